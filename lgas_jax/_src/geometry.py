"""Analytic ray-primitive intersection in JAX (box, cylinder, sphere, capsule).

Functions take rays in the primitive's LOCAL frame as coordinate triples — origins
o = (ox, oy, oz), directions d = (dx, dy, dz), each an array broadcasting to (N, P) — and
MuJoCo sizes broadcasting to (P,). They return the smallest hit distance t > EPS along d (in
units of |d|), or +inf on a miss. Component triples instead of (..., 3) arrays let XLA fuse
every test into one elementwise loop (about 3x faster on a CPU than the stacked form).
"""

from __future__ import annotations

import jax.numpy as jnp

from lgas_jax._src.catalog import BOX, CAPSULE, CYLINDER, SPHERE

EPS = 1e-6
INF = jnp.inf


def safe(x):
    """Nudge exact zeros (axis-parallel directions) so 1/x stays finite and signs hold."""
    return jnp.where(jnp.abs(x) > 1e-12, x, jnp.where(x >= 0, 1e-12, -1e-12))


def _first_positive(*ts):
    t = INF
    for ti in ts:
        t = jnp.minimum(t, jnp.where(ti > EPS, ti, INF))
    return t


def _roots(a, b, c):
    """Roots of a t^2 + 2 b t + c = 0, +inf where none (a > 0 assumed, guarded)."""
    disc = b * b - a * c
    ok = (disc >= 0) & (a > 1e-12)
    s = jnp.sqrt(jnp.maximum(disc, 0.0))
    ia = 1.0 / jnp.where(ok, a, 1.0)
    return jnp.where(ok, (-b - s) * ia, INF), jnp.where(ok, (-b + s) * ia, INF)


def ray_box(o, d, half):
    """Box with half extents ``half`` = (hx, hy, hz) centred at the origin: slab method."""
    tn, tf = -INF, INF
    for i in range(3):
        inv = 1.0 / safe(d[i])
        t1, t2 = (-half[i] - o[i]) * inv, (half[i] - o[i]) * inv
        tn, tf = jnp.maximum(tn, jnp.minimum(t1, t2)), jnp.minimum(tf, jnp.maximum(t1, t2))
    return jnp.where((tn <= tf) & (tf > EPS), jnp.where(tn > EPS, tn, tf), INF)


def ray_sphere(o, d, radius):
    """Sphere of ``radius`` at the origin."""
    a = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    b = o[0] * d[0] + o[1] * d[1] + o[2] * d[2]
    c = o[0] * o[0] + o[1] * o[1] + o[2] * o[2] - radius * radius
    return _first_positive(*_roots(a, b, c))


def _side(o, d, radius, half):
    """Side of the cylinder along local z, restricted to |z| <= half."""
    a = d[0] * d[0] + d[1] * d[1]
    b = o[0] * d[0] + o[1] * d[1]
    c = o[0] * o[0] + o[1] * o[1] - radius * radius
    t0, t1 = _roots(a, b, c)
    return (jnp.where(jnp.abs(o[2] + t0 * d[2]) <= half, t0, INF),
            jnp.where(jnp.abs(o[2] + t1 * d[2]) <= half, t1, INF))


def ray_cylinder(o, d, radius, half):
    """Closed cylinder along local z with ``radius`` and half length ``half``."""
    s0, s1 = _side(o, d, radius, half)
    idz = 1.0 / safe(d[2])
    caps = []
    for zc in (half, -half):
        t = (zc - o[2]) * idz
        x, y = o[0] + t * d[0], o[1] + t * d[1]
        caps.append(jnp.where(x * x + y * y <= radius * radius, t, INF))
    return _first_positive(s0, s1, *caps)


def ray_capsule(o, d, radius, half):
    """Capsule along local z: the segment |z| <= half swept by ``radius``."""
    s0, s1 = _side(o, d, radius, half)
    a = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    ends = []
    for sign in (1.0, -1.0):
        oz = o[2] - sign * half
        ends += _roots(a, o[0] * d[0] + o[1] * d[1] + oz * d[2],
                       o[0] * o[0] + o[1] * o[1] + oz * oz - radius * radius)
    return _first_positive(s0, s1, *ends)


def intersect_local(kind: int, o, d, size):
    """Dispatch on a static primitive type; ``size`` (P, 3) in MuJoCo's convention."""
    if kind == BOX:
        return ray_box(o, d, (size[:, 0], size[:, 1], size[:, 2]))
    if kind == CYLINDER:
        return ray_cylinder(o, d, size[:, 0], size[:, 1])
    if kind == CAPSULE:
        return ray_capsule(o, d, size[:, 0], size[:, 1])
    if kind == SPHERE:
        return ray_sphere(o, d, size[:, 0])
    raise ValueError(f"unknown primitive type {kind}")


def normal_local(kind, p, size):
    """Outward unit normals at local hit points p (N, 3) on primitives of type ``kind`` (N,)
    (traced ints) with MuJoCo sizes ``size`` (N, 3)."""
    r, h = size[:, 0], size[:, 1]
    q = jnp.abs(p) / jnp.maximum(size, 1e-9)
    n_box = jnp.sign(p) * (jnp.arange(3) == jnp.argmax(q, -1)[:, None])
    rho = jnp.sqrt(p[:, 0] ** 2 + p[:, 1] ** 2)
    on_cap = jnp.abs(p[:, 2]) / jnp.maximum(h, 1e-9) >= rho / jnp.maximum(r, 1e-9)
    cap = jnp.stack([jnp.zeros_like(r), jnp.zeros_like(r), jnp.sign(p[:, 2])], -1)
    n_cyl = jnp.where(on_cap[:, None], cap, p * jnp.asarray([1.0, 1.0, 0.0]))
    zc = jnp.clip(p[:, 2], -h, h)
    n_cap = p - jnp.stack([jnp.zeros_like(zc), jnp.zeros_like(zc), zc], -1)
    k = kind[:, None]
    n = jnp.where(k == BOX, n_box, jnp.where(k == CYLINDER, n_cyl,
                                             jnp.where(k == CAPSULE, n_cap, p)))
    return n / jnp.maximum(jnp.linalg.norm(n, axis=-1, keepdims=True), 1e-9)
