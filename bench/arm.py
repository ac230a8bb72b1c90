"""The arm in the planner: kinematics, batched view IK against mink, feasibility's cost.

Measured in one run, compile apart (common.timeit), on this machine:

* ``kinematics``: camera pose of B configurations, the closed form (``arm_forward``, jitted)
  against MJX (``jax.vmap(mjx.kinematics)`` on the exported arm, the camera read from
  ``cam_xpos``/``cam_xmat``) -- the reason the library uses the closed form;
* ``ik``: ``view_ik`` (one jitted batched solve, default IKConfig) on B targets made by
  ``arm_forward`` of random self-collision-free configurations, solves/s and success (centre
  within 5 mm, axis within 1 degree); the named reference: mink (MuJoCo IK, daqp QP solver)
  solving the first --ref targets one by one on the same model (a FrameTask on the
  ``wrist_cam_opencv`` site, roll free), with its success on the same targets;
* ``decision``: one GMM-MPC decision with ROI-ScoreNet on the default scene after the
  overview, reach_model "sphere" (no arm) against "arm" (the arm's test on the elites) and
  "arm" with arm_in_search (the test on every sample); the arm's share of a decision, and
  the arm's test alone on the K elites; over --fallback-scenes sampled scenes (an ROI from
  a generated prompt, after the overview), how often each variant finds no view the arm
  can take (the camera then goes back to v0), the scorer's value of the chosen view, and the
  mean decision time there (the default "arm" searches again with the full test when none of
  its elites is reachable).

Run: python bench/arm.py [--batch 1000] [--ref 30] [--parts decision,ik,kinematics]
"""

from __future__ import annotations

import functools
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import block, parser, timeit, write  # noqa: E402

import lgas_jax as lg  # noqa: E402
from lgas_jax._src.arm import collision as col  # noqa: E402
from lgas_jax._src.arm.feasibility import view_feasible  # noqa: E402
from lgas_jax._src.arm.kinematics import forward_unchecked  # noqa: E402
from lgas_jax._src.models.checkpoint import load_scorenet  # noqa: E402
from lgas_jax._src.planning.config import SensingConfig  # noqa: E402
from lgas_jax._src.planning.episode import plan_viewpoint  # noqa: E402
from lgas_jax._src.planning.scorers import SCORE_FUNCTIONS, Scorer  # noqa: E402
from lgas_jax._src.scene import arm_model as am  # noqa: E402
from lgas_jax._src.scene.scene import make_scene  # noqa: E402


def targets(n, seed=1):
    lo, hi = np.asarray(am.Q_LOWER), np.asarray(am.Q_UPPER)
    q = (lo + np.random.default_rng(seed).random((4 * n, 7)) * (hi - lo)).astype(np.float32)
    a, b = col.capsule_segments([jnp.asarray(q[:, i]) for i in range(7)])
    q = q[~np.asarray(col.self_collision(a, b))][:n]
    t = np.asarray(lg.arm_forward(q))
    return np.concatenate([t[:, :3, 3], t[:, :3, 3] + 0.4 * t[:, :3, 2]], 1).astype(np.float32)


def view_errors(q, views):
    t = np.asarray(lg.arm_forward(np.asarray(q, np.float32)))
    d = views[:, 3:] - views[:, :3]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    err = np.linalg.norm(t[:, :3, 3] - views[:, :3], axis=1)
    ang = np.degrees(np.arccos(np.clip((t[:, :3, 2] * d).sum(1), -1, 1)))
    return (err <= 0.005) & (ang <= 1.0)


def kinematics(n, repeats):
    import mujoco
    from mujoco import mjx

    q = jnp.asarray(np.random.default_rng(0).uniform(am.Q_LOWER, am.Q_UPPER, (n, 7)),
                    jnp.float32)
    closed = jax.jit(forward_unchecked)
    ours = timeit(lambda: block(closed(q)), repeats)
    m = mujoco.MjModel.from_xml_string(am.arm_mjcf())
    mx = mjx.put_model(m)
    d0 = mjx.make_data(mx)
    cam = m.camera(am.CAMERA_NAME).id

    @jax.jit
    def mjx_fk(q):
        d = jax.vmap(lambda qi: mjx.kinematics(mx, d0.replace(qpos=qi)))(q)
        d = jax.vmap(lambda di: mjx.camlight(mx, di))(d)
        return d.cam_xpos[:, cam], d.cam_xmat[:, cam]

    ref = timeit(lambda: block(mjx_fk(q)), repeats)
    pos, _ = mjx_fk(q)
    diff = float(jnp.abs(pos - closed(q)[:, :3, 3]).max())
    return dict(configs=n, closed_form=ours, mjx=ref, max_position_diff_m=diff,
                speedup=ref["median_s"] / ours["median_s"],
                configs_per_s_closed_form=n / ours["median_s"],
                configs_per_s_mjx=n / ref["median_s"])


def mink_solve(views, max_iters=300, dt=0.05):
    import mink
    import mujoco

    model = mujoco.MjModel.from_xml_string(am.arm_mjcf())
    conf = mink.Configuration(model)
    task = mink.FrameTask(f"{am.CAMERA_NAME}_opencv", "site", position_cost=1.0,
                          orientation_cost=np.array([1.0, 1.0, 0.0]), lm_damping=1e-3)
    limits = [mink.ConfigurationLimit(model)]
    out = []
    for v in views:
        rot = np.asarray(lg.look_at_rotation(jnp.asarray(v)), np.float64)
        task.set_target(mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(rot),
                                                               v[:3].astype(np.float64)))
        conf.update(np.asarray(am.Q_READY))
        for _ in range(max_iters):
            vel = mink.solve_ik(conf, [task], dt, "daqp", damping=1e-3, limits=limits)
            conf.integrate_inplace(vel, dt)
            err = task.compute_error(conf)
            if np.linalg.norm(err[:3]) < 1e-3 and np.linalg.norm(err[3:5]) < 2e-3:
                break
        out.append(conf.q.copy())
    return np.asarray(out)


def ik(n, n_ref, repeats):
    views = targets(n)
    scene = make_scene((5.0, -0.5, 0.3), (5.5, 0.5, 0.6),
                       [dict(type=lg.CATALOG[0].geom, size=(0.03, 0.03, 0.05),
                             pos=(5.2, 0, 0.35))])
    key = jax.random.PRNGKey(0)
    solve = lambda v: block(lg.view_ik(key, v, scene))  # noqa: E731
    ours = timeit(lambda: solve(views), repeats)
    q, ok = lg.view_ik(key, views, scene)
    solved = view_errors(np.asarray(q), views)
    t = time.perf_counter()
    qm = mink_solve(views[:n_ref])
    mink_s = time.perf_counter() - t
    mink_solved = view_errors(qm, views[:n_ref])
    return dict(targets=n, config=dict(restarts=lg.IKConfig().restarts,
                                       iterations=lg.IKConfig().iterations),
                view_ik=ours, solves_per_s=n / ours["median_s"],
                success=float(solved.mean()), ok_rate=float(np.asarray(ok).mean()),
                success_on_ref_targets=float(solved[:n_ref].mean()),
                mink=dict(targets=n_ref, seconds=mink_s, solves_per_s=n_ref / mink_s,
                          success=float(mink_solved.mean()), start="Q_READY",
                          solver="daqp"),
                speedup=(n / ours["median_s"]) / (n_ref / mink_s))


def decision_inputs():
    """One planner decision's inputs: the shipped ROI-ScoreNet, the default scene's belief
    after the overview and a generated prompt's ROI. -> (scorer, variables, scene, base cfg,
    roi, state, key)."""
    net, variables = load_scorenet("roi")
    scene = lg.default_scene()
    base = SensingConfig()
    text, slot, direction = lg.make_prompt(jax.random.PRNGKey(0), scene, grid=base.grid)
    roi = lg.roi_for(scene, slot, direction, base.grid)
    state = lg.init_grid(scene, base.grid)
    _, state = lg.observe(scene, state, lg.initial_viewpoint(scene, base.views), base.cam)
    return Scorer(fn=SCORE_FUNCTIONS["roi"], net=net), variables, scene, base, roi, state, jax.random.PRNGKey(1)


def decision(repeats, fallback_scenes=8):
    scorer, variables, scene, base, roi, state, key = decision_inputs()
    out = {}
    variants = dict(sphere=base.views.replace(reach_model="sphere"), arm=base.views,
                    arm_in_search=base.views.replace(arm_in_search=True))
    for name, views in variants.items():
        cfg = base.replace(views=views)
        f = jax.jit(functools.partial(plan_viewpoint, scorer=scorer, cfg=cfg))
        r = repeats if name != "arm_in_search" else max(3, repeats // 2)
        out[name] = timeit(lambda f=f: block(f(key, scene, state, roi.mask, variables)), r)
        v, s = f(key, scene, state, roi.mask, variables)
        out[name]["view"] = np.asarray(v).round(4).tolist()
        out[name]["score"] = float(s)
    fall = {}
    for name in ("sphere", "arm", "arm_in_search"):
        cfg = base.replace(views=variants[name])
        f = jax.jit(functools.partial(plan_viewpoint, scorer=scorer, cfg=cfg))
        fell, scores, secs = 0, [], []
        block(f(key, scene, state, roi.mask, variables))  # compiled before the timed calls
        for i in range(fallback_scenes):
            sc = lg.sample_scene(jax.random.PRNGKey(1000 + i))
            _, sl, dr = lg.make_prompt(jax.random.PRNGKey(i), sc, grid=base.grid)
            r_i = lg.roi_for(sc, sl, dr, base.grid)
            st = lg.init_grid(sc, base.grid)
            _, st = lg.observe(sc, st, lg.initial_viewpoint(sc, base.views), base.cam)
            t0 = time.perf_counter()
            _, s_i = block(f(key, sc, st, r_i.mask, variables))
            secs.append(time.perf_counter() - t0)
            fell += not np.isfinite(float(s_i))
            scores.append(float(s_i) if np.isfinite(float(s_i)) else float("nan"))
        fall[name] = dict(scenes=fallback_scenes, back_to_v0=fell,
                          mean_decision_s=float(np.mean(secs)),
                          mean_score=float(np.nanmean(scores)) if fell < fallback_scenes
                          else float("nan"))
    out["fallback"] = fall
    # the arm's share of a decision, averaged over the scenes (retries included)
    out["arm_share_over_scenes"] = 1.0 - (fall["sphere"]["mean_decision_s"]
                                          / fall["arm"]["mean_decision_s"])
    k = base.mpc.num_elites
    elites, _ = lg.sample_feasible_views(jax.random.PRNGKey(2), scene, state, k, base.views)
    test = jax.jit(lambda e: view_feasible(key, e, scene, state, base.views))
    out["arm_test_on_elites"] = dict(views=k, **timeit(lambda: block(test(elites)), repeats))
    out["arm_share"] = 1.0 - out["sphere"]["median_s"] / out["arm"]["median_s"]
    out["arm_test_share"] = out["arm_test_on_elites"]["median_s"] / out["arm"]["median_s"]
    out["arm_in_search_share"] = 1.0 - out["sphere"]["median_s"] / out["arm_in_search"]["median_s"]
    return out


def main():
    p = parser("arm")
    p.add_argument("--batch", type=int, default=1000, help="IK targets in one batched solve")
    p.add_argument("--ref", type=int, default=30, help="targets mink solves one by one")
    p.add_argument("--configs", type=int, default=3500, help="configurations for kinematics")
    p.add_argument("--parts", default="decision,ik,kinematics", help="comma-separated parts")
    p.add_argument("--fallback-scenes", type=int, default=8,
                   help="sampled scenes on which the decision variants are run once")
    args = p.parse_args()
    result = dict(benchmark="arm", note="compare numbers within one run only")
    for name, part in (("decision", lambda: decision(args.repeats, args.fallback_scenes)),
                       ("ik", lambda: ik(args.batch, args.ref, args.repeats)),
                       ("kinematics", lambda: kinematics(args.configs, args.repeats))):
        if name not in args.parts.split(","):
            continue
        t = time.perf_counter()
        result[name] = part()
        print(f"{name}: {time.perf_counter() - t:.0f} s", file=sys.stderr, flush=True)
    write(args.out, result)


if __name__ == "__main__":
    main()
