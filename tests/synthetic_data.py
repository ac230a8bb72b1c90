"""A cheap, learnable stand-in for ``make_samples`` (tests and benchmarks only).

Per scene: a small shelf grid at a random world position, an observed front slab (free) with a
few occupied blobs, the rest unknown, and -1 outside a random interior. Per sample: a random ROI
box and a view from in front of the shelf. The coverage target is a genuine function of
(grid, roi, view): the fraction of ROI interior voxels already observed or inside the view's
cone (half-angle ``HALF_ANGLE``). scene_coverage is the same over the whole interior.
"""

from __future__ import annotations

import math

import jax
import numpy as np

from lgas_jax._src.data.samples import Samples

SMALL_GRID = (12, 14, 6)
SMALL_VOXEL = 0.05
HALF_ANGLE = math.radians(22.0)


def _scene(rng, shape):
    X, Y, Z = shape
    grid = np.full(shape, -1, np.int8)
    xi, yi, zi = (rng.integers(n // 2, n + 1) for n in (X, Y, Z))
    y0 = (Y - yi) // 2
    grid[:xi, y0:y0 + yi, :zi] = 0
    front = rng.integers(0, max(1, xi // 2))
    interior = grid == 0
    grid[:front][interior[:front]] = 1
    for _ in range(rng.integers(0, 4)):
        c = rng.integers(0, shape)
        sl = tuple(slice(max(0, a - 1), a + 1) for a in c)
        blob = np.zeros(shape, bool)
        blob[sl] = True
        grid[blob & interior] = 2
    return grid


def make_synthetic(key, n: int, shape=SMALL_GRID, voxel: float = SMALL_VOXEL,
                   samples_per_scene: int = 4, scene_id_offset: int = 0) -> Samples:
    """``n`` samples from ceil(n / samples_per_scene) scenes, deterministic in ``key``."""
    seed = np.asarray(jax.random.key_data(key) if jax.dtypes.issubdtype(
        getattr(key, "dtype", None), jax.dtypes.prng_key) else key).astype(np.uint32)
    rng = np.random.default_rng(seed.tolist())
    shape = tuple(shape)
    ext = np.array(shape) * voxel
    idx = np.stack(np.meshgrid(*[np.arange(s) for s in shape], indexing="ij"), -1)
    out = {k: [] for k in ("grid", "roi", "view", "coverage", "scene_coverage", "scene_id",
                           "origin")}
    for i in range(n):
        if i % samples_per_scene == 0:
            grid = _scene(rng, shape)
            origin = np.array([rng.uniform(0.3, 0.7), -ext[1] / 2, rng.uniform(0.3, 0.6)])
            centers = origin + (idx + 0.5) * voxel
        lo = rng.integers(0, np.array(shape) - 2)
        size = rng.integers(2, np.maximum(3, np.array(shape) // 2) + 1)
        roi = np.zeros(shape, bool)
        roi[tuple(slice(a, a + b) for a, b in zip(lo, size))] = True
        p = origin + np.array([rng.uniform(-0.45, -0.1), rng.uniform(0, ext[1]),
                               rng.uniform(0, ext[2] * 1.5)])
        f = origin + rng.uniform(0.1, 0.9, 3) * ext
        d = (f - p) / np.linalg.norm(f - p)
        to = centers - p
        cosang = (to @ d) / np.linalg.norm(to, axis=-1)
        seen = (grid >= 1) | ((cosang > math.cos(HALF_ANGLE)) & (grid >= 0))
        inside = grid >= 0
        r = roi & inside
        out["grid"].append(grid)
        out["roi"].append(roi)
        out["view"].append(np.concatenate([p, f]))
        out["coverage"].append((seen & r).sum() / max(1, r.sum()))
        out["scene_coverage"].append((seen & inside).sum() / max(1, inside.sum()))
        out["scene_id"].append(scene_id_offset + i // samples_per_scene)
        out["origin"].append(origin)
    a = {k: np.stack(v) for k, v in out.items()}
    return Samples(grid=a["grid"].astype(np.int8), roi=a["roi"], view=a["view"].astype(np.float32),
                   coverage=a["coverage"].astype(np.float32),
                   scene_coverage=a["scene_coverage"].astype(np.float32),
                   scene_id=a["scene_id"].astype(np.int32), origin=a["origin"].astype(np.float32))


# A small architecture for CPU tests: two conv blocks keep 3 x 4 x 2 cells of the small grid.
TINY_NET = dict(grid_shape=SMALL_GRID, voxel=SMALL_VOXEL, channels=(8, 16), latent_channels=8,
                latent=64, pose_hidden=(32, 64), head_hidden=(64, 16))
