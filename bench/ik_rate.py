"""View IK on reachable, collision-free targets near the shelf: the share it solves.

Targets are made independently of the solver: uniform joint configurations within the limits,
kept when the arm there is free of the scene (the true geometry: boards, side table, objects)
and of itself (``arm_in_collision``) and its camera centre lies within ``--near`` m of the
shelf's box (interior grown by the boards); the target is that camera's centre and a look-at
point 0.4 m along its optical axis. ``view_ik`` (the planner's IKConfig) on the true geometry
must bring the camera within 5 mm and 1 degree of it, collision-free. Sampled scenes, each
gripper asked for.

Run: python bench/ik_rate.py [--scenes 8] [--per-scene 64] [--grippers franka_hand,...]
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

import lgas_jax as lg
from lgas_jax._src.scene import arm_model as am


def targets(key, scene, n, near, gripper, batch=4096, rounds=40):
    lo = np.asarray(scene.shelf_lo) - scene.board
    hi = np.asarray(scene.shelf_hi) + scene.board
    out = []
    rng = np.random.default_rng(int(jax.random.randint(key, (), 0, 2 ** 31 - 1)))
    for _ in range(rounds):
        q = (np.asarray(am.Q_LOWER) + rng.random((batch, 7))
             * (np.asarray(am.Q_UPPER) - np.asarray(am.Q_LOWER))).astype(np.float32)
        t = np.asarray(lg.arm_forward(q, gripper))
        c = t[:, :3, 3]
        d = np.linalg.norm(np.maximum(np.maximum(lo - c, c - hi), 0.0), axis=-1)
        keep = d <= near
        if not keep.any():
            continue
        q, t = q[keep], t[keep]
        free = ~np.asarray(lg.arm_in_collision(q, scene, gripper=gripper))
        views = np.concatenate([t[:, :3, 3], t[:, :3, 3] + 0.4 * t[:, :3, 2]], 1)[free]
        out.append(views)
        if sum(len(v) for v in out) >= n:
            break
    return np.concatenate(out)[:n].astype(np.float32)


def rate(scenes, per_scene, near, gripper, cfg=None):
    solved = total = 0
    t_solve = 0.0
    for i in range(scenes.batch_shape[0]):
        sc = scenes[i]
        v = targets(jax.random.PRNGKey(100 + i), sc, per_scene, near, gripper)
        t0 = time.perf_counter()
        q, ok = lg.view_ik(jax.random.PRNGKey(i), jnp.asarray(v), sc, None, cfg, gripper)
        ok = np.asarray(jax.block_until_ready(ok))
        t_solve += time.perf_counter() - t0
        # independent of the solver's own verdict: forward kinematics and MuJoCo-free exact test
        t = np.asarray(lg.arm_forward(np.asarray(q), gripper))
        err_p = np.linalg.norm(t[:, :3, 3] - v[:, :3], axis=-1)
        want = v[:, 3:] - v[:, :3]
        want /= np.linalg.norm(want, axis=-1, keepdims=True)
        err_a = np.degrees(np.arccos(np.clip((t[:, :3, 2] * want).sum(-1), -1, 1)))
        hit = np.asarray(lg.arm_in_collision(np.asarray(q), sc, gripper=gripper))
        good = (err_p <= 0.005) & (err_a <= 1.0) & ~hit
        solved += int(good.sum())
        total += len(v)
    return solved / max(total, 1), total, t_solve


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--scenes", type=int, default=8)
    p.add_argument("--per-scene", type=int, default=64)
    p.add_argument("--near", type=float, default=0.15)
    p.add_argument("--grippers", default="long_stroke,franka_hand,suction")
    p.add_argument("--restarts", type=int, default=None)
    p.add_argument("--iterations", type=int, default=None)
    p.add_argument("--refine", type=int, default=None)
    p.add_argument("--refine-sigma", type=float, default=None)
    p.add_argument("--refine-iterations", type=int, default=None)
    p.add_argument("--random-roll", type=float, default=None)
    a = p.parse_args()
    scenes = lg.sample_scenes(jax.random.PRNGKey(7), lg.SceneConfig(), n=a.scenes)
    cfg = lg.IKConfig()
    if a.restarts:
        cfg = cfg.replace(restarts=a.restarts)
    if a.iterations:
        cfg = cfg.replace(iterations=a.iterations)
    if a.refine is not None:
        cfg = cfg.replace(refine=a.refine)
    if a.random_roll is not None:
        cfg = cfg.replace(random_roll=a.random_roll)
    if a.refine_iterations is not None:
        cfg = cfg.replace(refine_iterations=a.refine_iterations)
    if a.refine_sigma is not None:
        cfg = cfg.replace(refine_sigma=a.refine_sigma)
    for name in a.grippers.split(","):
        r, n, secs = rate(scenes, a.per_scene, a.near, lg.gripper(name), cfg)
        print(json.dumps(dict(gripper=name, solved=round(r, 4), targets=n, ik=str(cfg),
                              solve_s=round(secs, 2))))


if __name__ == "__main__":
    main()
