"""Voxel belief of the shelf interior, voxel-centric integration and ROI coverage (eq. 1).

Labels (docs/DESIGN.md, "Voxel belief"): -1 outside this shelf's interior, 0 unknown, 1 observed free,
2 observed occupied. The grid is anchored at the interior's front-bottom-centre, sized for the
largest shelf; smaller shelves mark the rest -1. Axis order (x depth, y width, z height).
"""

from __future__ import annotations

import functools
import math
import os

import jax
import jax.numpy as jnp
from flax import struct

from lgas_jax._src.geometry.camera import CameraConfig, look_at_rotation
from lgas_jax._src.runtime.checks import check_number, is_number
from lgas_jax._src.sensing import render as render_lib
from lgas_jax._src.sensing.labels import FREE, OCCUPIED, OUTSIDE, UNKNOWN  # noqa: F401 (re-exported)


@struct.dataclass
class GridConfig:
    """Static voxel grid. voxel: edge length (m); extent: (depth, width, height) it covers (m)."""

    voxel: float = struct.field(pytree_node=False, default=0.02)
    extent: tuple = struct.field(pytree_node=False, default=(1.00, 1.40, 0.40))

    def __post_init__(self):
        check_number("GridConfig", "voxel", self.voxel, 0.002, 0.2, unit="m")
        if (not isinstance(self.extent, tuple) or len(self.extent) != 3
                or not all(is_number(e) and e > 0 for e in self.extent)):
            raise ValueError(f"GridConfig.extent must be three positive lengths, got "
                             f"{self.extent!r}")
        if math.prod(self.shape) > 64_000_000:
            raise ValueError(f"GridConfig: {self.shape} voxels is too many; use a larger voxel")

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(int(math.ceil(e / self.voxel - 1e-6)) for e in self.extent)


@struct.dataclass
class VoxelState:
    """labels: (X, Y, Z) int8 voxel labels; origin: (3,) world position of the grid corner;
    voxel: static edge length (m)."""

    labels: jax.Array
    origin: jax.Array
    voxel: float = struct.field(pytree_node=False, default=0.02)

    @property
    def grid(self) -> GridConfig:
        return GridConfig(voxel=self.voxel,
                          extent=tuple(n * self.voxel for n in self.labels.shape[-3:]))


def grid_origin(scene, grid: GridConfig):
    """World position (3,) of the grid's (x-min, y-min, z-min) corner for ``scene``."""
    lo, hi = scene.shelf_lo, scene.shelf_hi
    yc = (lo[1] + hi[1]) / 2
    return jnp.stack([lo[0], yc - grid.extent[1] / 2, lo[2]])


def _axis_centers(origin, grid: GridConfig):
    """World coordinate of the voxel centres along each grid axis: [(X,), (Y,), (Z,)]."""
    return [origin[a] + (jnp.arange(n, dtype=jnp.float32) + 0.5) * grid.voxel
            for a, n in enumerate(grid.shape)]


def _centers_from_origin(origin, grid: GridConfig):
    return jnp.stack(jnp.meshgrid(*_axis_centers(origin, grid), indexing="ij"), -1)


def voxel_centers(scene, grid: GridConfig | None = None):
    """World coordinates of every voxel centre, shape ``grid.shape + (3,)``."""
    grid = GridConfig() if grid is None else grid
    return _centers_from_origin(grid_origin(scene, grid), grid)


def interior_mask(scene, grid: GridConfig | None = None):
    """(X, Y, Z) bool: voxel centre inside the shelf interior."""
    grid = GridConfig() if grid is None else grid
    c = voxel_centers(scene, grid)
    return jnp.all((c > scene.shelf_lo) & (c < scene.shelf_hi), axis=-1)


def init_grid(scene, grid: GridConfig | None = None) -> VoxelState:
    """Everything inside the interior unknown (0), the rest outside (-1)."""
    grid = GridConfig() if grid is None else grid
    labels = jnp.where(interior_mask(scene, grid), UNKNOWN, OUTSIDE).astype(jnp.int8)
    return VoxelState(labels=labels, origin=grid_origin(scene, grid), voxel=grid.voxel)


def integrate(state: VoxelState, depth, view, cam: CameraConfig,
              zero_is_free: bool = True) -> VoxelState:
    """Voxel-centric depth integration (as in TSDF fusion) of a frame taken from ``view``.

    A voxel becomes observed when its centre projects into the image (nearest pixel) and its
    z-depth is in front of, or within half a voxel of, the depth there. Within half a voxel of
    the surface it is occupied, in front of it free. Labels only rise (unknown < free <
    occupied): observing never removes information. A depth of 0 is, with ``zero_is_free``
    (static; default, the renderer's convention), "no return within range": the ray is free to
    max range; without it (a real sensor, whose 0 also means "invalid") no information.
    depth: (H, W) z-depth (m); view: (6,). Same rule as ``integrate_pose`` (one implementation).
    """
    view = jnp.asarray(view, jnp.float32)
    return integrate_rt(state, depth, look_at_rotation(view), view[:3], *cam.intrinsics,
                        zero_is_free=zero_is_free)


def integrate_pose(state: VoxelState, depth, pose, fx, fy, cx, cy,
                   zero_is_free: bool = False) -> VoxelState:
    """``integrate`` for a frame given by a (4, 4) camera-to-world pose (OpenCV camera frame:
    x right, y down, z forward) and pinhole intrinsics in pixels; depth: (H, W) z-depth (m),
    0 = invalid by default (a real camera, whose pose is not a roll-free look-at viewpoint)."""
    pose = jnp.asarray(pose, jnp.float32)
    return integrate_rt(state, depth, pose[:3, :3], pose[:3, 3], fx, fy, cx, cy,
                        zero_is_free=zero_is_free)


def integrate_rt(state: VoxelState, depth, rotation, position, fx, fy, cx, cy, *,
                 zero_is_free: bool = True) -> VoxelState:
    """The integration rule of ``integrate`` (see there) for any camera: rotation (3, 3)
    camera-to-world (columns = OpenCV camera axes in the world frame), position (3,) world,
    fx, fy, cx, cy pinhole intrinsics (pixels); the image size is ``depth.shape`` (H, W);
    zero_is_free: static, what a depth of 0 means (see ``integrate``).

    On a CUDA GPU, with zero_is_free, the rule runs as one Pallas kernel
    (``integrate_gpu.integrate_rt_pallas``: the same labels, faster than the XLA form;
    BENCHMARKS.md) when ``integrate_kernel()`` says "pallas" (the default on a GPU host);
    elsewhere, and otherwise, as the XLA form below."""
    if zero_is_free and integrate_kernel() == "pallas":
        from lgas_jax._src.sensing.integrate_gpu import integrate_rt_pallas

        xla = functools.partial(_integrate_rt_xla, zero_is_free=True)
        return jax.lax.platform_dependent(state, depth, rotation, position, fx, fy, cx, cy,
                                          cuda=integrate_rt_pallas, default=xla)
    return _integrate_rt_xla(state, depth, rotation, position, fx, fy, cx, cy,
                             zero_is_free=zero_is_free)


KERNELS = ("auto", "xla", "pallas")


def integrate_kernel() -> str:
    """Which form ``integrate_rt`` traces on CUDA GPUs, "xla" or "pallas": the environment
    variable LGAS_INTEGRATE_KERNEL, read when a function is traced (a jitted function keeps
    the form it was first traced with). "auto" (the default) is "pallas" where JAX's default
    backend is a GPU and "xla" elsewhere, so that a CPU host never traces the kernel it
    would not run."""
    kind = os.environ.get("LGAS_INTEGRATE_KERNEL", "auto")
    if kind not in KERNELS:
        raise ValueError(f"LGAS_INTEGRATE_KERNEL must be one of {KERNELS}, got {kind!r}")
    if kind == "auto":
        return "pallas" if jax.default_backend() == "gpu" else "xla"
    return kind


def _integrate_rt_xla(state: VoxelState, depth, rotation, position, fx, fy, cx, cy, *,
                      zero_is_free: bool = True) -> VoxelState:
    """``integrate_rt`` as one XLA fusion (any backend)."""
    voxel = state.voxel
    height, width = depth.shape
    rotation = jnp.asarray(rotation, jnp.float32)
    # Voxel centre minus camera, one 1-D axis each, broadcast to (X, Y, Z) below: written out
    # per component (not centres @ rotation) so that XLA fuses projection, depth gather and
    # label update into one pass over the grid instead of a K=3 matrix product beside it.
    x, y, z = (c - position[a] for a, c in enumerate(_axis_centers(state.origin, state.grid)))
    x, y, z = x[:, None, None], y[None, :, None], z[None, None, :]
    pcx, pcy, z = (x * rotation[0, c] + y * rotation[1, c] + z * rotation[2, c]
                   for c in range(3))
    zs = jnp.where(z > 1e-6, z, 1e-6)
    u, v = fx * pcx / zs + cx, fy * pcy / zs + cy
    ui, vi = jnp.round(u).astype(jnp.int32), jnp.round(v).astype(jnp.int32)
    in_img = (ui >= 0) & (ui < width) & (vi >= 0) & (vi < height) & (z > 1e-3)
    d = depth.reshape(-1)[jnp.clip(vi, 0, height - 1) * width + jnp.clip(ui, 0, width - 1)]
    if not zero_is_free:  # an invalid pixel says nothing about the voxels behind it
        in_img = in_img & (d > 0)
    d = jnp.where(d > 0, d, jnp.inf)
    half = voxel / 2
    occupied = in_img & (jnp.abs(z - d) <= half)
    free = in_img & (z < d - half)
    obs = jnp.where(occupied, OCCUPIED, jnp.where(free, FREE, UNKNOWN)).astype(jnp.int8)
    labels = jnp.where(state.labels == OUTSIDE, state.labels, jnp.maximum(state.labels, obs))
    return state.replace(labels=labels)


def coverage(state: VoxelState, roi_mask) -> jax.Array:
    """Eq. (1): observed ROI voxels over ROI voxels, in [0, 1] (0 for an empty ROI).

    roi_mask: (X, Y, Z) bool; voxels outside the interior never count.
    """
    labels = state.labels if isinstance(state, VoxelState) else state
    roi = jnp.asarray(roi_mask, bool) & (labels != OUTSIDE)
    n = roi.sum(axis=(-3, -2, -1))
    seen = (roi & (labels >= FREE)).sum(axis=(-3, -2, -1))
    return jnp.where(n > 0, seen / jnp.maximum(n, 1), 0.0).astype(jnp.float32)


@functools.partial(jax.jit, static_argnames="cam")
def _observe(scene, state: VoxelState, view, cam: CameraConfig):
    r = render_lib.render_jit(scene, view, cam)
    return r, integrate(state, r.depth, view, cam)


def observe(scene, state: VoxelState, view, cam: CameraConfig | None = None):
    """Render ``scene`` from ``view`` (6,) and integrate the depth: -> (Render, VoxelState).

    One scene and one view; vmap it for batches (e.g. ``jax.vmap(observe, (0, 0, 0, None))``).
    """
    cam = CameraConfig() if cam is None else cam
    view = jnp.asarray(view, jnp.float32)
    if view.shape[-1:] != (6,):
        raise ValueError(f"view must have shape (6,) (camera position, look-at), got {view.shape}")
    return _observe(scene, state, view, cam)
