"""The robot arm: a Franka Emika Panda with an in-hand RGB-D camera, from published parameters.

Kinematics: Franka's modified (Craig) Denavit-Hartenberg table (Franka Control Interface docs,
"Robot and interface specifications"; the same frames as MuJoCo Menagerie's ``panda.xml``): the
transform from link i-1 to link i is RotX(alpha) TransX(a) RotZ(q_i) TransZ(d). Limits are
Franka's published joint position, speed and acceleration limits for the Panda (FE-3).

The tool on the flange -- hand, fingers, wrist camera, TCP -- is a ``scene.gripper.Gripper``
value: the functions here that need it take it (None: the default preset).

Collision geometry is one capsule table (``capsules(gripper)``: the links' ``ARM_CAPSULES``
in link frames, then the gripper's in the hand frame) read by the MJCF writer and by the JAX
collision test, so both see the same shapes.
"""

from __future__ import annotations

import math

import numpy as np
from flax import struct

from lgas_jax._src.geometry.camera import CameraConfig
from lgas_jax._src.runtime.checks import check_int, check_number
from lgas_jax._src.scene.gripper import Gripper, resolve

# (a, d, alpha) of joints 1..7 and of the flange, modified DH, metres / radians
DH = (
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -math.pi / 2),
    (0.0, 0.316, math.pi / 2),
    (0.0825, 0.0, math.pi / 2),
    (-0.0825, 0.384, -math.pi / 2),
    (0.0, 0.0, math.pi / 2),
    (0.088, 0.0, math.pi / 2),
)
FLANGE_D = 0.107  # flange frame: TransZ(0.107) from link 7
Q_LOWER = (-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973)
Q_UPPER = (2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973)
QD_MAX = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)  # rad/s
QDD_MAX = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)  # rad/s^2
NUM_JOINTS = 7
JOINT_NAMES = tuple(f"joint{i}" for i in range(1, 8))
# Franka's "ready" pose (hand pointing down in front of the robot)
Q_READY = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)

CAMERA_NAME = "wrist_cam"

# A necessary condition of reach, cheap enough for every sample of a viewpoint search: the
# point WRIST_AXIS_OFFSET behind the camera centre on its optical axis (roll-free, so a view
# fixes it) stays within WRIST_REACH of the shoulder (joint 2, SHOULDER above the base) for
# every configuration in the joint limits. The offset minimises that radius: its maximum over
# 400,000 uniform configurations is 0.862 m (tests/test_arm.py samples it again), plus 1.3 cm.
SHOULDER = (0.0, 0.0, 0.333)
WRIST_AXIS_OFFSET = 0.16
WRIST_REACH = 0.875

# Collision capsules: (body, p1, p2, radius) in the body's frame. Bodies: 0 = base (fixed),
# 1..7 = links, 8 = hand (the gripper's capsules, ``capsules``).
BODY_NAMES = ("link0", "link1", "link2", "link3", "link4", "link5", "link6", "link7", "hand")
HAND_BODY = 8
ARM_CAPSULES = (
    (0, (-0.05, 0.0, 0.07), (0.0, 0.0, 0.07), 0.075),
    (1, (0.0, 0.0, -0.19), (0.0, 0.0, -0.06), 0.065),
    (2, (0.0, 0.0, -0.06), (0.0, 0.0, 0.06), 0.065),
    (2, (0.0, -0.05, 0.0), (0.0, -0.20, 0.0), 0.06),
    (3, (0.0, 0.0, -0.12), (0.0, 0.0, 0.0), 0.06),
    (3, (0.0, 0.0, 0.0), (0.0825, 0.0, 0.0), 0.055),
    (4, (0.0, 0.0, -0.055), (0.0, 0.0, 0.055), 0.06),
    (4, (0.0, 0.0, 0.0), (-0.0825, 0.09, 0.0), 0.055),
    (5, (0.0, 0.0, -0.30), (0.0, 0.0, -0.17), 0.06),
    (5, (0.0, 0.07, -0.16), (0.0, 0.08, 0.0), 0.04),
    (6, (0.0, 0.0, -0.04), (0.0, 0.0, 0.02), 0.055),
    (7, (0.0, 0.0, -0.04), (0.0, 0.0, 0.08), 0.05),
)
# Self-collision is tested between capsules of bodies at least this many links apart (nearer
# pairs touch by construction at the joints, as Franka's own self-collision model filters them)
SELF_GAP = 3


@struct.dataclass
class IKConfig:
    """Static settings of the viewpoint IK (``arm.view_ik``).

    restarts: start postures per view (the forward-looking seeds first, then random ones);
    iterations: damped least-squares steps from each; tol_pos (m), tol_deg: how close the
    camera centre and optical axis must come; probe_spacing (m): distance between the points
    of the belief collision test along each capsule; refine: more starts per view, each the
    first round's most accurate solution with the hand turned on joint 7 and its joints shaken
    by refine_sigma (rad), solved for refine_iterations steps (refine 0: none); random_roll:
    the weight of the level-roll pull on the random starts (0: they keep their own roll).
    """

    restarts: int = struct.field(pytree_node=False, default=8)
    iterations: int = struct.field(pytree_node=False, default=30)
    tol_pos: float = struct.field(pytree_node=False, default=0.005)
    tol_deg: float = struct.field(pytree_node=False, default=1.0)
    probe_spacing: float = struct.field(pytree_node=False, default=0.03)
    refine: int = struct.field(pytree_node=False, default=4)
    refine_sigma: float = struct.field(pytree_node=False, default=0.6)
    refine_iterations: int = struct.field(pytree_node=False, default=8)
    random_roll: float = struct.field(pytree_node=False, default=0.0)

    def __post_init__(self):
        check_int("IKConfig", "restarts", self.restarts, 1, 1024)
        check_int("IKConfig", "iterations", self.iterations, 1, 10_000)
        check_int("IKConfig", "refine", self.refine, 0, 1024)
        check_int("IKConfig", "refine_iterations", self.refine_iterations, 1, 10_000)
        for name in ("tol_pos", "tol_deg", "probe_spacing", "refine_sigma"):
            check_number("IKConfig", name, getattr(self, name), 0.0, lo_open=True)


def capsules(gripper: Gripper | None = None, opening: float | None = None) -> tuple:
    """Every collision capsule, (body, p1, p2, radius) in the body's frame: the links', then
    the gripper's in the hand frame, its fingers at ``opening`` (None: closed)."""
    g = resolve(gripper)
    return ARM_CAPSULES + tuple((HAND_BODY, p1, p2, r) for p1, p2, r in g.capsules(opening))


def self_pairs(gripper: Gripper | None = None):
    """Index pairs (i, j), i < j, of ``capsules(gripper)`` that are tested against each
    other."""
    caps = capsules(gripper)
    return tuple((i, j) for i in range(len(caps)) for j in range(i + 1, len(caps))
                 if caps[j][0] - caps[i][0] >= SELF_GAP)


def _f(x) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.ravel(x))


def _quat_x(alpha: float):
    return (math.cos(alpha / 2), math.sin(alpha / 2), 0.0, 0.0)


def link_offset(i: int):
    """Body frame of link i+1 in link i's: (pos (3,), quat wxyz (4,)) of its joint-zero pose.

    Modified DH: RotX(alpha) TransX(a) RotZ(q) TransZ(d); RotZ and TransZ commute, and RotX
    leaves x fixed, so the body sits at (a, 0, 0) + RotX(alpha) (0, 0, d), turned RotX(alpha),
    and its joint turns about its own z axis at its origin.
    """
    a, d, alpha = DH[i]
    return ((a, -d * math.sin(alpha), d * math.cos(alpha)),
            (math.cos(alpha / 2), math.sin(alpha / 2), 0.0, 0.0))


def arm_body_xml(cam: CameraConfig | None = None, indent: str = "    ",
                 gripper: Gripper | None = None, opening: float | None = None) -> list[str]:
    """MJCF lines of the arm's body tree (to go inside <worldbody>), base at the origin, with
    ``gripper`` (None: the default) on the flange, its fingers at ``opening`` (None: closed)."""
    cam = CameraConfig() if cam is None else cam
    g = resolve(gripper)
    fovy = math.degrees(2 * math.atan((cam.height / 2) / cam.fy))
    geoms = {b: [] for b in range(len(BODY_NAMES))}
    for k, (b, p1, p2, r) in enumerate(capsules(g, opening)):
        geoms[b].append(f'<geom name="arm_c{k}" class="arm" type="capsule" '
                        f'fromto="{_f(p1)} {_f(p2)}" size="{r:.9g}"/>')
    lines = [f'{indent}<body name="{BODY_NAMES[0]}" pos="0 0 0">']
    lines += [f"{indent}  {g}" for g in geoms[0]]
    for i in range(NUM_JOINTS):
        pad = indent + "  " * (i + 1)
        pos, quat = link_offset(i)
        lines.append(f'{pad}<body name="{BODY_NAMES[i + 1]}" pos="{_f(pos)}" quat="{_f(quat)}" '
                     'gravcomp="1">')
        lines.append(f'{pad}  <joint name="{JOINT_NAMES[i]}" class="arm" '
                     f'range="{Q_LOWER[i]:.9g} {Q_UPPER[i]:.9g}"/>')
        lines += [f"{pad}  {g}" for g in geoms[i + 1]]
    pad = indent + "  " * (NUM_JOINTS + 1)
    c, s = math.cos(g.hand_yaw / 2), math.sin(g.hand_yaw / 2)
    rot = np.asarray(g.camera_rot)
    # MuJoCo cameras look along their -z with y up: x as OpenCV's, y the opposite of OpenCV's
    xyaxes = np.concatenate([rot[:, 0], -rot[:, 1]])
    lines += [f'{pad}<body name="{BODY_NAMES[8]}" pos="0 0 {FLANGE_D:.9g}" '
              f'quat="{_f((c, 0.0, 0.0, s))}" gravcomp="1">']
    lines += [f"{pad}  {g}" for g in geoms[8]]
    # the same frame as a site in the OpenCV convention (z forward), for IK libraries (mink)
    lines += [f'{pad}  <camera name="{CAMERA_NAME}" pos="{_f(g.camera_pos)}" '
              f'xyaxes="{_f(xyaxes)}" fovy="{fovy:.9g}"/>',
              f'{pad}  <site name="tcp" pos="0 0 {g.tcp:.9g}" size="0.004"/>',
              f'{pad}  <site name="{CAMERA_NAME}_opencv" pos="{_f(g.camera_pos)}" '
              f'xyaxes="{_f(np.concatenate([rot[:, 0], rot[:, 1]]))}" size="0.005"/>',
              f"{pad}</body>"]
    for i in range(NUM_JOINTS, -1, -1):
        lines.append(f"{indent + '  ' * i}</body>")
    return lines


# joint ranges are in radians; MuJoCo's compiler reads angles as degrees unless told
COMPILER_XML = '  <compiler angle="radian" autolimits="true"/>'


def arm_default_xml() -> list[str]:
    """The MJCF <default> class ``arm``: hinge joints about z, damped; capsules that collide
    with the scene (contype 2 / conaffinity 1 against the scene's 1 / 1) but not with each
    other -- self-collision is the <exclude>-filtered set below."""
    return ['    <default class="arm">',
            '      <joint type="hinge" axis="0 0 1" damping="10" armature="0.1"/>',
            '      <geom contype="2" conaffinity="1" density="500" rgba="0.92 0.92 0.95 1"'
            ' group="2"/>',
            '    </default>']


def arm_contact_xml(gripper: Gripper | None = None) -> list[str]:
    """MJCF <contact> lines: the self-collision pairs of ``self_pairs`` (arm geoms do not
    collide with each other through contype/conaffinity, so each tested pair is explicit)."""
    lines = ['  <contact>']
    lines += [f'    <pair geom1="arm_c{i}" geom2="arm_c{j}"/>' for i, j in self_pairs(gripper)]
    lines.append('  </contact>')
    return lines


def arm_mjcf(cam: CameraConfig | None = None, gripper: Gripper | None = None) -> str:
    """MJCF text of the arm alone (no scene), base at the world origin."""
    return "\n".join(['<mujoco model="lgas_panda">', COMPILER_XML,
                      '  <asset><material name="default_mat" rgba="1 1 1 1"/></asset>',
                      '  <default>', *arm_default_xml(), '  </default>',
                      '  <worldbody>', *arm_body_xml(cam, gripper=gripper), '  </worldbody>',
                      *arm_contact_xml(gripper), '</mujoco>'])
