"""Voxel integration (the rule of ``voxels.integrate_rt``, zero_is_free) as one Pallas Triton
kernel for CUDA GPUs: projection, depth gather and label update in one pass over the grid.

A program takes ``BLOCK`` consecutive (y, z) storage positions (lanes along z: contiguous label
bytes in the (X, Y, Z) storage) times a run of ``RUN`` voxels along x, so the division into
(y, z), their centres and the scene's parameters are paid once a run; the round to even is one
``cvt.rni``; the depth is read only where it can change the label. The float operations a voxel
are those of ``integrate_rt``, so the labels are the same (tests: interpret mode on the CPU).
BENCHMARKS.md has its speed against the XLA fusion; bench/integrate_variants.py holds the
forms this one was chosen from.

One scene: ``jax.vmap`` adds the batch as a grid axis.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from lgas_jax._src.sensing.labels import FREE, OCCUPIED, OUTSIDE

BLOCK, RUN, WARPS = 128, 25, 1  # (y, z) positions, x run, warps a program: fewest SASS a voxel


def round_half_even(x):
    """jnp.round (half to even), which Pallas Triton does not lower; x - floor(x) is exact."""
    fl = jnp.floor(x)
    frac = x - fl
    odd = (fl - 2.0 * jnp.floor(fl * 0.5)) == 1.0
    return fl + jnp.where((frac > 0.5) | ((frac == 0.5) & odd), 1.0, 0.0)


def round_even_asm(x):
    """jnp.round (half to even) in one PTX instruction (``cvt.rni``); GPU only."""
    from jax.experimental.pallas import triton as plgpu

    return plgpu.elementwise_inline_asm(
        "cvt.rni.f32.f32 $0, $1;", args=[x], constraints="=r,r", pack=1,
        result_shape_dtypes=[jax.ShapeDtypeStruct(x.shape, x.dtype)])[0]


def params_row(rotation, position, origin, intrinsics):
    """(32,) float32: rotation (9, row-major), camera position (3), grid origin (3),
    fx, fy, cx, cy, zero pad (Triton wants power-of-2 vectors; the kernel reads scalars)."""
    return jnp.concatenate([jnp.asarray(rotation, jnp.float32).reshape(9),
                            jnp.asarray(position, jnp.float32).reshape(3),
                            jnp.asarray(origin, jnp.float32).reshape(3),
                            jnp.asarray(intrinsics, jnp.float32).reshape(4),
                            jnp.zeros((13,), jnp.float32)])


def centre(p, axis, i, voxel):
    """Voxel-centre coordinate minus the camera's along ``axis`` for grid indices ``i`` (int32),
    from the parameter scalars ``p`` (``params_row``); as ``voxels._axis_centers``."""
    return p[12 + axis] + (i.astype(jnp.float32) + 0.5) * voxel - p[9 + axis]


def project(p, x, y, z, *, intr, hw, rnd):
    """Camera depth ``z``, in-image mask and flat pixel index of voxels whose centres minus the
    camera are (x, y, z). The pixel tests run on the rounded floats (exact below 2**24) and the
    index is not clipped: a lane outside the image reads nothing (its gather is masked)."""
    fx, fy, cx, cy = intr
    height, width = hw
    pcx, pcy, z = (x * p[c] + y * p[3 + c] + z * p[6 + c] for c in range(3))
    zs = jnp.where(z > 1e-6, z, 1e-6)
    ur, vr = rnd(fx * pcx / zs + cx), rnd(fy * pcy / zs + cy)
    in_img = (ur >= 0) & (ur < width) & (vr >= 0) & (vr < height) & (z > 1e-3)
    return z, in_img, (vr * width + ur).astype(jnp.int32)


def observe(lab, d, z, in_img, *, voxel):
    """The updated labels from the gathered depth ``d`` (``integrate_rt``'s rule), as
    max(lab, obs | lab >> 31) in int32: OUTSIDE = -1 is all ones, so it absorbs obs."""
    d = jnp.where(d > 0, d, jnp.inf)
    half = voxel / 2
    occupied = in_img & (jnp.abs(z - d) <= half)
    free = in_img & (z < d - half)
    lab32 = lab.astype(jnp.int32)
    obs = occupied.astype(jnp.int32) * OCCUPIED + free.astype(jnp.int32) * FREE
    return jnp.maximum(lab32, obs | (lab32 >> 31)).astype(jnp.int8)


def runs_kernel(params_ref, depth_ref, labels_ref, out_ref, *, shape, block, run, voxel, hw,
                rnd):
    """One program: ``block`` (y, z) positions times a run of ``run`` voxels along x, one scene.
    Refs: params (32,) (``params_row``), depth (H*W,), labels and out (X*Y*Z,) int8. Label
    addresses are clamped, not masked: a mask makes Triton vectorize the label bytes in a
    layout of their own and convert it through shared memory (twice the instructions)."""
    from jax.experimental import pallas as pl
    from jax.experimental.pallas import triton as plgpu

    blk, xr = pl.program_id(0), pl.program_id(1)
    nx, ny, nz = shape
    q = jnp.minimum(blk * block + jnp.arange(block, dtype=jnp.int32), ny * nz - 1)
    iy, iz = jax.lax.div(q, nz), jax.lax.rem(q, nz)
    p = [params_ref[j] for j in range(19)]
    y, z = centre(p, 1, iy, voxel), centre(p, 2, iz, voxel)
    for k in range(run):  # unrolled: straight-line code, the run's x is a scalar
        ix = jnp.minimum(xr * run + k, nx - 1)
        addr = ix * (ny * nz) + q
        lab = labels_ref[addr]
        zc, ok, pix = project(p, centre(p, 0, ix, voxel), y, z, intr=tuple(p[15:19]), hw=hw,
                              rnd=rnd)
        # read the depth only where it can change the label: in view, inside the shelf
        d = plgpu.load(depth_ref.at[pix], mask=ok & (lab != OUTSIDE), other=0.0)
        out_ref[addr] = observe(lab, d, zc, ok, voxel=voxel)


def integrate_rt_pallas(state, depth, rotation, position, fx, fy, cx, cy, *,
                        interpret: bool = False):
    """``voxels.integrate_rt(..., zero_is_free=True)`` as the run kernel: one scene (labels
    (X, Y, Z) int8, depth (H, W)); vmap it for batches. The labels go to a fresh buffer
    (aliasing the input would make XLA copy an undonated one first). Interpret mode (CPU)
    rounds with ``round_half_even``, since it cannot run PTX."""
    nx, ny, nz = state.labels.shape
    params = params_row(rotation, position, state.origin, jnp.stack((fx, fy, cx, cy)))
    kernel = functools.partial(
        runs_kernel, shape=(nx, ny, nz), block=BLOCK, run=RUN, voxel=state.voxel,
        hw=depth.shape, rnd=round_half_even if interpret else round_even_asm)
    return launch(kernel, state, depth, params, block=BLOCK, run=RUN, num_warps=WARPS,
                  interpret=interpret)


def launch(kernel, state, depth, params, *, block, run, num_warps, interpret):
    """Run a run kernel over one scene's grid: programs of ``block`` (y, z) positions times
    ``run`` x voxels; the labels go to a fresh buffer (aliasing the input would make XLA copy
    an undonated one first)."""
    from jax.experimental import pallas as pl
    from jax.experimental.pallas import triton as plgpu

    nx, ny, nz = state.labels.shape
    out = pl.pallas_call(
        kernel, grid=(pl.cdiv(ny * nz, block), pl.cdiv(nx, run)),
        out_shape=jax.ShapeDtypeStruct((nx * ny * nz,), jnp.int8),
        interpret=interpret,
        compiler_params=plgpu.CompilerParams(num_warps=num_warps),  # Triton, not Mosaic GPU
    )(params, jnp.asarray(depth, jnp.float32).reshape(-1), state.labels.reshape(-1))
    return state.replace(labels=out.reshape(state.labels.shape))
