"""Lowered programs kept on disk beside JAX's persistent compilation cache (``jax.export``), so
that a warm start skips tracing and lowering; and the rules that keep that folder private.

JAX's persistent cache keys a compiled executable by the lowered module: a process that finds
its executable there has traced and lowered the program first all the same, which for the
episode program is 10-15 s of Python on a 2-core CPU at every start. ``lower`` keys a program by
this library's source, JAX's and jaxlib's versions, the backend and device model, the static
arguments and the argument shapes; on a hit it deserializes the exported StableHLO
(``jax.export``) instead of tracing, and the compile that follows finds its executable in the
persistent cache. It is on exactly while the persistent cache is (``jax_compilation_cache_dir``:
the CLI sets it) and that folder is private (``folder_problem``), in its ``programs/`` folder.
The GPU's Triton kernels are exported too (``SAME_VERSION_CUSTOM_CALLS``); a program that still
cannot be exported is lowered as usual, with one warning.

The folder holds XLA executables, native code that JAX loads and runs: whoever can write there
runs code in this process. So it is treated as ssh treats ``~/.ssh``: created 0700, and not
used when it, or a folder above it, can be written by another user (``folder_problem``).
Nothing here unpickles: an entry is a checksummed header, the output tree as JSON (built-in
containers and pytree classes this process has already imported, looked up by name) and the
exported program's own serialization. An entry that fails any check (another user's file, a
bad checksum, another key, an unknown class) is ignored, lowered anew and replaced.

``counts()`` tallies, for this process, the persistent cache's requests and hits (JAX's
monitoring events) and this cache's loads and exports: run.json records them, the tests count
with them.
"""

from __future__ import annotations

import collections
import functools
import hashlib
import json
import os
import stat
import sys
import threading
import time
import warnings

import jax
from jax import monitoring

from lgas_jax._src.runtime import fileio

_FORMAT = "lgas-exported-2"
_MAGIC = b"lgas-exported-2\n"

# JAX's events -> our names (jax._src.compiler records them for every compile that uses the
# persistent cache; a request without a hit compiled anew and wrote its entry)
_JAX_EVENTS = {"/jax/compilation_cache/compile_requests_use_cache": "xla_requests",
               "/jax/compilation_cache/cache_hits": "xla_hits"}
# durations: every XLA compile or cache load (hits included), and the loads of the hits
_JAX_DURATIONS = {"/jax/core/compile/backend_compile_duration": "xla_seconds",
                  "/jax/compilation_cache/cache_retrieval_time_sec": "xla_load_seconds"}
_COUNTS: collections.Counter = collections.Counter()
_COUNTS_LOCK = threading.Lock()  # compiles run in worker threads (runner.start_precompile)


def _count(name: str, n=1) -> None:
    with _COUNTS_LOCK:
        _COUNTS[name] += n


def _on_event(event: str, **kwargs) -> None:
    if event in _JAX_EVENTS:
        _count(_JAX_EVENTS[event])


def _on_duration(event: str, seconds: float, **kwargs) -> None:
    if event in _JAX_DURATIONS:
        _count(_JAX_DURATIONS[event], float(seconds))


monitoring.register_event_listener(_on_event)
monitoring.register_event_duration_secs_listener(_on_duration)

_COUNTERS = ("xla_requests", "xla_hits", "programs_loaded", "programs_exported",
             "programs_not_exported", "episode_programs")
_SECONDS = ("xla_seconds", "xla_load_seconds", "programs_load_seconds", "programs_trace_seconds")


def counts(since: dict | None = None) -> dict:
    """This process's compile-cache tallies so far (since: less an earlier ``counts()``, e.g.
    those of one command): xla_requests / xla_hits (compiles that asked
    JAX's persistent cache / found their executable there), programs_loaded / programs_exported
    (programs read from / written to ``programs/``), programs_not_exported (lowered as usual:
    not exportable, or their output tree not storable); and seconds, summed over threads:
    xla_seconds in XLA (compiles and cache loads), xla_load_seconds of the loads,
    programs_load_seconds reading programs back, programs_trace_seconds tracing them."""
    since = since or {}
    with _COUNTS_LOCK:
        return ({k: int(_COUNTS[k]) - since.get(k, 0) for k in _COUNTERS}
                | {k: round(float(_COUNTS[k]) - since.get(k, 0.0), 3) for k in _SECONDS})


def note_episode_program() -> None:
    """Count one episode program compiled (evaluation/runner.py), for ``counts()``."""
    _count("episode_programs")


# ---------------------------------------------------------------------------------------------
# a private folder


def folder_problem(path) -> str | None:
    """Why the compile-cache folder ``path`` must not be used, as one sentence that names the
    folder at fault and the fix, or None when it is private (or does not exist yet).

    The rules are ssh's for ``~/.ssh`` (StrictModes): the folder, and every folder above it up
    to ``/``, must be owned by this user (or root, above it) and not writable by group or
    others. A folder above it that others may write but that has the sticky bit (``/tmp``) is
    allowed: there they cannot rename or remove what is ours. Entries that the folder holds
    are checked where they are read (``lower``)."""
    if not hasattr(os, "getuid"):  # no POSIX owners and modes to check
        return None
    uid = os.getuid()
    real = os.path.realpath(os.fspath(path))  # a link is judged by where it leads
    if not os.path.exists(real):
        return None
    where = real if real == os.path.abspath(os.fspath(path)) else f"{real} (from {path})"
    st = os.stat(real)
    if st.st_uid != uid:
        return (f"{where} is owned by {_owner(st.st_uid)}, not by you: remove it (it is made "
                f"again, private) or set LGAS_COMPILE_CACHE to a folder of yours")
    if st.st_mode & 0o022:
        return (f"{where} is writable by group or others: run `chmod 700 {real}` to use it, "
                f"or set LGAS_COMPILE_CACHE to a private folder")
    for sub in SUBFOLDERS:  # made by us or by XLA inside it; each must be private too
        s = os.path.join(real, sub)
        if os.path.isdir(s):
            sst = os.stat(s)
            what = ("writable by group or others" if sst.st_uid == uid
                    else f"owned by {_owner(sst.st_uid)}")
            if sst.st_uid != uid or sst.st_mode & 0o022:
                return f"{s} is {what}: remove it (it is made again, private) to use {real}"
    d = os.path.dirname(real)
    while True:
        try:
            st = os.stat(d)
        except OSError as e:
            return f"{d}, above the compile cache {real}, cannot be checked ({e.strerror})"
        if st.st_uid not in (uid, 0):
            return (f"{d}, above the compile cache {real}, is owned by {_owner(st.st_uid)}: "
                    f"set LGAS_COMPILE_CACHE to a folder of yours")
        if st.st_mode & 0o022 and not st.st_mode & stat.S_ISVTX:
            return (f"{d}, above the compile cache {real}, is writable by group or others: run "
                    f"`chmod go-w {d}` or set LGAS_COMPILE_CACHE to a private folder")
        parent = os.path.dirname(d)
        if parent == d:
            return None
        d = parent


# the folders inside the cache folder: our programs, and XLA's autotuning results on a GPU
# (jax_persistent_cache_enable_xla_caches)
SUBFOLDERS = ("programs", "xla_gpu_per_fusion_autotune_cache_dir")


def _owner(uid: int) -> str:
    try:
        import pwd

        return f"{pwd.getpwuid(uid).pw_name} (uid {uid})"
    except (ImportError, KeyError):
        return f"uid {uid}"


def make_private(path) -> None:
    """Create the folder ``path`` and the missing folders above it, each 0700 (``os.makedirs``
    gives the folders above the mode of the umask). An existing folder is left as it is."""
    path = os.path.abspath(os.fspath(path))
    missing = []
    while not os.path.exists(path):
        missing.append(path)
        path = os.path.dirname(path)
    for p in reversed(missing):
        try:
            os.mkdir(p, 0o700)
        except FileExistsError:  # another process made it meanwhile: folder_problem judges it
            continue
        os.chmod(p, 0o700)  # the umask may have taken bits from mkdir's mode, never added


_WARNED: set = set()


def cache_dir() -> str | None:
    """The folder of the exported programs, or None (the persistent cache is off, or its folder
    is not private: then a warning, once per folder)."""
    base = jax.config.jax_compilation_cache_dir
    if not base:
        return None
    problem = folder_problem(base)
    if problem is not None:
        if base not in _WARNED:
            _WARNED.add(base)
            warnings.warn(f"lowered programs not cached: {problem}", stacklevel=2)
        return None
    return os.path.join(base, "programs")


# ---------------------------------------------------------------------------------------------
# keys and entries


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
    the arguments' tree, shapes and dtypes, the source, JAX, the backend and the device model
    (a GPU kernel in the program is compiled for it, see ``SAME_VERSION_CUSTOM_CALLS``)."""
    import jaxlib

    parts = (_FORMAT, name, sorted((k, repr(v)) for k, v in static.items()), repr(in_tree),
             [(tuple(x.shape), str(x.dtype), bool(getattr(x, "weak_type", False)))
              for x in leaves],
             source_digest(), jax.__version__, jaxlib.__version__, jax.default_backend(),
             _device_model(), bool(jax.config.jax_enable_x64))
    return hashlib.sha256(repr(parts).encode()).hexdigest()


def _device_model() -> str:
    """The default device's kind and, on a GPU, its compute capability: a folder shared by
    hosts with other GPUs must not hand one a kernel built for another."""
    d = jax.devices()[0]
    return f"{d.device_kind} {getattr(d, 'compute_capability', '')}".strip()


# Custom calls that jax.export refuses by default, their payload (Triton IR, or a Triton
# kernel compiled for this GPU) having no promise to load under another jax or jaxlib. An entry
# is read back only by the same jax, jaxlib, backend and device model (``program_key``), so
# these may be stored. On a GPU host every episode program holds one: the voxel integration's
# Pallas Triton kernel (sensing/integrate_gpu.py), "__gpu$xla.gpu.triton" up to jaxlib 0.10.2
# and "triton_kernel_call_ffi" after. Refused, no episode program was stored on a GPU, and
# every start, warm ones too, traced each twice (the refused export, then the plain lowering).
# A Python callback, whose call holds an index into this process, stays refused: such a
# program is not stored.
SAME_VERSION_CUSTOM_CALLS = ("__gpu$xla.gpu.triton", "triton_kernel_call_ffi",
                             "triton_kernel_call")


def export(fn, abstract, platforms=None):
    """``jax.export.export(fn)(*abstract)`` with the custom calls of
    ``SAME_VERSION_CUSTOM_CALLS`` allowed; platforms: as jax.export's (default: this backend)."""
    checks = [jax.export.DisabledSafetyCheck.custom_call(t) for t in SAME_VERSION_CUSTOM_CALLS]
    return jax.export.export(fn, platforms=platforms, disabled_checks=checks)(*abstract)


class _Unstorable(ValueError):
    """A pytree node (or its auxiliary data) that the JSON form of a tree cannot hold."""


_BUILTIN_TYPES = {"tuple": tuple, "list": list, "dict": dict, "None": type(None)}


def _encode_aux(v):
    """A node's auxiliary data (dict keys, a dataclass's static fields) as tagged JSON."""
    if v is None or isinstance(v, (bool, str)):
        return v
    if isinstance(v, int):  # exact: an int stays an int
        return {"int": str(v)}
    if isinstance(v, float):
        return {"float": repr(v)}
    if type(v) in (tuple, list):
        return {type(v).__name__: [_encode_aux(x) for x in v]}
    raise _Unstorable(f"auxiliary data of type {type(v).__name__}")


def _decode_aux(v):
    if v is None or isinstance(v, (bool, str)):
        return v
    (tag, x), = v.items()
    if tag == "int":
        return int(x)
    if tag == "float":
        return float(x)
    if tag == "tuple":
        return tuple(_decode_aux(y) for y in x)
    if tag == "list":
        return [_decode_aux(y) for y in x]
    raise ValueError(f"unknown tag {tag!r}")


def tree_to_json(treedef) -> dict:
    """A PyTreeDef as JSON: {"leaf": 1} or {"type", "aux", "children"}; a type is a built-in
    container's name or ``module:qualname`` of a registered pytree class. _Unstorable for a
    node it cannot write (e.g. auxiliary data that is not plain data)."""
    data = treedef.node_data()
    if data is None:
        return {"leaf": 1}
    cls, aux = data
    name = next((n for n, t in _BUILTIN_TYPES.items() if t is cls), None)
    if name is None:
        if "<locals>" in cls.__qualname__:
            raise _Unstorable(f"{cls.__qualname__} cannot be looked up by name")
        name = f"{cls.__module__}:{cls.__qualname__}"
    return {"type": name, "aux": _encode_aux(aux),
            "children": [tree_to_json(c) for c in treedef.children()]}


def tree_from_json(node: dict):
    """The PyTreeDef that ``tree_to_json`` wrote. A class is taken from a module this process
    has already imported (nothing is imported, nothing run); ValueError for anything else."""
    if node.get("leaf"):
        return jax.tree_util.tree_structure(0)
    name = node["type"]
    cls = _BUILTIN_TYPES.get(name)
    if cls is None:
        module, _, qualname = name.partition(":")
        obj = sys.modules.get(module)
        if obj is None:
            raise ValueError(f"module {module} is not imported")
        for part in qualname.split("."):
            obj = getattr(obj, part)
        if not isinstance(obj, type):
            raise ValueError(f"{name} is not a class")
        cls = obj
    children = [tree_from_json(c) for c in node["children"]]
    return jax.tree_util.PyTreeDef.from_node_data_and_children(
        jax.tree_util.default_registry, (cls, _decode_aux(node["aux"])), children)


def _entry_bytes(key: str, blob: bytes, out_tree) -> bytes:
    """magic, sha256 of the rest, then the JSON header's length, the header and the blob."""
    head = json.dumps({"key": key, "out_tree": tree_to_json(out_tree)}).encode()
    body = len(head).to_bytes(8, "big") + head + blob
    return _MAGIC + hashlib.sha256(body).hexdigest().encode() + body


def _read_entry(path: str, key: str):
    """(exported, out_tree) of the entry at ``path``, or None if it is not a good entry of this
    key: not ours, not private, damaged, another key or format, or an unknown class."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))  # a link: not ours
    except OSError:
        return None
    try:
        st = os.fstat(fd)
        if hasattr(os, "getuid") and (st.st_uid != os.getuid() or st.st_mode & 0o022):
            return None  # another user's file, or one others may change: not trusted
        with os.fdopen(fd, "rb") as f:
            fd = None
            data = f.read()
    finally:
        if fd is not None:
            os.close(fd)
    n = len(_MAGIC)
    if data[:n] != _MAGIC:
        return None
    digest, body = data[n:n + 64], data[n + 64:]
    if hashlib.sha256(body).hexdigest().encode() != digest:
        return None  # cut short or changed since it was written
    try:
        size = int.from_bytes(body[:8], "big")
        head = json.loads(body[8:8 + size])
        if head.get("key") != key:
            return None
        out_tree = tree_from_json(head["out_tree"])
        return jax.export.deserialize(bytearray(body[8 + size:])), out_tree
    except Exception:  # a well-formed file with content we cannot use: lowered anew
        return None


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
    key = program_key(name, static, leaves, in_tree)
    path = os.path.join(folder, key + ".exported")
    t0 = time.perf_counter()
    entry = _read_entry(path, key)
    if entry is not None:
        lowered = _FlatLowered(entry[0], leaves, entry[1])
        _count("programs_loaded")
        _count("programs_load_seconds", time.perf_counter() - t0)
        return lowered
    try:
        return _lower_and_store(jitted, args, static, name, leaves, in_tree, key, path, folder)
    finally:
        _count("programs_trace_seconds", time.perf_counter() - t0)


def _lower_and_store(jitted, args, static, name, leaves, in_tree, key, path, folder):
    """``lower``'s miss: trace and export the program, store it, and lower the export."""
    box = []

    def flat(*xs):
        out = jitted(*jax.tree_util.tree_unflatten(in_tree, xs), **static)
        out_leaves, out_tree = jax.tree_util.tree_flatten(out)
        box.append(out_tree)
        return out_leaves

    abstract = [jax.ShapeDtypeStruct(x.shape, x.dtype) for x in leaves]
    try:
        import flatbuffers  # noqa: F401  (what jax.export serializes with)

        exported = export(jax.jit(flat), abstract)
        data = _entry_bytes(key, exported.serialize(), box[0])
        if tree_from_json(tree_to_json(box[0])) != box[0]:  # read back as it was written
            raise _Unstorable("the output tree does not survive JSON")
    except Exception as e:  # e.g. a callback: no cache for it, and every start traces it
        _count("programs_not_exported")
        # said once a process: unsaid, it hides that every start pays this trace again
        reason = " ".join(f"{type(e).__name__}: {e}".split())[:200]
        if name not in _WARNED:
            _WARNED.add(name)
            warnings.warn(f"lowered program {name} not cached (each start traces it "
                          f"again): {reason}", stacklevel=3)
        return jitted.lower(*args, **static)
    try:
        if not os.path.isdir(folder):
            make_private(folder)
        fileio.atomic_write_bytes(path, data, private=True)  # replaces a bad entry
        _count("programs_exported")
    except OSError:  # a read-only or full cache folder costs the next start a trace, no more
        pass
    return _FlatLowered(exported, leaves, box[0])
