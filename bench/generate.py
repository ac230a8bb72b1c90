"""Training-sample generation throughput (samples/s), compile apart, median of repeats.

Three numbers: ``make_samples`` in memory; encoding + deflating + writing one shard of those
samples (``write_shard``, CPU work); and ``lgas generate`` end to end into a fresh directory
(``--shards`` shards of ``--samples``, manifest and checksums included) with the shard writes
in background threads (default) and inline (writers=1), the in-memory rate as the reference.

Run: python bench/generate.py [--samples 500] [--batch-scenes 50] [--shards 4]
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile

import jax

sys.path.insert(0, os.path.dirname(__file__))
from common import parser, timeit, write  # noqa: E402

from lgas_jax._src.data.datagen import SampleConfig, generate, make_samples  # noqa: E402
from lgas_jax._src.data.samples import to_numpy, write_shard  # noqa: E402


def main():
    p = parser("generate")
    p.add_argument("--samples", type=int, default=200)
    p.add_argument("--batch-scenes", type=int, default=20)
    p.add_argument("--shards", type=int, default=3,
                   help="shards of --samples each for the end-to-end run (0: skip it)")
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
    shard = to_numpy(make_samples(jax.random.PRNGKey(0), args.samples, cfg,
                                  batch_scenes=args.batch_scenes))
    tmp = tempfile.mkdtemp(prefix="lgas_bench_")
    try:
        t_w = timeit(lambda: write_shard(os.path.join(tmp, "shard.npz"), shard),
                     max(3, args.repeats // 2))
        res["write_shard"] = dict(timing=t_w, samples_per_s=args.samples / t_w["median_s"],
                                  bytes=os.path.getsize(os.path.join(tmp, "shard.npz")))
        n = args.samples * args.shards
        for name, writers in (("files_background", min(4, os.cpu_count() or 1)),
                              ("files_inline", 1)):
            if not args.shards:
                break
            runs = iter(range(10_000))

            def run():
                d = os.path.join(tmp, f"{name}_{next(runs)}")
                m = generate(d, n, seed=1, cfg=cfg, shard_size=args.samples,
                             batch_scenes=args.batch_scenes, progress=False, writers=writers)
                shutil.rmtree(d)
                return m

            t_e = timeit(run, 2)
            res[name] = dict(samples=n, writers=writers,
                             timing=t_e, samples_per_s=n / t_e["median_s"],
                             seconds_per_10k=1e4 * t_e["median_s"] / n,
                             vs_in_memory=(n / t_e["median_s"]) / res["samples_per_s"])
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    write(args.out, res)


if __name__ == "__main__":
    main()
