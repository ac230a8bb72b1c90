"""Compile time of the full evaluation's episode programs (one per distinct scorer).

``lgas evaluate`` compiles every method's program before its first episode
(``runner.start_precompile``): the programs are traced one after the other and XLA compiles
them in worker threads, the longest compile first. This times that step for each ``--workers``
count and lowering order in one process (each from scratch: the in-process executable cache
and JAX's caches cleared, no persistent cache), the first being the named reference (1 = one
program after the other, as before).
Run: python bench/compile.py [--workers 1,0g,0] [--methods all]   (0 = the default thread count)
"""

from __future__ import annotations

import os
import sys
import time

import jax
import jax.numpy as jnp

sys.path.insert(0, os.path.dirname(__file__))
from common import parser, write  # noqa: E402

from lgas_jax._src.language import make_prompt, roi_for  # noqa: E402
from lgas_jax._src.evaluation import runner  # noqa: E402
from lgas_jax._src.evaluation import evaluate as ev  # noqa: E402
from lgas_jax._src.planning import methods as methods_lib  # noqa: E402
from lgas_jax._src.evaluation.evaluate import Task, default_batch_size  # noqa: E402
from lgas_jax._src.scene.scene import SceneConfig, sample_scenes  # noqa: E402


def main():
    p = parser("compile")
    p.add_argument("--workers", default="1,0g,0", help="comma-separated thread counts (0 = "
                   "default); a 'g' suffix lowers the programs in the methods' order instead of "
                   "the longest compile first")
    p.add_argument("--methods", default="all", help="comma-separated registry names or 'all'")
    p.add_argument("--batch-size", type=int, default=None,
                   help="scenes per vmapped call (default: the backend's, as lgas evaluate)")
    args = p.parse_args()
    names = list(methods_lib.METHODS) if args.methods == "all" else args.methods.split(",")
    chosen = [methods_lib.get_method(m) for m in names]
    cfg = ev.SensingConfig()
    batch = args.batch_size or default_batch_size()
    scenes = sample_scenes(jax.random.PRNGKey(0), SceneConfig(), batch)
    tasks = []
    for i in range(batch):  # the generated ROI: no parser needed for a compile
        _, slot, direction = make_prompt(jax.random.PRNGKey(i), scenes[i], grid=cfg.grid)
        tasks.append(Task(i, "", slot, direction, roi_for(scenes[i], slot, direction, cfg.grid),
                          0.0, True, 0.0))
    keys = jax.random.split(jax.random.PRNGKey(1), batch)
    boxes = jnp.stack([t.roi.box for t in tasks])
    masks = jnp.stack([jnp.asarray(t.roi.mask) for t in tasks])
    table = methods_lib.method_table(chosen, None, cfg.grid)
    programs = 1  # the methods of a run share one episode program (its planners a switch)
    runs = []
    for spec in args.workers.split(","):
        w, given = int(spec.rstrip("g")), spec.endswith("g")
        runner._COMPILED.clear()
        jax.clear_caches()
        t0 = time.perf_counter()
        sec = ev._start_precompile(chosen, table, scenes, keys, boxes, masks, cfg, batch,
                                   None, w or None, longest_first=not given)()
        runs.append(dict(workers=w or min(programs, os.cpu_count() or 1),
                         order="methods" if given else "longest_first",
                         wall_s=time.perf_counter() - t0, per_method_s=sec))
        print(runs[-1], flush=True)
    ref = runs[0]["wall_s"]
    write(args.out, dict(benchmark="compile", methods=names, batch_size=batch,
                         programs=programs, runs=runs,
                         speedup_vs_first=[ref / r["wall_s"] for r in runs]))


if __name__ == "__main__":
    main()
