"""What the view IK's settings cost a planner decision: one GMM-MPC decision with ROI-ScoreNet
on the default scene after the overview (as bench/arm.py's "decision"), and the arm's test
alone on 100 elites, for several IKConfigs in ONE process, the variants' repeats interleaved
(so that a shared machine's load falls on all of them alike).

Run: python bench/ik_cost.py [--repeats 9]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import time

import jax
import numpy as np

import lgas_jax as lg
from lgas_jax._src.arm.feasibility import view_feasible
from lgas_jax._src.planning.episode import plan_viewpoint

sys.path.insert(0, os.path.dirname(__file__))
from arm import decision_inputs  # noqa: E402

VARIANTS = {"restarts 8, no refine (main's IK)": dict(refine=0, random_roll=0.02),
            "restarts 8, refine 4 x 8 steps, random starts roll free (default)": dict(),
            "restarts 8, no refine, random starts roll free": dict(refine=0)}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--repeats", type=int, default=9)
    a = p.parse_args()
    scorer, variables, scene, base, roi, state, key = decision_inputs()
    elites, _ = lg.sample_feasible_views(jax.random.PRNGKey(2), scene, state, 100, base.views)
    fns = {}
    for name, ch in VARIANTS.items():
        views = base.views.replace(ik=base.views.ik.replace(**ch))
        cfg = base.replace(views=views)
        dec = jax.jit(functools.partial(plan_viewpoint, scorer=scorer, cfg=cfg))
        test = jax.jit(lambda e, views=views: view_feasible(key, e, scene, state, views))
        jax.block_until_ready(dec(key, scene, state, roi.mask, variables))
        jax.block_until_ready(test(elites))
        fns[name] = (dec, test)
    times = {n: ([], []) for n in fns}
    for _ in range(a.repeats):
        for name, (dec, test) in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(dec(key, scene, state, roi.mask, variables))
            t1 = time.perf_counter()
            jax.block_until_ready(test(elites))
            t2 = time.perf_counter()
            times[name][0].append(t1 - t0)
            times[name][1].append(t2 - t1)
    out = {n: dict(decision_median_s=float(np.median(d)), arm_test_100_median_s=float(np.median(t)))
           for n, (d, t) in times.items()}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
