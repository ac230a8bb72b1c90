"""Benchmark: RRT-Connect plans/s (OMPL, MuJoCo collision checks) and the grasp test's cost.

Usage: python bench/arm_motion.py [--out bench/results/arm_motion_cpu.json] [--queries 12]

* plans: ``ArmScene.plan`` between random collision-free configurations with the hand in front
  of the shelf (1 cm clear), on the default scene: RRT-Connect only (try_direct=False), and as
  robot time uses it (straight segment first). Reference in the same run: OMPL's one-tree RRT
  on the same queries, validity checker and resolution (a planner the field compares to).
  Reported: median/min/max seconds a plan, plans/s, success rate, collision checks a plan.
* one MuJoCo collision check (mj_kinematics + mj_collision through the validity checker).
* grasp: ``grasp_candidates`` (IK of every object's 6 grasps + the clearance table, once per
  episode) and ``graspable`` (every removal decision), jitted, compile apart.
"""

from __future__ import annotations

import os
import statistics
import sys
import time

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import block, parser, timeit, write  # noqa: E402

from lgas_jax._src.arm import motion  # noqa: E402
from lgas_jax._src.arm.grasp import grasp_candidates, graspable  # noqa: E402
from lgas_jax._src.scene import arm_model  # noqa: E402
from lgas_jax._src.scene.scene import default_scene  # noqa: E402


def queries(arm, scene, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(arm_model.Q_LOWER), np.asarray(arm_model.Q_UPPER)
    hand = arm.model.body("hand").id
    front = float(scene.shelf_lo[0]) - 0.25
    out = []
    while len(out) < 2 * n:
        q = lo + rng.random(7) * (hi - lo)
        if arm.clearance(q, 0.01) >= 0.01 and arm.data.xpos[hand][0] > front:
            out.append(q)
    return list(zip(out[::2], out[1::2]))


def run_planner(arm, pairs, cfg) -> dict:
    times, checks, ok = [], [], 0
    for i, (a, b) in enumerate(pairs):
        p = arm.plan(a, b, cfg, seed=i)
        times.append(p.plan_seconds)
        checks.append(p.checks)
        ok += p.ok
    return dict(median_s=statistics.median(times), min_s=min(times), max_s=max(times),
                plans_per_s=len(times) / sum(times), success=ok / len(pairs),
                checks_median=statistics.median(checks), queries=len(pairs))


def main():
    ap = parser("arm_motion")
    ap.add_argument("--queries", type=int, default=12)
    args = ap.parse_args()
    scene = default_scene()
    arm = motion.ArmScene(scene)
    pairs = queries(arm, scene, args.queries)
    out = dict(scene="default_scene", lipschitz_m_per_rad=arm.lipschitz)
    rrt_only = motion.MotionConfig(try_direct=False)
    out["rrt_connect"] = run_planner(arm, pairs, rrt_only)
    out["rrt_connect_direct_first"] = run_planner(arm, pairs, motion.MotionConfig())
    out["reference_ompl_rrt"] = run_planner(
        arm, pairs, motion.MotionConfig(try_direct=False, planner="RRT"))
    q = np.asarray(arm_model.Q_READY)
    t = time.perf_counter()
    for _ in range(2000):
        arm.clearance(q, 0.01)
    out["collision_check_us"] = (time.perf_counter() - t) / 2000 * 1e6
    key = jax.random.PRNGKey(0)
    cand = jax.jit(grasp_candidates)
    out["grasp_candidates"] = timeit(lambda: block(cand(key, scene)), repeats=5)
    grasps = cand(key, scene)
    gfn = jax.jit(graspable)
    out["graspable"] = timeit(lambda: block(gfn(grasps, scene, scene.active)), repeats=21)
    for k, v in out.items():
        print(k, v)
    write(args.out, out)


if __name__ == "__main__":
    main()
