"""Where a removed object goes: a spot on the shelf board itself or on the side table beside
the robot (paper Alg. 2 lines 12-13, "relocate it to a feasible region outside the ROI").

``find_place`` searches as ``ArmConfig.relocation`` says: "shelf_or_staging" the board first,
then the side table; "shelf" the board only; "staging" the side table only.

The side table (``scene.side_table``: level with the shelf's floor, behind every camera)
holds objects the arm carries out (``find_table_place``): the arm turns at its base toward a
spot and reaches in or out, so the object turns about the vertical with the hand (it stood at
rest, so it stands at rest turned); its footprint keeps ``wall_gap`` inside the table's edges
and ``gap`` from the objects already there; the place pose is the pick's turned about the
base's z axis by that angle and moved to the spot, its IK started from the pick's joint angles
with joint 1 turned by the same angle; spots that joint 1 can turn to within its limits come
first, and among them those whose distance from the base is nearest the object's own (the
least reach change).

``find_placement`` searches ``PlacementConfig.num_candidates`` spots on the board for ONE object
of ONE scene, keeping the object's orientation (it stood at rest on the board, so it stands at
rest anywhere on it; the carried object only translates, so the place pose is the pick pose
moved by the same offset). A spot is valid when

* footprint: the object's footprint rectangle (support widths along its own horizontal axes,
  conservative for round shapes) keeps ``wall_gap`` from the walls and ``gap`` from every other
  object present now (``scene.sample_scene``'s separating-axis test and clearances);
* ROI: its axis-aligned box keeps ``roi_margin`` from the ROI box;
* observed free: every voxel of the belief whose centre lies in its box, from the second voxel
  layer up (the bottom layer touches the board and is often labelled occupied by the board's
  own surface), is observed FREE (at least the voxel holding the box centre on an axis where the
  box spans no centre; a summed-volume table of the grid makes each spot eight lookups);
* reach (``place_reachable``): the pick's pre-grasp and grasp TCP poses, moved by the offset, have
  IK solutions (``arm.grasp.tcp_ik_from``, started from the pick's joint angles) within the
  tolerances of ``arm.grasp``, and the arm there is free of the shelf and of every other object
  present (``arm.collision``, true geometry, as ``arm.grasp.graspable``). Without an arm
  (``ArmConfig.grasp`` None) reach is not tested.

Valid spots are ranked by the fraction of camera rays to the ROI (a lattice of ROI-box points
seen from the current viewpoint) that the object's box would cut -- spots that do not block the
current view again come first -- then by distance from where the object stood; the IK runs on
the ``num_reach`` best, and the first reachable one is taken. Pure JAX, static sizes; one object
of one scene, vmapped at the episode edge.
"""

from __future__ import annotations


import jax
import jax.numpy as jnp
from flax import struct

from lgas_jax._src.arm.grasp import (ANGLE_TOL, POS_TOL, half_extent, object_boxes, tcp_forward,
                                     tcp_ik_from)
from lgas_jax._src.arm.kinematics import Q_LOWER, Q_UPPER
from lgas_jax._src.geometry.primitives import slab_intersect
from lgas_jax._src.runtime.checks import check_int, check_number
from lgas_jax._src.scene.gripper import Gripper
from lgas_jax._src.scene.scene import Scene, _obb_overlap, quat_to_mat, side_table
from lgas_jax._src.sensing.labels import FREE

RELOCATIONS = ("shelf_or_staging", "shelf", "staging")


@struct.dataclass
class PlacementConfig:
    """Static sizes of the placement search (lengths in m).

    num_candidates: spots sampled uniformly on the board per search; num_reach: best-ranked
    valid spots whose place pose gets IK; gap, wall_gap: footprint clearance to other objects
    and to the walls (the scene sampler's); roi_margin: clearance of the object's box from the
    ROI box; roi_rays: lattice points per
    axis of the ROI box for the view-blocking rank; iterations: IK iterations of the pre-place
    pose (the place pose gets half, from there); far_weight: rank weight of the distance from
    the original spot (per metre) against the blocked-ray fraction.
    """

    num_candidates: int = struct.field(pytree_node=False, default=512)
    num_reach: int = struct.field(pytree_node=False, default=4)
    gap: float = struct.field(pytree_node=False, default=0.008)
    wall_gap: float = struct.field(pytree_node=False, default=0.006)
    roi_margin: float = struct.field(pytree_node=False, default=0.01)
    roi_rays: int = struct.field(pytree_node=False, default=4)
    iterations: int = struct.field(pytree_node=False, default=40)
    far_weight: float = struct.field(pytree_node=False, default=0.1)

    def __post_init__(self):
        own = "PlacementConfig"
        for name, lo, hi in (("num_candidates", 1, 4096), ("num_reach", 1, 64),
                             ("roi_rays", 2, 16), ("iterations", 1, 1000)):
            check_int(own, name, getattr(self, name), lo, hi)
        if self.num_reach > self.num_candidates:
            raise ValueError(f"PlacementConfig.num_reach ({self.num_reach}) must be at most "
                             f"num_candidates ({self.num_candidates})")
        for name in ("gap", "wall_gap", "roi_margin", "far_weight"):
            check_number(own, name, getattr(self, name), 0, 1)

    def to_dict(self) -> dict:
        return {f: getattr(self, f) for f in (
            "num_candidates", "num_reach", "gap", "wall_gap", "roi_margin",
            "roi_rays", "iterations", "far_weight")}


@struct.dataclass
class Placement:
    """Result of one search. ok (): a spot was found; pos (3,): the object's new centre (its
    old one when not ok); q (2, 7): pre-place and place joint angles (zeros without an arm or
    when not ok); valid (): spots that passed the footprint, ROI and free-space tests (board)
    or the footprint test (table); turn (): the object's turn about the vertical (rad, 0 on the
    board); table (): the spot is on the side table."""

    ok: jax.Array
    pos: jax.Array
    q: jax.Array
    valid: jax.Array
    turn: jax.Array = 0.0
    table: jax.Array = False

    @staticmethod
    def none(pos, steps: int = 2):
        """No place found: the object stays at ``pos``."""
        return Placement(ok=jnp.bool_(False), pos=pos, q=jnp.zeros((steps, 7)),
                         valid=jnp.int32(0), turn=jnp.float32(0.0), table=jnp.bool_(False))


def turn_quat(quat, turn):
    """(4,) wxyz quaternion turned by ``turn`` (rad) about the world z: Rz(turn) * quat."""
    c, s = jnp.cos(turn / 2), jnp.sin(turn / 2)
    w, x, y, z = quat[0], quat[1], quat[2], quat[3]
    return jnp.stack([c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w])


def footprints(scene: Scene):
    """Footprint rectangles of every slot: (half (K, 2) along the object's own horizontal axes,
    yaw (K,) of its first axis). Support widths, so the rectangle contains the object's
    footprint for any orientation."""
    types = jnp.asarray(scene.slot_types)
    rot = quat_to_mat(scene.obj_quat)
    e1 = rot[:, :, 0] * jnp.array([1.0, 1.0, 0.0])
    # an object whose local x points up (not made by the sampler) falls back to its local y
    e1 = jnp.where((jnp.linalg.norm(e1, axis=-1) < 1e-3)[:, None],
                   rot[:, :, 1] * jnp.array([1.0, 1.0, 0.0]), e1)
    e1 = e1 / jnp.maximum(jnp.linalg.norm(e1, axis=-1, keepdims=True), 1e-9)
    e2 = jnp.cross(jnp.array([0.0, 0.0, 1.0]), e1)
    half = jnp.stack([half_extent(types, scene.obj_size, rot, e1),
                      half_extent(types, scene.obj_size, rot, e2)], -1)
    return half, jnp.arctan2(e1[:, 1], e1[:, 0])


def _box_lattice(lo, hi, n: int):
    """(n^3, 3) points filling the box [lo, hi] (corners included)."""
    t = jnp.linspace(0.0, 1.0, n)
    g = jnp.stack(jnp.meshgrid(t, t, t, indexing="ij"), -1).reshape(-1, 3)
    return lo + g * (hi - lo)


def observed_free(state, lo, hi):
    """(N,) bool: every voxel whose centre lies in the box [lo, hi] (N, 3), from the second
    layer up, is labelled FREE in ``state`` (module doc)."""
    shape = state.labels.shape
    bad = (state.labels != FREE).astype(jnp.int32)
    sat = jnp.pad(bad.cumsum(0).cumsum(1).cumsum(2), ((1, 0), (1, 0), (1, 0)))
    g = lambda p: (p - state.origin) / state.voxel  # noqa: E731  voxel units
    a = jnp.ceil(g(lo) - 0.5).astype(jnp.int32)
    b = jnp.floor(g(hi) - 0.5).astype(jnp.int32)
    a = a.at[:, 2].set(jnp.maximum(a[:, 2], 1))
    c = jnp.floor(g((lo + hi) / 2)).astype(jnp.int32).at[:, 2].set(a[:, 2])
    empty = a > b
    a, b = jnp.where(empty, c, a), jnp.where(empty, c, b)
    dims = jnp.asarray(shape)
    inside = jnp.all((a >= 0) & (b < dims), -1)
    a, b = jnp.clip(a, 0, dims - 1), jnp.clip(b, 0, dims - 1) + 1
    count = 0
    for corner in range(8):  # inclusion-exclusion over the box's corners
        pick = [(corner >> ax) & 1 for ax in range(3)]
        idx = [jnp.where(pick[ax], b[:, ax], a[:, ax]) for ax in range(3)]
        sign = (-1) ** (3 - sum(pick))
        count = count + sign * sat[idx[0], idx[1], idx[2]]
    return inside & (count == 0)


def view_blocking(view, roi_box, lo, hi, n: int):
    """(N,) fraction of the rays from the camera view[:3] to an n^3 lattice of the ROI box
    that the boxes [lo, hi] (N, 3) cut before reaching their ROI point."""
    c = view[:3]
    pts = _box_lattice(roi_box[0], roi_box[1], n)

    def one(l, h):
        s_near, s_far, hit = slab_intersect(c, pts - c, l, h)
        return jnp.mean(hit & (s_far > 0) & (s_near < 1))

    return jax.vmap(one)(lo, hi)


def spot_tests(key, scene: Scene, slot, state, roi_box, cfg: PlacementConfig):
    """Sample ``cfg.num_candidates`` spots for object ``slot`` and test them (module doc).

    Returns (pos (N, 3) candidate centres, valid (N,) bool: footprint, ROI and free-space tests
    passed, box_lo, box_hi (N, 3): the object's box there)."""
    k = scene.num_slots
    lo, hi = scene.shelf_lo, scene.shelf_hi
    half, yaw = footprints(scene)
    h_s, yaw_s = half[slot], yaw[slot]
    c, s = jnp.abs(jnp.cos(yaw_s)), jnp.abs(jnp.sin(yaw_s))
    aabb_half = jnp.stack([c * h_s[0] + s * h_s[1], s * h_s[0] + c * h_s[1]])
    margin = aabb_half + cfg.wall_gap
    u = jax.random.uniform(key, (cfg.num_candidates, 2))
    xy = lo[:2] + margin + u * jnp.maximum(hi[:2] - lo[:2] - 2 * margin, 0.0)
    inside = jnp.all((xy - aabb_half >= lo[:2] + cfg.wall_gap - 1e-6)
                     & (xy + aabb_half <= hi[:2] - cfg.wall_gap + 1e-6), -1)
    others = scene.active & (jnp.arange(k) != slot)
    hit = _obb_overlap(xy[:, None, :], h_s, yaw_s, scene.obj_pos[None, :, :2], half[None],
                       yaw[None], cfg.gap)
    free_of_objects = ~jnp.any(hit & others[None], axis=1)
    pos = jnp.concatenate([xy, jnp.broadcast_to(scene.obj_pos[slot, 2], (len(xy), 1))], -1)
    b_lo, b_hi = object_boxes(scene)
    off = pos - scene.obj_pos[slot]
    box_lo, box_hi = b_lo[slot] + off, b_hi[slot] + off
    roi_lo, roi_hi = roi_box[0] - cfg.roi_margin, roi_box[1] + cfg.roi_margin
    outside_roi = jnp.any((box_hi <= roi_lo) | (box_lo >= roi_hi), -1)
    valid = inside & free_of_objects & outside_roi & observed_free(state, box_lo, box_hi)
    return pos, valid, box_lo, box_hi


def place_reachable(scene: Scene, slot, q_pick, moves, grasp_cfg, iterations: int,
                    gripper: Gripper | None = None, opening=None, turns=None):
    """Reach test of places: the pick's pre-grasp and grasp TCP poses (joint angles q_pick
    (2 or 3, 7): pre-grasp, grasp, ...) carried by the rigid moves (..., 4, 4) that take the
    object to each place; turns (...,): each move's turn about the base's z (rad; None: 0),
    by which joint 1 of the IK's start turns too. -> (ok (...,), q (..., 2, 7)): IK within
    arm.grasp's tolerances, and the arm with ``gripper`` (its fingers at ``opening``, holding
    the object) at both configurations free of the shelf and of the other objects present
    (the carried object itself is in the hand). grasp_cfg None: no arm, always ok."""
    from lgas_jax._src.arm.collision import collision_unchecked

    lead = moves.shape[:-2]
    if grasp_cfg is None:
        return jnp.ones(lead, bool), jnp.zeros(lead + (2, 7))
    t_pre, t_grasp = tcp_forward(q_pick[0], gripper), tcp_forward(q_pick[1], gripper)
    others = scene.with_active(scene.active & (jnp.arange(scene.num_slots) != slot))
    turns = jnp.zeros(lead) if turns is None else turns

    def one(move, turn):
        q0 = jnp.clip(q_pick[0].at[0].add(turn), Q_LOWER, Q_UPPER)
        qp, ep, ap = tcp_ik_from(q0, move @ t_pre, iterations, gripper=gripper)
        qg, eg, ag = tcp_ik_from(qp, move @ t_grasp, max(iterations // 2, 1), gripper=gripper)
        ok = (ep < POS_TOL) & (eg < POS_TOL) & (ap < ANGLE_TOL) & (ag < ANGLE_TOL)
        q = jnp.stack([qp, qg])
        hit = collision_unchecked(q, others, gripper=gripper, opening=opening)
        return ok & ~jnp.any(hit), q

    ok, q = jax.vmap(one)(moves.reshape(-1, 4, 4), turns.reshape(-1))
    return ok.reshape(lead), q.reshape(lead + (2, 7))


def translations(offset):
    """(..., 3) offsets -> (..., 4, 4) rigid moves by them."""
    eye = jnp.broadcast_to(jnp.eye(4, dtype=offset.dtype), offset.shape[:-1] + (4, 4))
    return eye.at[..., :3, 3].set(offset)


def find_placement(key, scene: Scene, slot, q_pick, state, view, roi_box,
                   cfg: PlacementConfig, grasp_cfg=None, gripper: Gripper | None = None,
                   opening=None) -> Placement:
    """A spot on the board for object ``slot`` of ``scene`` (its objects where they stand now,
    ``active`` = present), as seen in ``state`` from ``view`` (6,) with ROI box roi_box (2, 3);
    q_pick (2, 7): the pick's pre-grasp and grasp joint angles (used with grasp_cfg, a
    GraspConfig; None: no reach test); gripper, opening: the tool and its fingers' opening
    while it holds the object. See the module doc for the tests and the rank."""
    pos, valid, box_lo, box_hi = spot_tests(key, scene, slot, state, roi_box, cfg)
    blocked = view_blocking(view, roi_box, box_lo, box_hi, cfg.roi_rays)
    far = jnp.linalg.norm(pos - scene.obj_pos[slot], axis=-1)
    rank = jnp.where(valid, -(blocked + cfg.far_weight * far), -jnp.inf)
    best_rank, best = jax.lax.top_k(rank, cfg.num_reach)
    reach, q = place_reachable(scene, slot, q_pick, translations(pos[best] - scene.obj_pos[slot]),
                               grasp_cfg, cfg.iterations, gripper, opening)
    good = reach & jnp.isfinite(best_rank)
    j = jnp.argmax(good)
    ok = good[j]
    return Placement(ok=ok, pos=jnp.where(ok, pos[best[j]], scene.obj_pos[slot]),
                     q=jnp.where(ok, q[j], 0.0), valid=valid.sum(), turn=jnp.float32(0.0),
                     table=jnp.bool_(False))


def _rot_z(a):
    c, s = jnp.cos(a), jnp.sin(a)
    return jnp.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def find_table_place(key, scene: Scene, slot, q_pick, cfg: PlacementConfig, grasp_cfg=None,
                     gripper: Gripper | None = None, opening=None) -> Placement:
    """A spot on the side table for object ``slot`` (module doc), among
    ``cfg.num_candidates`` uniform ones; with grasp_cfg (a GraspConfig) the place pose must be
    reached and collision-free with the objects present (those on the table included)."""
    k = scene.num_slots
    t_lo, t_hi = side_table(scene)
    half, yaw = footprints(scene)
    h_s, yaw_s = half[slot], yaw[slot]
    p = scene.obj_pos[slot]
    u = jax.random.uniform(key, (cfg.num_candidates, 2))
    xy = t_lo[:2] + u * (t_hi[:2] - t_lo[:2])
    turn = jnp.arctan2(xy[:, 1], xy[:, 0]) - jnp.arctan2(p[1], p[0])  # the base's turn
    turn = jnp.arctan2(jnp.sin(turn), jnp.cos(turn))
    new_yaw = yaw_s + turn
    c, s = jnp.abs(jnp.cos(new_yaw)), jnp.abs(jnp.sin(new_yaw))
    aabb = jnp.stack([c * h_s[0] + s * h_s[1], s * h_s[0] + c * h_s[1]], -1)   # (N, 2)
    inside = jnp.all((xy - aabb >= t_lo[:2] + cfg.wall_gap)
                     & (xy + aabb <= t_hi[:2] - cfg.wall_gap), -1)
    others = scene.active & (jnp.arange(k) != slot)
    hit = _obb_overlap(xy[:, None, :], h_s, new_yaw[:, None], scene.obj_pos[None, :, :2],
                       half[None], yaw[None], cfg.gap)
    valid = inside & ~jnp.any(hit & others[None], axis=1)
    # the same height above its support: the table's top is level with the shelf's floor
    z = p[2] - scene.shelf_lo[2] + t_lo[2]
    pos = jnp.concatenate([xy, jnp.broadcast_to(z, (len(xy), 1))], -1)
    reach_change = jnp.abs(jnp.linalg.norm(xy, axis=-1) - jnp.linalg.norm(p[:2]))
    # The turn is joint 1's: the pick's configuration turned by it puts the object on the spot
    # exactly, unless joint 1 would pass its limit (the table lies 105-155 degrees round from
    # the shelf, so an object picked on the shelf's left side cannot be turned to the table's
    # far end). Such spots come last: the IK from the clipped start seldom finds another way.
    q1 = jnp.stack([q_pick[0][0], q_pick[1][0]])
    within = jnp.all((q1[None] + turn[:, None] >= Q_LOWER[0] + 0.02)
                     & (q1[None] + turn[:, None] <= Q_UPPER[0] - 0.02), -1)
    rank = jnp.where(valid, -(reach_change + 0.05 * jnp.abs(turn)) - 10.0 * ~within, -jnp.inf)
    best_rank, best = jax.lax.top_k(rank, cfg.num_reach)
    # the arm turns at its base: the object, turned with it about the base's z, onto the spot
    rot = jax.vmap(_rot_z)(turn[best])
    moves = jnp.broadcast_to(jnp.eye(4), (cfg.num_reach, 4, 4)).at[:, :3, :3].set(rot)
    moves = moves.at[:, :3, 3].set(pos[best] - rot @ p)
    reach, q = place_reachable(scene, slot, q_pick, moves, grasp_cfg, cfg.iterations, gripper,
                               opening, turns=turn[best])
    good = reach & jnp.isfinite(best_rank)
    j = jnp.argmax(good)
    ok = good[j]
    return Placement(ok=ok, pos=jnp.where(ok, pos[best[j]], p), q=jnp.where(ok, q[j], 0.0),
                     valid=valid.sum(), turn=jnp.where(ok, turn[best[j]], 0.0),
                     table=ok)


def find_place(key, scene: Scene, slot, q_pick, state, view, roi_box, cfg: PlacementConfig,
               relocation: str, grasp_cfg=None, gripper: Gripper | None = None,
               opening=None) -> Placement:
    """A place for object ``slot`` as ``relocation`` (RELOCATIONS) says: "shelf_or_staging"
    the board (``find_placement``) and, without a spot there, the side table
    (``find_table_place``); "shelf" the board only; "staging" the side table only."""
    k_board, k_table = jax.random.split(key)
    if relocation == "staging":
        return find_table_place(k_table, scene, slot, q_pick, cfg, grasp_cfg, gripper, opening)
    board = find_placement(k_board, scene, slot, q_pick, state, view, roi_box, cfg, grasp_cfg,
                           gripper, opening)
    if relocation == "shelf":
        return board
    # the table's IK only when the board has no spot (one branch runs outside vmap)
    return jax.lax.cond(board.ok, lambda: board,
                        lambda: find_table_place(k_table, scene, slot, q_pick, cfg, grasp_cfg,
                                                 gripper, opening))
