"""Training-sample generation throughput (samples/s), compile apart, median of repeats.

Run: python bench/generate.py [--samples 500] [--batch-scenes 50]
"""

from __future__ import annotations

import os
import sys

import jax

sys.path.insert(0, os.path.dirname(__file__))
from common import parser, timeit, write  # noqa: E402

from lgas_jax._src.datagen import SampleConfig, make_samples  # noqa: E402


def main():
    p = parser("generate")
    p.add_argument("--samples", type=int, default=200)
    p.add_argument("--batch-scenes", type=int, default=20)
    args = p.parse_args()
    cfg = SampleConfig()
    seeds = iter(range(10_000))

    def run():
        s = make_samples(jax.random.PRNGKey(next(seeds)), args.samples, cfg,
                         batch_scenes=args.batch_scenes)
        return s.coverage.sum()

    t = timeit(run, max(2, args.repeats // 2))
    observes = cfg.situations * (1 + 2 * cfg.max_history + cfg.views_per_situation)
    per = cfg.per_scene
    res = dict(benchmark="generate", samples=args.samples, batch_scenes=args.batch_scenes,
               config=cfg.to_dict(), timing=t,
               samples_per_s=args.samples / t["median_s"],
               renders_per_s=args.samples / per * observes / t["median_s"],
               seconds_per_10k=1e4 / (args.samples / t["median_s"]))
    write(args.out, res)


if __name__ == "__main__":
    main()
