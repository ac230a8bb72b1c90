"""Voxel integration throughput: our jitted voxel-centric integration vs a NumPy reference.

Counts voxels/s for one depth image integrated into the default (50, 70, 20) grid, and for a
batch of scenes (vmap); "previous" is the same rule in its earlier XLA form (centres @ rotation,
a 2-D depth gather: the reference function below run through jax.numpy). The floor of a batch
is the bytes it must move -- each label read and written once (2 B a voxel) and each depth
image read once (4 B a pixel) -- over the copy bandwidth measured in the same run.
Run: python bench/observe.py [--batch 64]
"""

from __future__ import annotations

import os
import sys

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import block, copy_bandwidth, parser, timeit, write  # noqa: E402

import lgas_jax as lg  # noqa: E402


def reference_integrate(labels, origin, voxel, depth, view, cam, xp=np):
    """The same rule as lgas_jax.integrate, vectorized over voxels with ``xp`` (NumPy or
    jax.numpy), float32."""
    X, Y, Z = labels.shape
    idx = xp.stack(xp.meshgrid(xp.arange(X), xp.arange(Y), xp.arange(Z), indexing="ij"), -1)
    c = origin + (idx.astype(np.float32) + 0.5) * voxel
    rot = lg.look_at_rotation(jnp.asarray(view)) if xp is jnp else np.asarray(
        lg.look_at_rotation(jnp.asarray(view)))
    pc = (c - view[:3]) @ rot
    z = pc[..., 2]
    zs = xp.where(z > 1e-6, z, 1e-6)
    u = xp.round(cam.fx * pc[..., 0] / zs + cam.cx).astype(np.int32)
    v = xp.round(cam.fy * pc[..., 1] / zs + cam.cy).astype(np.int32)
    ok = (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height) & (z > 1e-3)
    d = depth[xp.clip(v, 0, cam.height - 1), xp.clip(u, 0, cam.width - 1)]
    d = xp.where(d > 0, d, np.inf)
    occ = ok & (xp.abs(z - d) <= voxel / 2)
    free = ok & (z < d - voxel / 2)
    obs = xp.where(occ, 2, xp.where(free, 1, 0)).astype(np.int8)
    return xp.where(labels == -1, labels, xp.maximum(labels, obs))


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
    ref = timeit(lambda: reference_integrate(*ref_in), args.repeats)
    ref_labels = reference_integrate(*ref_in)
    ours_labels = np.asarray(integrate(state, depth, view, cam).labels)

    def previous(st, dep, vw):
        return reference_integrate(st.labels, st.origin, st.voxel, dep, vw, cam, xp=jnp)

    prev_one = jax.jit(previous)
    prev = timeit(lambda: block(prev_one(state, depth, view)), args.repeats)
    scenes = lg.sample_scenes(jax.random.PRNGKey(0), lg.SceneConfig(), args.batch)
    states = jax.vmap(lg.init_grid)(scenes)
    views = jax.vmap(lg.initial_viewpoint)(scenes)
    depths = jax.vmap(lg.render, in_axes=(0, 0, None))(scenes, views, cam).depth
    batched = jax.jit(jax.vmap(lg.integrate, in_axes=(0, 0, 0, None)), static_argnums=3)
    bt = timeit(lambda: block(batched(states, depths, views, cam).labels), args.repeats)
    prev_batched = jax.jit(jax.vmap(previous))
    pbt = timeit(lambda: block(prev_batched(states, depths, views)), args.repeats)
    same_batched = bool(np.array_equal(np.asarray(batched(states, depths, views, cam).labels),
                                       np.asarray(prev_batched(states, depths, views))))
    obs = jax.jit(lg.observe, static_argnames="cam")
    ob = timeit(lambda: block(obs(scene, state, view, cam)[1].labels), args.repeats)
    bw = copy_bandwidth()
    floor_bytes = args.batch * (2 * n_vox + 4 * cam.width * cam.height)
    floor_s = floor_bytes / (bw["GBps"] * 1e9)
    res = dict(
        benchmark="observe", grid=list(state.labels.shape), voxels=n_vox,
        image=f"{cam.width}x{cam.height}",
        numpy_matches=bool(np.array_equal(ref_labels, ours_labels)),
        numpy_differing_voxels=int((ref_labels != ours_labels).sum()),
        previous_form_matches_batched=same_batched,
        ours=ours, numpy=ref, previous_form=prev, ours_batched=dict(batch=args.batch, **bt),
        previous_form_batched=dict(batch=args.batch, **pbt), observe_render_plus=ob,
        copy_bandwidth=bw, floor_bytes=floor_bytes, floor_s=floor_s,
        ours_voxels_per_s=n_vox / ours["median_s"],
        numpy_voxels_per_s=n_vox / ref["median_s"],
        ours_batched_voxels_per_s=n_vox * args.batch / bt["median_s"],
        previous_batched_voxels_per_s=n_vox * args.batch / pbt["median_s"],
        speedup_vs_numpy=ref["median_s"] / ours["median_s"],
        speedup_vs_previous_batched=pbt["median_s"] / bt["median_s"],
        batched_fraction_of_floor=floor_s / bt["median_s"],
        batched_effective_GBps=floor_bytes / bt["median_s"] / 1e9,
    )
    write(args.out, res)


if __name__ == "__main__":
    main()
