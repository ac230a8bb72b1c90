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
    python bench/views_alone.py --n-scenes 200 --ideal 100 --out bench/results/views_alone.json

By default the scenes are the evaluation's set (``evaluation.scene_set.evaluation_scenes``:
scenes that the acceptance rule ``needs_manipulation`` rejects are replaced), and the rate on
the sampled scenes without the rule is reported beside it (``without_rule``); ``--no-rule``
measures the sampled scenes only.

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


def run(method_name, cfg, scenes, tasks, keys, log_prefix, limit=None, log=True, only=None):
    """Each scene's record of ``method_name`` under ``cfg``, one scene per call (the CPU's
    fastest layout, as evaluate's default batch of 1). -> list of dict rows. only: run just
    these scene indices."""
    from lgas_jax._src.evaluation.runner import compiled_episode, episode_args
    from lgas_jax._src.planning import methods as methods_lib

    m = methods_lib.get_method(method_name)
    table = methods_lib.method_table([m], None, cfg.grid)
    rows = []
    n = len(tasks) if limit is None else min(limit, len(tasks))
    for i in (range(n) if only is None else only):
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


def _summary(rows):
    return dict(views_alone_rate=float(np.mean([r["success"] for r in rows])),
                first_view=quartiles([r["first_view"] for r in rows]),
                overview=quartiles([r["coverage0"] for r in rows]),
                final_views_only=quartiles([r["final"] for r in rows]),
                n_objects=quartiles([r["n_objects"] for r in rows]),
                directions={d: float(np.mean([r["success"] for r in rows
                                              if r["direction"] == d]))
                            for d in sorted({r["direction"] for r in rows})})


def _reused(path, n, seed, scene_cfg, prompts):
    """The sampled scenes' Oracle rows from an earlier ``--no-rule`` run's JSON at ``path``
    (same seed, generator and prompts), waiting for the file: so that the two halves of the
    measurement can run side by side in two processes."""
    while not os.path.exists(path):
        time.sleep(10)
    time.sleep(2)  # let the writer finish
    with open(path) as f:
        old = json.load(f)
    if (old["seed"], old["scene_config"]) != (seed, repr(scene_cfg)) or old["n_scenes"] < n:
        raise ValueError(f"{path} measured another scene set: seed {old['seed']}, "
                         f"{old['n_scenes']} scenes, {old['scene_config']}")
    rows = old["oracle"][:n]
    if [r["prompt"] for r in rows] != prompts:
        raise ValueError(f"{path} has other prompts (another tree's make_prompt?)")
    return rows


def measure(n_scenes: int, seed: int = 0, ideal: int = 0, ideal_method: str = "ours",
            scene_cfg=None, log: bool = True, rule: bool = True, reuse=None,
            partial=None) -> dict:
    """The measurement (module doc) on the first ``n_scenes`` scenes of ``lgas evaluate --seed
    seed``; ``ideal``: also run ``ideal_method`` with ideal manipulation on the first N.

    rule: also the scene set ``lgas evaluate`` uses (``scene_set.evaluation_scenes``): the
    scenes that the acceptance rule ``needs_manipulation`` rejects are replaced, and the Oracle
    runs on the replacements, so the rate is given on both sets (``without_rule``, and the
    top-level keys for the evaluation's set); the ideal run uses the evaluation's set.
    reuse: the path of a ``--no-rule`` run's JSON whose Oracle rows stand for the sampled
    scenes' (``_reused``); partial: a path where this process's own rows go first."""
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
    if reuse is None:
        oracle = run("Oracle", views_cfg, scenes, tasks, keys, "oracle-views-only", log=log)
    out = dict(machine=device_info(), seed=seed, n_scenes=n, scene_config=repr(scene_cfg),
               lgas_jax=os.path.dirname(__import__("lgas_jax").__file__), rule=rule)
    ev_scenes, ev_tasks, extra = scenes, tasks, {}
    if rule:
        from lgas_jax._src.evaluation.scene_set import evaluation_scenes

        t1 = time.perf_counter()
        ev_scenes, ev_tasks, stats = evaluation_scenes(k_scene, k_prompt, scene_cfg, n, base)
        rule_s = time.perf_counter() - t1
        new = [p for p, (b, _) in enumerate(stats["source"]) if b > 0]
        extra = {r["scene"]: r for r in run("Oracle", views_cfg, ev_scenes, ev_tasks, keys,
                                            "oracle-views-only (replacement)", log=log,
                                            only=new)}
    if ideal:
        if "manipulation" in SensingConfig.__dataclass_fields__:
            ideal_cfg = base.replace(manipulation="ideal")
        else:  # an older tree: the same removals spelled out
            ideal_cfg = base.replace(grasp=None, relocation="staging")
        rows = run(ideal_method, ideal_cfg, ev_scenes, ev_tasks, keys, f"{ideal_method}-ideal",
                   limit=ideal, log=log)
        out.update(ideal_method=ideal_method, ideal_scenes=len(rows),
                   ideal_success_rate=float(np.mean([r["success"] for r in rows])),
                   ideal_moved_mean=float(np.mean([r["moved"] for r in rows])),
                   ideal_views_mean=float(np.mean([r["views"] for r in rows])), ideal=rows)
    if partial is not None:  # what this process measured, in case the rest fails
        with open(partial, "w") as f:
            json.dump(dict(out, replacements=list(extra.values()),
                           rule_stats=stats if rule else None), f, default=str)
    if reuse is not None:
        oracle = _reused(reuse, n, seed, scene_cfg, [t.prompt for t in tasks])
    if rule:
        kept = [extra.get(p, oracle[p]) for p in range(n)]
        dense0 = {i: (c, ok) for b, i, c, ok in stats["tried"] if b == 0}
        for r in oracle:
            r["dense"], r["accepted"] = dense0[r["scene"]]
        rejected0 = [r for r in oracle if not r["accepted"]]
        tried = stats["candidates"]
        out.update(_summary(kept), oracle=kept, without_rule=dict(_summary(oracle), oracle=oracle),
                   rule_stats=dict({k: v for k, v in stats.items() if k != "tried"},
                                   rejected_of_first=len(rejected0),
                                   rejected_fraction=(stats["rejected_views"]
                                                      + stats["rejected_prompt"]) / tried,
                                   oracle_success_among_rejected=float(np.mean(
                                       [r["success"] for r in rejected0])) if rejected0 else None,
                                   seconds=rule_s, seconds_per_candidate=rule_s / tried),
                   dense_coverage=quartiles(stats["dense_coverage"]))
    else:
        out.update(_summary(oracle), oracle=oracle)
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
    p.add_argument("--no-rule", action="store_true",
                   help="only the scenes as sampled, without the evaluation's acceptance rule")
    p.add_argument("--reuse", default=None, metavar="JSON",
                   help="take the sampled scenes' Oracle rows from this --no-rule run's output "
                        "(waits for it): the two halves side by side in two processes")
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)

    from lgas_jax._src.scene.scene import SceneConfig

    scene_cfg = SceneConfig(**{f: ast.literal_eval(v) for f, v in
                               (item.split("=", 1) for item in a.scene)})
    out = measure(a.n_scenes, a.seed, a.ideal, a.ideal_method, scene_cfg, rule=not a.no_rule,
                  reuse=a.reuse, partial=a.out and a.out + ".partial")
    summary = {k: v for k, v in out.items() if k not in ("oracle", "ideal")}
    if "without_rule" in summary:
        summary["without_rule"] = {k: v for k, v in summary["without_rule"].items()
                                   if k != "oracle"}
    for k in ("source", "dense_coverage"):
        summary.get("rule_stats", {}).pop(k, None)
    print(json.dumps(summary, indent=1))
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
