"""Voxel integration throughput: our jitted voxel-centric integration vs a NumPy reference.

Counts voxels/s for one depth image integrated into the default (50, 70, 20) grid, and for a
batch of scenes (vmap). Reports the bytes each integration touches (labels read + written,
one depth gather per voxel) as effective memory bandwidth.
Run: python bench/observe.py [--batch 64]
"""

from __future__ import annotations

import os
import sys

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import block, parser, timeit, write  # noqa: E402

import lgas_jax as lg  # noqa: E402


def numpy_integrate(labels, origin, voxel, depth, view, cam):
    """The same rule as lgas_jax.integrate, in vectorized NumPy (float32)."""
    X, Y, Z = labels.shape
    idx = np.stack(np.meshgrid(np.arange(X), np.arange(Y), np.arange(Z), indexing="ij"), -1)
    c = origin + (idx.astype(np.float32) + 0.5) * voxel
    rot = np.asarray(lg.look_at_rotation(jnp.asarray(view)))
    pc = (c - view[:3]) @ rot
    z = pc[..., 2]
    zs = np.where(z > 1e-6, z, 1e-6)
    u = np.round(cam.fx * pc[..., 0] / zs + cam.cx).astype(np.int32)
    v = np.round(cam.fy * pc[..., 1] / zs + cam.cy).astype(np.int32)
    ok = (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height) & (z > 1e-3)
    d = depth[np.clip(v, 0, cam.height - 1), np.clip(u, 0, cam.width - 1)]
    d = np.where(d > 0, d, np.inf)
    occ = ok & (np.abs(z - d) <= voxel / 2)
    free = ok & (z < d - voxel / 2)
    obs = np.where(occ, 2, np.where(free, 1, 0)).astype(np.int8)
    return np.where(labels == -1, labels, np.maximum(labels, obs))


def main():
    p = parser("observe")
    p.add_argument("--batch", type=int, default=32)
    args = p.parse_args()
    cam = lg.CameraConfig()
    scene = lg.default_scene()
    state = lg.init_grid(scene)
    view = lg.initial_viewpoint(scene)
    depth = lg.render(scene, view, cam).depth
    n_vox = int(np.prod(state.labels.shape))
    integrate = jax.jit(lg.integrate, static_argnames="cam")
    ours = timeit(lambda: block(integrate(state, depth, view, cam).labels), args.repeats)
    ref_in = (np.asarray(state.labels), np.asarray(state.origin), state.voxel, np.asarray(depth),
              np.asarray(view), cam)
    ref = timeit(lambda: numpy_integrate(*ref_in), args.repeats)
    same = np.array_equal(numpy_integrate(*ref_in), np.asarray(integrate(state, depth, view, cam)
                                                               .labels))
    scenes = lg.sample_scenes(jax.random.PRNGKey(0), lg.SceneConfig(), args.batch)
    states = jax.vmap(lg.init_grid)(scenes)
    views = jax.vmap(lg.initial_viewpoint)(scenes)
    depths = jax.vmap(lg.render, in_axes=(0, 0, None))(scenes, views, cam).depth
    batched = jax.jit(jax.vmap(lg.integrate, in_axes=(0, 0, 0, None)), static_argnums=3)
    bt = timeit(lambda: block(batched(states, depths, views, cam).labels), args.repeats)
    bytes_per_voxel = 1 + 1 + 4  # label read, label write, one depth gather
    obs = jax.jit(lg.observe, static_argnames="cam")
    ob = timeit(lambda: block(obs(scene, state, view, cam)[1].labels), args.repeats)
    res = dict(
        benchmark="observe", grid=list(state.labels.shape), voxels=n_vox,
        image=f"{cam.width}x{cam.height}", numpy_matches=bool(same),
        ours=ours, numpy=ref, ours_batched=dict(batch=args.batch, **bt), observe_render_plus=ob,
        ours_voxels_per_s=n_vox / ours["median_s"],
        numpy_voxels_per_s=n_vox / ref["median_s"],
        ours_batched_voxels_per_s=n_vox * args.batch / bt["median_s"],
        speedup_vs_numpy=ref["median_s"] / ours["median_s"],
        batched_effective_GBps=n_vox * args.batch * bytes_per_voxel / bt["median_s"] / 1e9,
    )
    write(args.out, res)


if __name__ == "__main__":
    main()
