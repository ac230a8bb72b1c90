"""Grasp feasibility: which objects the arm can take out of the shelf now, with its gripper.

Each object has A = 8 grasp candidates (``APPROACHES``), each an approach direction a (tool
z) and a finger closing axis c (tool y, the hand's finger axis), in pairs that differ by the
hand's roll (the camera housing on one side or the other):

* front: horizontally into the shelf along the face normal nearest +x (boxes and lying
  objects; +x for upright round ones);
* front_down: the same pitched ``down_deg`` below the horizontal (the palm clears the floor);
* top: straight down, closing across the narrower horizontal axis;
* side: horizontally along the other face normal (boxes and lying objects: the fingers close
  across the front face's width instead) or, for upright round objects, turned ``side_deg``
  to the left / right of +x -- past a neighbour that stands right in front.

The gripper (``scene.gripper.Gripper``) says which approaches exist (``Gripper.approaches``)
and what holds:

* parallel: the object's extent along c fits the stroke; the fingers open to that width plus
  ``FINGER_MARGIN`` each side (capped at the stroke), and the collision test sees them there;
  the TCP goes ``min(depth along a, finger_depth)`` past the near face (front, side) or below
  the top,
  a horizontal grasp as near the shelf's mid-height as the object allows;
* suction (front and top only): the cup meets the face's centre, which must be flat and at
  least the cup's diameter, or curved with a sag under the rim of at most ``max_sag``.

Then, for every candidate:

* reach: ``tcp_ik_from`` finds joint angles for the pre-grasp (``retreat`` back along -a), the
  grasp (solved from the pre-grasp's solution, so the approach is a short joint move) and the
  pull-out (the grasp moved ``pull`` straight back toward the opening and ``lift`` up: a held
  object first slides out of its neighbours' way, then leaves along -a), within the joint
  limits;
* collision: the arm at the three configurations is free of the shelf, of itself and of the
  OTHER objects present now (the grasped object is left out: the fingers or the cup hold it),
  by a lower bound of ``arm.collision``'s distances (``_clearances``), so a grasp called free is
  free. Every IK restart that meets the poses is kept and tested, not only the most accurate:
  the same TCP poses are reached with the elbow and wrist in other places, and in a dense row
  the most accurate solution's forearm or the hand turned one way round often meets a
  neighbour or a board where another solution is free (on the seeded scenes this takes a
  suction cup from 71 to 85 of 217 objects graspable with every neighbour present);
* way out (``GraspConfig.way_out``, off by default): pulled out toward the opening -- front:
  lifted ``lift``; top: lifted until its top is ``hand_height`` below the shelf ceiling -- the
  object's box meets no other present object's box (axis-aligned boxes: conservative for
  yawed objects).

Reach (IK) does not depend on which objects are present, so ``grasp_candidates`` solves it
once per scene; ``graspable`` then tests collision (and way out) for the objects present, and
``refusal_reasons`` says why an object has no feasible candidate (``REFUSAL_REASONS``: width
or no face, reach, collision). Pure JAX, one scene; vmap at the edge.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from lgas_jax._src.arm import kinematics as kin
from lgas_jax._src.arm.kinematics import tcp_forward  # noqa: F401  (placement, tests)
from lgas_jax._src.runtime.checks import check_int, check_number, check_type
from lgas_jax._src.scene.catalog import BOX, CAPSULE, CYLINDER
from lgas_jax._src.scene.gripper import FINGER_MARGIN, REFUSAL_REASONS, Gripper
from lgas_jax._src.scene.scene import Scene, quat_to_mat

# candidate a of (K, A) arrays, in pairs: the second of each pair turned by pi about the tool z
# (round objects' side pair: turned left, then right, of +x)
APPROACHES = ("front", "front_flipped", "front_down", "front_down_flipped", "top", "top_flipped",
              "side", "side_flipped")
APPROACH_KIND = ("front", "front", "front_down", "front_down", "top", "top", "side", "side")
_TOP = np.array([k == "top" for k in APPROACH_KIND])
_DOWN = np.array([k == "front_down" for k in APPROACH_KIND])
_SIDE = np.array([k == "side" for k in APPROACH_KIND])
_FLIP = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
POSES = ("pre", "grasp", "pull")  # the configurations of a grasp, in GraspSet.q's axis 2


@struct.dataclass
class GraspConfig:
    """Static sizes of the grasp test (m); the gripper (stroke, TCP, fingers) is
    ``ArmConfig.gripper``.

    finger_depth: how far the fingertip centre may go past the near face or below the top;
    finger_clearance: least height of a horizontal grasp's fingertip centre above the shelf
    floor; retreat: pre-grasp stand-off along the approach; lift: how high a held object is
    raised for the pull-out (and, with way_out, to slide out); pull: how far the pull-out slides
    a horizontally held object straight back toward the opening before it leaves along the
    approach; hand_height: room the hand needs above a top-grasped object (fingertip centre to
    the top of the hand + margin); down_deg: pitch of the front_down approach below the
    horizontal; side_deg: turn of an upright round object's side approaches from +x; way_out:
    also require a free way out (module doc); restarts, iterations: of the grasp IK.
    """

    finger_depth: float = struct.field(pytree_node=False, default=0.03)
    finger_clearance: float = struct.field(pytree_node=False, default=0.025)
    retreat: float = struct.field(pytree_node=False, default=0.08)
    lift: float = struct.field(pytree_node=False, default=0.01)
    pull: float = struct.field(pytree_node=False, default=0.03)
    hand_height: float = struct.field(pytree_node=False, default=0.16)
    down_deg: float = struct.field(pytree_node=False, default=40.0)
    side_deg: float = struct.field(pytree_node=False, default=35.0)
    way_out: bool = struct.field(pytree_node=False, default=False)
    restarts: int = struct.field(pytree_node=False, default=6)
    iterations: int = struct.field(pytree_node=False, default=60)

    def __post_init__(self):
        own = "GraspConfig"
        for name in ("finger_depth", "finger_clearance", "retreat", "lift", "hand_height"):
            check_number(own, name, getattr(self, name), 0, lo_open=True, unit="m")
        check_number(own, "pull", self.pull, 0, 0.2, unit="m")
        for name in ("restarts", "iterations"):
            check_int(own, name, getattr(self, name), 1, 1000)
        for name in ("down_deg", "side_deg"):
            check_number(own, name, getattr(self, name), 0, 90, lo_open=True, hi_open=True,
                         unit="degrees")
        check_type(own, "way_out", self.way_out, bool)

    def to_dict(self) -> dict:
        return {f: getattr(self, f) for f in ("finger_depth", "finger_clearance", "retreat",
                                              "lift", "pull", "hand_height", "down_deg",
                                              "side_deg", "way_out", "restarts",
                                              "iterations")}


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


def _sag_ok(radius, g: Gripper):
    """A face of this radius (curved in one or both directions) seals under the cup."""
    half = g.cup_diameter / 2
    sag = radius - jnp.sqrt(jnp.maximum(radius ** 2 - half ** 2, 0.0))
    return (radius >= half) & (sag <= g.max_sag)


def _suction_faces(types, size, lying, front_along_e1, g: Gripper):
    """(front ok (K,), top ok (K,)): whether the face the cup meets from the front (along the
    object's e1 face normal when ``front_along_e1``, else e2 or +x) and from the top is one it
    seals on (module doc). Lying turns an object 90 degrees about its local x, so its local z
    (a round object's axis) lies along e2."""
    d = g.cup_diameter
    t = jnp.asarray(types)
    r, hl, hz = size[:, 0], size[:, 1], size[:, 2]
    is_box, is_cyl, is_cap = t == BOX, t == CYLINDER, t == CAPSULE
    # boxes: flat faces; height and the other horizontal extent of the face met
    box_h = jnp.where(lying, 2 * hl, 2 * hz)
    box_e1, box_e2 = 2 * r, jnp.where(lying, 2 * hz, 2 * hl)   # extents along e1, e2
    box_front = jnp.minimum(box_h, jnp.where(front_along_e1, box_e2, box_e1)) >= d
    box_top = jnp.minimum(box_e1, box_e2) >= d
    curved = _sag_ok(r, g)
    # upright round: curved side of length 2 hl (a capsule's straight part), top flat (cylinder)
    # or round (capsule); lying: the side is the top, the front is the side (along e1) or the
    # end (along e2: a cylinder's flat disc, a capsule's round cap)
    side_long = 2 * hl >= d
    cyl_front = jnp.where(lying, jnp.where(front_along_e1, curved & side_long, 2 * r >= d),
                          curved & side_long)
    cyl_top = jnp.where(lying, curved & side_long, 2 * r >= d)
    cap_front = jnp.where(lying & ~front_along_e1, curved, curved & side_long)
    cap_top = jnp.where(lying, curved & side_long, curved)
    front = jnp.where(is_box, box_front, jnp.where(is_cyl, cyl_front,
                                                   jnp.where(is_cap, cap_front, curved)))
    top = jnp.where(is_box, box_top, jnp.where(is_cyl, cyl_top,
                                               jnp.where(is_cap, cap_top, curved)))
    return front, top


def grasp_poses(scene: Scene, cfg: GraspConfig | None = None, gripper: Gripper | None = None):
    """TCP poses of every object's grasp candidates (APPROACHES) for ONE scene and gripper.

    Returns (poses (K, A, 3, 4, 4): world poses of the pre-grasp, grasp and pull-out (POSES),
    tool z = approach, tool y = finger axis; fits (K, A) bool: the gripper has this approach
    and holds the object this way (module doc); opening (K, A): the fingers' opening (m; 0
    for suction)).
    """
    cfg = GraspConfig() if cfg is None else cfg
    g = kin.resolve(gripper)
    types = jnp.asarray(scene.slot_types)
    rot = quat_to_mat(scene.obj_quat)
    p = scene.obj_pos
    k = len(p)
    size = scene.obj_size
    ez = jnp.array([0.0, 0.0, 1.0])
    ex = jnp.array([1.0, 0.0, 0.0])
    hz = half_extent(types, size, rot, ez)
    top_z = p[:, 2] + hz
    # the object's local x stays horizontal upright and lying (the tilt is about it)
    e1 = _unit(rot[:, :, 0] * jnp.array([1.0, 1.0, 0.0]))
    e2 = jnp.cross(ez, e1)
    faces = jnp.stack([e1, -e1, e2, -e2], 1)  # (K, 4, 3) horizontal face normals
    best = jnp.argmax(faces[..., 0], 1)
    face = faces[jnp.arange(k), best]
    along_e1 = best < 2
    # the side approach: the other pair's normal nearest +x
    other = jnp.where(along_e1[:, None, None], faces[:, 2:], faces[:, :2])
    side_face = other[jnp.arange(k), jnp.argmax(other[..., 0], 1)]
    use_face = (types == BOX) | scene.obj_lying
    a_front = jnp.where(use_face[:, None], face, ex)
    t = math.radians(cfg.side_deg)
    yawed = jnp.array([[math.cos(t), math.sin(t), 0.0], [math.cos(t), -math.sin(t), 0.0]])
    a_side = jnp.where(use_face[:, None, None], side_face[:, None], yawed[None])  # (K, 2, 3)
    w1 = half_extent(types, size, rot, e1)
    w2 = half_extent(types, size, rot, e2)
    c_top = jnp.where((w1 <= w2)[:, None], e1, e2)
    mid = 0.5 * (scene.shelf_lo[2] + scene.shelf_hi[2])
    floor = scene.shelf_lo[2]

    def horizontal_tcp(a):
        """TCP of a horizontal approach a (K, 3): past the near face, at the grasp height (as
        near the shelf's mid-height as the object allows: the forearm and hand, 10-12 cm
        thick, then clear the floor and the ceiling best)."""
        ha = half_extent(types, size, rot, a)
        if g.parallel:
            tcp = p + a * (jnp.minimum(ha, cfg.finger_depth) - ha)[:, None]
            z_lo = jnp.maximum(p[:, 2] - hz, floor + cfg.finger_clearance)
            z_hi = top_z - jnp.minimum(hz, cfg.finger_depth)
        else:  # the cup on the face's vertical centre line, its rim inside the face
            tcp = p - a * ha[:, None]
            z_lo = floor + g.cup_diameter / 2 + 0.005
            z_hi = top_z - g.cup_diameter / 2
        z = jnp.clip(mid, z_lo, jnp.maximum(z_lo, z_hi))
        return tcp.at[:, 2].set(z), z <= top_z - 0.005

    tcp_f, low_f = horizontal_tcp(a_front)
    tcp_s0, low_s0 = horizontal_tcp(a_side[:, 0])
    tcp_s1, low_s1 = horizontal_tcp(a_side[:, 1])
    top_depth = jnp.minimum(hz, cfg.finger_depth) if g.parallel else 0.0
    tcp_t = jnp.concatenate([p[:, :2], (top_z - top_depth)[:, None]], 1)

    c_front = _unit(jnp.cross(ez, a_front))
    c_side = _unit(jnp.cross(ez, a_side))                                # (K, 2, 3)
    width = lambda c: 2 * half_extent(types, size, rot, c)  # noqa: E731
    w_front, w_top = width(c_front), 2 * jnp.minimum(w1, w2)
    w_side = jnp.stack([width(c_side[:, 0]), width(c_side[:, 1])], 1)  # (K, 2)
    if g.parallel:
        fits_f = (w_front <= g.stroke) & low_f
        fits_t = w_top <= g.stroke
        fits_s = (w_side <= g.stroke) & jnp.stack([low_s0, low_s1], 1)
    else:
        front_ok, top_ok = _suction_faces(types, size, scene.obj_lying,
                                          along_e1 | ~use_face, g)
        fits_f, fits_t, fits_s = front_ok, top_ok, jnp.zeros((k, 2), bool)

    pitch = math.radians(cfg.down_deg)
    a_down = math.cos(pitch) * a_front - math.sin(pitch) * ez
    side_round = ~use_face[:, None]
    # (K, A, 3): approach, finger axis, TCP; side pair: a box's one face with both rolls, a
    # round object's two turns with the same roll
    a = jnp.stack([a_front, a_front, a_down, a_down, -ez[None].repeat(k, 0),
                   -ez[None].repeat(k, 0), a_side[:, 0], a_side[:, 1]], 1)
    c = jnp.stack([c_front, c_front, c_front, c_front, c_top, c_top, c_side[:, 0],
                   c_side[:, 1]], 1)
    flip = jnp.broadcast_to(jnp.asarray(_FLIP), (k, len(APPROACHES)))
    flip = flip.at[:, 7].set(jnp.where(side_round[:, 0], 1.0, -1.0))
    c = c * flip[..., None]
    tcp = jnp.stack([tcp_f, tcp_f, tcp_f, tcp_f, tcp_t, tcp_t, tcp_s0,
                     jnp.where(side_round, tcp_s1, tcp_s0)], 1)
    fits = jnp.stack([fits_f, fits_f, fits_f, fits_f, fits_t, fits_t, fits_s[:, 0],
                      jnp.where(side_round[:, 0], fits_s[:, 1], fits_s[:, 0])], 1)
    have = np.array([kind in g.approaches for kind in APPROACH_KIND])
    fits = fits & jnp.asarray(have)[None]
    w = jnp.stack([w_front, w_front, w_front, w_front, w_top, w_top, w_side[:, 0],
                   jnp.where(side_round[:, 0], w_side[:, 1], w_side[:, 0])], 1)
    opening = (jnp.minimum(w + 2 * FINGER_MARGIN, g.stroke) if g.parallel
               else jnp.zeros_like(w))

    rotm = jnp.stack([jnp.cross(c, a), c, a], -1)                        # columns x, y, z

    def pose(pos):
        top = jnp.concatenate([rotm, pos[..., None]], -1)
        bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0]), pos.shape[:-1] + (1, 4))
        return jnp.concatenate([top, bottom], -2)

    # the pull-out: straight back toward the opening and up, along the approach's horizontal
    # part (a top grasp only lifts)
    a_h = a * jnp.array([1.0, 1.0, 0.0])
    a_h = jnp.where(jnp.linalg.norm(a_h, axis=-1, keepdims=True) > 1e-3, _unit(a_h), 0.0)
    pull = tcp - cfg.pull * a_h + cfg.lift * ez
    poses = jnp.stack([pose(tcp - cfg.retreat * a), pose(tcp), pose(pull)], 2)
    return poses, fits, opening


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


def _pose_error(q, target, g: Gripper):
    """(6,) error of the TCP at q (7,) to target (4, 4): position, then rotation (axis-angle
    of the small rotation taking the TCP frame onto the target's), and the (6, 7) Jacobian."""
    qs = [q[i] for i in range(7)]
    frames = kin.body_frames(qs, g)
    rot, pos = frames[-1]
    rot = jnp.array([[jnp.asarray(rot[i][j], jnp.float32) for j in range(3)] for i in range(3)])
    pos = jnp.stack([jnp.asarray(p, jnp.float32) for p in pos]) + g.tcp * rot[:, 2]
    e_p = target[:3, 3] - pos
    e_r = 0.5 * jnp.cross(rot, target[:3, :3], axis=0).sum(-1)
    cols = []
    for i in range(1, 8):  # joint i turns body i about its own z axis at its origin
        r_i, o_i = frames[i]
        z = jnp.stack([jnp.asarray(r_i[k][2], jnp.float32) for k in range(3)])
        o = jnp.stack([jnp.asarray(v, jnp.float32) for v in o_i])
        cols.append(jnp.concatenate([jnp.cross(z, pos - o), z]))
    return jnp.concatenate([e_p, e_r]), jnp.stack(cols, -1)


def tcp_ik_from(q0, target, iterations: int, damping: float = 1e-2,
                gripper: Gripper | None = None):
    """Damped least squares from q0 (7,) toward the TCP pose target (4, 4) of ``gripper``,
    joint limits by clipping. -> (q (7,), position error (m), rotation error (rad))."""
    g = kin.resolve(gripper)
    lo, hi = jnp.asarray(kin.Q_LOWER), jnp.asarray(kin.Q_UPPER)

    def step(q, _):
        e, jac = _pose_error(q, target, g)
        dq = jac.T @ jnp.linalg.solve(jac @ jac.T + damping ** 2 * jnp.eye(6), e)
        return jnp.clip(q + jnp.clip(dq, -0.5, 0.5), lo, hi), None

    q, _ = jax.lax.scan(step, q0, None, length=iterations)
    e, _ = _pose_error(q, target, g)
    rel = target[:3, :3].T @ tcp_forward(q, g)[:3, :3]
    ang = jnp.arccos(jnp.clip((jnp.trace(rel) - 1) / 2, -1.0, 1.0))
    return q, jnp.linalg.norm(e[:3]), ang


@struct.dataclass
class GraspSet:
    """Every object's grasp candidates, solved for reach (arrays of ONE scene).

    q (K, A, R, 3, 7): joint angles at the pre-grasp, the grasp and the pull-out (POSES) of
    candidate a (APPROACHES) from IK restart r, the restarts of a candidate most accurate
    first; reach (K, A, R): all three solved within POS_TOL / ANGLE_TOL and the joint limits;
    fits (K, A): ``grasp_poses``' test (the gripper has the approach and holds the object so);
    opening (K, A): the fingers' opening (m); fixed (K, A, R): the arm at one of the poses meets
    a shelf board or itself; clear (K, A, R, K): least clearance (m) of the arm at the poses to
    each object slot (< 0: contact), so that a collision test with any set of present objects
    is a mask and a min.
    """

    q: jax.Array
    reach: jax.Array
    fits: jax.Array
    opening: jax.Array
    fixed: jax.Array
    clear: jax.Array


POS_TOL = 0.002  # m
ANGLE_TOL = math.radians(2.0)


PROBES = 10  # points along each capsule's axis for the grasp collision test


def _clearances(q, scene: Scene, gripper: Gripper | None = None, opening=None):
    """Arm at q (..., 7) against the scene: (boards or self-collision (...,) bool, clearance
    to each object slot (..., K) in m), a lower bound from ``arm.collision``'s capsules and
    signed distances: the least signed distance at PROBES points along each capsule's axis,
    less half their spacing (a signed distance changes at most 1 m per m), less the radius.
    opening (...): the fingers' (None: closed)."""
    from lgas_jax._src.arm import collision as col

    a, b = col.capsule_segments([q[..., i] for i in range(7)], gripper, opening)  # (..., C, 3)
    t = jnp.linspace(0.0, 1.0, PROBES)
    pts = a[..., None, :] + t[:, None] * (b - a)[..., None, :]            # (..., C, P, 3)
    centre, rot, size, kinds, _ = col._shapes(scene)
    d = col._sdf(kinds, pts, centre, rot, size).min(-2)                   # (..., C, N)
    half = jnp.linalg.norm(b - a, axis=-1) / (2 * (PROBES - 1))
    per = d - (half + col.radii(gripper))[..., None]
    n = col.N_STRUCTURE
    boards = jnp.any(per[..., :n] < 0, axis=(-2, -1)) | col.self_collision(a, b, gripper)
    return boards, per[..., n:].min(-2)


def grasp_candidates(key, scene: Scene, cfg: GraspConfig | None = None,
                     gripper: Gripper | None = None) -> GraspSet:
    """Solve the IK of every object's grasp candidates (``grasp_poses``) for ONE scene and
    gripper (None: the default preset), and the arm's clearance there to the boards and to
    each object.

    ``cfg.restarts`` starts (view_ik's forward-looking postures, then uniform in the joint
    limits, shared by all candidates); each solves the pre-grasp, then the grasp and the
    pull-out from there; every start is kept (most accurate first) with its collision
    clearances, so that the choice at each decision can take any collision-free one.
    """
    from lgas_jax._src.arm.ik import seeds as ik_seeds

    cfg = GraspConfig() if cfg is None else cfg
    g = kin.resolve(gripper)
    poses, fits, opening = grasp_poses(scene, cfg, g)
    seeds = ik_seeds(key, 1, cfg.restarts)[0]  # view_ik's forward-looking postures, then random

    def solve(targets):
        def one(q0):
            qp, ep, ap = tcp_ik_from(q0, targets[0], cfg.iterations, gripper=g)
            qg, eg, ag = tcp_ik_from(qp, targets[1], cfg.iterations // 2, gripper=g)
            qo, eo, ao = tcp_ik_from(qg, targets[2], cfg.iterations // 4, gripper=g)
            ok = ((jnp.maximum(jnp.maximum(ep, eg), eo) < POS_TOL)
                  & (jnp.maximum(jnp.maximum(ap, ag), ao) < ANGLE_TOL))
            return jnp.stack([qp, qg, qo]), ok, ep + eg + eo + 0.1 * (ap + ag + ao)

        qs, ok, err = jax.vmap(one)(seeds)
        order = jnp.argsort(jnp.where(ok, err, jnp.inf + err))  # reached first, most accurate
        return qs[order], ok[order]

    k, a = fits.shape
    r = seeds.shape[0]
    q, reach = jax.vmap(solve)(poses.reshape(k * a, 3, 4, 4))
    q = q.reshape(k, a, r, 3, 7)
    fixed, clear = _clearances(q, scene, g, jnp.broadcast_to(opening[..., None, None],
                                                             (k, a, r, 3)))
    return GraspSet(q=q, reach=reach.reshape(k, a, r), fits=fits, opening=opening,
                    fixed=fixed.any(-1), clear=clear.min(-2))


def _hits(grasps: GraspSet, active):
    """(K, A, R) bool: the arm at a candidate's poses (restart r's solution) meets a board,
    itself or another object of those ``active`` (K,) present (the grasped one is left out)."""
    slots = jnp.arange(grasps.reach.shape[0])
    others = active[None, :] & (slots[:, None] != slots[None, :])  # (K, K)
    return jnp.any((grasps.clear < 0) & others[:, None, None, :], -1) | grasps.fixed


def _feasible(grasps: GraspSet, scene: Scene, active, cfg: GraspConfig):
    """(K, A, R) bool: candidates that fit, are reached by restart r's solution and are free
    with ``active`` present."""
    ok = grasps.fits[..., None] & grasps.reach & ~_hits(grasps, active)
    if cfg.way_out:
        ok = ok & way_out(scene, active, cfg)[:, _TOP.astype(np.int32)][..., None]
    return ok


def graspable(grasps: GraspSet, scene: Scene, active, cfg: GraspConfig | None = None):
    """Which objects the arm can grasp now, with the objects ``active`` (K,) present.

    A candidate is feasible when it fits, is reached, and the arm at its poses is free of the
    shelf, of itself and of every other present object (the grasped object itself is left
    out), and -- with cfg.way_out -- the object has a way out. Returns (can (K,) bool, q (K, 3,
    7): the first feasible candidate's pre-grasp, grasp and pull-out joint angles, zeros where
    none).
    """
    can, q, _ = grasp_choice(grasps, scene, active, cfg)
    return can, q


def grasp_choice(grasps: GraspSet, scene: Scene, active, cfg: GraspConfig | None = None):
    """``graspable`` with the chosen candidate's finger opening: -> (can (K,), q (K, 3, 7),
    opening (K,) m, 0 where none)."""
    cfg = GraspConfig() if cfg is None else cfg
    k, a, r = grasps.reach.shape
    ok = _feasible(grasps, scene, active, cfg).reshape(k, a * r)
    first = jnp.argmax(ok, axis=1)  # the first approach, then its most accurate free solution
    can = ok.any(1) & active
    ks = jnp.arange(k)
    q = jnp.where(can[:, None, None], grasps.q[ks, first // r, first % r], 0.0)
    return can, q, jnp.where(can, grasps.opening[ks, first // r], 0.0)


def refusal_reasons(grasps: GraspSet, scene: Scene, active, gripper: Gripper | None = None):
    """(K, len(REFUSAL_REASONS)) bool: why each object has no feasible grasp now -- the first
    stage at which every candidate fails: "width" (parallel) or "no_face" (suction) when none
    fits, else "reach" when none that fits is reached, else "collision" (the hand or the arm
    meets a board, itself or a present neighbour). All False for an object that can be
    grasped; "no_place" is the place search's (never set here)."""
    g = kin.resolve(gripper)
    k = grasps.reach.shape[0]
    hit = _hits(grasps, active)
    fits = grasps.fits.any(1)
    reach = grasps.fits[..., None] & grasps.reach
    reached = reach.any((1, 2))
    free = (reach & ~hit).any((1, 2))
    reason = {"width": ~fits & g.parallel, "no_face": ~fits & (not g.parallel),
              "reach": fits & ~reached, "collision": reached & ~free,
              "no_place": jnp.zeros(k, bool)}
    return jnp.stack([reason[r] for r in REFUSAL_REASONS], -1)
