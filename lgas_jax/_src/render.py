"""Depth, segmentation and shaded colour images of a shelf scene (DESIGN §2).

Pure-JAX analytic ray casting over the five shelf boards and the object slots. Object slots are
grouped by their static primitive type, so each ray meets each primitive exactly once
(``rays x (5 + K)`` ray-primitive tests). Written for one scene and one viewpoint; vmap it over
scenes and viewpoints.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from lgas_jax._src import geometry
from lgas_jax._src.camera import CameraConfig, camera_rays, look_at_rotation
from lgas_jax._src.catalog import BOX
from lgas_jax._src.scene import Scene, quat_to_mat, shelf_boxes

SEG_SHELF, SEG_NONE = -1, -2
SHELF_RGB = (0.70, 0.55, 0.38)
BACKGROUND_RGB = (0.86, 0.88, 0.91)
_LIGHT = (-0.45, 0.25, 0.86)  # from the front-left, above


@struct.dataclass
class Render:
    """depth (H, W) float32 z-depth (m), 0 = no return; seg (H, W) int32: k >= 0 object slot,
    -1 shelf, -2 nothing hit; rgb (H, W, 3) uint8."""

    depth: jax.Array
    seg: jax.Array
    rgb: jax.Array


def _best(t, axis=-1):
    j = jnp.argmin(t, axis=axis)
    return j, jnp.take_along_axis(t, j[..., None], axis=axis)[..., 0]


def trace(scene: Scene, origin, dirs):
    """Closest hit of each ray.

    origin (3,) or (N, 3) world; dirs (N, 3) unit world directions.
    Returns (t (N,) distance along the ray, inf on a miss; seg (N,) int32 as in Render;
    normal (N, 3) world-frame unit normal at the hit, 0 on a miss).
    """
    origin = jnp.broadcast_to(origin, dirs.shape)
    groups_t, groups_seg, groups_n = [], [], []

    # shelf boards: axis-aligned boxes
    c, half = shelf_boxes(scene)
    o = origin[:, None, :] - c[None]
    t = geometry.ray_box(o, dirs[:, None, :], half[None])
    j, tb = _best(t)
    p = jnp.take_along_axis(o, j[:, None, None], 1)[:, 0] + tb[:, None] * dirs
    n = geometry.normal_local(BOX, p, half[j])
    groups_t.append(tb)
    groups_seg.append(jnp.full(tb.shape, SEG_SHELF, jnp.int32))
    groups_n.append(n)

    # objects, one static group per primitive type
    for kind in sorted(set(scene.slot_types)):
        idx = jnp.asarray([k for k, s in enumerate(scene.slot_types) if s == kind])
        rot = quat_to_mat(scene.obj_quat[idx])  # (Kt, 3, 3) local -> world
        size = scene.obj_size[idx]
        o_l = jnp.einsum("nkj,kji->nki", origin[:, None, :] - scene.obj_pos[idx][None], rot)
        d_l = jnp.einsum("nj,kji->nki", dirs, rot)
        t = geometry.intersect_local(kind, o_l, d_l, size[None])
        t = jnp.where(scene.active[idx][None], t, jnp.inf)
        j, tb = _best(t)
        p_l = (jnp.take_along_axis(o_l, j[:, None, None], 1)[:, 0]
               + tb[:, None] * jnp.take_along_axis(d_l, j[:, None, None], 1)[:, 0])
        n_l = geometry.normal_local(kind, p_l, size[j])
        groups_t.append(tb)
        groups_seg.append(idx[j].astype(jnp.int32))
        groups_n.append(jnp.einsum("nij,nj->ni", rot[j], n_l))

    g, t = _best(jnp.stack(groups_t, -1))
    seg = jnp.take_along_axis(jnp.stack(groups_seg, -1), g[:, None], 1)[:, 0]
    normal = jnp.take_along_axis(jnp.stack(groups_n, 1), g[:, None, None], 1)[:, 0]
    hit = jnp.isfinite(t)
    return t, jnp.where(hit, seg, SEG_NONE), jnp.where(hit[:, None], normal, 0.0)


def shade(scene: Scene, seg, normal, dirs):
    """Lambert shading with a headlight and one fixed light; (N,) seg -> (N, 3) uint8."""
    base = jnp.where((seg >= 0)[:, None], scene.obj_rgb[jnp.clip(seg, 0)],
                     jnp.asarray(SHELF_RGB))
    light = jnp.asarray(_LIGHT) / jnp.linalg.norm(jnp.asarray(_LIGHT))
    lum = (0.25 + 0.5 * jnp.abs((normal * dirs).sum(-1))
           + 0.25 * jnp.maximum((normal * light).sum(-1), 0.0))
    rgb = jnp.where((seg == SEG_NONE)[:, None], jnp.asarray(BACKGROUND_RGB), base * lum[:, None])
    return jnp.clip(jnp.round(rgb * 255), 0, 255).astype(jnp.uint8)


def _render(scene: Scene, view, cam: CameraConfig) -> Render:
    origins, dirs = camera_rays(view, cam)
    d = dirs.reshape(-1, 3)
    t, seg, normal = trace(scene, origins[0, 0], d)
    fwd = look_at_rotation(view)[:, 2]
    z = t * (d @ fwd)
    far = ~(z <= cam.max_depth)  # also catches inf
    seg = jnp.where(far, SEG_NONE, seg)
    hw = (cam.height, cam.width)
    return Render(depth=jnp.where(far, 0.0, z).reshape(hw).astype(jnp.float32),
                  seg=seg.reshape(hw), rgb=shade(scene, seg, normal, d).reshape(hw + (3,)))


def render(scene: Scene, view, cam: CameraConfig | None = None) -> Render:
    """Render one scene from viewpoint ``view`` (6,) = (camera position, look-at), world frame.

    jit-compiled per camera config; ``jax.vmap(render, (0, None, None))`` batches scenes and
    ``jax.vmap(render, (None, 0, None))`` batches viewpoints.
    """
    cam = CameraConfig() if cam is None else cam
    view = jnp.asarray(view, jnp.float32)
    if view.shape[-1:] != (6,):
        raise ValueError(f"view must have shape (6,) (camera position, look-at), got {view.shape}")
    return render_jit(scene, view, cam)


render_jit = jax.jit(_render, static_argnames="cam")
