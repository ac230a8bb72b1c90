"""Voxel integration: the shipped form against alternative layouts of the same rule (GPU study).

The shipped ``integrate_rt`` runs over the grid in its (X, Y, Z) storage order, z fastest. The
camera looks along +x into the shelf, so voxels one after another in z project ~8 pixels apart
vertically (at 320x180): every depth gather of a warp touches its own 32-byte sector. Voxels
one after another in x lie on nearly the same ray and hit the same pixels. "x_fastest" computes
the new observation in (Y, Z, X) order (gathers coalesced), stores it as int8, and lets a
second pass transpose it back and take the max with the labels (1 B written and read again a
voxel). Every form must give labels identical to the shipped one; the JSON holds the times,
the number of fusions in each optimized HLO module and the in-view fraction of voxels. On a GPU
the Pallas kernel of integrate_pallas.py (projection, gather and label update in one pass) is
timed too, at 256, 1024 and 4096 voxels a program, in storage order, with x fastest and in
(y z, x) tiles. Three diagnostics (diag_*, not the rule: their JSON counts the voxels that
differ) split the time into arithmetic, depth gather and memory. Each form is timed blocking
(one call, then wait) and queued (16 calls, wait for the last), the latter without the per-call
dispatch and wait that ``sync_latency_s`` records.
Run: python bench/integrate_forms.py [--batch 1024] [--forms shipped,pallas,...]
"""

from __future__ import annotations

import functools
import os
import re
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import (block, copy_bandwidth, parser, pipelined, sync_latency,  # noqa: E402
                    timeit, write)
from integrate_pallas import from_storage, to_storage  # noqa: E402

import lgas_jax as lg  # noqa: E402
from lgas_jax._src.sensing import voxels as V  # noqa: E402


def _project(origin, voxel, shape, depth, rotation, position, fx, fy, cx, cy, order,
             one_division=False, gather=True, labels=None):
    """Observation labels (int8) of the rule in ``integrate_rt``, axes laid out in ``order``
    (a permutation of 'xyz'); returns (obs in that order, in-view mask)."""
    height, width = depth.shape
    axes = [origin[a] + (jnp.arange(n, dtype=jnp.float32) + 0.5) * voxel - position[a]
            for a, n in enumerate(shape)]
    pos = {c: i for i, c in enumerate(order)}

    def bc(a):
        s = [1, 1, 1]
        s[pos["xyz"[a]]] = shape[a]
        return axes[a].reshape(s)

    x, y, z = bc(0), bc(1), bc(2)
    pcx, pcy, z = (x * rotation[0, c] + y * rotation[1, c] + z * rotation[2, c]
                   for c in range(3))
    zs = jnp.where(z > 1e-6, z, 1e-6)
    if one_division:  # diagnostic: a reciprocal and two products (not bit-equal at .5 ties)
        inv = 1.0 / zs
        ui = jnp.round(fx * pcx * inv + cx).astype(jnp.int32)
        vi = jnp.round(fy * pcy * inv + cy).astype(jnp.int32)
    else:
        ui = jnp.round(fx * pcx / zs + cx).astype(jnp.int32)
        vi = jnp.round(fy * pcy / zs + cy).astype(jnp.int32)
    in_img = (ui >= 0) & (ui < width) & (vi >= 0) & (vi < height) & (z > 1e-3)
    pix = jnp.clip(vi, 0, height - 1) * width + jnp.clip(ui, 0, width - 1)
    if labels is not None:  # voxels whose depth cannot change their label all read pixel 0
        pix = jnp.where(in_img & (labels != V.OUTSIDE), pix, 0)
    # diagnostic without the gather: a depth made from the pixel index (the image is not read)
    d = depth.reshape(-1)[pix] if gather else (pix % 97).astype(jnp.float32) * 0.01
    d = jnp.where(d > 0, d, jnp.inf)
    half = voxel / 2
    occupied = in_img & (jnp.abs(z - d) <= half)
    free = in_img & (z < d - half)
    return jnp.where(occupied, 2, jnp.where(free, 1, 0)).astype(jnp.int8), in_img


def x_fastest(state, depth, view, cam):
    """Same labels as ``lg.integrate``; the observation is computed in (Y, Z, X) order."""
    view = jnp.asarray(view, jnp.float32)
    rot = lg.look_at_rotation(view)
    obs, _ = _project(state.origin, state.voxel, state.labels.shape, depth, rot, view[:3],
                      *cam.intrinsics, order="yzx")
    obs = jax.lax.optimization_barrier(obs)  # keep the coalesced pass apart from the transpose
    obs = jnp.transpose(obs, (2, 0, 1))
    lab = state.labels
    return state.replace(labels=jnp.where(lab == V.OUTSIDE, lab, jnp.maximum(lab, obs)))


def x_fastest_unfenced(state, depth, view, cam):
    """``x_fastest`` without the barrier: XLA may fuse the transpose back in (and recompute)."""
    view = jnp.asarray(view, jnp.float32)
    obs, _ = _project(state.origin, state.voxel, state.labels.shape, depth,
                      lg.look_at_rotation(view), view[:3], *cam.intrinsics, order="yzx")
    obs = jnp.transpose(obs, (2, 0, 1))
    lab = state.labels
    return state.replace(labels=jnp.where(lab == V.OUTSIDE, lab, jnp.maximum(lab, obs)))


def yzx_storage(state, depth, view, cam):
    """The bound on a storage change: labels kept in (Y, Z, X) order (state.labels transposed
    before timing), updated in one x-fastest pass. Returns labels in (Y, Z, X) order."""
    view = jnp.asarray(view, jnp.float32)
    lab = state.labels
    shape = (lab.shape[2], lab.shape[0], lab.shape[1])
    obs, _ = _project(state.origin, state.voxel, shape, depth, lg.look_at_rotation(view),
                      view[:3], *cam.intrinsics, order="yzx")
    return state.replace(labels=jnp.where(lab == V.OUTSIDE, lab, jnp.maximum(lab, obs)))


def _storage_order_update(state, depth, view, cam, **project_kw):
    """``integrate``'s label update with the observation of ``_project`` in storage order,
    ``project_kw`` its variant (one_division, gather, labels)."""
    view = jnp.asarray(view, jnp.float32)
    lab = state.labels
    obs, _ = _project(state.origin, state.voxel, lab.shape, depth, lg.look_at_rotation(view),
                      view[:3], *cam.intrinsics, order="xyz", **project_kw)
    return state.replace(labels=jnp.where(lab == V.OUTSIDE, lab, jnp.maximum(lab, obs)))


def redirected(state, depth, view, cam):
    """Same labels as ``lg.integrate``: the voxels whose depth cannot change their label (out of
    view, or outside this shelf: ~60% of a batch) all gather pixel 0, one cached value a warp
    instead of a memory sector a voxel; costs a read of the labels in the gather's pass."""
    return _storage_order_update(state, depth, view, cam, labels=state.labels)


def diag_one_division(state, depth, view, cam):
    """Diagnostic, not the rule: the shipped form with one division a voxel instead of two (a
    reciprocal), to see how much of the time is arithmetic."""
    return _storage_order_update(state, depth, view, cam, one_division=True)


def diag_no_gather(state, depth, view, cam):
    """Diagnostic, not the rule: the whole projection, but the depth made from the pixel index
    instead of read from the image (labels read and written only): shipped minus this is what
    the depth gather costs, this minus diag_memory_only the arithmetic."""
    return _storage_order_update(state, depth, view, cam, gather=False)


def diag_memory_only(state, depth, view, cam):
    """Diagnostic, not the rule: the same bytes (labels read and written, one depth read a
    voxel, the image read whole) with no projection: depth read at the voxel's flat index
    modulo the image size (coalesced). Its time is what this kernel shape costs in memory."""
    lab = state.labels
    d = depth.reshape(-1)
    idx = jax.lax.rem(jnp.arange(lab.size, dtype=jnp.int32).reshape(lab.shape), d.size)
    obs = jnp.where(d[idx] > 0.5, V.OCCUPIED, V.FREE).astype(jnp.int8)
    return state.replace(labels=jnp.where(lab == V.OUTSIDE, lab, jnp.maximum(lab, obs)))


def in_view_fraction(state, depth, view, cam):
    view = jnp.asarray(view, jnp.float32)
    _, ok = _project(state.origin, state.voxel, state.labels.shape, depth,
                     lg.look_at_rotation(view), view[:3], *cam.intrinsics, order="xyz")
    return ok.mean()


FORMS = {"shipped": lg.integrate, "x_fastest": x_fastest,
         "x_fastest_unfenced": x_fastest_unfenced, "yzx_storage": yzx_storage,
         "redirected": redirected, "diag_one_division": diag_one_division,
         "diag_no_gather": diag_no_gather, "diag_memory_only": diag_memory_only}
# forms that are not the rule: their JSON has differing_voxels instead of a label check
DIAGNOSTICS = {"diag_one_division", "diag_no_gather", "diag_memory_only"}
# whole-batch Pallas kernels (GPU only): voxels per program, visiting order, warps per program
BATCH_FORMS = {"pallas": dict(block=1024), "pallas_256": dict(block=256),
               "pallas_4096": dict(block=4096),
               "pallas_masked": dict(block=1024, masked_gather=True),
               "pallas_masked_256": dict(block=256, masked_gather=True),
               "pallas_x_fastest": dict(block=1024, order="yzx"),
               "pallas_tile_128x8": dict(tile=(128, 8)),
               "pallas_tile_64x16": dict(tile=(64, 16)),
               "pallas_tile_32x32": dict(tile=(32, 32)),
               "pallas_tile_256x8_w8": dict(tile=(256, 8), num_warps=8),
               "pallas_tile_32x8_w1": dict(tile=(32, 8), num_warps=1),
               "pallas_round_asm": dict(block=1024, round_asm=True),
               "pallas_masked_round_asm": dict(block=1024, masked_gather=True, round_asm=True),
               "pallas_yzx_storage": dict(block=1024, order="yzx", storage="yzx"),
               "pallas_yzx_storage_fast": dict(block=1024, order="yzx", storage="yzx",
                                               masked_gather=True, round_asm=True),
               "pallas_runs_10": dict(block=128, run=10, num_warps=4),
               "pallas_runs_10_w1_fast": dict(block=128, run=10, num_warps=1,
                                              masked_gather=True, round_asm=True),
               "pallas_runs_25_w1_lean": dict(block=128, run=25, num_warps=1,
                                              masked_gather=True, round_asm=True, lean=True),
               "pallas_runs_25_b256_w2_lean": dict(block=256, run=25, num_warps=2,
                                                   masked_gather=True, round_asm=True,
                                                   lean=True),
               "pallas_runs_50_w1_lean": dict(block=128, run=50, num_warps=1,
                                              masked_gather=True, round_asm=True, lean=True),
               "pallas_library": dict(block=128, run=25, num_warps=1, masked_gather=True,
                                      round_asm=True, lean=True, traced_intrinsics=True),
               # x steps whose loads go out together (runs_kernel's group): latency, not issue
               **{f"pallas_library_g{g}{suffix}": dict(
                   block=b, run=25, num_warps=w, group=g, masked_gather=True, round_asm=True,
                   lean=True, traced_intrinsics=True)
                  for g in (5, 10, 25) for suffix, b, w in (("", 128, 1), ("_b32", 32, 1),
                                                            ("_b64_w2", 64, 2),
                                                            ("_b128_w4", 128, 4))},
               **{f"pallas_library_g{g}_b64_w2_pre": dict(
                   block=64, run=25, num_warps=2, group=g, preload=True, masked_gather=True,
                   round_asm=True, lean=True, traced_intrinsics=True) for g in (5, 10)},
               "pallas_library_g25_b32_r50": dict(block=32, run=50, num_warps=1, group=25,
                                                  masked_gather=True, round_asm=True, lean=True,
                                                  traced_intrinsics=True),
               "pallas_rows_16": dict(rows=16),
               "pallas_rows_yzx_8_fast": dict(rows=8, storage="yzx", masked_gather=True,
                                              round_asm=True)}
# forms that read and write the labels in (Y, Z, X) storage (the study transposes in and back)
YZX_STORAGE = {"yzx_storage"} | {k for k, v in BATCH_FORMS.items() if v.get("storage") == "yzx"}


def batch_inputs(batch: int, cam):
    """The study's inputs: ``batch`` seeded scenes' initial grids, their overview depth images
    (B, H, W) and viewpoints (B, 6)."""
    scenes = lg.sample_scenes(jax.random.PRNGKey(0), lg.SceneConfig(), batch)
    views = jax.vmap(lg.initial_viewpoint)(scenes)
    depths = jax.vmap(lg.render, in_axes=(0, 0, None))(scenes, views, cam).depth
    return jax.vmap(lg.init_grid)(scenes), depths, views


def fusions(compiled) -> int:
    text = compiled.as_text()
    return len(re.findall(r"^\s*\S+ = \S+ fusion\(", text, re.M))


def main():
    p = parser("integrate_forms")
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--hlo-dir", default=None, help="write each form's optimized HLO here")
    p.add_argument("--forms", default=None,
                   help="comma-separated subset of the forms to time (shipped always runs first, "
                        "as the labels' reference)")
    args = p.parse_args()
    cam = lg.CameraConfig()
    states, depths, views = batch_inputs(args.batch, cam)
    n_vox = int(np.prod(states.labels.shape[1:]))
    frac = float(jax.vmap(in_view_fraction, in_axes=(0, 0, 0, None))(states, depths, views,
                                                                      cam).mean())
    bw = copy_bandwidth()
    floor_bytes = args.batch * (2 * n_vox + 4 * cam.width * cam.height)
    floor_s = floor_bytes / (bw["GBps"] * 1e9)
    floor_pipelined_s = floor_bytes / (bw["pipelined_GBps"] * 1e9)
    ref = None
    out = {}
    yzx = states.replace(labels=to_storage(states.labels, "yzx"))
    forms = dict(FORMS)
    if jax.default_backend() == "gpu":
        from integrate_pallas import integrate_batch
        for name, kw in BATCH_FORMS.items():
            forms[name] = functools.partial(integrate_batch, **kw)
    if args.forms:
        wanted = {"shipped", *args.forms.split(",")}
        unknown = wanted - set(FORMS) - set(BATCH_FORMS)  # Pallas forms: skipped off a GPU
        if unknown:
            p.error(f"--forms: unknown {sorted(unknown)}; known: {sorted(forms)}")
        # in the order asked (shipped first): a call cut off at its limit keeps the first ones
        forms = {k: forms[k] for k in ["shipped", *args.forms.split(",")] if k in forms}
    sync_s = sync_latency()

    def save(echo):
        write(args.out, dict(benchmark="integrate_forms", batch=args.batch,
                             grid=list(states.labels.shape[1:]), image=f"{cam.width}x{cam.height}",
                             in_view_fraction=frac, copy_bandwidth=bw, floor_bytes=floor_bytes,
                             floor_s=floor_s, floor_pipelined_s=floor_pipelined_s,
                             sync_latency_s=sync_s, forms=out), echo=echo)

    for name, fn in forms.items():
        st = yzx if name in YZX_STORAGE else states
        f = (jax.jit(fn, static_argnums=3) if name in BATCH_FORMS else
             jax.jit(jax.vmap(fn, in_axes=(0, 0, 0, None)), static_argnums=3))
        t0 = time.perf_counter()
        try:
            compiled = f.lower(st, depths, views, cam).compile()
        except Exception as e:  # a kernel this jax/Triton cannot lower: say so, time the rest
            out[name] = dict(error=f"{type(e).__name__}: {str(e)[:300]}")
            continue
        compile_s = time.perf_counter() - t0
        labels = np.asarray(compiled(st, depths, views).labels)
        if name in YZX_STORAGE:
            labels = from_storage(labels, "yzx")
        if args.hlo_dir:
            os.makedirs(args.hlo_dir, exist_ok=True)
            with open(os.path.join(args.hlo_dir, f"{name}_{args.batch}.hlo.txt"), "w") as fh:
                fh.write(compiled.as_text())
        ref = labels if ref is None else ref
        check = (dict(differing_voxels=int((labels != ref).sum())) if name in DIAGNOSTICS else
                 dict(equal_to_shipped=bool(np.array_equal(labels, ref))))
        t = timeit(lambda: block(compiled(st, depths, views).labels), args.repeats)
        t["first_call_s"] = compile_s  # lowering + compile (timeit's first call was warm)
        q = pipelined(lambda: compiled(st, depths, views).labels)
        out[name] = dict(t, voxels_per_s=n_vox * args.batch / t["median_s"],
                         fraction_of_floor=floor_s / t["median_s"], fusions=fusions(compiled),
                         pipelined_s=q["median_s"],
                         fraction_of_floor_pipelined=floor_pipelined_s / q["median_s"],
                         **check)
        save(echo=False)  # after each form: a run cut off at its limit keeps what finished
        print(f"{name}: {out[name]['pipelined_s'] * 1e3:.3f} ms queued, "
              f"{out[name].get('equal_to_shipped', out[name].get('differing_voxels'))}",
              flush=True)
    save(echo=True)


if __name__ == "__main__":
    main()
