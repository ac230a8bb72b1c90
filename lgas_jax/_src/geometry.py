"""Analytic ray-primitive intersection in JAX (box, cylinder, sphere, capsule).

Every function takes rays in the primitive's LOCAL frame — origins o (..., 3), unit-length or
not directions d (..., 3) — and MuJoCo sizes, and returns the smallest hit distance t > eps
along d (in units of |d|), or +inf on a miss. Rays starting inside a primitive report its exit
(a camera inside an object sees the inside), like MuJoCo's ray caster does not; the renderer
never places the camera inside objects.
"""

from __future__ import annotations

import jax.numpy as jnp

from lgas_jax._src.catalog import BOX, CAPSULE, CYLINDER

EPS = 1e-6
INF = jnp.inf


def _first_positive(*ts):
    t = INF
    for ti in ts:
        t = jnp.minimum(t, jnp.where(ti > EPS, ti, INF))
    return t


def ray_box(o, d, half):
    """Box with half extents ``half`` (..., 3) centred at the origin: slab method."""
    inv = 1.0 / jnp.where(jnp.abs(d) > 1e-12, d, jnp.where(d >= 0, 1e-12, -1e-12))
    t1, t2 = (-half - o) * inv, (half - o) * inv
    tn = jnp.max(jnp.minimum(t1, t2), -1)
    tf = jnp.min(jnp.maximum(t1, t2), -1)
    hit = (tn <= tf) & (tf > EPS)
    return jnp.where(hit, jnp.where(tn > EPS, tn, tf), INF)


def _quadratic_roots(a, b, c):
    """Roots of a t^2 + 2 b t + c = 0 (nan-free; +inf where none)."""
    disc = b * b - a * c
    ok = (disc >= 0) & (a > 1e-12)
    s = jnp.sqrt(jnp.where(ok, disc, 0.0))
    a_ = jnp.where(ok, a, 1.0)
    return jnp.where(ok, (-b - s) / a_, INF), jnp.where(ok, (-b + s) / a_, INF)


def ray_sphere(o, d, radius):
    """Sphere of ``radius`` (...,) at the origin."""
    t0, t1 = _quadratic_roots((d * d).sum(-1), (o * d).sum(-1), (o * o).sum(-1) - radius ** 2)
    return _first_positive(t0, t1)


def _side(o, d, radius, half):
    """Infinite-cylinder side hits restricted to |z| <= half (axis = local z)."""
    a = d[..., 0] ** 2 + d[..., 1] ** 2
    b = o[..., 0] * d[..., 0] + o[..., 1] * d[..., 1]
    c = o[..., 0] ** 2 + o[..., 1] ** 2 - radius ** 2
    t0, t1 = _quadratic_roots(a, b, c)
    z0, z1 = o[..., 2] + t0 * d[..., 2], o[..., 2] + t1 * d[..., 2]
    return jnp.where(jnp.abs(z0) <= half, t0, INF), jnp.where(jnp.abs(z1) <= half, t1, INF)


def ray_cylinder(o, d, radius, half):
    """Closed cylinder along local z: ``radius``, half length ``half`` (...,)."""
    s0, s1 = _side(o, d, radius, half)
    dz = jnp.where(jnp.abs(d[..., 2]) > 1e-12, d[..., 2], 1e-12)
    caps = []
    for zc in (half, -half):
        t = (zc - o[..., 2]) / dz
        x, y = o[..., 0] + t * d[..., 0], o[..., 1] + t * d[..., 1]
        caps.append(jnp.where(x * x + y * y <= radius ** 2, t, INF))
    return _first_positive(s0, s1, *caps)


def ray_capsule(o, d, radius, half):
    """Capsule along local z: segment of half length ``half`` swept by ``radius``."""
    s0, s1 = _side(o, d, radius, half)
    off = jnp.stack([jnp.zeros_like(half), jnp.zeros_like(half), half], -1)
    ends = []
    for sign in (1.0, -1.0):
        oc = o - sign * off
        t0, t1 = _quadratic_roots((d * d).sum(-1), (oc * d).sum(-1),
                                  (oc * oc).sum(-1) - radius ** 2)
        ends += [t0, t1]
    return _first_positive(s0, s1, *ends)


def normal_local(kind, p, size):
    """Outward unit normal at local hit point p (..., 3) of primitive ``kind`` (static int)."""
    if kind == BOX:
        q = jnp.abs(p) / jnp.maximum(size, 1e-9)
        axis = jnp.argmax(q, -1)
        n = jnp.sign(p) * (jnp.arange(3) == axis[..., None])
    elif kind == CYLINDER:
        r, h = size[..., 0], size[..., 1]
        on_cap = (jnp.abs(p[..., 2]) >= h - 1e-5) & (
            jnp.abs(p[..., 2]) / jnp.maximum(h, 1e-9)
            >= jnp.sqrt(p[..., 0] ** 2 + p[..., 1] ** 2) / jnp.maximum(r, 1e-9))
        side = p * jnp.asarray([1.0, 1.0, 0.0])
        cap = jnp.stack([0 * p[..., 0], 0 * p[..., 1], jnp.sign(p[..., 2])], -1)
        n = jnp.where(on_cap[..., None], cap, side)
    elif kind == CAPSULE:
        h = size[..., 1]
        zc = jnp.clip(p[..., 2], -h, h)
        n = p - jnp.stack([0 * zc, 0 * zc, zc], -1)
    else:  # sphere
        n = p
    return n / jnp.maximum(jnp.linalg.norm(n, axis=-1, keepdims=True), 1e-9)


def intersect_local(kind, o, d, size):
    """Dispatch on a static primitive type; ``size`` (..., 3) MuJoCo convention."""
    if kind == BOX:
        return ray_box(o, d, size)
    if kind == CYLINDER:
        return ray_cylinder(o, d, size[..., 0], size[..., 1])
    if kind == CAPSULE:
        return ray_capsule(o, d, size[..., 0], size[..., 1])
    return ray_sphere(o, d, size[..., 0])
