"""Voxel integration (the rule of ``voxels.integrate_rt``, zero_is_free) as one Pallas Triton
kernel for CUDA GPUs: projection, depth gather and label update in one pass over the grid.

Why a kernel of its own (BENCHMARKS.md): the flat one-pass kernel, which ran as fast
as XLA's fused form on the H100, spends 125 SASS instructions a voxel (the flat index divided
into (x, y, z), the centre rebuilt from it, a ten-operation round), which puts its issue bound
at twice the memory floor. Here a program takes ``block`` consecutive
(y, z) storage positions (lanes along z: contiguous label bytes in the (X, Y, Z) storage) times
a run of ``run`` voxels along x, so the division, the y and z centres and the scene's
parameters are paid once a run; the round is one ``cvt.rni``; the depth is read only where it
can change the label. Same float operations a voxel as ``integrate_rt``, so the same labels
(tests: interpret mode on the CPU; the GPU study in bench/integrate_forms.py).

One scene: ``jax.vmap`` adds the batch as a grid axis. bench/integrate_pallas.py holds the
study's other forms, built from the pieces here.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from lgas_jax._src.sensing.integrate_gpu import (  # noqa: F401 (the study's shared pieces)
    centre, launch, params_row, round_even_asm, round_half_even)
from lgas_jax._src.sensing.labels import FREE, OCCUPIED, OUTSIDE, UNKNOWN

BLOCK, RUN, WARPS = 128, 25, 1  # (y, z) positions, x run, warps a program: fewest SASS a voxel
GROUP = 1  # x steps whose loads go out together (runs_kernel)


def project(p, x, y, z, *, intr, hw, masked_gather=False, round_asm=False, lean=False):
    """The camera depth ``z``, the in-image mask and the flat pixel index of voxels whose
    centres minus the camera are (x, y, z), with ``integrate_rt``'s float operations (see
    ``labels_at`` for the flags)."""
    fx, fy, cx, cy = intr
    height, width = hw
    pcx, pcy, z = (x * p[c] + y * p[3 + c] + z * p[6 + c] for c in range(3))
    zs = jnp.where(z > 1e-6, z, 1e-6)
    rnd = round_even_asm if round_asm else round_half_even
    ur, vr = rnd(fx * pcx / zs + cx), rnd(fy * pcy / zs + cy)
    if lean:
        in_img = (ur >= 0) & (ur < width) & (vr >= 0) & (vr < height) & (z > 1e-3)
        if not masked_gather:
            ur, vr = jnp.clip(ur, 0, width - 1), jnp.clip(vr, 0, height - 1)
        return z, in_img, (vr * width + ur).astype(jnp.int32)
    ui, vi = ur.astype(jnp.int32), vr.astype(jnp.int32)
    in_img = (ui >= 0) & (ui < width) & (vi >= 0) & (vi < height) & (z > 1e-3)
    return z, in_img, jnp.clip(vi, 0, height - 1) * width + jnp.clip(ui, 0, width - 1)


def gather_mask(in_img, lab, masked_gather):
    """Where the depth is read (None: every lane): with ``masked_gather``, only where it can
    change the label, in view and inside the shelf."""
    return in_img & (lab != OUTSIDE) if masked_gather else None


def observe(lab, d, z, in_img, *, voxel, lean=False):
    """The updated labels from the gathered depth ``d`` (``integrate_rt``'s rule)."""
    d = jnp.where(d > 0, d, jnp.inf)
    half = voxel / 2
    occupied = in_img & (jnp.abs(z - d) <= half)
    free = in_img & (z < d - half)
    if lean:
        lab32 = lab.astype(jnp.int32)
        obs = occupied.astype(jnp.int32) * OCCUPIED + free.astype(jnp.int32) * FREE
        return jnp.maximum(lab32, obs | (lab32 >> 31)).astype(jnp.int8)
    obs = jnp.where(occupied, OCCUPIED, jnp.where(free, FREE, UNKNOWN)).astype(jnp.int8)
    return jnp.where(lab == OUTSIDE, lab, jnp.maximum(lab, obs))


def gather(ref, pix, mask):
    """``ref[pix]`` in a Pallas Triton kernel, read only where ``mask`` (None: all lanes); the
    other lanes get 0, which ``observe`` never uses. ``pix`` an index or a tuple of them."""
    from jax.experimental.pallas import triton as plgpu

    if mask is None:
        return ref[pix]
    return plgpu.load(ref.at[pix], mask=mask, other=0.0)


def labels_at(p, load_depth, x, y, z, lab, *, voxel, intr, hw, masked_gather=False,
              round_asm=False, lean=False):
    """The updated labels of voxels whose centres minus the camera are (x, y, z) (shapes that
    broadcast to ``lab``'s): ``project``, the depth gather, ``observe``.

    load_depth(pix, mask): the depth at flat pixel indices ``pix`` (mask None: all lanes).
    masked_gather: read the depth only where it can change the label (in view, inside the
    shelf); the other lanes' value never reaches the result. round_asm: ``round_even_asm``.
    lean: the same values in fewer instructions: the pixel tests and the pixel index on the
    rounded floats (exact below 2**24; no clip where the gather is masked, since a masked lane
    reads nothing), and the label rule as max(lab, obs | lab >> 31) in int32 (OUTSIDE = -1 is
    all ones, so it absorbs obs)."""
    z, in_img, pix = project(p, x, y, z, intr=intr, hw=hw, masked_gather=masked_gather,
                             round_asm=round_asm, lean=lean)
    d = load_depth(pix, gather_mask(in_img, lab, masked_gather))
    return observe(lab, d, z, in_img, voxel=voxel, lean=lean)


def runs_kernel(params_ref, depth_ref, labels_ref, out_ref, *, shape, block, run, voxel, hw,
                group=1, preload=False, intrinsics=None, masked_gather=False, round_asm=False,
                lean=False):
    """One program: ``block`` consecutive (y, z) positions times a run of ``run`` voxels along
    x, for one scene (vmap adds the batch as a grid axis). Refs: params (32,) (``params_row``),
    depth (H*W,), labels and out (X*Y*Z,) int8. ``intrinsics`` (fx, fy, cx, cy) as constants
    instead of the params' (the study's forms). Label addresses are clamped, not masked: a
    mask makes Triton vectorize the label bytes in a layout of their own and convert it
    through shared memory (131 instead of 64 instructions a voxel).

    ``group``: the run is written in groups of that many x steps, each group's label loads,
    then its depth gathers, then its stores. Why: the compiler cannot move a load above a
    store to another buffer it cannot prove apart, so one x step at a time waits for a label
    load and then a gather, each step in turn; a group has its loads in flight together.
    ``preload``: all the run's label loads first (one register each a lane), then the groups'
    gathers and stores, so that only the gathers wait group by group. The other flags: see
    ``labels_at``."""
    from jax.experimental import pallas as pl

    blk, xr = pl.program_id(0), pl.program_id(1)
    nx, ny, nz = shape
    q = jnp.minimum(blk * block + jnp.arange(block, dtype=jnp.int32), ny * nz - 1)
    iy, iz = jax.lax.div(q, nz), jax.lax.rem(q, nz)
    n_params = 15 if intrinsics is not None else 19
    p = [params_ref[j] for j in range(n_params)]
    intr = intrinsics if intrinsics is not None else tuple(p[15:19])
    y, z = centre(p, 1, iy, voxel), centre(p, 2, iz, voxel)

    load_depth = functools.partial(gather, depth_ref)

    def address(k):
        ix = jnp.minimum(xr * run + k, nx - 1)
        return ix, ix * (ny * nz) + q

    # each x step's indices are made where they are used: made all up front, they stay live
    # in the group=1 kernel (70 instead of 59 registers: fewer warps an SM)
    lab_all = [labels_ref[address(k)[1]] for k in range(run)] if preload else None
    for k0 in range(0, run, group):  # unrolled: straight-line code, the run's x is a scalar
        ixs, addrs = zip(*(address(k) for k in range(k0, min(k0 + group, run))))
        labs = lab_all[k0:k0 + group] if preload else [labels_ref[a] for a in addrs]
        proj = [project(p, centre(p, 0, ix, voxel), y, z, intr=intr, hw=hw,
                        masked_gather=masked_gather, round_asm=round_asm, lean=lean)
                for ix in ixs]
        ds = [load_depth(pix, gather_mask(ok, lab, masked_gather))
              for lab, (_, ok, pix) in zip(labs, proj)]
        for a, lab, d, (zc, ok, _) in zip(addrs, labs, ds, proj):
            out_ref[a] = observe(lab, d, zc, ok, voxel=voxel, lean=lean)


def integrate_rt_pallas(state, depth, rotation, position, fx, fy, cx, cy, *,
                        interpret: bool = False, block: int = BLOCK, run: int = RUN,
                        num_warps: int = WARPS, group: int = GROUP, preload: bool = False,
                        masked_gather: bool = True, round_asm: bool = True, lean: bool = True,
                        static_intrinsics=False):
    """``voxels.integrate_rt(..., zero_is_free=True)`` as the run kernel: one scene (labels
    (X, Y, Z) int8, depth (H, W)); vmap it for batches. The labels go to a fresh buffer
    (aliasing the input would make XLA copy an undonated one first). ``round_asm`` is ignored
    in interpret mode (which cannot run PTX); ``static_intrinsics``: fx..cy are Python
    numbers, compiled in as constants."""
    nx, ny, nz = state.labels.shape
    intr = (fx, fy, cx, cy)
    params = params_row(rotation, position, state.origin,
                        jnp.zeros(4) if static_intrinsics else jnp.stack(intr))
    kernel = functools.partial(
        runs_kernel, shape=(nx, ny, nz), block=block, run=run, group=group, preload=preload,
        voxel=state.voxel, hw=depth.shape,
        intrinsics=tuple(map(float, intr)) if static_intrinsics else None,
        masked_gather=masked_gather, lean=lean, round_asm=round_asm and not interpret)
    return launch(kernel, state, depth, params, block=block, run=run, num_warps=num_warps,
                  interpret=interpret)
