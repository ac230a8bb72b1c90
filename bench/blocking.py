"""Benchmark: blocking scores (eq. 4) in JAX vs NumPy on ~20k points, and object_points.

Usage: python bench/blocking.py [--out bench/results/blocking_cpu.json] [--points 20000]

* ours: ``blocking_scores`` eager (validated public call) and under ``jax.jit`` (as inside a
  jitted pipeline: value checks drop out, only the kernel runs).
* NumPy reference: the vectorized float64 version a user would write (slab test + bincount),
  and the per-point Python loop (the straightforward port) on the same inputs.
* ``object_points`` on one default-size RGB-D frame (voxelization by sorting voxel keys).
Compile time is reported apart; timings are median/min/max over repeats after warm-up.
"""

from __future__ import annotations

import os
import sys

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import block, parser, timeit, write  # noqa: E402

from lgas_jax._src.planning.blocking import blocking_scores, object_points  # noqa: E402
from lgas_jax._src.geometry.camera import CameraConfig  # noqa: E402


def timed(fn, repeats: int) -> dict:
    """First call (compile + run) apart, then median/min/max of ``repeats`` blocked calls."""
    return timeit(lambda: block(fn()), repeats=repeats)


def numpy_vectorized(points, obj, cam, lo, hi, n):
    """Eq. (4) in vectorized NumPy (float64)."""
    v = points - cam
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - cam) / v, (hi - cam) / v
    par = v == 0
    inside = (cam >= lo) & (cam <= hi)
    t_far = np.where(par, np.inf, np.maximum(t1, t2)).min(-1)
    t_near = np.where(par, -np.inf, np.minimum(t1, t2)).max(-1)
    hit = (t_near <= t_far) & np.all(~par | inside, -1)
    ok = hit & (t_far > 1) & (obj >= 0)
    contrib = np.where(ok, (t_far - 1) * np.linalg.norm(v, axis=-1), 0.0)
    return np.bincount(np.where(obj >= 0, obj, 0), weights=contrib, minlength=n)


def numpy_loop(points, obj, cam, lo, hi, n):
    """Eq. (4) one point at a time, with the paper's dot-product indicator."""
    h = np.zeros(n)
    for p, o in zip(points, obj):
        if o < 0:
            continue
        d = p - cam
        t_near, t_far = -np.inf, np.inf
        for i in range(3):
            if d[i] == 0:
                if not lo[i] <= cam[i] <= hi[i]:
                    t_near = np.inf
                continue
            a, b = (lo[i] - cam[i]) / d[i], (hi[i] - cam[i]) / d[i]
            t_near, t_far = max(t_near, min(a, b)), min(t_far, max(a, b))
        if t_near > t_far:
            continue
        p2 = cam + t_far * d
        if np.dot(p2 - p, cam - p) < 0:
            h[o] += np.linalg.norm(p - p2)
    return h


def main():
    ap = parser("blocking")
    ap.set_defaults(repeats=50)
    ap.add_argument("--points", type=int, default=20000)
    ap.add_argument("--objects", type=int, default=20)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    # A shelf-like setting: ROI box deep in the shelf, camera in front, points around it.
    lo, hi = np.array([0.9, -0.2, 0.45]), np.array([1.2, 0.1, 0.7])
    cam = np.array([0.2, 0.0, 0.8])
    pts = rng.uniform([0.6, -0.6, 0.4], [1.4, 0.6, 0.8], (a.points, 3))
    obj = rng.integers(-1, a.objects, a.points)
    jp, jo, jc = jnp.asarray(pts, jnp.float32), jnp.asarray(obj, jnp.int32), jnp.asarray(cam)
    box = (jnp.asarray(lo), jnp.asarray(hi))

    jitted = jax.jit(blocking_scores, static_argnames=("num_objects",))
    res = {"eager_public": timed(lambda: blocking_scores(jp, jo, jc, box, a.objects), a.repeats),
           "jit": timed(lambda: jitted(jp, jo, jc, box, num_objects=a.objects), a.repeats),
           "numpy_vectorized_f64": timed(lambda: numpy_vectorized(pts, obj, cam, lo, hi,
                                                                  a.objects), a.repeats),
           "numpy_loop_f64": timed(lambda: numpy_loop(pts, obj, cam, lo, hi, a.objects), 3)}
    ours = np.asarray(jitted(jp, jo, jc, box, num_objects=a.objects))
    ref = numpy_loop(pts, obj, cam, lo, hi, a.objects)
    vec = numpy_vectorized(pts, obj, cam, lo, hi, a.objects)
    res["max_abs_diff_vectorized_vs_loop"] = float(np.abs(vec - ref).max())
    res["max_abs_diff_vs_loop"] = float(np.abs(ours - ref).max())
    res["max_rel_diff_vs_loop"] = float((np.abs(ours - ref) / np.maximum(np.abs(ref), 1e-9)).max())
    res["points_per_s_jit"] = a.points / res["jit"]["median_s"]

    camc = CameraConfig()
    depth = np.where(rng.uniform(size=(camc.height, camc.width)) < 0.9,
                     rng.uniform(0.5, 1.2, (camc.height, camc.width)), 0.0)
    seg = rng.integers(-2, a.objects, (camc.height, camc.width))
    view = np.array([0.2, 0.0, 0.8, 1.0, 0.0, 0.55])
    op = timed(lambda: object_points(depth, seg, view, camc, 0.02), a.repeats)
    op["image"] = [camc.height, camc.width]
    res["object_points"] = op

    write(a.out, {"name": "blocking", "numpy": np.__version__, "units": "seconds",
                  "sizes": {"points": a.points, "objects": a.objects}, "results": res})


if __name__ == "__main__":
    main()
