"""Pallas (Triton) kernels for voxel integration, candidates from the GPU study
(bench/integrate_forms.py). XLA:GPU writes the gathered depth of every voxel to memory before
the label pass reads it back; here one program does projection, depth gather and label update,
so each voxel's label is read and written once and nothing else goes through memory. On the
H100 that did not make it faster (1.04-1.10x at 1024 scenes, 0.83x at 4096; BENCHMARKS.md):
the bytes are not what bounds this kernel. Variants: visiting order, (yz, x) tiles, warps, and
a depth read masked to the voxels that need it. Same rule as ``voxels.integrate_rt``
(zero_is_free=True), written with the same float operations; ``interpret=True`` runs it on a
CPU for the label check.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as plgpu

import integrate_variants as G  # noqa: E402 (bench/ on sys.path)
from lgas_jax._src.sensing import voxels as V
from lgas_jax._src.geometry.camera import look_at_rotation

BLOCK = 1024


def _voxel_index(off, shape, order):
    """Grid indices (ix, iy, iz) of the voxels at positions ``off`` in the program order:
    "xyz" = storage order (z fastest); "yzx" = x fastest, so the lanes of a warp run along the
    camera's depth axis, hit (nearly) the same pixel and gather it coalesced, while the z
    neighbours in the same program still fill each label sector. off >= 0: truncating lax.div/rem
    equal // and % (and lower to Triton without sign handling)."""
    nx, ny, nz = shape
    div, rem = jax.lax.div, jax.lax.rem
    if order == "xyz":
        return div(off, ny * nz), rem(div(off, nz), ny), rem(off, nz)
    if order == "yzx":
        return rem(off, nx), div(off, nx * nz), rem(div(off, nx), nz)
    raise ValueError(f"order must be 'xyz' or 'yzx', got {order!r}")


def _new_labels(params_ref, depth_ref, b, ix, iy, iz, lab, *, voxel, intr, hw,
                masked_gather=False, round_asm=False):
    """The rule of ``voxels.integrate_rt`` for voxels (ix, iy, iz) (int32, any one shape) with
    labels ``lab`` of scene ``b`` (``integrate_gpu.labels_at``): the updated labels.
    masked_gather: read the depth only where it can change the label (in view and inside the
    shelf: about 38% of the voxels of a batch, half the grid lies outside smaller shelves).
    round_asm: one-instruction round (the caller passes False in interpret mode)."""
    p = [params_ref[b, j] for j in range(15)]  # scalar loads: Triton wants power-of-2 vectors

    load_depth = lambda pix, mask: G.gather(depth_ref, (b, pix), mask)  # noqa: E731
    x, y, z = (G.centre(p, a, i, voxel) for a, i in enumerate((ix, iy, iz)))
    return G.labels_at(p, load_depth, x, y, z, lab, voxel=voxel, intr=intr, hw=hw,
                       masked_gather=masked_gather, round_asm=round_asm)


def _label_address(ix, iy, iz, shape, storage):
    """Flat label offset of voxel (ix, iy, iz) in a grid stored in ``storage`` order ("xyz":
    (X, Y, Z) arrays, z fastest; "yzx": (Y, Z, X), x fastest)."""
    nx, ny, nz = shape
    if storage == "xyz":
        return (ix * ny + iy) * nz + iz
    if storage == "yzx":
        return (iy * nz + iz) * nx + ix
    raise ValueError(f"storage must be 'xyz' or 'yzx', got {storage!r}")


def to_storage(labels, storage: str):
    """(B, X, Y, Z) labels in ``storage`` order ("yzx": (B, Y, Z, X)); NumPy or JAX arrays."""
    return labels.transpose(0, 2, 3, 1) if storage == "yzx" else labels


def from_storage(labels, storage: str):
    """``to_storage`` undone: (B, X, Y, Z) labels."""
    return labels.transpose(0, 3, 1, 2) if storage == "yzx" else labels


def _kernel(params_ref, depth_ref, labels_ref, out_ref, *, shape, block, order, storage,
            **rule):
    """``block`` voxels a program, a flat range in ``order``, labels stored in ``storage``
    order (``_label_address``)."""
    b, blk = pl.program_id(0), pl.program_id(1)
    nx, ny, nz = shape
    n = nx * ny * nz
    off = blk * block + jnp.arange(block, dtype=jnp.int32)
    # The tail's extra lanes redo the last voxel and store the same value there: unmasked, since
    # the output is a fresh buffer and a masked lane of interpret mode writes it uninitialized.
    off = jnp.minimum(off, n - 1)
    ix, iy, iz = _voxel_index(off, shape, order)
    # visited in storage order the address is the offset itself, written so that Triton sees the
    # label bytes of a program as one contiguous range
    addr = off if order == storage else _label_address(ix, iy, iz, shape, storage)
    out_ref[b, addr] = _new_labels(params_ref, depth_ref, b, ix, iy, iz, labels_ref[b, addr],
                                   **rule)


def _tiled_kernel(params_ref, depth_ref, labels_ref, out_ref, *, shape, tile, **rule):
    """A (BYZ, BX) tile a program: BX consecutive x (the camera's depth axis: lanes along it
    gather the same pixels) times BYZ consecutive (y, z) storage positions (contiguous label
    bytes). The label addresses stay visibly contiguous along the tile's first axis (no clip on
    it, a mask instead), so Triton may give the label load and store a layout of their own."""
    b, bx, byz = pl.program_id(0), pl.program_id(1), pl.program_id(2)
    nx, ny, nz = shape
    tyz, tx = tile
    ix = jnp.minimum(bx * tx + jnp.arange(tx, dtype=jnp.int32), nx - 1)[None, :]
    iyz = byz * tyz + jnp.arange(tyz, dtype=jnp.int32)[:, None]
    ok = jnp.broadcast_to(iyz < ny * nz, (tyz, tx))
    addr = ix * (ny * nz) + iyz
    iyz_in = jnp.minimum(iyz, ny * nz - 1)
    iy, iz = jax.lax.div(iyz_in, nz), jax.lax.rem(iyz_in, nz)
    ix, iy, iz = (jnp.broadcast_to(i, (tyz, tx)) for i in (ix, iy, iz))
    lab = plgpu.load(labels_ref.at[b, addr], mask=ok, other=0)
    plgpu.store(out_ref.at[b, addr],
                _new_labels(params_ref, depth_ref, b, ix, iy, iz, lab, **rule), mask=ok)


def _rows_kernel(params_ref, depth_ref, labels_ref, out_ref, *, shape, rows, storage, **rule):
    """A (rows, P) block a program: ``rows`` whole rows of the contiguous storage axis s2
    (padded to P, the next power of 2, masked), storage axes (s0, s1, s2) = (x, y, z) for
    "xyz" and (y, z, x) for "yzx". The index along s2 is an ``arange`` of its own and the row's
    (s0, s1) is divided out once per row, not once a voxel, and Triton computes a voxel-centre
    coordinate once per distinct index a thread holds; the float operations per voxel are the
    other forms'."""
    b, blk = pl.program_id(0), pl.program_id(1)
    nx, ny, nz = shape
    axes = "xyz" if storage == "xyz" else "yzx"
    n = dict(x=nx, y=ny, z=nz)
    n0, n1, n2 = (n[a] for a in axes)
    p2 = 1 << (n2 - 1).bit_length()
    row = (blk * rows + jnp.arange(rows, dtype=jnp.int32))[:, None]
    j2 = jnp.arange(p2, dtype=jnp.int32)[None, :]
    ok = (row < n0 * n1) & (j2 < n2)
    row_in = jnp.minimum(row, n0 * n1 - 1)
    idx = dict(zip(axes, (jax.lax.div(row_in, n1), jax.lax.rem(row_in, n1), j2)))
    addr = row * n2 + j2
    lab = plgpu.load(labels_ref.at[b, addr], mask=ok, other=V.OUTSIDE)
    new = _new_labels(params_ref, depth_ref, b, idx["x"], idx["y"], idx["z"], lab, **rule)
    plgpu.store(out_ref.at[b, addr], new, mask=ok)


@functools.partial(jax.jit, static_argnames=("cam", "interpret", "block", "order",
                                             "num_warps", "tile", "masked_gather", "storage",
                                             "round_asm", "rows", "run", "lean",
                                             "traced_intrinsics", "group",
                                             "preload"))
def integrate_batch(states: V.VoxelState, depths, views, cam, interpret: bool = False,
                    block: int = BLOCK, order: str = "xyz", num_warps: int = 4,
                    tile: tuple | None = None, masked_gather: bool = False,
                    storage: str = "xyz", round_asm: bool = False,
                    rows: int | None = None, run: int | None = None, lean: bool = False,
                    traced_intrinsics: bool = False, group: int = 1, preload: bool = False):
    """``jax.vmap(voxels.integrate)`` (zero_is_free=True) as one Pallas call, ``block``
    voxels (a power of 2) a program, visited in ``order`` (see ``_voxel_index``); or, with
    ``tile`` = (BYZ, BX) (powers of 2), one such tile a program (``_tiled_kernel``);
    ``masked_gather``, ``round_asm``: see ``_new_labels`` (``round_asm`` is ignored in
    interpret mode). ``rows`` (a power of 2): one ``_rows_kernel`` block a program
    instead; ``run``: ``block`` (y, z) positions times ``run`` voxels along x a program
    (``integrate_gpu.runs_kernel``, the library's; ``lean``, ``group``, ``preload`` there;
    ``traced_intrinsics``: the intrinsics read from the parameters, as the library does).
    ``storage="yzx"``: the labels are stored (B, Y, Z, X), x fastest (the
    camera's depth axis: a warp's lanes then gather the same few pixels and touch contiguous
    label bytes), and so is the result; the study's bound on changing the grid's layout.
    The labels go to a new buffer: aliasing them to the input would make XLA copy the
    (undonated) input first, one more pass over the grid.

    states: a batch of B VoxelStates (labels (B, X, Y, Z)); depths (B, H, W); views (B, 6).
    """
    if storage not in ("xyz", "yzx"):
        raise ValueError(f"storage must be 'xyz' or 'yzx', got {storage!r}")
    if storage == "yzx" and tile is not None:
        raise ValueError("tile forms read (X, Y, Z) storage only")
    bsz, *shape = states.labels.shape
    if storage == "yzx":
        shape = [shape[2], shape[0], shape[1]]
    n = shape[0] * shape[1] * shape[2]
    rot = jax.vmap(look_at_rotation)(jnp.asarray(views, jnp.float32))
    params = jnp.concatenate([rot.reshape(bsz, 9), views[:, :3], states.origin,
                              jnp.zeros((bsz, 1), jnp.float32)], 1)  # (B, 16)
    hw = depths.shape[1:]
    rule = dict(shape=tuple(shape), voxel=states.voxel, intr=cam.intrinsics, hw=hw,
                masked_gather=masked_gather, round_asm=round_asm and not interpret)
    if run is not None:  # the library's kernel (lgas_jax/_src/sensing/integrate_gpu.py), vmapped
        if storage != "xyz":
            raise ValueError("run forms read (X, Y, Z) storage only")
        one = functools.partial(G.integrate_rt_pallas, interpret=interpret, block=block,
                                run=run, num_warps=num_warps, group=group, preload=preload,
                                masked_gather=masked_gather,
                                round_asm=round_asm, lean=lean,
                                static_intrinsics=not traced_intrinsics)
        return jax.vmap(one, in_axes=(0, 0, 0, 0) + (None,) * 4)(
            states, depths, rot, views[:, :3], *cam.intrinsics)
    if lean:
        raise ValueError("lean is a form of the run kernel only")
    if rows is not None:
        kernel = functools.partial(_rows_kernel, rows=rows, storage=storage, **rule)
        n2 = shape[2] if storage == "xyz" else shape[0]
        grid = (bsz, pl.cdiv(n // n2, rows))
    elif tile is None:
        kernel = functools.partial(_kernel, block=block, order=order, storage=storage, **rule)
        grid = (bsz, pl.cdiv(n, block))
    else:
        kernel = functools.partial(_tiled_kernel, tile=tuple(tile), **rule)
        grid = (bsz, pl.cdiv(shape[0], tile[1]), pl.cdiv(shape[1] * shape[2], tile[0]))
    out = pl.pallas_call(
        kernel, grid=grid,
        out_shape=jax.ShapeDtypeStruct((bsz, n), jnp.int8),
        interpret=interpret,
        compiler_params=plgpu.CompilerParams(num_warps=num_warps),  # Triton, not Mosaic GPU
    )(params, depths.reshape(bsz, -1), states.labels.reshape(bsz, n))
    return states.replace(labels=out.reshape(states.labels.shape))
