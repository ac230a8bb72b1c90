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
from lgas_jax._src.catalog import BOX, SPHERE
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


def primitives(scene: Scene):
    """All primitives of a scene, boards first, then object slots grouped by static type.

    Returns (groups, pos (P, 3), rot (P, 3, 3), size (P, 3), kind (P,) int32, seg (P,) int32,
    active (P,) bool); groups = static tuples (kind, start, stop) into the P axis.
    """
    c, half = shelf_boxes(scene)
    n_b = c.shape[0]
    groups, order = [(BOX, 0, n_b)], []
    for kind in sorted(set(scene.slot_types)):
        idx = [k for k, s in enumerate(scene.slot_types) if s == kind]
        groups.append((kind, n_b + len(order), n_b + len(order) + len(idx)))
        order += idx
    kinds = [BOX] * n_b + [scene.slot_types[k] for k in order]
    order = jnp.asarray(order, jnp.int32)
    eye = jnp.broadcast_to(jnp.eye(3), (n_b, 3, 3))
    return (tuple(groups), jnp.concatenate([c, scene.obj_pos[order]]),
            jnp.concatenate([eye, quat_to_mat(scene.obj_quat[order])]),
            jnp.concatenate([half, scene.obj_size[order]]), jnp.asarray(kinds, jnp.int32),
            jnp.concatenate([jnp.full(n_b, SEG_SHELF, jnp.int32), order]),
            jnp.concatenate([jnp.ones(n_b, bool), scene.active[order]]))


def trace(scene: Scene, origin, dirs):
    """Closest hit of each ray from one origin.

    origin (3,) world; dirs (N, 3) unit world directions.
    Returns (t (N,) distance along the ray, inf on a miss; seg (N,) int32 as in Render;
    normal (N, 3) world-frame unit normal at the hit, 0 on a miss).
    """
    groups, pos, rot, size, kind, seg_of, active = primitives(scene)
    o_all = jnp.einsum("pj,pji->pi", origin - pos, rot)  # (P, 3): origin in each local frame
    ts = []
    for gi, (k, a, b) in enumerate(groups):
        if gi == 0 or k == SPHERE:  # boards are axis-aligned and spheres round: no rotation
            d_l = [dirs[:, i:i + 1] for i in range(3)]  # (N, 1) each, broadcast over Pk
            o_l = tuple((origin - pos[a:b])[:, i] for i in range(3))
        else:
            d_l = [dirs @ rot[a:b, :, i].T for i in range(3)]  # (N, Pk) each
            o_l = (o_all[a:b, 0], o_all[a:b, 1], o_all[a:b, 2])
        ts.append(jnp.where(active[a:b], geometry.intersect_local(k, o_l, d_l, size[a:b]),
                            jnp.inf))
    t_all = jnp.concatenate(ts, 1)
    j = jnp.argmin(t_all, 1)
    t = jnp.min(t_all, 1)
    hit = jnp.isfinite(t)
    tj = jnp.where(hit, t, 0.0)
    # broadcast-multiply-sum, not einsum: XLA:CPU runs a batched (1x3)@(3x3) dot per ray slowly
    rj = rot[j]
    p_l = ((origin + tj[:, None] * dirs - pos[j])[:, :, None] * rj).sum(1)
    n = (rj * geometry.normal_local(kind[j], p_l, size[j])[:, None, :]).sum(2)
    return t, jnp.where(hit, seg_of[j], SEG_NONE), jnp.where(hit[:, None], n, 0.0)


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
