"""A robot's RGB-D frame at the session's edge: intrinsics, and the checks every frame passes.

Conventions (docs/DESIGN.md, "Conventions"): world frame metres, +z up; camera frame OpenCV (x right, y down,
z forward); a pose is the 4x4 camera-to-world transform [R p; 0 0 0 1], R's columns the camera
axes in the world frame, p the optical centre. Depth is z-depth along the optical axis, uint16
millimetres or float metres, 0 = invalid (no return). Instance masks are either an (H, W)
integer label image (object id >= 0, negative = no object) or a mapping {id: (H, W) bool}.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from flax import struct

from lgas_jax._src.geometry.camera import CameraConfig
from lgas_jax._src.runtime.checks import check_int, check_number

MAX_DEPTH_M = 50.0  # a float depth beyond it is taken for millimetres passed as metres
ORTHO_TOL = 1e-4  # |R^T R - I| allowed: float32 poses from a robot's kinematics are ~1e-7
MAX_OBJECT_ID = 2**31 - 1


class SessionError(ValueError):
    """A sensing-session call that cannot be carried out; the session is left unchanged."""


class FrameError(SessionError):
    """A frame (depth, instance masks, pose or colour image) that the session refuses."""


@struct.dataclass
class Intrinsics:
    """Static pinhole intrinsics of the robot's depth camera: fx, fy, cx, cy in pixels (cx, cy:
    the principal point, pixel centres at integers), width, height in pixels. Hashable, so it
    is a jit static argument like CameraConfig, and has the same attribute names."""

    fx: float = struct.field(pytree_node=False, default=0.0)
    fy: float = struct.field(pytree_node=False, default=0.0)
    cx: float = struct.field(pytree_node=False, default=0.0)
    cy: float = struct.field(pytree_node=False, default=0.0)
    width: int = struct.field(pytree_node=False, default=0)
    height: int = struct.field(pytree_node=False, default=0)

    def __post_init__(self):
        for name in ("width", "height"):
            check_int("Intrinsics", name, getattr(self, name), 2, 8192, unit="pixels",
                      error=FrameError)
        for name in ("fx", "fy", "cx", "cy"):
            check_number("Intrinsics", name, getattr(self, name), error=FrameError)
        if self.fx <= 0 or self.fy <= 0:
            raise FrameError(f"Intrinsics: focal lengths must be positive, got fx={self.fx}, "
                             f"fy={self.fy}")
        if not (0 <= self.cx <= self.width - 1 and 0 <= self.cy <= self.height - 1):
            raise FrameError(f"Intrinsics: the principal point ({self.cx}, {self.cy}) lies "
                             f"outside the {self.width}x{self.height} image; are width and "
                             "height swapped, or the intrinsics from another resolution?")

    @staticmethod
    def of(value) -> "Intrinsics":
        """From an Intrinsics, a CameraConfig, a dict with fx, fy, cx, cy, width, height, or
        the 6 numbers (fx, fy, cx, cy, width, height)."""
        if isinstance(value, Intrinsics):
            return value
        if isinstance(value, CameraConfig):
            return Intrinsics(*value.intrinsics, value.width, value.height)
        if isinstance(value, dict):
            missing = {"fx", "fy", "cx", "cy", "width", "height"} - set(value)
            if missing:
                raise FrameError(f"intrinsics need {sorted(missing)} too")
            value = [value[k] for k in ("fx", "fy", "cx", "cy", "width", "height")]
        try:
            fx, fy, cx, cy, w, h = (np.asarray(value, np.float64).reshape(-1).tolist())
        except (TypeError, ValueError):
            raise FrameError("intrinsics must be an Intrinsics, a CameraConfig, a dict or the 6 "
                             "numbers (fx, fy, cx, cy, width, height)") from None
        if not (float(w).is_integer() and float(h).is_integer()):
            raise FrameError(f"intrinsics width and height must be whole pixels, got {w}, {h}")
        return Intrinsics(float(fx), float(fy), float(cx), float(cy), int(w), int(h))

    def as_array(self) -> np.ndarray:
        return np.asarray([self.fx, self.fy, self.cx, self.cy, self.width, self.height],
                          np.float64)


class Frame(NamedTuple):
    """A checked frame: depth (H, W) float32 m; ids (n,) int64 object ids in the frame, sorted;
    labels (H, W) int32 index into ``ids`` (-1 = no object); pose (4, 4) float32; rgb (H, W, 3)
    uint8 or None."""

    depth: np.ndarray
    ids: np.ndarray
    labels: np.ndarray
    pose: np.ndarray
    rgb: np.ndarray | None


def depth_metres(depth, hw) -> np.ndarray:
    """(H, W) uint16 mm or float m -> float32 metres (0 = invalid); FrameError otherwise."""
    d = np.asarray(depth)
    if d.shape != hw:
        raise FrameError(f"depth has shape {d.shape}, but the intrinsics say {hw[1]}x{hw[0]} "
                         f"(width x height), i.e. shape {hw}; resize the image or pass the "
                         "intrinsics of this resolution")
    if d.dtype == np.uint16:
        # times 0.001, not divided by 1000: the same float32 as the simulator's mm quantisation
        return d.astype(np.float32) * np.float32(0.001)
    if d.dtype not in (np.float32, np.float64):
        raise FrameError(f"depth must be uint16 millimetres or float32/float64 metres, got "
                         f"{d.dtype}")
    if not np.all(np.isfinite(d)):
        raise FrameError(f"depth holds {int((~np.isfinite(d)).sum())} NaN/inf pixels; mark "
                         "invalid pixels 0 (e.g. np.nan_to_num(depth, nan=0.0, posinf=0.0))")
    if np.any(d < 0):
        raise FrameError("depth holds negative values; invalid pixels must be 0")
    if d.size and float(d.max()) > MAX_DEPTH_M:
        raise FrameError(f"float depth reaches {float(d.max()):.1f} m; float depth must be in "
                         "metres (pass millimetres as uint16)")
    return d.astype(np.float32)


def check_pose(pose) -> np.ndarray:
    """(4, 4) camera-to-world pose -> float32 copy; FrameError unless finite, rigid, proper."""
    try:
        p = np.asarray(pose, np.float64)
    except (TypeError, ValueError):
        raise FrameError("camera_pose must be a (4, 4) array of numbers") from None
    if p.shape != (4, 4):
        raise FrameError(f"camera_pose must be a (4, 4) camera-to-world matrix, got shape "
                         f"{p.shape}")
    if not np.all(np.isfinite(p)):
        raise FrameError("camera_pose holds NaN or inf")
    if np.abs(p[3] - (0, 0, 0, 1)).max() > 1e-6:
        raise FrameError(f"camera_pose's last row must be [0, 0, 0, 1], got {p[3].tolist()}")
    r = p[:3, :3]
    err = float(np.abs(r.T @ r - np.eye(3)).max())
    if err > ORTHO_TOL:
        raise FrameError(f"camera_pose's rotation is not orthonormal (|R^T R - I| = {err:.2e} > "
                         f"{ORTHO_TOL:g}); re-orthonormalise it (e.g. from a quaternion)")
    if np.linalg.det(r) < 0:
        raise FrameError("camera_pose's rotation has determinant -1 (a reflection): check the "
                         "handedness of the camera axes (OpenCV: x right, y down, z forward)")
    return np.asarray(pose, np.float32).copy()


def _int_id(k) -> int:
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k <= MAX_OBJECT_ID:
        raise FrameError(f"object ids must be integers in [0, 2^31), got {k!r}")
    return int(k)


def check_masks(masks, hw) -> tuple[np.ndarray, np.ndarray]:
    """Instance masks -> (ids (n,) int64 sorted, labels (H, W) int32 index into ids, -1 none)."""
    if isinstance(masks, dict):
        ids = sorted(_int_id(k) for k in masks)
        labels = np.full(hw, -1, np.int32)
        for i, k in enumerate(ids):
            m = np.asarray(masks[k])
            if m.shape != hw:
                raise FrameError(f"the mask of object {k} has shape {m.shape}, the depth {hw}")
            if m.dtype != bool:
                if not (np.issubdtype(m.dtype, np.integer) and np.isin(m, (0, 1)).all()):
                    raise FrameError(f"the mask of object {k} must be boolean (or 0/1), got "
                                     f"{m.dtype}")
                m = m.astype(bool)
            clash = m & (labels >= 0)
            if clash.any():
                other = ids[int(labels[clash][0])]
                raise FrameError(f"the masks of objects {other} and {k} overlap in "
                                 f"{int(clash.sum())} pixels; a pixel shows one object: "
                                 "resolve overlaps (e.g. keep the nearer or higher-scoring one)")
            labels[m] = i
        return np.asarray(ids, np.int64), labels
    m = np.asarray(masks)
    if m.ndim == 3:
        raise FrameError(f"instance masks of shape {m.shape}: pass a dict {{object_id: (H, W) "
                         "bool mask}} (ids matter) or an (H, W) integer label image")
    if m.shape != hw:
        raise FrameError(f"the instance label image has shape {m.shape}, the depth {hw}")
    if not np.issubdtype(m.dtype, np.integer):
        raise FrameError(f"an instance label image must be integer (id >= 0, negative = no "
                         f"object), got {m.dtype}; boolean masks go in a dict {{id: mask}}")
    if m.size and int(m.max()) > MAX_OBJECT_ID:
        raise FrameError(f"object ids must be below 2^31, the label image holds {int(m.max())}")
    ids, inverse = np.unique(np.where(m >= 0, m, -1), return_inverse=True)
    labels = inverse.reshape(hw).astype(np.int32)
    if ids.size and ids[0] < 0:  # index 0 is the "no object" value
        ids, labels = ids[1:], labels - 1
    return ids.astype(np.int64), labels


def check_frame(depth, masks, pose, intr: Intrinsics, rgb=None) -> Frame:
    """All checks of one frame (module doc); FrameError says what is wrong."""
    hw = (intr.height, intr.width)
    d = depth_metres(depth, hw)
    ids, labels = check_masks(masks, hw)
    p = check_pose(pose)
    if rgb is not None:
        rgb = np.asarray(rgb)
        if rgb.shape != hw + (3,) or rgb.dtype != np.uint8:
            raise FrameError(f"rgb must be a {hw + (3,)} uint8 image registered to the depth, got "
                             f"{rgb.shape} {rgb.dtype}")
        rgb = rgb.copy()
    return Frame(d, ids, labels, p, rgb)
