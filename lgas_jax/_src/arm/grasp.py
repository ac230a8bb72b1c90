"""Grasp feasibility: which objects the arm can take out of the shelf now.

An object can be removed when one of its grasps is feasible. Each object has two FRONT grasps
(the hand comes in from the shelf opening, +x: horizontally, and pitched ``down_deg`` down) and
a TOP grasp (straight down), each with the fingers closing either way round (roll 0 or pi), so
A = 6 candidates (``APPROACHES``). For a
candidate with approach a and finger closing axis c (tool z = a, tool y = c, the Panda hand's
finger axis):

* width: the object's extent along c fits the open hand (``GraspConfig.max_opening``);
* pose: the fingertip centre (TCP) goes ``min(depth along a, finger_depth)`` past the object's
  near face (front) or below its top (top), a front grasp no lower than ``finger_clearance``
  above the shelf floor; the pre-grasp stands ``retreat`` back along -a;
* reach: ``tcp_ik`` finds joint angles for both poses within the joint limits (damped least
  squares from ``restarts`` starts, the grasp solved from the pre-grasp's solution so that the
  approach is a short joint move);
* collision: the arm at both configurations is free of the shelf, of itself and of the OTHER
  objects present now (the grasped object itself is left out: the fingers wrap it), by a lower
  bound of ``arm.collision``'s distances (``_clearances``), so a grasp called free is free;
* way out (``GraspConfig.way_out``, off by default): pulled out toward the opening -- front:
  lifted ``lift``; top: lifted until its top is ``hand_height`` below the shelf ceiling -- the
  object's box meets no other present object's box (axis-aligned boxes: conservative for
  yawed objects). Off, an object is carried out as if the others let it pass.

Boxes and lying objects are approached from the front along the face normal nearest to +x;
upright round objects along +x. The top grasp closes across the narrower horizontal axis.
Reach (IK) does not depend on which objects are present, so ``grasp_candidates`` solves it
once per scene; ``graspable`` then tests width, way out and collision for the objects present.
Pure JAX, one scene; vmap at the edge.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from lgas_jax._src.runtime.checks import check_int, check_number, check_type
from lgas_jax._src.scene.catalog import BOX, CAPSULE, CYLINDER
from lgas_jax._src.scene.scene import Scene, quat_to_mat

# candidate a of (K, A) arrays: approach direction, fingers closing one way or the other
APPROACHES = ("front", "front_flipped", "front_down", "front_down_flipped", "top", "top_flipped")
_TOP = np.array([False, False, False, False, True, True])
_DOWN = np.array([False, False, True, True, False, False])
_FLIP = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])


@struct.dataclass
class GraspConfig:
    """Static sizes of the grasp test (m).

    max_opening: the gripper's finger stroke: 0.14 by default, a long-stroke parallel gripper
    (the class of a Robotiq 2F-140) that holds most of the catalog's large objects (the
    Franka Hand's 0.08 holds the small ones and few large ones); the hand's collision
    capsules are the Franka Hand's either way; finger_depth: how far the fingertip centre
    may go past the near face or below the top; finger_clearance: least height of a front
    grasp's fingertip centre above the shelf floor; retreat: pre-grasp stand-off along the
    approach; lift: how high a front-grasped object is raised to slide out; hand_height: room
    the hand needs above a top-grasped object (fingertip centre to the top of the hand + margin);
    down_deg: pitch of the second front approach below the horizontal (the hand comes in from
    above the front, so its palm clears the floor); way_out: also require a free way out
    (module doc); restarts, iterations: of the grasp IK.
    """

    max_opening: float = struct.field(pytree_node=False, default=0.14)
    finger_depth: float = struct.field(pytree_node=False, default=0.03)
    finger_clearance: float = struct.field(pytree_node=False, default=0.025)
    retreat: float = struct.field(pytree_node=False, default=0.08)
    lift: float = struct.field(pytree_node=False, default=0.01)
    hand_height: float = struct.field(pytree_node=False, default=0.16)
    down_deg: float = struct.field(pytree_node=False, default=40.0)
    way_out: bool = struct.field(pytree_node=False, default=False)
    restarts: int = struct.field(pytree_node=False, default=6)
    iterations: int = struct.field(pytree_node=False, default=60)

    def __post_init__(self):
        own = "GraspConfig"
        for name in ("max_opening", "finger_depth", "finger_clearance", "retreat", "lift",
                     "hand_height"):
            check_number(own, name, getattr(self, name), 0, lo_open=True, unit="m")
        for name in ("restarts", "iterations"):
            check_int(own, name, getattr(self, name), 1, 1000)
        check_number(own, "down_deg", self.down_deg, 0, 90, lo_open=True, hi_open=True,
                     unit="degrees")
        check_type(own, "way_out", self.way_out, bool)

    def to_dict(self) -> dict:
        return {f: getattr(self, f) for f in ("max_opening", "finger_depth", "finger_clearance",
                                              "retreat", "lift", "hand_height", "down_deg",
                                              "way_out",
                                              "restarts", "iterations")}


def half_extent(types, size, rot, u):
    """(K,) half extent of each object along the world unit vector(s) u ((3,) or (K, 3)):
    its support function. types (K,) static ints, size (K, 3) MuJoCo sizes, rot (K, 3, 3)."""
    ul = jnp.einsum("kji,kj->ki", rot, jnp.broadcast_to(u, rot.shape[:-1]))  # R^T u
    r, hl = size[:, 0], size[:, 1]
    uz = jnp.abs(ul[:, 2])
    box = (jnp.abs(ul) * size).sum(-1)
    cyl = r * jnp.sqrt(jnp.maximum(1.0 - uz ** 2, 0.0)) + hl * uz
    cap = r + hl * uz
    t = jnp.asarray(types)
    return jnp.where(t == BOX, box, jnp.where(t == CYLINDER, cyl, jnp.where(t == CAPSULE, cap, r)))


def _unit(v):
    return v / jnp.maximum(jnp.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def grasp_poses(scene: Scene, cfg: GraspConfig | None = None):
    """TCP poses of every object's grasp candidates (APPROACHES) for ONE scene.

    Returns (grasp (K, A, 4, 4), pre (K, A, 4, 4) world poses, tool z = approach, tool y =
    finger axis; fits (K, A) bool: the object fits the open hand and the front grasp's fingertips
    stay between the floor clearance and the object's top).
    """
    cfg = GraspConfig() if cfg is None else cfg
    types = jnp.asarray(scene.slot_types)
    rot = quat_to_mat(scene.obj_quat)
    p = scene.obj_pos
    ez = jnp.array([0.0, 0.0, 1.0])
    ex = jnp.array([1.0, 0.0, 0.0])
    hz = half_extent(types, scene.obj_size, rot, ez)
    top_z = p[:, 2] + hz
    # the object's local x stays horizontal upright and lying (the tilt is about it)
    e1 = _unit(rot[:, :, 0] * jnp.array([1.0, 1.0, 0.0]))
    e2 = jnp.cross(ez, e1)
    faces = jnp.stack([e1, -e1, e2, -e2], 1)  # (K, 4, 3) horizontal face normals
    face = faces[jnp.arange(len(p)), jnp.argmax(faces[..., 0], 1)]
    use_face = (types == BOX) | scene.obj_lying
    a_front = jnp.where(use_face[:, None], face, ex)
    c_front = _unit(jnp.cross(ez, a_front))
    w1 = half_extent(types, scene.obj_size, rot, e1)
    w2 = half_extent(types, scene.obj_size, rot, e2)
    c_top = jnp.where((w1 <= w2)[:, None], e1, e2)
    # fingertip centres
    ha = half_extent(types, scene.obj_size, rot, a_front)
    tcp_f = p + a_front * (jnp.minimum(ha, cfg.finger_depth) - ha)[:, None]
    # grasp height: as near the middle of the shelf's height as the object allows (the
    # forearm and hand, 10-12 cm thick, then clear the floor and the ceiling best), between
    # finger_clearance above the floor and ``finger_depth`` below the object's top
    mid = 0.5 * (scene.shelf_lo[2] + scene.shelf_hi[2])
    z_lo = jnp.maximum(p[:, 2] - hz + 0.0, scene.shelf_lo[2] + cfg.finger_clearance)
    z_hi = top_z - jnp.minimum(hz, cfg.finger_depth)
    tcp_f = tcp_f.at[:, 2].set(jnp.clip(mid, z_lo, jnp.maximum(z_lo, z_hi)))
    tcp_t = jnp.concatenate([p[:, :2], (top_z - jnp.minimum(hz, cfg.finger_depth))[:, None]], 1)
    fits_f = ((2 * half_extent(types, scene.obj_size, rot, c_front) <= cfg.max_opening)
              & (tcp_f[:, 2] <= top_z - 0.005))
    fits_t = 2 * jnp.minimum(w1, w2) <= cfg.max_opening

    pitch = math.radians(cfg.down_deg)
    a_down = math.cos(pitch) * a_front - math.sin(pitch) * ez
    a = jnp.where(_TOP[None, :, None], -ez,
                  jnp.where(_DOWN[None, :, None], a_down[:, None], a_front[:, None]))  # (K, A, 3)
    c = jnp.where(_TOP[None, :, None], c_top[:, None], c_front[:, None]) * _FLIP[None, :, None]
    tcp = jnp.where(_TOP[None, :, None], tcp_t[:, None], tcp_f[:, None])
    rotm = jnp.stack([jnp.cross(c, a), c, a], -1)                        # columns x, y, z
    def pose(pos):
        top = jnp.concatenate([rotm, pos[..., None]], -1)
        bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0]), pos.shape[:-1] + (1, 4))
        return jnp.concatenate([top, bottom], -2)
    fits = jnp.where(_TOP[None], fits_t[:, None], fits_f[:, None])
    return pose(tcp), pose(tcp - cfg.retreat * a), fits


def box_half_widths(scene: Scene):
    """(K, 3) half widths of every slot's exact world axis-aligned box."""
    types = jnp.asarray(scene.slot_types)
    rot = quat_to_mat(scene.obj_quat)
    eye = jnp.eye(3)
    return jnp.stack([half_extent(types, scene.obj_size, rot, eye[i]) for i in range(3)], -1)


def object_boxes(scene: Scene):
    """Exact world axis-aligned boxes of every slot: (lo (K, 3), hi (K, 3))."""
    h = box_half_widths(scene)
    return scene.obj_pos - h, scene.obj_pos + h


def way_out(scene: Scene, active, cfg: GraspConfig | None = None):
    """(K, 2) bool: object k can slide out to the opening after a front / top grasp without its
    axis-aligned box meeting that of another object present (``active`` (K,)); see module doc."""
    cfg = GraspConfig() if cfg is None else cfg
    p = scene.obj_pos
    h = box_half_widths(scene)
    lo, hi = p - h, p + h
    tol = 0.002
    k = len(p)
    # z range of the moving box: front lifted by cfg.lift; top raised under the ceiling
    z_top_lo = scene.shelf_hi[2] - cfg.hand_height - 2 * h[:, 2]
    room = z_top_lo >= lo[:, 2]
    z_lo = jnp.stack([lo[:, 2] + cfg.lift, z_top_lo], -1)           # (K, 2)
    z_hi = z_lo + 2 * h[:, 2:3]
    y_hit = (jnp.minimum(hi[:, None, 1], hi[None, :, 1])
             - jnp.maximum(lo[:, None, 1], lo[None, :, 1])) > tol   # (K, K)
    z_hit = (jnp.minimum(z_hi[:, None, :], hi[None, :, 2:3])
             - jnp.maximum(z_lo[:, None, :], lo[None, :, 2:3])) > tol  # (K, K, 2)
    in_front = p[None, :, 0] < p[:, None, 0]
    other = active[None, :] & ~jnp.eye(k, dtype=bool)
    blocked = jnp.any((y_hit & in_front & other)[..., None] & z_hit, axis=1)  # (K, 2)
    return ~blocked & jnp.stack([jnp.ones(k, bool), room], -1)


TCP_Z = 0.1034  # fingertip centre on the hand's z axis (Franka hand's TCP)


def tcp_forward(q):
    """(..., 7) joint angles -> (..., 4, 4) world pose of the TCP: the hand frame moved
    ``TCP_Z`` along its z (z = approach, y = finger axis)."""
    from lgas_jax._src.arm.kinematics import body_frames, to_matrix

    q = jnp.asarray(q, jnp.float32)
    qs = [q[..., i] for i in range(7)]
    rot, pos = body_frames(qs)[-1]
    pos = [p + TCP_Z * rot[k][2] for k, p in enumerate(pos)]
    return to_matrix(rot, pos, qs[0])


def _pose_error(q, target):
    """(6,) error of the TCP at q (7,) to target (4, 4): position, then rotation (axis-angle
    of the small rotation taking the TCP frame onto the target's), and the (6, 7) Jacobian."""
    from lgas_jax._src.arm.kinematics import body_frames

    qs = [q[i] for i in range(7)]
    frames = body_frames(qs)
    rot, pos = frames[-1]
    rot = jnp.array([[jnp.asarray(rot[i][j], jnp.float32) for j in range(3)] for i in range(3)])
    pos = jnp.stack([jnp.asarray(p, jnp.float32) for p in pos]) + TCP_Z * rot[:, 2]
    e_p = target[:3, 3] - pos
    e_r = 0.5 * jnp.cross(rot, target[:3, :3], axis=0).sum(-1)
    cols = []
    for i in range(1, 8):  # joint i turns body i about its own z axis at its origin
        r_i, o_i = frames[i]
        z = jnp.stack([jnp.asarray(r_i[k][2], jnp.float32) for k in range(3)])
        o = jnp.stack([jnp.asarray(v, jnp.float32) for v in o_i])
        cols.append(jnp.concatenate([jnp.cross(z, pos - o), z]))
    return jnp.concatenate([e_p, e_r]), jnp.stack(cols, -1)


def tcp_ik_from(q0, target, iterations: int, damping: float = 1e-2):
    """Damped least squares from q0 (7,) toward the TCP pose target (4, 4), joint limits by
    clipping. -> (q (7,), position error (m), rotation error (rad))."""
    from lgas_jax._src.arm.kinematics import Q_LOWER, Q_UPPER

    lo, hi = jnp.asarray(Q_LOWER), jnp.asarray(Q_UPPER)

    def step(q, _):
        e, jac = _pose_error(q, target)
        dq = jac.T @ jnp.linalg.solve(jac @ jac.T + damping ** 2 * jnp.eye(6), e)
        return jnp.clip(q + jnp.clip(dq, -0.5, 0.5), lo, hi), None

    q, _ = jax.lax.scan(step, q0, None, length=iterations)
    e, _ = _pose_error(q, target)
    rel = target[:3, :3].T @ tcp_forward(q)[:3, :3]
    ang = jnp.arccos(jnp.clip((jnp.trace(rel) - 1) / 2, -1.0, 1.0))
    return q, jnp.linalg.norm(e[:3]), ang


@struct.dataclass
class GraspSet:
    """Every object's grasp candidates, solved for reach (arrays of ONE scene).

    q (K, A, 2, 7): joint angles at the pre-grasp and the grasp of candidate a (APPROACHES);
    reach (K, A): both solved within POS_TOL / ANGLE_TOL and the joint limits; fits (K, A):
    ``grasp_poses``' width / height test; fixed (K, A): the arm at either pose meets a shelf
    board or itself; clear (K, A, K): least clearance (m) of the arm at either pose to each
    object slot (< 0: contact), so that a collision test with any set of present objects is a
    mask and a min.
    """

    q: jax.Array
    reach: jax.Array
    fits: jax.Array
    fixed: jax.Array
    clear: jax.Array


POS_TOL = 0.002  # m
ANGLE_TOL = math.radians(2.0)


PROBES = 10  # points along each capsule's axis for the grasp collision test


def _clearances(q, scene: Scene):
    """Arm at q (..., 7) against the scene: (boards or self-collision (...,) bool, clearance
    to each object slot (..., K) in m), a lower bound from ``arm.collision``'s capsules and
    signed distances: the least signed distance at PROBES points along each capsule's axis,
    less half their spacing (a signed distance changes at most 1 m per m), less the radius."""
    from lgas_jax._src.arm import collision as col

    a, b = col.capsule_segments([q[..., i] for i in range(7)])            # (..., C, 3)
    t = jnp.linspace(0.0, 1.0, PROBES)
    pts = a[..., None, :] + t[:, None] * (b - a)[..., None, :]            # (..., C, P, 3)
    centre, rot, size, kinds, _ = col._shapes(scene)
    d = col._sdf(kinds, pts, centre, rot, size).min(-2)                   # (..., C, N)
    half = jnp.linalg.norm(b - a, axis=-1) / (2 * (PROBES - 1))
    per = d - (half + col._RADII)[..., None]
    boards = jnp.any(per[..., :5] < 0, axis=(-2, -1)) | col.self_collision(a, b)
    return boards, per[..., 5:].min(-2)


def grasp_candidates(key, scene: Scene, cfg: GraspConfig | None = None) -> GraspSet:
    """Solve the IK of every object's grasp candidates (``grasp_poses``) for ONE scene, and
    the arm's clearance there to the boards and to each object.

    ``cfg.restarts`` starts (view_ik's forward-looking postures, then uniform in the joint
    limits, shared by all candidates); each solves the pre-grasp, then the grasp from there; the
    start whose two poses are met with the smallest error is kept.
    """
    from lgas_jax._src.arm.ik import seeds as ik_seeds

    cfg = GraspConfig() if cfg is None else cfg
    grasp, pre, fits = grasp_poses(scene, cfg)
    seeds = ik_seeds(key, 1, cfg.restarts)[0]  # view_ik's forward-looking postures, then random

    def solve(t_pre, t_grasp):
        def one(q0):
            qp, ep, ap = tcp_ik_from(q0, t_pre, cfg.iterations)
            qg, eg, ag = tcp_ik_from(qp, t_grasp, cfg.iterations // 2)
            ok = (ep < POS_TOL) & (eg < POS_TOL) & (ap < ANGLE_TOL) & (ag < ANGLE_TOL)
            return jnp.stack([qp, qg]), ok, ep + eg + 0.1 * (ap + ag)

        qs, ok, err = jax.vmap(one)(seeds)
        best = jnp.argmin(jnp.where(ok, err, jnp.inf + err))
        return qs[best], ok[best]

    k, a = fits.shape
    q, reach = jax.vmap(solve)(pre.reshape(k * a, 4, 4), grasp.reshape(k * a, 4, 4))
    q = q.reshape(k, a, 2, 7)
    fixed, clear = _clearances(q, scene)
    return GraspSet(q=q, reach=reach.reshape(k, a), fits=fits, fixed=fixed.any(-1),
                    clear=clear.min(-2))


def graspable(grasps: GraspSet, scene: Scene, active, cfg: GraspConfig | None = None):
    """Which objects the arm can grasp now, with the objects ``active`` (K,) present.

    A candidate is feasible when it fits, is reached, and the arm at its pre-grasp and grasp is
    free of the shelf, of itself and of every other present object (the grasped object itself
    is left out: the fingers wrap it), and -- with cfg.way_out -- the object has a way out.
    Returns (can (K,) bool, q (K, 2, 7): the first feasible candidate's pre-grasp and grasp
    joint angles, zeros where none).
    """
    cfg = GraspConfig() if cfg is None else cfg
    k = grasps.reach.shape[0]
    slots = jnp.arange(k)
    others = active[None, :] & (slots[:, None] != slots[None, :])  # (K, K)
    hit = jnp.any((grasps.clear < 0) & others[:, None, :], -1)     # (K, A)
    ok = grasps.fits & grasps.reach & ~grasps.fixed & ~hit
    if cfg.way_out:
        ok = ok & way_out(scene, active, cfg)[:, _TOP.astype(np.int32)]
    first = jnp.argmax(ok, axis=1)
    can = ok.any(1) & active
    q = jnp.where(can[:, None, None], grasps.q[slots, first], 0.0)
    return can, q
