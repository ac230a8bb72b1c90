"""One language-guided active-sensing episode (paper §III-F, Alg. 2), as one pure JAX function.

``sensing_episode`` runs Alg. 2 lines 6-19 for ONE scene inside jit, as MJX's solver runs its
iterations: a ``Context`` pytree (named fields) is the carry of an outer ``while_loop`` over
planned viewpoints and an inner one over the removal phase at each viewpoint, and each loop
body calls module-level stages: ``choose_viewpoint`` (line 7), ``take_out`` (lines 12-13),
``observe`` (lines 8, 14), ``choose_removal`` (lines 9, 15), ``restore`` (line 17); ``start``
is lines 1-3. What the episode reads and never changes is one ``Inputs`` pytree. The method is
data (``MethodIndex``): its planner is a branch of a ``lax.switch`` over the run's table of
scorers, its removal policy an index, so every method of a run shares one compiled program.
It returns a fixed-size ``EpisodeRecord`` (never images); ``jax.vmap`` batches it over scenes
(evaluate.py). runner.py is the Python edge: the compiled programs and ``run_episode`` (prompt
-> ROI, §III-B, the jitted core, timing, robot time, the images the user sees).

Choices Alg. 2 leaves open (documented once):

* The overview v0 gives the user I^0 and, with ``SensingConfig.integrate_overview`` (default,
  as in the nets' training data), its depth enters S^0; the loop runs while c < c_max, so an
  ROI that v0 already covers is a success with 0 viewpoints. Without it S^0 is empty and c = 0
  (Alg. 2 line 1 read literally) and at least one viewpoint is planned. v0 is never counted as
  a viewpoint (the robot starts there).
* Each iteration plans v^t with GMM-MPC over the search box (``views.search_bounds``) with
  ``views.feasible`` on the current belief (with the arm's necessary reach condition), and the
  arm's test (``arm.view_feasible``: view IK finds a configuration collision-free on the belief)
  on the search's elites, best first; when the arm can take none of them, the search runs
  again with that test on every sample (as it always does with ``ViewConfig.arm_in_search``);
  when no feasible view
  is found the camera goes back to v0 (reachable on every sampled scene, tests/test_arm.py).
  Every iteration counts as one unique viewpoint.
* Removal phase (lines 9-16): after each observation the per-object frame summary is computed
  (removal.py); while c < c_max, the policy has a candidate and fewer than
  ``removals_per_view`` objects were removed, the chosen object is taken out and the scene is
  observed again from the SAME viewpoint. ``SensingConfig.arm.relocation`` says where it goes:
  to a spot on the board outside the ROI in observed free space that the arm can reach
  (arm/placement.py), where it is rendered and occludes, and the policy does not take it
  again in this phase; with no such spot, "shelf_or_staging" (default) carries it out of the
  shelf to the side table beside the robot (``scene.side_table``, behind every camera: it
  neither occludes nor is seen), "shelf" looks no further; "staging" always carries it to the
  table. An object with no place at all stays where it is and the policy takes the next one
  (counted in ``EpisodeRecord.place_failed`` / ``place_refused``, refusal "no_place").
  ``SensingConfig.manipulation`` "ideal" takes the chosen object out of the scene
  (``active = False``: it neither occludes nor is seen) with no grasp test and no placement
  search (paper §V as written); the viewpoints stay the arm's. With
  ``SensingConfig.arm.grasp`` the policy only chooses among objects the arm can grasp now
  (``arm.grasp.graspable``: reach solved once per episode, collisions with what is present
  tested at every decision); those it skips are marked in ``EpisodeRecord.grasp_skipped`` and,
  by reason, in ``EpisodeRecord.refused``.
* Futile removals: an object whose latest removal, from a viewpoint near the current one, gained
  less than ``SensingConfig.min_removal_gain`` coverage is no candidate there
  (``futile_removals``): eq. (4) ignores what is already observed, and a blocker whose far side
  was seen from close by blocks nothing new. Alg. 2 has no such rule (min_removal_gain = 0).
* Restoration (line 17): after the phase every removed object is put back where it stood (the
  next plan and phase start from ``scene`` itself: poses and ``active`` exactly as given). Voxel
  labels only rise, so space observed while an object was away
  stays observed (the coverage of eq. 1 counts it as seen).
* Success: c >= c_max with at most ``max_views`` planned viewpoints.
* Sensor model: with ``SensingConfig.sensor_noise`` every integrated frame (I^0 included) goes
  through ``sensing.noise.apply_sensor_noise``, keyed by the episode key and the frame number (so
  a recording redraws it), and a depth of 0 then reads as invalid, not as free space.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from lgas_jax._src.arm.feasibility import view_feasible
from lgas_jax._src.arm.grasp import grasp_candidates, grasp_choice, refusal_reasons
from lgas_jax._src.scene.gripper import REFUSAL_REASONS
from lgas_jax._src.sensing import render as render_lib
from lgas_jax._src.planning.gmm import gmm_mpc
from lgas_jax._src.planning.config import SensingConfig
from lgas_jax._src.arm.placement import Placement, find_place, turn_quat
from lgas_jax._src.planning.removal import (FrameObjects, candidates, frame_objects,
                                            select_object)
from lgas_jax._src.planning.scorers import Scorer, make_score_fn
from lgas_jax._src.sensing.noise import apply_sensor_noise, frame_noise_key
from lgas_jax._src.scene.scene import Scene
from lgas_jax._src.sensing.views import feasible, initial_viewpoint, search_bounds
from lgas_jax._src.sensing.voxels import VoxelState, coverage, init_grid, integrate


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
    step_grasp (S, 3, 7): joint angles (pre-grasp, grasp, pull-out: arm.grasp.POSES) of the
    object removed before step s (zeros where none); grasp_skipped (K,): objects the policy
    would have taken at some decision but the arm could not grasp then (arm.grasp; all False
    with cfg.arm.grasp None); refused (K, R): why, per REFUSAL_REASONS (an object refused at
    several decisions for different reasons has several), "no_place" for an object the policy
    chose that found no place at all;
    step_place (S, 3): where the object removed before step s was put (on the board or the side
    table; zeros where none); step_place_q (S, 2, 7): the pre-place and place joint angles of
    that move (zeros without an arm); step_place_turn (S,): its turn about the vertical (rad;
    0 on the board, the base's turn on the table); step_place_table (S,): put on the side
    table; place_tries, place_failed: place searches run and those that found no place at all;
    place_refused (K,): objects the policy chose at some decision that found no place (they
    stayed);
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
    step_grasp: jax.Array
    grasp_skipped: jax.Array
    step_place: jax.Array
    step_place_q: jax.Array
    step_place_turn: jax.Array
    step_place_table: jax.Array
    place_tries: jax.Array
    place_failed: jax.Array
    place_refused: jax.Array
    refused: jax.Array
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
        coverage=jnp.float32(0), success=jnp.bool_(False),
        step_grasp=jnp.zeros((num_steps, 3, 7), jnp.float32),
        grasp_skipped=jnp.zeros(num_slots, bool),
        step_place=jnp.zeros((num_steps, 3), jnp.float32),
        step_place_q=jnp.zeros((num_steps, 2, 7), jnp.float32),
        step_place_turn=jnp.zeros(num_steps, jnp.float32),
        step_place_table=jnp.zeros(num_steps, bool), place_tries=jnp.int32(0),
        place_failed=jnp.int32(0), place_refused=jnp.zeros(num_slots, bool),
        refused=jnp.zeros((num_slots, len(REFUSAL_REASONS)), bool))


def _log(rec: EpisodeRecord, view_idx, removed, cov, active, frame=None,
         grasp_q=None, place=None) -> EpisodeRecord:
    i = rec.n_steps
    if grasp_q is not None:
        rec = rec.replace(step_grasp=rec.step_grasp.at[i].set(grasp_q))
    if place is not None:
        rec = rec.replace(step_place=rec.step_place.at[i].set(place.pos),
                          step_place_q=rec.step_place_q.at[i].set(place.q),
                          step_place_turn=rec.step_place_turn.at[i].set(place.turn),
                          step_place_table=rec.step_place_table.at[i].set(place.table))
    if rec.frame_depth is not None:  # cfg.keep_frames: image i + 1 is this step's
        rec = rec.replace(frame_depth=rec.frame_depth.at[i + 1].set(frame.depth),
                          frame_seg=rec.frame_seg.at[i + 1].set(frame.seg))
    return rec.replace(step_view=rec.step_view.at[i].set(view_idx),
                       step_removed=rec.step_removed.at[i].set(removed),
                       step_coverage=rec.step_coverage.at[i].set(cov),
                       step_active=rec.step_active.at[i].set(active), n_steps=i + 1)


def near_views(views, others, radius: float, angle_deg: float):
    """(B, V) bool: view b (of ``views`` (B, 6)) has its camera within ``radius`` (m) of view
    v's (of ``others`` (V, 6)) and looks within ``angle_deg`` of its direction."""
    def unit(d):
        return d / jnp.maximum(jnp.linalg.norm(d, axis=-1, keepdims=True), 1e-9)

    near = jnp.linalg.norm(views[:, None, :3] - others[None, :, :3], axis=-1) < radius
    cos = (unit(views[:, None, 3:] - views[:, None, :3])
           * unit(others[None, :, 3:] - others[None, :, :3])).sum(-1)
    return near & (cos > jnp.cos(jnp.deg2rad(angle_deg)))


def revisits(views, visited, n_visited, cfg: SensingConfig):
    """(B,) bool: candidate ``views`` (B, 6) that repeat one of the first ``n_visited`` rows of
    ``visited`` (V, 6): camera within cfg.revisit_radius and viewing direction within
    cfg.revisit_angle_deg. Such a view, with the scene restored, sees what that one saw."""
    if cfg.revisit_radius <= 0:
        return jnp.zeros(views.shape[:1], bool)
    same = near_views(views, visited, cfg.revisit_radius, cfg.revisit_angle_deg)
    return jnp.any(same & (jnp.arange(visited.shape[0]) < n_visited)[None, :], axis=1)


def futile_removals(view, last_view, last_gain, cfg: SensingConfig):
    """(K,) bool: objects not to remove at ``view`` (6,): their latest removal, from
    ``last_view`` (K, 6) near this one (cfg.near_view_radius / near_view_angle_deg), gained
    ``last_gain`` (K,) < cfg.min_removal_gain coverage (inf: never removed). See SensingConfig."""
    near = near_views(view[None], last_view, cfg.near_view_radius, cfg.near_view_angle_deg)[0]
    return (last_gain < cfg.min_removal_gain) & near


def plan_viewpoint(key, scene: Scene, state, roi_mask, variables, *, scorer: Scorer,
                   cfg: SensingConfig, visited=None, n_visited=0):
    """One GMM-MPC decision (Alg. 2 line 7 = Alg. 1) for ONE scene and belief.

    The scorer's expensive part runs once (the nets' trunk), then every candidate is scored in
    batches; the search box is ``views.search_bounds`` and ``views.feasible`` on ``state``
    filters it; the arm's test picks the best elite the robot can take (module doc). Returns
    (view (6,), score ()): the best feasible view, or v0 with score -inf when none is.
    visited (V, 6), n_visited: viewpoints already taken; candidates that repeat one of them
    (``revisits``) are infeasible.
    """
    mpc = scorer.mpc(cfg)
    lower, upper = search_bounds(scene, cfg.views)
    score_fn = make_score_fn(scorer, variables, scene, state, roi_mask)

    k_arm = jax.random.fold_in(key, 1)
    arm = cfg.views.reach_model == "arm"

    def feas_with(full_arm_test):
        def feas(views):
            if full_arm_test:
                ok = view_feasible(k_arm, views, scene, state, cfg.views, cfg.arm.gripper)
            else:
                ok = feasible(views, scene=scene, state=state, cfg=cfg.views)
            if visited is None:
                return ok
            return ok & ~revisits(views, visited, n_visited, cfg)
        return feas

    def search(full_arm_test):
        best, _, scores = gmm_mpc(key, score_fn, lower, upper, mpc, feas_with(full_arm_test))
        return best, scores[0]

    if arm and not cfg.views.arm_in_search:
        # the cheap search, then the best of its elites the arm can take; when none is (the
        # elites cluster where the arm cannot go), the search again with the full test inside
        best, elites, scores = gmm_mpc(key, score_fn, lower, upper, mpc, feas_with(False))
        valid = jnp.isfinite(scores) & view_feasible(k_arm, elites, scene, state, cfg.views,
                                                     cfg.arm.gripper)
        i = jnp.argmax(valid)
        best, score = jax.lax.cond(valid[i], lambda: (elites[i], scores[i]),
                                   lambda: search(True))
    else:
        best, score = search(arm and cfg.views.arm_in_search)
    ok = jnp.isfinite(score)
    return jnp.where(ok, best, initial_viewpoint(scene, cfg.views)), score


@struct.dataclass
class MethodIndex:
    """A method of the run as data (methods.method_table): scorer, the index of its planner in
    the episode's table (``lax.switch``); policy, the index of its removal policy in
    removal.POLICIES. Traced, so every method of a run shares one compiled episode."""

    scorer: jax.Array
    policy: jax.Array


@struct.dataclass
class Inputs:
    """What one episode reads and never changes. key: the episode's PRNG key; scene: all
    objects in place; roi_box (2, 3); roi_mask (X, Y, Z); variables: one net-variables tree per
    planner of ``scorers``; method: the MethodIndex; v0: the overview viewpoint; grasps: every
    object's grasps (reach solved once; None without an arm test); scorers, cfg: static."""

    key: jax.Array
    scene: Scene
    roi_box: jax.Array
    roi_mask: jax.Array
    variables: tuple
    method: MethodIndex
    v0: jax.Array
    grasps: object
    scorers: tuple = struct.field(pytree_node=False, default=())
    cfg: SensingConfig = struct.field(pytree_node=False, default=None)

    @property
    def num_slots(self) -> int:
        return self.scene.num_slots

    @property
    def out_of_scene(self) -> bool:
        """Removed objects leave the scene with no place search: ideal manipulation, or
        "staging" without an arm (the ideal hand the no-arm mode compares with)."""
        arm = self.cfg.arm
        return self.cfg.manipulation == "ideal" or (arm.grasp is None
                                                    and arm.relocation == "staging")


@struct.dataclass
class Context:
    """The carry of the episode's loops (as MJX's solver carries its Context).

    key: PRNG key of the next viewpoint's draws; state: the belief S^t; cov: ROI coverage;
    rec: the EpisodeRecord so far; last_view (K, 6), last_gain (K,): each object's latest
    removal, where and what it gained (inf: never removed), for the futile-removal rule.
    The viewpoint being worked at: view (6,), k_rm (its removal draws), futile (K,).
    Its removal phase: cur (the scene as it stands: relocated objects where they were put),
    moved (K,) objects taken in this phase, frame (the latest image's FrameObjects), slot,
    found, grasp_q (3, 7), place: the next object the policy chose, its grasp and its place;
    passes: observations at this viewpoint so far (the first sees every object in place).
    """

    key: jax.Array
    state: VoxelState
    cov: jax.Array
    rec: EpisodeRecord
    last_view: jax.Array
    last_gain: jax.Array
    view: jax.Array
    k_rm: jax.Array
    futile: jax.Array
    cur: Scene
    moved: jax.Array
    frame: FrameObjects
    slot: jax.Array
    found: jax.Array
    grasp_q: jax.Array
    place: Placement
    passes: jax.Array


def shot(ep: Inputs, scene: Scene, view, frame):
    """Image number ``frame`` of the episode (0 = I^0), through cfg.sensor_noise if set (its
    key depends on the episode key and the frame only: recordings redraw it)."""
    r = render_lib.render_jit(scene, view, ep.cfg.cam)
    if ep.cfg.sensor_noise is None:
        return r
    return apply_sensor_noise(frame_noise_key(ep.key, frame), r, ep.cfg.sensor_noise)


def _phase_start(ep: Inputs) -> dict:
    """The removal phase's fields as a phase begins: every object where ``scene`` puts it."""
    k = ep.num_slots
    zeros = jnp.zeros(k, jnp.float32)
    return dict(cur=ep.scene, moved=jnp.zeros(k, bool), slot=jnp.int32(0),
                      found=jnp.bool_(False), grasp_q=jnp.zeros((3, 7)),
                      place=Placement.none(jnp.zeros(3)), passes=jnp.int32(0),
                      frame=FrameObjects(blocking=zeros, points=jnp.zeros(k, jnp.int32),
                                         overlap=jnp.zeros(k, bool), nearest=zeros))


def start(ep: Inputs) -> Context:
    """Alg. 2 lines 1-3: the empty belief S^0, observe(v^0) (integrated with
    cfg.integrate_overview), the empty record (I^0 in it with cfg.keep_frames)."""
    cfg, k = ep.cfg, ep.num_slots
    v_max, r_max = cfg.max_views, cfg.removals_per_view(k)
    state = init_grid(ep.scene, cfg.grid)
    overview = shot(ep, ep.scene, ep.v0, 0) if cfg.integrate_overview or cfg.keep_frames else None
    if cfg.integrate_overview:  # Alg. 2 line 3: observe(v^0)
        state = integrate(state, overview.depth, ep.v0, cfg.cam, cfg.sensor_noise is None)
    rec = _empty_record(v_max, v_max * (1 + r_max), k)
    if cfg.keep_frames:
        hw = (1 + v_max * (1 + r_max), cfg.cam.height, cfg.cam.width)
        rec = rec.replace(frame_depth=jnp.zeros(hw, jnp.float32).at[0].set(overview.depth),
                          frame_seg=jnp.zeros(hw, jnp.int32).at[0].set(overview.seg))
    cov0 = coverage(state, ep.roi_mask)
    rec = rec.replace(coverage0=cov0)
    return Context(key=ep.key, state=state, cov=cov0, rec=rec,
                   last_view=jnp.zeros((k, 6), jnp.float32),
                   last_gain=jnp.full((k,), jnp.inf, jnp.float32), view=ep.v0, k_rm=ep.key,
                   futile=jnp.zeros(k, bool), **_phase_start(ep))


def choose_viewpoint(ep: Inputs, ctx: Context) -> Context:
    """Alg. 2 line 7: GMM-MPC (Alg. 1) on the current belief, the scene restored, with the
    method's planner: ``lax.switch`` over the run's table (one branch: a plain call). The
    overview and every viewpoint taken so far are excluded (``revisits``); objects whose
    removal from a nearby viewpoint gained nothing stay in place (``futile_removals``)."""
    key, k_plan, k_rm = jax.random.split(ctx.key, 3)
    visited = jnp.concatenate([ep.v0[None], ctx.rec.views])

    def planner(i):
        return lambda: plan_viewpoint(k_plan, ep.scene, ctx.state, ep.roi_mask, ep.variables[i],
                                      scorer=ep.scorers[i], cfg=ep.cfg, visited=visited,
                                      n_visited=ctx.rec.n_views + 1)

    view, score = jax.lax.switch(ep.method.scorer, [planner(i) for i in range(len(ep.scorers))])
    vi = ctx.rec.n_views
    rec = ctx.rec.replace(views=ctx.rec.views.at[vi].set(view),
                          plan_score=ctx.rec.plan_score.at[vi].set(score))
    return ctx.replace(key=key, k_rm=k_rm, view=view, rec=rec,
                       futile=futile_removals(view, ctx.last_view, ctx.last_gain, ep.cfg))


def take_out(ep: Inputs, ctx: Context) -> Context:
    """Alg. 2 lines 12-13 (passes after the first): pop the chosen object and relocate it (on
    the board, or out to the side table, turned with the hand; out of the scene with
    ``out_of_scene``); a chosen object always has its place (``choose_removal``)."""
    take, slot, place, cur = ctx.passes > 0, ctx.slot, ctx.place, ctx.cur
    if ep.out_of_scene:
        cur = cur.replace(active=jnp.where(take, cur.active.at[slot].set(False), cur.active))
    else:
        put = take & place.ok
        cur = cur.replace(
            obj_pos=jnp.where(put, cur.obj_pos.at[slot].set(place.pos), cur.obj_pos),
            obj_quat=jnp.where(put, cur.obj_quat.at[slot].set(
                turn_quat(cur.obj_quat[slot], place.turn)), cur.obj_quat))
    return ctx.replace(cur=cur, moved=jnp.where(take, ctx.moved.at[slot].set(True), ctx.moved))


def observe(ep: Inputs, ctx: Context) -> Context:
    """observe(v) of Alg. 2 lines 8, 14: the image of the scene as it stands, the belief update
    (eq. 1's coverage), the per-object frame summary (removal.py), the step in the record and,
    after a removal, what it gained (for ``futile_removals``)."""
    cfg, take = ep.cfg, ctx.passes > 0
    rec, vi = ctx.rec, ctx.rec.n_views
    # a real sensor's 0 is "invalid", the perfect renderer's "no return within range"
    r = shot(ep, ctx.cur, ctx.view, rec.n_steps + 1)
    state = integrate(ctx.state, r.depth, ctx.view, cfg.cam, cfg.sensor_noise is None)
    cov = coverage(state, ep.roi_mask)
    frame = frame_objects(r.depth, r.seg, ctx.view, cfg.cam, state, ep.roi_box, ep.num_slots)
    place = jax.tree_util.tree_map(lambda x: jnp.where(take, x, jnp.zeros_like(x)), ctx.place)
    rec = _log(rec, vi, jnp.where(take, ctx.slot, -1), cov, ctx.cur.active, r,
               jnp.where(take, ctx.grasp_q, 0.0), place)
    at = jnp.where(take, ctx.slot, ep.num_slots)  # out of range: the update is dropped
    return ctx.replace(state=state, cov=cov, frame=frame, rec=rec,
                       last_view=ctx.last_view.at[at].set(ctx.view, mode="drop"),
                       last_gain=ctx.last_gain.at[at].set(cov - ctx.cov, mode="drop"))


def choose_removal(ep: Inputs, ctx: Context) -> Context:
    """Alg. 2 lines 9, 15: the next object (removal.select_object under the method's policy)
    among those the arm can grasp now and that have a place (``find_place``: an object with
    none stays and the policy takes the next one); those the policy would have taken but the
    arm could not are marked in the record (grasp_skipped / refused / place_refused)."""
    cfg, arm, k = ep.cfg, ep.cfg.arm, ep.num_slots
    key, cur, rec, info = jax.random.fold_in(ctx.k_rm, ctx.passes), ctx.cur, ctx.rec, ctx.frame
    policy = ep.method.policy
    takeable = cur.active & ~(ctx.moved | ctx.futile)
    if ep.grasps is None:
        can, q, opening = None, jnp.zeros((k, 3, 7)), jnp.zeros(k)
    else:
        can, q, opening = grasp_choice(ep.grasps, cur, cur.active, arm.grasp)
        wanted = candidates(info, takeable, policy, cfg.min_block_score, cfg.min_visible_points)
        why = refusal_reasons(ep.grasps, cur, cur.active, arm.gripper)
        rec = rec.replace(grasp_skipped=rec.grasp_skipped | (wanted & ~can),
                          refused=rec.refused | (why & (wanted & ~can)[:, None]))

    def pick(refused):
        return select_object(key, info, takeable & ~refused, policy, cfg.min_block_score,
                             cfg.min_visible_points, graspable=can)

    slot, found = pick(jnp.zeros(k, bool))
    place = Placement.none(cur.obj_pos[jnp.maximum(slot, 0)])  # slot -1: nothing found
    if not ep.out_of_scene:
        slot, found, place, rec = _find_places(ep, ctx, key, slot, found, place, q, opening,
                                               pick, rec)
    return ctx.replace(slot=slot, found=found, grasp_q=q[jnp.maximum(slot, 0)], place=place,
                       rec=rec, passes=ctx.passes + 1)


def _find_places(ep, ctx, key, slot, found, place, q, opening, pick, rec):
    """``choose_removal``'s place search: while the chosen object has no place (neither on the
    board nor on the side table, as the relocation mode allows) it stays, and the policy
    takes the next one."""
    arm, k = ep.cfg.arm, ep.num_slots
    no_place = np.asarray([r == "no_place" for r in REFUSAL_REASONS])

    def search(key, slot):
        return find_place(key, ctx.cur, slot, q[slot], ctx.state, ctx.view, ep.roi_box,
                          arm.placement, arm.relocation, arm.grasp, arm.gripper, opening[slot])

    def p_cond(c):
        _, found, place, _, _ = c
        return found & ~place.ok

    def p_body(c):
        slot, _, _, refused, n = c
        place = search(jax.random.fold_in(key, n), slot)
        refused = refused | ((jnp.arange(k) == slot) & ~place.ok)
        nxt, nxt_found = pick(refused)
        return (jnp.where(place.ok, slot, nxt), place.ok | nxt_found, place, refused, n + 1)

    slot, found, place, refused, n = jax.lax.while_loop(
        p_cond, p_body, (slot, found, place, jnp.zeros(k, bool), jnp.int32(0)))
    rec = rec.replace(place_tries=rec.place_tries + n,
                      place_failed=rec.place_failed + refused.sum(),
                      place_refused=rec.place_refused | refused,
                      refused=rec.refused | (refused[:, None] & no_place[None]))
    return slot, found, place, rec


def removal_pass(ep: Inputs, ctx: Context) -> Context:
    """One pass of the removal phase (lines 8-16 in one loop, so the program holds one copy of
    the renderer and the frame summary): the first pass observes v with every object in
    place, each later one first takes out the object chosen after the pass before."""
    return choose_removal(ep, observe(ep, take_out(ep, ctx)))


def more_removals(ep: Inputs, ctx: Context):
    """Alg. 2 line 10: the phase goes on while c < c_max, the policy found an object and the
    phase's bound (cfg.removals_per_view) is not reached; the first pass always runs."""
    r_max = ep.cfg.removals_per_view(ep.num_slots)
    return (ctx.passes == 0) | ((ctx.cov < ep.cfg.c_max) & ctx.found & (ctx.passes <= r_max))


def restore(ep: Inputs, ctx: Context) -> Context:
    """Alg. 2 line 17: every removed object back where it stood (the next plan and phase start
    from ``scene`` itself); the phase's removals counted. Voxel labels only rise: space seen
    while an object was away stays seen."""
    n_rm, vi = ctx.passes - 1, ctx.rec.n_views
    rec = ctx.rec.replace(removals=ctx.rec.removals.at[vi].set(n_rm), n_views=vi + 1,
                          objects_moved=ctx.rec.objects_moved + n_rm)
    return ctx.replace(rec=rec, **_phase_start(ep))


def sensing_episode(key, scene: Scene, roi_box, roi_mask, variables, method: MethodIndex, *,
                    scorers: tuple, cfg: SensingConfig) -> EpisodeRecord:
    """Alg. 2 (language-guided active sensing) for ONE scene, pure and jittable.

    key: PRNG key; scene: one Scene (all objects in place); roi_box (2, 3) world lo/hi;
    roi_mask (X, Y, Z) bool on ``cfg.grid``; variables: one net-variables tree per planner of
    ``scorers`` ({} for IG / Oracle / Random); method: the MethodIndex (traced, so every
    method of a run shares one compile); scorers (the run's planners), cfg: static. Returns
    the EpisodeRecord.
    """
    grasps = None
    if cfg.arm.grasp is not None and cfg.manipulation != "ideal":  # no grasp test when ideal
        grasps = grasp_candidates(jax.random.fold_in(key, 0x67726173), scene, cfg.arm.grasp,
                                  cfg.arm.gripper)
    ep = Inputs(key=key, scene=scene, roi_box=jnp.asarray(roi_box, jnp.float32),
                roi_mask=roi_mask, variables=tuple(variables), method=method,
                v0=initial_viewpoint(scene, cfg.views), grasps=grasps, scorers=tuple(scorers),
                cfg=cfg)

    def more_views(ctx):
        return (ctx.rec.n_views < cfg.max_views) & (ctx.cov < cfg.c_max)

    def viewpoint(ctx):  # lines 7-17
        ctx = choose_viewpoint(ep, ctx)
        ctx = jax.lax.while_loop(functools.partial(more_removals, ep),
                                 functools.partial(removal_pass, ep), ctx)
        return restore(ep, ctx)

    ctx = jax.lax.while_loop(more_views, viewpoint, start(ep))
    return ctx.rec.replace(coverage=ctx.cov, success=ctx.cov >= cfg.c_max)
