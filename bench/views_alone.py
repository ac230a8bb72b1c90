"""How often views alone suffice: the Oracle with removals off on seeded scenes (paper §III-E).

The paper's scenes are built so that "the ROI cannot be fully covered by simply changing
viewpoints but requires object manipulation". This measures it: the Oracle (true coverage
from the simulator, the best scorer there is) with ``max_removals_per_view=0``, the usual 8
viewpoints and the overview integrated, on the scenes and prompts ``lgas evaluate --seed S``
draws. It also reports the ROI coverage after the Oracle's first viewpoint (the best single
arm-feasible viewpoint its search finds, the overview integrated) and, with ``--ideal``, the
success of a method (default ours) with ideal manipulation on the same scenes, so that a low
views-alone rate is not bought with an unobservable ROI.

    python bench/views_alone.py --n-scenes 40 --out /tmp/va.json
    python bench/views_alone.py --n-scenes 200 --ideal 60 --out bench/results/views_alone.json

Prints one line per scene and writes JSON (rates, quartiles, per-scene rows, the machine).
The generator measured is the default ``SceneConfig`` (``--scene FIELD=VALUE`` changes a
field) of whatever ``lgas_jax`` imports: an older tree's on PYTHONPATH measures its generator.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import device_info  # noqa: E402


def run(method_name, cfg, scenes, tasks, keys, log_prefix, limit=None, log=True):
    """Each scene's record of ``method_name`` under ``cfg``, one scene per call (the CPU's
    fastest layout, as evaluate's default batch of 1). -> list of dict rows."""
    from lgas_jax._src.evaluation.runner import compiled_episode, episode_args
    from lgas_jax._src.planning import methods as methods_lib

    m = methods_lib.get_method(method_name)
    table = methods_lib.method_table([m], None, cfg.grid)
    rows = []
    n = len(tasks) if limit is None else min(limit, len(tasks))
    for i in range(n):
        sc = jax.tree_util.tree_map(lambda x: x[i], scenes)
        t = tasks[i]
        args = episode_args(keys[i], sc, t.roi.box, t.roi.mask, table.variables,
                            table.index[m.name])
        exe, compile_s = compiled_episode(False, table.scorers, cfg, args)
        t0 = time.perf_counter()
        rec = jax.block_until_ready(exe(*args))
        steps = np.asarray(rec.step_coverage)[: int(rec.n_steps)]
        row = dict(scene=i, prompt=t.prompt, direction=t.direction, anchor=int(t.anchor),
                   success=bool(rec.success), coverage0=float(rec.coverage0),
                   first_view=float(steps[0]) if len(steps) else float(rec.coverage0),
                   final=float(rec.coverage), views=int(rec.n_views),
                   moved=int(rec.objects_moved), n_objects=int(np.asarray(sc.active).sum()),
                   seconds=time.perf_counter() - t0, compile_s=compile_s)
        rows.append(row)
        if log:
            print(f"{log_prefix} {i:3d} ok={int(row['success'])} c0={row['coverage0']:.2f} "
                  f"v1={row['first_view']:.2f} end={row['final']:.2f} views={row['views']} "
                  f"moved={row['moved']} n={row['n_objects']} {row['direction']:6s} "
                  f"{row['seconds']:.1f}s{f' (compile {compile_s:.0f}s)' if compile_s else ''}",
                  flush=True)
    return rows


def quartiles(x):
    q = np.percentile(np.asarray(x, np.float64), [25, 50, 75]) if len(x) else [np.nan] * 3
    return dict(q1=float(q[0]), median=float(q[1]), q3=float(q[2]))


def measure(n_scenes: int, seed: int = 0, ideal: int = 0, ideal_method: str = "ours",
            scene_cfg=None, log: bool = True) -> dict:
    """The measurement (module doc) on the first ``n_scenes`` scenes of ``lgas evaluate --seed
    seed``; ``ideal``: also run ``ideal_method`` with ideal manipulation on the first N."""
    from lgas_jax._src.evaluation.evaluate import make_tasks
    from lgas_jax._src.planning.config import SensingConfig
    from lgas_jax._src.scene.scene import SceneConfig, sample_scenes

    key = jax.random.PRNGKey(seed)
    k_scene, k_prompt, k_ep = jax.random.split(key, 3)  # as evaluate() splits its key
    n = n_scenes
    keys = jax.random.split(k_ep, n)
    scene_cfg = SceneConfig() if scene_cfg is None else scene_cfg
    scenes = sample_scenes(k_scene, scene_cfg, n)
    base = SensingConfig()
    tasks = make_tasks(k_prompt, scenes, n, base.grid)
    t0 = time.perf_counter()
    views_cfg = base.replace(max_removals_per_view=0)
    oracle = run("Oracle", views_cfg, scenes, tasks, keys, "oracle-views-only", log=log)
    out = dict(machine=device_info(), seed=seed, n_scenes=n, scene_config=repr(scene_cfg),
               lgas_jax=os.path.dirname(__import__("lgas_jax").__file__),
               views_alone_rate=float(np.mean([r["success"] for r in oracle])),
               first_view=quartiles([r["first_view"] for r in oracle]),
               overview=quartiles([r["coverage0"] for r in oracle]),
               final_views_only=quartiles([r["final"] for r in oracle]),
               n_objects=quartiles([r["n_objects"] for r in oracle]),
               directions={d: float(np.mean([r["success"] for r in oracle
                                             if r["direction"] == d]))
                           for d in sorted({r["direction"] for r in oracle})},
               oracle=oracle)
    if ideal:
        if "manipulation" in SensingConfig.__dataclass_fields__:
            ideal_cfg = base.replace(manipulation="ideal")
        else:  # an older tree: the same removals spelled out
            ideal_cfg = base.replace(grasp=None, relocation="staging")
        rows = run(ideal_method, ideal_cfg, scenes, tasks, keys, f"{ideal_method}-ideal",
                   limit=ideal, log=log)
        out.update(ideal_method=ideal_method, ideal_scenes=len(rows),
                   ideal_success_rate=float(np.mean([r["success"] for r in rows])),
                   ideal_moved_mean=float(np.mean([r["moved"] for r in rows])),
                   ideal_views_mean=float(np.mean([r["views"] for r in rows])), ideal=rows)
    out["wall_s"] = time.perf_counter() - t0
    return out


def main(argv=None):
    import ast

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--n-scenes", type=int, default=40)
    p.add_argument("--seed", type=int, default=0, help="as lgas evaluate --seed")
    p.add_argument("--ideal", type=int, default=0,
                   help="also run --ideal-method with ideal manipulation on the first N scenes")
    p.add_argument("--ideal-method", default="ours")
    p.add_argument("--scene", action="append", default=[], metavar="FIELD=VALUE",
                   help="a SceneConfig field for this run, e.g. shelf_height='(0.25, 0.32)'")
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)

    from lgas_jax._src.scene.scene import SceneConfig

    scene_cfg = SceneConfig(**{f: ast.literal_eval(v) for f, v in
                               (item.split("=", 1) for item in a.scene)})
    out = measure(a.n_scenes, a.seed, a.ideal, a.ideal_method, scene_cfg)
    summary = {k: v for k, v in out.items() if k not in ("oracle", "ideal")}
    print(json.dumps(summary, indent=1))
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
