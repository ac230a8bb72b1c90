"""One language-guided active-sensing episode (paper §III-F, Alg. 2), as one pure JAX function.

``sensing_episode`` runs Alg. 2 lines 6-19 for ONE scene inside jit: an outer ``while_loop``
over planned viewpoints, an inner one over the removal phase at each viewpoint. It returns a
fixed-size ``EpisodeRecord`` (never images); ``jax.vmap`` batches it over scenes (evaluate.py).
``run_episode`` is the Python edge: prompt -> ROI (§III-B), the jitted core, timing, modelled
robot time, and the images the user sees, re-rendered from the record.

Choices Alg. 2 leaves open (documented once):

* The overview v0 gives the user I^0 and, with ``SensingConfig.integrate_overview`` (default,
  as in the nets' training data), its depth enters S^0; the loop runs while c < c_max, so an
  ROI that v0 already covers is a success with 0 viewpoints. Without it S^0 is empty and c = 0
  (Alg. 2 line 1 read literally) and at least one viewpoint is planned. v0 is never counted as
  a viewpoint (the robot starts there).
* Each iteration plans v^t with GMM-MPC over the search box (``views.search_bounds``) with
  ``views.feasible`` on the current belief; when no feasible sample is found the camera goes back
  to v0 (always reachable). Every iteration counts as one unique viewpoint.
* Removal phase (lines 9-16): after each observation the per-object frame summary is computed
  (removal.py); while c < c_max, the policy has a candidate and fewer than
  ``removals_per_view`` objects were removed, the chosen object is taken out -- modelled as
  ``active = False``, i.e. carried to a staging area outside the shelf, where it neither occludes
  nor is seen -- and the scene is observed again from the SAME viewpoint.
* Restoration (line 17): after the phase every removed object is put back (the next plan sees
  ``scene.active`` again). Voxel labels only rise, so space observed while an object was away
  stays observed (the coverage of eq. 1 counts it as seen).
* Success: c >= c_max with at most ``max_views`` planned viewpoints.
* Sensor model: with ``SensingConfig.sensor_noise`` every integrated frame (I^0 included) goes
  through ``robot.noise.apply_sensor_noise``, keyed by the episode key and the frame number (so
  a recording redraws it), and a depth of 0 then reads as invalid, not as free space.
"""

from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from lgas_jax._src import render as render_lib
from lgas_jax._src.gmm import gmm_mpc
from lgas_jax._src.pipeline import methods as methods_lib
from lgas_jax._src.pipeline.config import SensingConfig
from lgas_jax._src.pipeline.removal import frame_objects, select_object
from lgas_jax._src.pipeline.result import EpisodeResult, episode_images, result_from_record
from lgas_jax._src.pipeline.robot_time import ROBOT, RobotTimeModel
from lgas_jax._src.pipeline.scorers import Scorer, make_score_fn
from lgas_jax._src.robot.noise import apply_sensor_noise, frame_noise_key
from lgas_jax._src.scene import Scene
from lgas_jax._src.views import feasible, initial_viewpoint, search_bounds
from lgas_jax._src.voxels import coverage, init_grid, integrate


@struct.dataclass
class EpisodeRecord:
    """Fixed-size trace of one episode (a batch: leading axis on every array).

    V = max_views, S = V * (1 + removals_per_view) steps, K object slots. A step is one
    observation: a new viewpoint (step_removed = -1) or a re-observation after removing
    step_removed. views (V, 6): planned viewpoints; plan_score (V,): the scorer's value of it
    (-inf: none feasible, the camera went to v0); removals (V,): objects removed at each
    viewpoint; step_view (S,): viewpoint index of each step (-1 = padding); step_coverage (S,):
    ROI coverage after the step; step_active (S, K): objects present in the step's image;
    n_views, n_steps, objects_moved: counts; coverage0: after v0; coverage: final; success;
    frame_depth (1 + S, H, W) float32, frame_seg (1 + S, H, W) int32: the images the episode
    integrated (0 = I^0, s + 1 = step s; zeros past n_steps), only with cfg.keep_frames, else
    None.
    """

    views: jax.Array
    plan_score: jax.Array
    removals: jax.Array
    step_view: jax.Array
    step_removed: jax.Array
    step_coverage: jax.Array
    step_active: jax.Array
    n_views: jax.Array
    n_steps: jax.Array
    objects_moved: jax.Array
    coverage0: jax.Array
    coverage: jax.Array
    success: jax.Array
    frame_depth: jax.Array | None = None
    frame_seg: jax.Array | None = None


def _empty_record(num_views: int, num_steps: int, num_slots: int) -> EpisodeRecord:
    i32 = lambda n: jnp.full((n,), -1, jnp.int32)  # noqa: E731
    return EpisodeRecord(
        views=jnp.zeros((num_views, 6), jnp.float32), plan_score=jnp.zeros(num_views),
        removals=jnp.zeros(num_views, jnp.int32), step_view=i32(num_steps),
        step_removed=i32(num_steps), step_coverage=jnp.zeros(num_steps),
        step_active=jnp.zeros((num_steps, num_slots), bool), n_views=jnp.int32(0),
        n_steps=jnp.int32(0), objects_moved=jnp.int32(0), coverage0=jnp.float32(0),
        coverage=jnp.float32(0), success=jnp.bool_(False))


def _log(rec: EpisodeRecord, view_idx, removed, cov, active, frame=None) -> EpisodeRecord:
    i = rec.n_steps
    if rec.frame_depth is not None:  # cfg.keep_frames: image i + 1 is this step's
        rec = rec.replace(frame_depth=rec.frame_depth.at[i + 1].set(frame.depth),
                          frame_seg=rec.frame_seg.at[i + 1].set(frame.seg))
    return rec.replace(step_view=rec.step_view.at[i].set(view_idx),
                       step_removed=rec.step_removed.at[i].set(removed),
                       step_coverage=rec.step_coverage.at[i].set(cov),
                       step_active=rec.step_active.at[i].set(active), n_steps=i + 1)


def revisits(views, visited, n_visited, cfg: SensingConfig):
    """(B,) bool: candidate ``views`` (B, 6) that repeat one of the first ``n_visited`` rows of
    ``visited`` (V, 6): camera within cfg.revisit_radius and viewing direction within
    cfg.revisit_angle_deg. Such a view, with the scene restored, sees what that one saw."""
    if cfg.revisit_radius <= 0:
        return jnp.zeros(views.shape[:1], bool)

    def unit(d):
        return d / jnp.maximum(jnp.linalg.norm(d, axis=-1, keepdims=True), 1e-9)

    near = jnp.linalg.norm(views[:, None, :3] - visited[None, :, :3], axis=-1) < cfg.revisit_radius
    cos = (unit(views[:, None, 3:] - views[:, None, :3])
           * unit(visited[None, :, 3:] - visited[None, :, :3])).sum(-1)
    same = near & (cos > jnp.cos(jnp.deg2rad(cfg.revisit_angle_deg)))
    return jnp.any(same & (jnp.arange(visited.shape[0]) < n_visited)[None, :], axis=1)


def plan_viewpoint(key, scene: Scene, state, roi_mask, variables, *, scorer: Scorer,
                   cfg: SensingConfig, visited=None, n_visited=0):
    """One GMM-MPC decision (Alg. 2 line 7 = Alg. 1) for ONE scene and belief.

    The scorer's expensive part runs once (the nets' trunk), then every candidate is scored in
    batches; the search box is ``views.search_bounds`` and ``views.feasible`` on ``state``
    filters it. Returns (view (6,), score ()): the best feasible view, or v0 with score -inf
    when no sampled view is feasible. visited (V, 6), n_visited: viewpoints already taken;
    candidates that repeat one of them (``revisits``) are infeasible.
    """
    mpc = cfg.mpc if scorer.learned else cfg.cheap_mpc
    lower, upper = search_bounds(scene, cfg.views)
    score_fn = make_score_fn(scorer, variables, scene, state, roi_mask, cfg)

    def feas(views):
        ok = feasible(views, scene=scene, state=state, cfg=cfg.views)
        if visited is None:
            return ok
        return ok & ~revisits(views, visited, n_visited, cfg)

    best, _, scores = gmm_mpc(key, score_fn, lower, upper, mpc, feas)
    ok = jnp.isfinite(scores[0])
    return jnp.where(ok, best, initial_viewpoint(scene, cfg.views)), scores[0]


def sensing_episode(key, scene: Scene, roi_box, roi_mask, variables, policy, *,
                    scorer: Scorer, cfg: SensingConfig) -> EpisodeRecord:
    """Alg. 2 (language-guided active sensing) for ONE scene, pure and jittable.

    key: PRNG key; scene: one Scene (all objects in place); roi_box (2, 3) world lo/hi;
    roi_mask (X, Y, Z) bool on ``cfg.grid``; variables: the scorer net's variables ({} for
    IG / Oracle / Random); policy: int32 index into removal.POLICIES (traced, so VB / RB / NB
    share one compile); scorer, cfg: static. Returns the EpisodeRecord.
    """
    k_slots, v_max = scene.num_slots, cfg.max_views
    r_max = cfg.removals_per_view(k_slots)
    cam = cfg.cam
    roi_box = jnp.asarray(roi_box, jnp.float32)
    v0 = initial_viewpoint(scene, cfg.views)
    state = init_grid(scene, cfg.grid)
    episode_key = key

    def shot(sc, view, frame):
        """Image number ``frame`` of the episode (0 = I^0), through cfg.sensor_noise if set
        (its key depends on the episode key and the frame only: recordings redraw it)."""
        r = render_lib.render_jit(sc, view, cam)
        if cfg.sensor_noise is None:
            return r
        return apply_sensor_noise(frame_noise_key(episode_key, frame), r, cfg.sensor_noise)

    # a real sensor's 0 is "invalid", the perfect renderer's "no return within range"
    zero_free = cfg.sensor_noise is None
    overview = shot(scene, v0, 0) if cfg.integrate_overview or cfg.keep_frames else None
    if cfg.integrate_overview:  # Alg. 2 line 3: observe(v^0)
        state = integrate(state, overview.depth, v0, cam, zero_free)
    cov0 = coverage(state, roi_mask)

    def look(state, active, view, frame):
        """observe(v) of Alg. 2: image with the present objects, belief update, coverage."""
        r = shot(scene.with_active(active), view, frame)
        state = integrate(state, r.depth, view, cam, zero_free)
        info = frame_objects(r.depth, r.seg, view, cam, state, roi_box, k_slots)
        return state, coverage(state, roi_mask), info, r

    def choose(key, info, active):
        return select_object(key, info, active, policy, cfg.min_block_score,
                             cfg.min_visible_points)

    def view_cond(c):
        _, _, cov, rec = c
        return (rec.n_views < v_max) & (cov < cfg.c_max)

    def view_body(c):
        key, state, cov, rec = c
        key, k_plan, k_rm = jax.random.split(key, 3)
        # Alg. 2 line 7: GMM-MPC on the current belief, the scene restored
        # the overview and every viewpoint taken so far are excluded (see revisits)
        visited = jnp.concatenate([v0[None], rec.views])
        view, score = plan_viewpoint(k_plan, scene, state, roi_mask, variables, scorer=scorer,
                                     cfg=cfg, visited=visited, n_visited=rec.n_views + 1)
        vi = rec.n_views
        rec = rec.replace(views=rec.views.at[vi].set(view),
                          plan_score=rec.plan_score.at[vi].set(score))

        # One loop for line 8 and the removal phase (lines 9-16), so the program holds one
        # copy of the renderer and the frame summary: pass i = 0 observes v with every object
        # in place, pass i >= 1 first takes out the object chosen after pass i - 1.
        def rm_cond(d):
            _, cov, _, _, found, i, _ = d
            return (i == 0) | ((cov < cfg.c_max) & found & (i <= r_max))  # line 10

        def rm_body(d):
            state, _, active, slot, _, i, rec = d
            removed = jnp.where(i > 0, slot, -1)
            # lines 12-13: pop, carry to the staging area
            active = jnp.where(i > 0, active.at[slot].set(False), active)
            state, cov, info, r = look(state, active, view, rec.n_steps + 1)  # lines 8, 14
            rec = _log(rec, vi, removed, cov, active, r)
            slot, found = choose(jax.random.fold_in(k_rm, i), info, active)  # lines 9, 15
            return state, cov, active, slot, found, i + 1, rec

        state, cov, _, _, _, passes, rec = jax.lax.while_loop(
            rm_cond, rm_body, (state, cov, scene.active, jnp.int32(0), jnp.bool_(False),
                               jnp.int32(0), rec))
        n_rm = passes - 1
        # line 17: restoration -- the next iteration plans and looks with scene.active again
        rec = rec.replace(removals=rec.removals.at[vi].set(n_rm), n_views=vi + 1,
                          objects_moved=rec.objects_moved + n_rm)
        return key, state, cov, rec

    rec = _empty_record(v_max, v_max * (1 + r_max), k_slots)
    if cfg.keep_frames:
        hw = (1 + v_max * (1 + r_max), cam.height, cam.width)
        rec = rec.replace(frame_depth=jnp.zeros(hw, jnp.float32).at[0].set(overview.depth),
                          frame_seg=jnp.zeros(hw, jnp.int32).at[0].set(overview.seg))
    _, _, cov, rec = jax.lax.while_loop(view_cond, view_body, (key, state, cov0, rec))
    return rec.replace(coverage0=cov0, coverage=cov, success=cov >= cfg.c_max)


def _batched_episodes(keys, scenes, roi_boxes, roi_masks, variables, policy, *, scorer, cfg):
    """``sensing_episode`` vmapped over a leading scene axis (net weights and policy shared)."""
    one = functools.partial(sensing_episode, scorer=scorer, cfg=cfg)
    return jax.vmap(one, in_axes=(0, 0, 0, 0, None, None))(keys, scenes, roi_boxes, roi_masks,
                                                           variables, policy)


_JITS = {False: jax.jit(sensing_episode, static_argnames=("scorer", "cfg")),
         True: jax.jit(_batched_episodes, static_argnames=("scorer", "cfg"))}
_COMPILED: dict = {}


# vmap axes of episode_args: keys, scenes, ROI boxes, ROI masks batched; weights, policy shared
EPISODE_AXES = (0, 0, 0, 0, None, None)


def _signature(batched, scorer, cfg, args, mesh):
    leaves, tree = jax.tree_util.tree_flatten(args)
    return (batched, scorer, cfg, tree, mesh,
            tuple((x.shape, str(x.dtype), bool(getattr(x, "weak_type", False))) for x in leaves))


def _lower(batched, scorer, cfg, args, mesh):
    if mesh is None:
        return _JITS[batched].lower(*args, scorer=scorer, cfg=cfg)
    from lgas_jax._src import distributed

    return distributed.sharded_vmap(sensing_episode, mesh, EPISODE_AXES, scorer=scorer,
                                    cfg=cfg).lower(*args)


def compiled_episode(batched: bool, scorer: Scorer, cfg: SensingConfig, args, mesh=None):
    """(executable, compile seconds) of the (batched) core for these argument shapes.

    Compiled ahead of time and cached, so timed calls never include compilation; the compile
    seconds are 0.0 on a cache hit. mesh: a device mesh (distributed.make_mesh) splits a
    batched call's scenes over its devices (args placed with distributed.place).
    """
    sig = _signature(batched, scorer, cfg, args, mesh)
    if sig in _COMPILED:
        return _COMPILED[sig], 0.0
    t0 = time.perf_counter()
    exe = _lower(batched, scorer, cfg, args, mesh).compile()
    _COMPILED[sig] = exe
    return exe, time.perf_counter() - t0


def precompile_episodes(jobs, workers: int | None = None) -> list[float]:
    """Compile several episode programs at once: jobs = [(batched, scorer, cfg, args, mesh)].

    Tracing and lowering run here one after the other (Python); each XLA compilation, which
    releases the GIL, starts in a worker thread as soon as its program is lowered (workers:
    default one per job, at most os.cpu_count()). The executables land in the cache that
    ``compiled_episode`` reads. Returns each job's seconds (its lowering + its own compile;
    0.0 for a program already compiled or repeated in ``jobs``); their sum exceeds the wall.
    """
    import os
    from concurrent.futures import ThreadPoolExecutor

    seconds, futures, seen = [0.0] * len(jobs), [], set()

    def build(lowered):
        t0 = time.perf_counter()
        return lowered.compile(), time.perf_counter() - t0

    n_new = len({_signature(*job) for job in jobs} - set(_COMPILED))
    if n_new == 0:
        return seconds
    with ThreadPoolExecutor(max_workers=workers or min(n_new, os.cpu_count() or 1)) as pool:
        for i, job in enumerate(jobs):
            sig = _signature(*job)
            if sig in _COMPILED or sig in seen:
                continue
            seen.add(sig)
            t0 = time.perf_counter()
            lowered = _lower(*job)
            futures.append((i, sig, time.perf_counter() - t0, pool.submit(build, lowered)))
        for i, sig, lower_s, fut in futures:
            exe, compile_s = fut.result()
            _COMPILED[sig] = exe
            seconds[i] = lower_s + compile_s
    return seconds


def episode_args(key, scene, roi_box, roi_mask, variables, policy: int):
    """Canonical dtypes of the core's arguments (one cache entry per shape)."""
    key = jnp.asarray(key)
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        key = jax.random.key_data(key)
    f = jax.tree_util.tree_map(jnp.asarray, scene)
    return (jnp.asarray(key, jnp.uint32), f, jnp.asarray(roi_box, jnp.float32),
            jnp.asarray(roi_mask, bool), jax.tree_util.tree_map(jnp.asarray, variables),
            jnp.int32(policy))


def check_one_scene(scene) -> None:
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a Scene, got {type(scene).__name__}")
    if scene.batch_shape:
        raise ValueError(f"expected ONE scene, got a batch of shape {scene.batch_shape}; index "
                         "it (scenes[i]) or use evaluate() for batches")


def ground_prompt(prompt, scene, grid, backend: str = "auto"):
    """(Roi, Command or None) of a prompt (str) or a ready Roi (paper §III-B)."""
    from lgas_jax._src.language import Roi, ground, parse_prompt, roi_for, scene_vocabulary

    if isinstance(prompt, Roi):
        if tuple(np.shape(prompt.mask)) != grid.shape:
            raise ValueError(f"the Roi mask has shape {np.shape(prompt.mask)}, the grid "
                             f"{grid.shape}")
        return prompt, None
    cmd = parse_prompt(prompt, backend=backend, vocabulary=scene_vocabulary(scene))
    return roi_for(scene, ground(scene, cmd), cmd.direction, grid), cmd


def run_episode(key, scene: Scene, prompt, method: str = "ours", *,
                cfg: SensingConfig | None = None, nets: dict | None = None,
                allow_untrained: bool = False, images: bool = True, backend: str = "auto",
                robot: RobotTimeModel = ROBOT) -> EpisodeResult:
    """Language-guided active sensing of ONE scene (paper Alg. 2) with a registry ``method``.

    key: PRNG key (same key, same episode); prompt: e.g. "show me behind the purple cylinder"
    (or a ready ``Roi``); method: a key of ``METHODS``; cfg: SensingConfig; nets: optional
    {"roi"|"scene": (net, variables)} instead of the weights shipped in lgas_jax/weights/
    (``load_scorenet``); allow_untrained: run a learned method with a random net when no
    weights are shipped (warns); images: re-render I^0..I^n; backend: prompt parser backend.
    Raises ValueError (unknown method: lists the registry; bad config), PromptError (prompt).
    """
    m = methods_lib.get_method(method)
    k = jnp.asarray(key)
    if not ((jnp.issubdtype(k.dtype, jax.dtypes.prng_key) and k.shape == ())
            or (k.dtype == jnp.uint32 and k.shape == (2,))):
        raise ValueError(f"key must be one jax.random key (PRNGKey or key), got dtype {k.dtype} "
                         f"shape {k.shape}")
    cfg = SensingConfig() if cfg is None else cfg
    if not isinstance(cfg, SensingConfig):
        raise TypeError(f"cfg must be a SensingConfig, got {type(cfg).__name__}")
    check_one_scene(scene)
    t0 = time.perf_counter()
    roi, cmd = ground_prompt(prompt, scene, cfg.grid, backend)
    parse_s = time.perf_counter() - t0
    scorer, variables = methods_lib.resolve_scorer(m, nets, cfg.grid, allow_untrained)
    args = episode_args(key, scene, roi.box, roi.mask, variables, m.policy)
    exe, compile_s = compiled_episode(False, scorer, cfg, args)
    t0 = time.perf_counter()
    rec = jax.block_until_ready(exe(*args))
    plan_s = time.perf_counter() - t0
    res = result_from_record(rec, initial_viewpoint(scene, cfg.views), m.name,
                             prompt if isinstance(prompt, str) else "", robot,
                             planning_seconds=plan_s, compile_seconds=compile_s,
                             parse_seconds=parse_s, roi=roi, command=cmd)
    if images:
        res.images = episode_images(scene, res, cfg)
    return res
