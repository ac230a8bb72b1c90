"""Planner throughput: one GMM-MPC decision (Alg. 2 line 7) with ROI-ScoreNet, batched decisions.

Measured in one run, compile apart (common.timeit), on the default scene after the overview:

* ``decision``: one full decision = ROI-ScoreNet trunk once + all S + M*B head evaluations inside
  GMM-MPC (with feasibility), jitted; and its parts: ``trunk`` alone, ``heads`` = one head call
  on S + M*B views (the ceiling: a decision cannot beat trunk + heads by much);
* ``batched``: the decision vmapped over --batch scenes -> decisions/s;
* ``predecessor``: the named reference -- the predecessor's one-candidate-per-call scoring (the
  whole net, trunk included, once per candidate), timed on --ref-candidates candidates and
  extrapolated to the S + M*B candidates of a decision;
* ``ig`` / ``oracle``: one decision of the two non-learned scorers at their own budget.

Run: python bench/plan.py [--batch 8] [--ref-candidates 32] [--untrained]
"""

from __future__ import annotations

import functools
import os
import sys

import jax
import jax.numpy as jnp

sys.path.insert(0, os.path.dirname(__file__))
from common import block, parser, timeit, write  # noqa: E402

import lgas_jax as lg  # noqa: E402
from lgas_jax._src.models.checkpoint import load_scorenet  # noqa: E402
from lgas_jax._src.models.predict import predict_coverage, viewpoint_scorer  # noqa: E402
from lgas_jax._src.planning import methods as methods_lib  # noqa: E402
from lgas_jax._src.planning.scorers import SCORE_FUNCTIONS, Scorer  # noqa: E402
from lgas_jax._src.planning.config import SensingConfig  # noqa: E402
from lgas_jax._src.planning.episode import plan_viewpoint  # noqa: E402
from lgas_jax._src.planning.methods import untrained_scorenet  # noqa: E402


def belief_after_overview(scene, cfg):
    state = lg.init_grid(scene, cfg.grid)
    _, state = lg.observe(scene, state, lg.initial_viewpoint(scene, cfg.views), cfg.cam)
    return state


def main():
    p = parser("plan")
    p.add_argument("--batch", type=int, default=8, help="scenes per batched decision")
    p.add_argument("--ref-candidates", type=int, default=32,
                   help="candidates timed one per call for the predecessor reference")
    p.add_argument("--untrained", action="store_true", help="random weights (same cost)")
    args = p.parse_args()
    cfg = SensingConfig()
    mpc = cfg.mpc
    if args.untrained:
        net, variables = untrained_scorenet("roi", cfg.grid.shape, cfg.grid.voxel)
    else:
        net, variables = load_scorenet("roi")
    scorer = Scorer(fn=SCORE_FUNCTIONS["roi"], net=net)

    scene = lg.default_scene()
    text, slot, direction = lg.make_prompt(jax.random.PRNGKey(0), scene, grid=cfg.grid)
    roi = lg.roi_for(scene, slot, direction, cfg.grid)
    state = belief_after_overview(scene, cfg)
    key = jax.random.PRNGKey(1)

    decide = jax.jit(functools.partial(plan_viewpoint, scorer=scorer, cfg=cfg))
    decision = timeit(lambda: block(decide(key, scene, state, roi.mask, variables)),
                      args.repeats)

    n_cand = mpc.budget
    views, _ = lg.sample_feasible_views(jax.random.PRNGKey(2), scene, state, n_cand, cfg.views)
    # viewpoint_scorer runs the trunk eagerly; its partial holds the features (args[2])
    trunk = timeit(lambda: block(viewpoint_scorer(net, variables, state, roi.mask).args[2]),
                   args.repeats)
    score_fn = viewpoint_scorer(net, variables, state, roi.mask)
    heads = timeit(lambda: block(score_fn(views)), args.repeats)

    # predecessor: the whole net per candidate (one trunk + one head per call)
    ref_views = views[: args.ref_candidates]

    def one_by_one():
        for i in range(ref_views.shape[0]):
            block(predict_coverage(net, variables, state, roi.mask, ref_views[i:i + 1]))

    ref = timeit(one_by_one, max(3, args.repeats // 2))
    per_candidate = ref["median_s"] / ref_views.shape[0]

    # batched decisions over scenes (vmap), each with its own belief and ROI
    n = args.batch
    scenes = lg.sample_scenes(jax.random.PRNGKey(3), n=n)
    states, masks = [], []
    for i in range(n):
        sc = scenes[i]
        t, s, d = lg.make_prompt(jax.random.PRNGKey(10 + i), sc, grid=cfg.grid)
        masks.append(lg.roi_for(sc, s, d, cfg.grid).mask)
        states.append(belief_after_overview(sc, cfg))
    states = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *states)
    masks = jnp.stack(masks)
    keys = jax.random.split(key, n)
    decide_b = jax.jit(jax.vmap(functools.partial(plan_viewpoint, scorer=scorer, cfg=cfg),
                                in_axes=(0, 0, 0, 0, None)))
    batched = timeit(lambda: block(decide_b(keys, scenes, states, masks, variables)),
                     max(3, args.repeats // 2))

    # the bfloat16 trunk (MethodConfig.trunk_dtype): same decisions and scenes, same keys
    scorer16 = scorer.replace(config=scorer.config.replace(trunk_dtype="bfloat16"))
    decide16 = jax.jit(functools.partial(plan_viewpoint, scorer=scorer16, cfg=cfg))
    decision16 = timeit(lambda: block(decide16(key, scene, state, roi.mask, variables)),
                        args.repeats)
    trunk16 = timeit(lambda: block(viewpoint_scorer(net, variables, state, roi.mask,
                                                    trunk_dtype="bfloat16").args[2]),
                     args.repeats)
    decide16_b = jax.jit(jax.vmap(functools.partial(plan_viewpoint, scorer=scorer16, cfg=cfg),
                                  in_axes=(0, 0, 0, 0, None)))
    batched16 = timeit(lambda: block(decide16_b(keys, scenes, states, masks, variables)),
                       max(3, args.repeats // 2))
    v32, s32 = decide_b(keys, scenes, states, masks, variables)
    v16, s16 = decide16_b(keys, scenes, states, masks, variables)
    scores16 = viewpoint_scorer(net, variables, state, roi.mask, trunk_dtype="bfloat16")(views)
    bf16 = dict(
        decision=decision16, trunk=trunk16,
        batched=dict(scenes=n, **batched16, decisions_per_s=n / batched16["median_s"]),
        speedup_decision=decision["median_s"] / decision16["median_s"],
        speedup_trunk=trunk["median_s"] / trunk16["median_s"],
        speedup_batched=batched["median_s"] / batched16["median_s"],
        max_abs_score_diff_points=float(100 * jnp.abs(scores16 - score_fn(views)).max()),
        batched_same_views=int(jnp.sum(jnp.all(jnp.abs(v32 - v16) < 1e-6, -1))),
        batched_max_view_shift_m=float(jnp.abs(v32 - v16)[:, :3].max()),
        # plan quality: the bfloat16 decision's view scored by the float32 net, against the
        # float32 decision's own best (GMM-MPC is a sampler: a tiny score change moves the
        # elites, so the views differ; what matters is how good the chosen view is)
        batched_regret_points=[float(x) for x in 100 * (s32 - predict_coverage(
            net, variables, states.labels, masks, v16, origin=states.origin))])

    others = {}
    for kind, name in (("ig", "IG"), ("oracle", "Oracle")):
        own, _ = methods_lib.resolve_scorer(methods_lib.get_method(name), None, cfg.grid)
        f = jax.jit(functools.partial(plan_viewpoint, scorer=own, cfg=cfg))
        others[kind] = dict(candidates=own.mpc(cfg).budget, **timeit(
            lambda f=f: block(f(key, scene, state, roi.mask, {})), max(3, args.repeats // 2)))

    result = dict(
        benchmark="plan", scene="default_scene", prompt=text, grid=list(cfg.grid.shape),
        weights="untrained" if args.untrained else "shipped",
        mpc=dict(num_uniform=mpc.num_uniform, iterations=mpc.iterations,
                 num_samples=mpc.num_samples, num_elites=mpc.num_elites,
                 num_components=mpc.num_components, candidates=n_cand),
        decision=decision, trunk=trunk, heads=dict(views=n_cand, **heads),
        ceiling_s=trunk["median_s"] + heads["median_s"],
        batched=dict(scenes=n, **batched, decisions_per_s=n / batched["median_s"]),
        decisions_per_s_single=1 / decision["median_s"],
        predecessor=dict(candidates_timed=int(ref_views.shape[0]), **ref,
                         per_candidate_s=per_candidate,
                         decision_s_extrapolated=per_candidate * n_cand),
        speedup_vs_predecessor=per_candidate * n_cand / decision["median_s"],
        ig=others["ig"], oracle=others["oracle"], bf16_trunk=bf16)
    print(f"decision {decision['median_s'] * 1e3:.1f} ms (trunk {trunk['median_s'] * 1e3:.1f} "
          f"+ {n_cand} heads {heads['median_s'] * 1e3:.1f}); batched {n} scenes: "
          f"{result['batched']['decisions_per_s']:.2f} decisions/s; predecessor "
          f"{per_candidate * 1e3:.1f} ms/candidate -> {per_candidate * n_cand:.1f} s/decision "
          f"({result['speedup_vs_predecessor']:.0f}x); bfloat16 trunk: decision "
          f"{decision16['median_s'] * 1e3:.1f} ms, trunk {trunk16['median_s'] * 1e3:.1f} ms, "
          f"regret of its batched decisions (float32 score points) "
          f"{min(bf16['batched_regret_points']):+.2f} .. {max(bf16['batched_regret_points']):+.2f}",
          flush=True)
    write(args.out, result)


if __name__ == "__main__":
    main()
