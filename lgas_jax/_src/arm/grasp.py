"""Grasp feasibility: which objects the arm can take out of the shelf now.

An object can be removed when one of its grasps is feasible. Each object has a FRONT grasp
(the hand comes in horizontally from the shelf opening, +x) and a TOP grasp (straight down),
each with the fingers closing either way round (roll 0 or pi), so A = 4 candidates. For a
candidate with approach a and finger closing axis c (tool z = a, tool y = c, the Panda hand's
finger axis):

* width: the object's extent along c fits the open hand (``GraspConfig.max_opening``);
* pose: the fingertip centre (TCP) goes ``min(depth along a, finger_depth)`` past the object's
  near face (front) or below its top (top), a front grasp no lower than ``finger_clearance``
  above the shelf floor; the pre-grasp stands ``retreat`` back along -a;
* reach: ``arm_pose_ik`` finds joint angles for both poses within the joint limits;
* collision: the arm at both configurations is free of the shelf and of the OTHER objects
  present now (``arm_in_collision``; the grasped object itself is left out: the fingers wrap it);
* way out: pulled out toward the opening -- front: lifted ``lift``; top: lifted until its top
  is ``hand_height`` below the shelf ceiling -- the object's box meets no other present object's
  box (axis-aligned boxes: conservative for yawed objects).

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
from flax import struct

from lgas_jax._src.scene.catalog import BOX, CAPSULE, CYLINDER
from lgas_jax._src.scene.scene import Scene, quat_to_mat

APPROACHES = ("front", "front_flipped", "top", "top_flipped")  # candidate a of (K, A) arrays
_TOP = jnp.array([False, False, True, True])
_FLIP = jnp.array([1.0, -1.0, 1.0, -1.0])


@struct.dataclass
class GraspConfig:
    """Static sizes of the grasp test (m).

    max_opening: the hand's finger stroke (Panda: 0.08); finger_depth: how far the fingertip
    centre may go past the near face or below the top; finger_clearance: least height of a front
    grasp's fingertip centre above the shelf floor; retreat: pre-grasp stand-off along the
    approach; lift: how high a front-grasped object is raised to slide out; hand_height: room
    the hand needs above a top-grasped object (fingertip centre to the top of the hand + margin).
    """

    max_opening: float = struct.field(pytree_node=False, default=0.08)
    finger_depth: float = struct.field(pytree_node=False, default=0.03)
    finger_clearance: float = struct.field(pytree_node=False, default=0.015)
    retreat: float = struct.field(pytree_node=False, default=0.08)
    lift: float = struct.field(pytree_node=False, default=0.01)
    hand_height: float = struct.field(pytree_node=False, default=0.16)

    def __post_init__(self):
        for name in ("max_opening", "finger_depth", "finger_clearance", "retreat", "lift",
                     "hand_height"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"GraspConfig.{name} must be a positive length (m), got {v!r}")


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
    tcp_f = tcp_f.at[:, 2].set(jnp.maximum(p[:, 2], scene.shelf_lo[2] + cfg.finger_clearance))
    tcp_t = jnp.concatenate([p[:, :2], (top_z - jnp.minimum(hz, cfg.finger_depth))[:, None]], 1)
    fits_f = ((2 * half_extent(types, scene.obj_size, rot, c_front) <= cfg.max_opening)
              & (tcp_f[:, 2] <= top_z - 0.005))
    fits_t = 2 * jnp.minimum(w1, w2) <= cfg.max_opening

    a = jnp.where(_TOP[None, :, None], -ez, a_front[:, None, :])          # (K, A, 3)
    c = jnp.where(_TOP[None, :, None], c_top[:, None], c_front[:, None]) * _FLIP[None, :, None]
    tcp = jnp.where(_TOP[None, :, None], tcp_t[:, None], tcp_f[:, None])
    rotm = jnp.stack([jnp.cross(c, a), c, a], -1)                        # columns x, y, z
    def pose(pos):
        top = jnp.concatenate([rotm, pos[..., None]], -1)
        bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0]), pos.shape[:-1] + (1, 4))
        return jnp.concatenate([top, bottom], -2)
    fits = jnp.where(_TOP[None], fits_t[:, None], fits_f[:, None])
    return pose(tcp), pose(tcp - cfg.retreat * a), fits


def way_out(scene: Scene, active, cfg: GraspConfig | None = None):
    """(K, 2) bool: object k can slide out to the opening after a front / top grasp without its
    axis-aligned box meeting that of another object present (``active`` (K,)); see module doc."""
    cfg = GraspConfig() if cfg is None else cfg
    types = jnp.asarray(scene.slot_types)
    rot = quat_to_mat(scene.obj_quat)
    p = scene.obj_pos
    eye = jnp.eye(3)
    h = jnp.stack([half_extent(types, scene.obj_size, rot, eye[i]) for i in range(3)], -1)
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
