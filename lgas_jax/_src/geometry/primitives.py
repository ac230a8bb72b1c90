"""Analytic ray-primitive intersection in JAX (box, cylinder, sphere, capsule).

Functions take rays in the primitive's LOCAL frame as coordinate triples — origins
o = (ox, oy, oz), directions d = (dx, dy, dz), each an array broadcasting to (N, P) — and
MuJoCo sizes broadcasting to (P,). They return the smallest hit distance t > EPS along d (in
units of |d|), or +inf on a miss. Component triples instead of (..., 3) arrays let XLA fuse
every test into one elementwise loop (about 3x faster on a CPU than the stacked form).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

BOX, CYLINDER, SPHERE, CAPSULE = 0, 1, 2, 3  # primitive codes (the catalog's geom types)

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


def _box_normal(p, sz):
    q = [jnp.abs(p[i]) / jnp.maximum(sz[i], 1e-9) for i in range(3)]
    first = (q[0] >= q[1]) & (q[0] >= q[2])  # the face of the largest scaled coordinate,
    second = ~first & (q[1] >= q[2])  # ties to the lower axis (as argmax)
    return [jnp.where(pick, jnp.sign(p[i]), 0.0)
            for i, pick in enumerate((first, second, ~first & ~second))]


def _cylinder_normal(p, sz):
    rho = jnp.sqrt(p[0] * p[0] + p[1] * p[1])
    cap = jnp.abs(p[2]) / jnp.maximum(sz[1], 1e-9) >= rho / jnp.maximum(sz[0], 1e-9)
    return [jnp.where(cap, 0.0, p[0]), jnp.where(cap, 0.0, p[1]),
            jnp.where(cap, jnp.sign(p[2]), 0.0)]


def _capsule_normal(p, sz):
    return [p[0], p[1], p[2] - jnp.clip(p[2], -sz[1], sz[1])]


_NORMALS = {BOX: _box_normal, CYLINDER: _cylinder_normal, CAPSULE: _capsule_normal,
            SPHERE: lambda p, sz: list(p)}


def normal_components(kind, p, sz):
    """Outward unit normals at local hit points on primitives of type ``kind``.

    p: 3 local-frame components, sz: the 3 MuJoCo size components, all broadcasting together;
    kind: a static int (one primitive type: only its formula is built) or a traced int array
    broadcasting with p (per-element type). Returns the 3 normal components.
    """
    if isinstance(kind, (int, np.integer)):
        n = _NORMALS[int(kind)](p, sz)
    else:
        n = list(p)  # spheres
        for k in (CAPSULE, CYLINDER, BOX):
            n = [jnp.where(kind == k, a, b) for a, b in zip(_NORMALS[k](p, sz), n)]
    norm = jnp.maximum(jnp.sqrt((n[0] * n[0] + n[1] * n[1]) + n[2] * n[2]), 1e-9)
    return [c / norm for c in n]


def normal_local(kind, p, size):
    """``normal_components`` for stacked arrays: local hit points p (N, 3) on primitives of
    type ``kind`` (N,) (traced ints) with MuJoCo sizes ``size`` (N, 3); returns (N, 3)."""
    return jnp.stack(normal_components(kind, [p[:, i] for i in range(3)],
                                       [size[:, i] for i in range(3)]), -1)


def slab_intersect(origin, dirs, lo, hi):
    """Slab test of the lines ``origin + s * dirs`` with the box [lo, hi].

    origin: (3,); dirs: (P, 3), need not be unit (s is in units of ``dirs``); lo, hi: (3,).
    Returns (s_near (P,), s_far (P,), hit (P,) bool) over the whole line (s may be < 0).
    A zero direction component is handled without 0/0: that slab is all-s when the origin lies
    within it, else the line misses.
    """
    par = dirs == 0
    safe = jnp.where(par, 1.0, dirs)
    t1 = (lo - origin) / safe
    t2 = (hi - origin) / safe
    inside_slab = (origin >= lo) & (origin <= hi)
    t_min = jnp.where(par, -jnp.inf, jnp.minimum(t1, t2))
    t_max = jnp.where(par, jnp.inf, jnp.maximum(t1, t2))
    s_near, s_far = t_min.max(-1), t_max.min(-1)
    hit = (s_near <= s_far) & jnp.all(~par | inside_slab, -1)
    return s_near, s_far, hit
