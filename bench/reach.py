"""Reach of the arm on sampled scenes, and Table I's chosen viewpoints under the arm's test.

* ``objects``: active objects the arm cannot reach (``arm.reach.object_reach``) on --scenes
  sampled scenes (SceneConfig defaults: the paper's ranges);
* ``rois``: every non-empty ROI (anchor x direction) of those scenes that no view from the
  front can look into with an IK solution (``arm.reach.roi_reach``);
* ``table1_views``: the method "ours" on the first --episodes scenes and prompts of
  ``lgas evaluate --seed 0`` with the reach-sphere proxy (Table I as it was made), each chosen
  viewpoint tested with ``view_ik`` against the true scene (the arm's exact collision test).

Run: python bench/reach.py [--scenes 30] [--episodes 100]
"""

from __future__ import annotations

import os
import sys

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import parser, write  # noqa: E402

import lgas_jax as lg  # noqa: E402
from lgas_jax._src.arm.reach import object_reach, roi_reach  # noqa: E402
from lgas_jax._src.evaluation.evaluate import make_tasks  # noqa: E402
from lgas_jax._src.language.roi import roi_box, roi_nonempty  # noqa: E402
from lgas_jax._src.planning.config import SensingConfig  # noqa: E402


def scene_reach(n, seed):
    scenes = lg.sample_scenes(jax.random.PRNGKey(seed), lg.SceneConfig(), n)
    grid = lg.GridConfig()
    cfg = lg.IKConfig(restarts=8, iterations=30)
    obj = jax.jit(lambda k, s: object_reach(k, s, cfg))
    rr = jax.jit(lambda k, s, b: roi_reach(k, s, b, lg.IKConfig(restarts=4, iterations=30)))
    n_obj = n_obj_out = n_roi = n_roi_out = 0
    depth_out = []
    for i in range(n):
        s = scenes[i]
        ok = np.asarray(obj(jax.random.PRNGKey(i), s))
        act = np.asarray(s.active)
        n_obj += int(act.sum())
        n_obj_out += int((act & ~ok).sum())
        depth_out += (np.asarray(s.obj_pos)[act & ~ok, 0] - float(s.shelf_lo[0])).tolist()
        pairs = np.argwhere(np.asarray(roi_nonempty(s, grid)))
        boxes = jnp.stack([roi_box(s, int(a), int(d)) for a, d in pairs])
        # pad to the most ROIs a scene can have: one compile for every scene
        full = jnp.zeros((4 * s.num_slots, 2, 3)).at[:len(pairs)].set(boxes)
        reach = np.asarray(rr(jax.random.PRNGKey(1000 + i), s, full))[:len(pairs)]
        n_roi += len(pairs)
        n_roi_out += int((~reach).sum())
    return dict(scenes=n, seed=seed, objects=n_obj, objects_out_of_reach=n_obj_out,
                objects_out_share=n_obj_out / max(n_obj, 1),
                out_of_reach_depth_behind_opening_m=dict(
                    min=float(np.min(depth_out)) if depth_out else None,
                    median=float(np.median(depth_out)) if depth_out else None),
                rois=n_roi, rois_out_of_reach=n_roi_out)


def table1_views(n):
    key = jax.random.PRNGKey(0)  # lgas evaluate --seed 0
    k_scene, k_prompt, k_ep = jax.random.split(key, 3)
    keys = jax.random.split(k_ep, 100)
    scenes = lg.sample_scenes(k_scene, lg.SceneConfig(), 100)
    cfg = SensingConfig(views=lg.ViewConfig(reach_model="sphere"))
    tasks = make_tasks(k_prompt, scenes, n, cfg.grid)
    total = bad = 0
    for i in range(n):
        res = lg.run_episode(keys[i], scenes[i], tasks[i].roi, "ours", cfg=cfg, images=False)
        views = np.asarray(res.views, np.float32)
        if len(views) == 0:
            continue
        _, ok = lg.view_ik(jax.random.PRNGKey(i), views, scenes[i])
        total += len(views)
        bad += int((~np.asarray(ok)).sum())
    return dict(episodes=n, method="ours", views=total, unreachable=bad,
                unreachable_share=bad / max(total, 1))


def main():
    p = parser("reach")
    p.add_argument("--scenes", type=int, default=30)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=5)
    args = p.parse_args()
    write(args.out, dict(benchmark="reach", sampled=scene_reach(args.scenes, args.seed),
                         table1_views=table1_views(args.episodes)))


if __name__ == "__main__":
    main()
