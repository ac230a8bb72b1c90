"""Data parallelism over a 1-D device mesh (axis ``"batch"``) with ``jax.sharding``.

Scenes, samples and episodes are independent, so the mesh splits their leading axis; parameters
and other shared inputs are replicated. Two ways to run on the mesh:

- ``sharded_vmap`` / ``map_sharded``: a per-instance function, vmapped inside ``shard_map``.
  Every device runs the vmapped function on its own slice of B / N instances, with no
  communication: bitwise the program a plain ``jax.jit(jax.vmap(fn))`` runs on those B / N
  instances alone. (Not bitwise a vmap over all B at once: XLA's batched kernels, e.g. the
  small dots of the renderer, round differently at different batch sizes. Callers that need
  the 1-device run's exact bits keep its chunks: see ``datagen._plan``.)
- GSPMD (``jax.jit`` with ``NamedSharding`` in/out shardings, used by training): the batch is
  sharded, reductions over it (the loss mean, BatchNorm statistics) become all-reduces, so
  gradients are averaged over devices and results equal the 1-device run within float rounding.

Multi-host: call ``maybe_initialize_distributed()`` first thing (before any JAX computation);
``jax.devices()`` then lists every host's devices and a mesh over all of them is global.
Host data enters through ``jax.make_array_from_callback`` (each process supplies its own
shards of the same full host array) and leaves through ``to_host``, which all-gathers what a
process cannot address.
"""

from __future__ import annotations

import functools
import os

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

AXIS = "batch"

# Environments in which maybe_initialize_distributed() starts the multi-host runtime: the
# variables that must be set, and the one that holds the process count (must be > 1).
# JAX_COORDINATOR_ADDRESS is JAX's own variable, but jax.distributed.initialize takes the
# process count and id only as arguments: JAX_NUM_PROCESSES / JAX_PROCESS_ID are ours. For
# SLURM and Open MPI, JAX's cluster detection reads the rest (coordinator = first node).
ENVIRONMENTS = {
    "jax": (("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID"),
            "JAX_NUM_PROCESSES"),
    "slurm": (("SLURM_JOB_ID", "SLURM_STEP_NODELIST", "SLURM_NTASKS", "SLURM_PROCID",
               "SLURM_LOCALID"), "SLURM_NTASKS"),
    "ompi": (("OMPI_MCA_orte_hnp_uri", "OMPI_COMM_WORLD_SIZE", "OMPI_COMM_WORLD_RANK"),
             "OMPI_COMM_WORLD_SIZE"),
}


def detect_environment(environ=None) -> str | None:
    """Name of the multi-process launch environment found in ``environ`` (default os.environ):
    "jax", "slurm" or "ompi" (see ``ENVIRONMENTS``), or None. A launch of one process (e.g. an
    interactive ``salloc`` shell, ``SLURM_NTASKS=1``) counts as none."""
    env = os.environ if environ is None else environ
    for name, (needed, count_var) in ENVIRONMENTS.items():
        if all(v in env for v in needed):
            try:
                count = int(env[count_var])
            except ValueError as e:
                raise ValueError(f"{count_var}={env[count_var]!r} is not an integer") from e
            if count > 1:
                return name
    return None


def maybe_initialize_distributed(environ=None) -> bool:
    """Start JAX's multi-host runtime when launched as several processes; returns whether it
    is running. A no-op (False) in a single process, so it is safe to call unconditionally.

    Detects (``ENVIRONMENTS``): ``JAX_COORDINATOR_ADDRESS`` (host:port of process 0) with
    ``JAX_NUM_PROCESSES`` and ``JAX_PROCESS_ID``; a SLURM step with ``SLURM_NTASKS`` > 1 (srun);
    Open MPI's mpirun with ``OMPI_COMM_WORLD_SIZE`` > 1. Must run before any JAX computation
    (also before ``jax.devices()``); raises RuntimeError otherwise.
    """
    if jax.distributed.is_initialized():
        return True
    env = os.environ if environ is None else environ
    name = detect_environment(env)
    if name is None:
        return False
    from jax._src import xla_bridge  # public API has no "backend started?" query

    if xla_bridge.backends_are_initialized():
        raise RuntimeError(f"a multi-process launch ({name}) was detected, but JAX already "
                           f"started its backend in this process; call "
                           f"maybe_initialize_distributed() before any JAX computation")
    if name == "jax":
        jax.distributed.initialize(coordinator_address=env["JAX_COORDINATOR_ADDRESS"],
                                   num_processes=int(env["JAX_NUM_PROCESSES"]),
                                   process_id=int(env["JAX_PROCESS_ID"]))
    else:  # JAX's cluster auto-detection reads the SLURM / Open MPI variables itself
        jax.distributed.initialize(cluster_detection_method=name)
    return True


def make_mesh(devices: int | None = None) -> Mesh:
    """A 1-D mesh (axis "batch") over the first ``devices`` of ``jax.devices()`` (None: all).

    Raises ValueError when ``devices`` is not a positive integer or exceeds
    ``jax.device_count()``, and, with several processes, unless it uses every device (each
    process must own a part of the mesh).
    """
    total = jax.device_count()
    if devices is None:
        devices = total
    if not isinstance(devices, (int, np.integer)) or isinstance(devices, bool) or devices < 1:
        raise ValueError(f"devices must be a positive integer or None, got {devices!r}")
    if devices > total:
        plat = jax.devices()[0].platform
        raise ValueError(f"devices={devices} but only {total} {plat} device(s) are visible (on a "
                         f"CPU, XLA_FLAGS=--xla_force_host_platform_device_count=N before JAX "
                         f"starts makes N host devices)")
    if jax.process_count() > 1 and devices != total:
        raise ValueError(f"with {jax.process_count()} processes the mesh must span all {total} "
                         f"devices, got devices={devices}")
    # Mesh() keeps the Auto axis type (jax.make_mesh defaults to Explicit sharding-in-types)
    return Mesh(np.array(jax.devices()[:int(devices)]), (AXIS,))


def resolve_mesh(devices: int | None = None, mesh: Mesh | None = None) -> Mesh | None:
    """The mesh an API call asked for: ``mesh`` as given, else ``make_mesh(devices)`` when
    ``devices`` is set, else None (the plain single-device path)."""
    if mesh is not None:
        if not isinstance(mesh, Mesh) or mesh.axis_names != (AXIS,):
            raise ValueError(f"mesh must be a 1-D jax.sharding.Mesh with axis {AXIS!r} "
                             f"(make_mesh), got {mesh!r}")
        if devices is not None and int(devices) != mesh.size:
            raise ValueError(f"devices={devices} disagrees with the mesh's {mesh.size} devices")
        return mesh
    return None if devices is None else make_mesh(devices)


def batch_sharding(mesh: Mesh) -> NamedSharding:
    """Leading axis split over the mesh."""
    return NamedSharding(mesh, P(AXIS))


def replicated(mesh: Mesh) -> NamedSharding:
    """A full copy on every device of the mesh."""
    return NamedSharding(mesh, P())


def padded_size(n: int, mesh: Mesh | None) -> int:
    """``n`` rounded up to a multiple of the mesh size (n itself without a mesh)."""
    k = 1 if mesh is None else mesh.size
    return -(-int(n) // k) * k


def pad_batch(tree, size: int):
    """Pad every leaf's leading axis (all of length n <= size) to ``size`` by repeating its
    last entry (a valid instance, so padded work cannot produce NaNs). Returns (tree, n)."""
    leaves = jax.tree_util.tree_leaves(tree)
    if not leaves:
        raise ValueError("pad_batch needs at least one array leaf")
    n = int(np.shape(leaves[0])[0])
    if any(np.shape(x)[0] != n for x in leaves) or not 1 <= n <= size:
        raise ValueError(f"all leaves need the same leading size n with 1 <= n <= {size}, got "
                         f"{[np.shape(x) for x in leaves]}")
    if n == size:
        return tree, n

    def pad(x):
        lib = np if isinstance(x, np.ndarray) else jnp
        return lib.concatenate([x, lib.repeat(x[-1:], size - n, axis=0)], axis=0)

    return jax.tree_util.tree_map(pad, tree), n


def _put(x, sharding):
    if isinstance(x, jax.Array) and x.sharding == sharding:
        return x
    if isinstance(x, jax.Array) and x.is_fully_addressable and sharding.is_fully_addressable:
        return jax.device_put(x, sharding)
    # host data (or a foreign array): every process hands over the slices its devices hold
    x = np.asarray(x)
    return jax.make_array_from_callback(x.shape, sharding, lambda idx: x[idx])


def shard_batch(tree, mesh: Mesh):
    """Place ``tree``'s leaves (NumPy or JAX, leading axis a multiple of the mesh size) split
    over the mesh along the leading axis; pad with ``pad_batch`` first where needed."""
    s = batch_sharding(mesh)
    for x in jax.tree_util.tree_leaves(tree):
        if np.ndim(x) == 0 or np.shape(x)[0] % mesh.size:
            raise ValueError(f"a leading axis of shape {np.shape(x)} does not split over "
                             f"{mesh.size} devices; pad it to a multiple (pad_batch)")
    return jax.tree_util.tree_map(lambda x: _put(x, s), tree)


def replicate(tree, mesh: Mesh):
    """A full copy of ``tree`` (parameters, optimizer state, shared inputs) on every device."""
    s = replicated(mesh)
    return jax.tree_util.tree_map(lambda x: _put(x, s), tree)


def place(args: tuple, mesh: Mesh, in_axes) -> tuple:
    """Arguments placed as ``sharded_vmap(..., in_axes)`` expects: 0 -> ``shard_batch``,
    None -> ``replicate`` (in_axes: one entry per argument)."""
    axes = _axes(in_axes, len(args))
    return tuple(shard_batch(a, mesh) if ax == 0 else replicate(a, mesh)
                 for a, ax in zip(args, axes))


def to_host(tree):
    """NumPy copy of ``tree``; arrays that span other processes' devices are all-gathered."""
    def get(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            from jax.experimental import multihost_utils
            return np.asarray(multihost_utils.process_allgather(x, tiled=True))
        return np.asarray(x)

    return jax.tree_util.tree_map(get, jax.device_get(tree) if jax.process_count() == 1
                                  else tree)


def _axes(in_axes, n: int) -> tuple:
    ok = isinstance(in_axes, (tuple, list)) and len(in_axes) == n
    if not ok or any(a not in (0, None) for a in in_axes):
        raise ValueError(f"in_axes must be a tuple with one entry, 0 or None, per argument"
                         f"{f' ({n})' if n >= 0 else ''}, got {in_axes!r}")
    return tuple(in_axes)


@functools.lru_cache(maxsize=64)
def _build(fn, mesh: Mesh | None, axes: tuple, static: tuple):
    body = jax.vmap(functools.partial(fn, **dict(static)) if static else fn, in_axes=axes)
    if mesh is None:
        return jax.jit(body)
    specs = tuple(P(AXIS) if a == 0 else P() for a in axes)
    # check_vma=False: the body has no collectives, and loops whose carries start as constants
    # would otherwise need explicit pvary annotations
    mapped = jax.shard_map(body, mesh=mesh, in_specs=specs, out_specs=P(AXIS), check_vma=False)
    shard = tuple(batch_sharding(mesh) if a == 0 else replicated(mesh) for a in axes)
    return jax.jit(mapped, in_shardings=shard, out_shardings=batch_sharding(mesh))


def sharded_vmap(fn, mesh: Mesh, in_axes: tuple = (0,), **static):
    """``jax.jit(jax.vmap(partial(fn, **static), in_axes))`` with the batch split over ``mesh``.

    fn: per-instance function of positional arguments; in_axes: one entry per argument, 0
    (batched: leading axis a multiple of ``mesh.size``) or None (shared: replicated); static:
    hashable keyword arguments bound into fn (configs, scorers). Outputs have a leading batch
    axis, split over the mesh. The jitted function is cached per (fn, mesh, in_axes, static),
    so pass a stable fn (a module-level function, not a fresh lambda) to reuse its compile.
    Arguments must be placed as in_axes says (``place``) or be host arrays; ``.lower(*args)``
    works for ahead-of-time compilation.
    """
    if not isinstance(mesh, Mesh):
        raise ValueError(f"mesh must be a jax.sharding.Mesh (make_mesh), got {mesh!r}")
    axes = _axes(in_axes, len(in_axes) if isinstance(in_axes, (tuple, list)) else -1)
    return _build(fn, mesh, axes, tuple(sorted(static.items())))


def map_sharded(fn, tree, mesh: Mesh | None, *shared, **static):
    """``jax.vmap(partial(fn, **static), in_axes=(0,) + (None,) * len(shared))(tree, *shared)``
    computed with ``tree``'s leading axis (n instances) split over ``mesh``.

    tree: pytree of arrays with leading axis n (scenes, keys, ...; a tuple for several batched
    arguments is passed to fn as ONE argument); shared: replicated arguments (params, policy).
    n need not divide the device count: the batch is padded by repeating its last instance and
    the padding is dropped from the outputs. mesh None: the plain vmap on the default device.
    Returns JAX arrays with leading axis n. Bitwise, device d's outputs equal a plain
    jit(vmap) over its own chunk of the padded batch; against one vmap over all n they agree
    up to float rounding (XLA's batched kernels are not bitwise batch-size invariant).
    """
    axes = (0,) + (None,) * len(shared)
    if mesh is None:
        return _build(fn, None, axes, tuple(sorted(static.items())))(tree, *shared)
    padded, n = pad_batch(tree, padded_size(jax.tree_util.tree_leaves(tree)[0].shape[0], mesh))
    out = sharded_vmap(fn, mesh, axes, **static)(*place((padded,) + shared, mesh, axes))
    if n == padded_size(n, mesh):
        return out
    return jax.tree_util.tree_map(lambda x: x[:n], out)


__all__ = ["AXIS", "ENVIRONMENTS", "batch_sharding", "detect_environment", "make_mesh",
           "map_sharded", "maybe_initialize_distributed", "pad_batch", "padded_size", "place",
           "replicate", "replicated", "resolve_mesh", "shard_batch", "sharded_vmap", "to_host"]
