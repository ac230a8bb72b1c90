"""Lowered programs kept on disk beside JAX's persistent compilation cache (``jax.export``), so
that a warm start skips tracing and lowering.

JAX's persistent cache keys a compiled executable by the lowered module: a process that finds
its executable there has traced and lowered the program first all the same, which for the
episode program is 10-15 s of Python on a 2-core CPU at every start. ``lower`` keys a program by
this library's source, JAX's version, the backend, the static arguments and the argument
shapes; on a hit it deserializes the exported StableHLO (``jax.export``) instead of tracing, and
the compile that follows finds its executable in the persistent cache. It is on exactly while
the persistent cache is (``jax_compilation_cache_dir``: the CLI sets it), in its ``programs/``
folder; a program that cannot be exported is lowered as usual.
"""

from __future__ import annotations

import functools
import hashlib
import os
import pickle

import jax

from lgas_jax._src.runtime import fileio

_FORMAT = "lgas-exported-1"


def cache_dir() -> str | None:
    """The folder of the exported programs, or None (the persistent cache is off)."""
    base = jax.config.jax_compilation_cache_dir
    return os.path.join(base, "programs") if base else None


@functools.cache
def source_digest() -> str:
    """sha256 over this library's Python sources: a changed line is another program."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    h = hashlib.sha256()
    for folder, dirs, files in os.walk(root):
        dirs.sort()
        for name in sorted(f for f in files if f.endswith(".py")):
            path = os.path.join(folder, name)
            h.update(os.path.relpath(path, root).encode())
            with open(path, "rb") as f:
                h.update(f.read())
    return h.hexdigest()


def program_key(name: str, static: dict, leaves, in_tree) -> str:
    """sha256 naming one program: the function's name, the static arguments (their repr),
    the arguments' tree, shapes and dtypes, the source, JAX and the backend."""
    import jaxlib

    parts = (_FORMAT, name, sorted((k, repr(v)) for k, v in static.items()), repr(in_tree),
             [(tuple(x.shape), str(x.dtype), bool(getattr(x, "weak_type", False)))
              for x in leaves],
             source_digest(), jax.__version__, jaxlib.__version__, jax.default_backend(),
             bool(jax.config.jax_enable_x64))
    return hashlib.sha256(repr(parts).encode()).hexdigest()


class _FlatCompiled:
    """An executable of the flattened program, called with the original (pytree) arguments."""

    def __init__(self, exe, out_tree):
        self._exe, self._out_tree = exe, out_tree

    def __call__(self, *args):
        return jax.tree_util.tree_unflatten(self._out_tree,
                                            self._exe(*jax.tree_util.tree_leaves(args)))


class _FlatLowered:
    """``jax.jit(exported.call)`` lowered on the flat arguments; ``compile`` as ``Lowered``'s."""

    def __init__(self, exported, leaves, out_tree):
        self._lowered = jax.jit(exported.call).lower(*leaves)
        self._out_tree = out_tree

    def compile(self, compiler_options=None):
        return _FlatCompiled(self._lowered.compile(compiler_options=compiler_options),
                             self._out_tree)


def lower(jitted, args, static: dict, name: str):
    """``jitted.lower(*args, **static)``, or the same program from the disk cache (see the
    module doc): an object whose ``compile(compiler_options=...)`` gives an executable called as
    ``exe(*args)``. args may be abstract (``jax.ShapeDtypeStruct`` leaves)."""
    folder = cache_dir()
    if folder is None:
        return jitted.lower(*args, **static)
    leaves, in_tree = jax.tree_util.tree_flatten(args)
    path = os.path.join(folder, program_key(name, static, leaves, in_tree) + ".exported")
    if os.path.exists(path):
        try:
            with open(path, "rb") as f:
                blob, out_tree = pickle.load(f)
            return _FlatLowered(jax.export.deserialize(blob), leaves, out_tree)
        except Exception:  # a damaged or foreign entry: lowered anew below, and replaced
            pass
    box = []

    def flat(*xs):
        out = jitted(*jax.tree_util.tree_unflatten(in_tree, xs), **static)
        out_leaves, out_tree = jax.tree_util.tree_flatten(out)
        box.append(out_tree)
        return out_leaves

    abstract = [jax.ShapeDtypeStruct(x.shape, x.dtype) for x in leaves]
    try:
        import flatbuffers  # noqa: F401  (what jax.export serializes with)

        exported = jax.export.export(jax.jit(flat))(*abstract)
        blob = exported.serialize()
    except Exception:  # e.g. a custom call without export guarantees: no cache for it
        return jitted.lower(*args, **static)
    try:
        os.makedirs(folder, exist_ok=True)
        fileio.atomic_write_bytes(path, pickle.dumps((blob, box[0])))
    except OSError:  # a read-only or full cache folder costs the next start a trace, no more
        pass
    return _FlatLowered(exported, leaves, box[0])
