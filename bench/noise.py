"""Success under sensor noise: method "ours" on N seeded scenes, noiseless and at the
two SENSOR_PRESETS levels (robot/noise.py), every other setting the paper's (SensingConfig()).

The scenes, prompts and episode keys are those of ``evaluate`` with the same seed, the same at
every level; only the frames the episode integrates change. Each episode runs alone
(``run_episode``, keeping its frames), is recorded (``record_episode``) and replayed through ``SensingSession``
(the replay must match it step by step: mismatches are counted). "true coverage" re-renders the
episode's own viewpoints and object removals with a perfect sensor and integrates those
frames: what the robot really saw, against the coverage its noisy belief claims; "verified
SR" counts episodes whose true coverage reaches c_max. Writes OUT/noise.json and OUT/noise.md;
exits 1 if any number is not finite or a replay departs from its episode.

Run: python bench/noise.py [--n-scenes 30] [--seed 0] [--c-max 0.8] [--out results/noise]
"""

from __future__ import annotations

import argparse
import math
import os
import shlex
import sys
import time

import jax
import numpy as np

import lgas_jax as lg  # noqa: F401  (the public package first: it sets up the modules)
from lgas_jax._src.runtime import fileio
from lgas_jax._src.planning.config import SensingConfig
from lgas_jax._src.evaluation.runner import run_episode
from lgas_jax._src.evaluation.evaluate import make_tasks
from lgas_jax._src.sensing.noise import SENSOR_PRESETS
from lgas_jax._src.robot.recording import record_episode, replay, replay_mismatches
from lgas_jax._src.scene.scene import SceneConfig, sample_scenes

LEVELS = ("none",) + tuple(SENSOR_PRESETS)


def run_level(level: str, scenes, tasks, keys, c_max: float) -> dict:
    noise = None if level == "none" else SENSOR_PRESETS[level]
    cfg = SensingConfig(c_max=c_max, sensor_noise=noise, keep_frames=True)
    perfect = cfg.replace(sensor_noise=None)
    rows, mismatches, t0, compile_s = [], 0, time.perf_counter(), 0.0
    for i, task in enumerate(tasks):
        res = run_episode(keys[i], scenes[i], task.prompt, "ours", cfg=cfg, images=False)
        compile_s += res.compile_seconds
        rec = record_episode(keys[i], scenes[i], res, cfg)
        mismatches += len(replay_mismatches(rec, replay(rec)))
        true = replay(record_episode(keys[i], scenes[i], res, perfect,
                                     rerender=True)).coverage
        rows.append(dict(success=res.success, final=res.final_coverage, cov0=res.coverage0,
                         true=float(true[-1]), moved=res.objects_moved,
                         views=res.unique_viewpoints,
                         finite=bool(np.all(np.isfinite(res.coverage))
                                     and math.isfinite(res.final_coverage))))
    arr = lambda k: np.asarray([r[k] for r in rows], np.float64)  # noqa: E731
    ms = lambda k: (float(arr(k).mean()), float(arr(k).std()))  # noqa: E731
    return dict(level=level, sensor_noise=None if noise is None else noise.to_dict(),
                n=len(rows), sr=100.0 * arr("success").mean(),
                verified_sr=100.0 * (arr("true") >= cfg.c_max).mean(),
                final_coverage=ms("final"), true_coverage=ms("true"), coverage0=ms("cov0"),
                objects_moved=ms("moved"), viewpoints=ms("views"),
                all_finite=all(r["finite"] for r in rows), replay_mismatches=mismatches,
                compile_s=compile_s, wall_s=time.perf_counter() - t0,
                success_by_scene=[bool(r["success"]) for r in rows])


def markdown(rows, command: str, c_max: float) -> str:
    out = [f"Command: `{command}`", "",
           f"Method ours, {rows[0]['n']} seeded scenes (evaluate's scenes and prompts), c_max "
           f"{c_max}, otherwise paper settings (8 viewpoints, staging 3, 320x180 camera, 2 cm "
           "voxels); "
           "sensor model lgas_jax/_src/sensing/noise.py. Means ± population std.", "",
           "| Sensor | SR (%) | verified SR (%) | final coverage (belief) | true coverage | "
           "coverage after v0 | # Obj-moved | # Viewpoints | finite | replay mismatches |",
           "|---|---:|---:|---:|---:|---:|---:|---:|:---:|---:|"]
    pm = lambda m: f"{m[0]:.2f} ± {m[1]:.2f}"  # noqa: E731
    for r in rows:
        out.append(f"| {r['level']} | {r['sr']:.0f} | {r['verified_sr']:.0f} | "
                   f"{pm(r['final_coverage'])} | {pm(r['true_coverage'])} | "
                   f"{pm(r['coverage0'])} | {pm(r['objects_moved'])} | {pm(r['viewpoints'])} | "
                   f"{'yes' if r['all_finite'] else 'NO'} | {r['replay_mismatches']} |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n-scenes", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--c-max", type=float, default=0.8, help="success coverage (paper: 0.8)")
    p.add_argument("--levels", default=",".join(LEVELS), help=f"subset of {LEVELS}")
    p.add_argument("--out", default="results/noise")
    argv = sys.argv[1:] if argv is None else list(argv)
    args = p.parse_args(argv)
    command = shlex.join(["python", "bench/noise.py"] + argv)
    levels = [s for s in args.levels.split(",") if s]
    bad = [s for s in levels if s not in LEVELS]
    if bad:
        raise SystemExit(f"unknown levels {bad}; choose from {LEVELS}")
    # evaluate's layout of the seed: scenes, prompts, episode keys
    k_scene, k_prompt, k_ep = jax.random.split(jax.random.PRNGKey(args.seed), 3)
    scenes = sample_scenes(k_scene, SceneConfig(), args.n_scenes)
    tasks = make_tasks(k_prompt, scenes, args.n_scenes, SensingConfig().grid)
    keys = jax.random.split(k_ep, args.n_scenes)
    rows = []
    for level in levels:
        rows.append(run_level(level, scenes, tasks, keys, args.c_max))
        r = rows[-1]
        print(f"{level}: SR {r['sr']:.0f}% verified {r['verified_sr']:.0f}%, coverage "
              f"{r['final_coverage'][0]:.3f} (true {r['true_coverage'][0]:.3f}), finite "
              f"{r['all_finite']}, replay mismatches {r['replay_mismatches']}, compile "
              f"{r['compile_s']:.0f} s, wall {r['wall_s']:.0f} s", flush=True)
    os.makedirs(args.out, exist_ok=True)
    fileio.atomic_write_json(os.path.join(args.out, "noise.json"),
                             dict(command=command, seed=args.seed, c_max=args.c_max,
                                  device=jax.devices()[0].platform,
                                  jax=jax.__version__, rows=rows,
                                  prompt_mismatch=int(sum(not t.prompt_ok for t in tasks))))
    table = markdown(rows, command, args.c_max)
    fileio.atomic_write_bytes(os.path.join(args.out, "noise.md"), table.encode())
    print(table)
    return 0 if all(r["all_finite"] and not r["replay_mismatches"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
