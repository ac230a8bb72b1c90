"""View-blocking object selection (paper §III-E): blocking score (eq. 4) and its max-heap order.

For every voxelized surface point p of a visible object, the line from the camera c through p
meets the convex ROI box at p1 (near) and p2 (far). Eq. (4) adds ||p - p2|| to the point's object
when p2 lies beyond p, i.e. (p2 - p) . (c - p) < 0; points behind the ROI (p2 between c and p) and
lines that miss the box add nothing. Taken literally, a point in front of the ROI adds the whole
stretch from p to the far exit (gap to the ROI included), a point inside it the part behind it.
"""

from __future__ import annotations

import functools
import heapq

import jax
import jax.numpy as jnp
import numpy as np

from lgas_jax._src.geometry.camera import CameraConfig, look_at_rotation, pixel_directions
from lgas_jax._src.geometry.primitives import slab_intersect

_NO_OBJECT = np.iinfo(np.int32).max  # sort key of pixels that carry no object


def _concrete(*xs) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in xs)


@functools.partial(jax.jit, static_argnames=("num_objects",))
def _blocking_scores(points, point_object, camera_pos, lo, hi, num_objects: int):
    v = points - camera_pos                               # (P, 3), p at s = 1 on the line
    length = jnp.linalg.norm(v, axis=-1)
    _, s_far, hit = slab_intersect(camera_pos, v, lo, hi)
    valid = ((point_object >= 0) & (point_object < num_objects) & (length > 1e-9)
             & jnp.all(jnp.isfinite(points), -1))
    # (p2 - p) . (c - p) = -(s_far - 1) |v|^2 < 0  <=>  s_far > 1: the far exit is beyond p.
    beyond = hit & (s_far > 1.0) & valid
    contrib = jnp.where(beyond, (jnp.where(beyond, s_far, 1.0) - 1.0) * length, 0.0)
    ids = jnp.where(valid, point_object, 0)  # segment_sum would wrap negative ids
    return jax.ops.segment_sum(contrib, ids, num_segments=num_objects)


def blocking_scores(points, point_object, camera_pos, roi_box, num_objects: int):
    """Eq. (4): per-object view-blocking score h_o = sum_p ||p - p2|| 1[(p2 - p).(c - p) < 0].

    points: (P, 3) world frame; point_object: (P,) int object slot, < 0 = ignore (padding);
    camera_pos: (3,) world frame; roi_box: (lo (3,), hi (3,)) axis-aligned ROI, world frame;
    num_objects: static number of slots. Returns (num_objects,) float32 >= 0 (metres summed).
    Points at the camera or non-finite ones (only possible under tracing) add 0.
    """
    if not isinstance(num_objects, (int, np.integer)) or isinstance(num_objects, bool) \
            or num_objects < 0:
        raise ValueError(f"num_objects must be a non-negative int, got {num_objects!r}")
    try:
        lo, hi = roi_box
    except (TypeError, ValueError):
        raise ValueError("roi_box must be a pair (lo (3,), hi (3,))") from None
    if jnp.ndim(points) != 2 or jnp.shape(points)[1] != 3:
        raise ValueError(f"points must have shape (P, 3), got {jnp.shape(points)}")
    if jnp.shape(point_object) != jnp.shape(points)[:1]:
        raise ValueError(f"point_object must have shape ({jnp.shape(points)[0]},), got "
                         f"{jnp.shape(point_object)}")
    if not jnp.issubdtype(jnp.result_type(point_object), jnp.integer):
        raise ValueError(f"point_object must be integer, got {jnp.result_type(point_object)}")
    for name, a in (("camera_pos", camera_pos), ("roi_box lo", lo), ("roi_box hi", hi)):
        if jnp.shape(a) != (3,):
            raise ValueError(f"{name} must have shape (3,), got {jnp.shape(a)}")
    if _concrete(points, point_object, camera_pos, lo, hi):
        for name, a in (("points", points), ("camera_pos", camera_pos), ("roi_box", lo),
                        ("roi_box", hi)):
            if not np.all(np.isfinite(np.asarray(a))):
                raise ValueError(f"{name} must be finite")
        if np.any(np.asarray(lo) > np.asarray(hi)):
            raise ValueError(f"roi_box lo {np.asarray(lo)} exceeds hi {np.asarray(hi)}")
        if np.any(np.asarray(point_object) >= num_objects):
            raise ValueError(f"point_object holds ids >= num_objects ({num_objects})")
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    return _blocking_scores(f32(points), jnp.asarray(point_object, jnp.int32), f32(camera_pos),
                            f32(lo), f32(hi), int(num_objects))


@functools.partial(jax.jit, static_argnames=("cam",))
def _object_points(depth, seg, view, cam: CameraConfig, voxel, origin):
    return object_points_rt(depth, seg, look_at_rotation(view), view[:3], cam, voxel, origin)


@functools.partial(jax.jit, static_argnames=("cam",))
def object_points_rt(depth, seg, rotation, position, cam, voxel, origin):
    """``object_points`` (no input checks) for any camera pose: rotation (3, 3) camera-to-world
    (OpenCV axes as columns), position (3,) world; cam: static intrinsics, anything with
    width, height, fx, fy, cx, cy (a CameraConfig or robot.frames.Intrinsics)."""
    pc = pixel_directions(cam) * depth[..., None]           # (H, W, 3) camera frame, z = depth
    world = (pc @ rotation.T + position).reshape(-1, 3)
    obj = seg.reshape(-1)
    valid = (depth.reshape(-1) > 0) & jnp.isfinite(depth.reshape(-1)) & (obj >= 0)
    ijk = jnp.floor((jnp.where(valid[:, None], world, origin) - origin) / voxel)
    ijk = jnp.clip(ijk, -2.0**30, 2.0**30).astype(jnp.int32)  # no int overflow far away
    key = jnp.where(valid, obj, _NO_OBJECT)
    # Sorting (object, i, j, k) groups equal voxels; the first of each run is the kept point.
    s_obj, si, sj, sk = jax.lax.sort((key, ijk[:, 0], ijk[:, 1], ijk[:, 2]), num_keys=4)
    s_ijk = jnp.stack([si, sj, sk], -1)
    new = jnp.concatenate([jnp.ones((1,), bool),
                           (s_obj[1:] != s_obj[:-1]) | jnp.any(s_ijk[1:] != s_ijk[:-1], -1)])
    first = new & (s_obj != _NO_OBJECT)
    n = key.shape[0]
    slot = jnp.where(first, jnp.cumsum(first) - 1, n)       # compact to the front, rest dropped
    centres = origin + (s_ijk.astype(jnp.float32) + 0.5) * voxel
    points = jnp.zeros((n, 3), jnp.float32).at[slot].set(centres, mode="drop")
    point_object = jnp.full((n,), -1, jnp.int32).at[slot].set(s_obj, mode="drop")
    return points, point_object


def object_points(depth, seg, view, cam: CameraConfig, voxel: float, origin=None):
    """Voxelized per-object point cloud of one RGB-D frame (input of eq. 4).

    depth: (H, W) z-depth (m), 0 = no return; seg: (H, W) int, k >= 0 object slot (else ignored);
    view: (6,) camera position and look-at point; cam: CameraConfig; voxel: edge (m);
    origin: (3,) world corner the voxel lattice is aligned to (default the world origin; pass
    ``VoxelState.origin`` to share the belief grid's lattice).
    Returns points (H*W, 3) world-frame voxel centres, one per occupied voxel per object, packed
    to the front and sorted by (object, voxel); point_object (H*W,) int32, -1 on the padding.
    """
    if not isinstance(cam, CameraConfig):
        raise ValueError(f"cam must be a CameraConfig, got {type(cam).__name__}")
    hw = (cam.height, cam.width)
    if jnp.shape(depth) != hw or jnp.shape(seg) != hw:
        raise ValueError(f"depth and seg must have shape {hw} (cam.height, cam.width), got "
                         f"{jnp.shape(depth)} and {jnp.shape(seg)}")
    if not jnp.issubdtype(jnp.result_type(seg), jnp.integer):
        raise ValueError(f"seg must be integer, got {jnp.result_type(seg)}")
    if jnp.shape(view) != (6,):
        raise ValueError(f"view must have shape (6,), got {jnp.shape(view)}")
    origin = jnp.zeros(3, jnp.float32) if origin is None else origin
    if jnp.shape(origin) != (3,):
        raise ValueError(f"origin must have shape (3,), got {jnp.shape(origin)}")
    if _concrete(voxel) and not (np.isfinite(voxel) and 0 < float(voxel) < 10):
        raise ValueError(f"voxel must be a positive edge length in metres, got {voxel!r}")
    if _concrete(depth, view, origin):
        d = np.asarray(depth)
        if not np.all(np.isfinite(d)) or np.any(d < 0):
            raise ValueError("depth must be finite and >= 0 (0 = no return)")
        if not (np.all(np.isfinite(np.asarray(view))) and np.all(np.isfinite(np.asarray(origin)))):
            raise ValueError("view and origin must be finite")
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    return _object_points(f32(depth), jnp.asarray(seg, jnp.int32), f32(view), cam, f32(voxel),
                          f32(origin))


def blocking_order(scores, min_score: float = 0.0) -> np.ndarray:
    """Max-heap order of Alg. 2 (host side, ``heapq``): object ids with score > min_score,
    largest score first, ties broken by the lower slot id. NaN scores never enter the heap.

    scores: (num_objects,). Returns an int64 NumPy array (possibly empty).
    """
    s = np.asarray(scores, np.float64)
    if s.ndim != 1:
        raise ValueError(f"scores must have shape (num_objects,), got {s.shape}")
    if not np.isfinite(min_score):
        raise ValueError(f"min_score must be finite, got {min_score!r}")
    heap = [(-float(v), k) for k, v in enumerate(s) if v > min_score]  # NaN > x is False
    heapq.heapify(heap)  # (-score, id): the smallest tuple is the largest score, then lower id
    return np.asarray([heapq.heappop(heap)[1] for _ in range(len(heap))], np.int64)


@jax.jit
def blocking_order_padded(scores, min_score):
    """In-JAX twin of ``blocking_order`` (for jitted / vmapped loops): a stable sort by -score.

    scores: (n,); min_score: scalar. Returns (order (n,) int32 with -1 after the ``count``
    eligible ids, count () int32). Same order as ``blocking_order``.
    """
    scores = jnp.asarray(scores, jnp.float32)
    ok = scores > min_score
    idx = jnp.arange(scores.shape[0], dtype=jnp.int32)
    _, _, order = jax.lax.sort((jnp.where(ok, 0, 1), jnp.where(ok, -scores, 0.0), idx),
                               num_keys=2, is_stable=True)
    count = ok.sum().astype(jnp.int32)
    return jnp.where(idx < count, order, -1), count
