"""Lowered programs on disk (runtime/program_cache.py): a hit skips tracing and computes the
same, a changed static argument or shape is another program, a damaged entry is lowered anew."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from lgas_jax._src.runtime import program_cache


@struct.dataclass
class Pair:
    a: jax.Array
    b: jax.Array


TRACES = []


def _f(x: Pair, w, *, scale):
    TRACES.append(scale)  # runs only while tracing
    return {"sum": x.a * scale + w, "pair": Pair(x.b.sum(), jnp.cumsum(x.a))}


F = jax.jit(_f, static_argnames=("scale",))


@pytest.fixture
def folder(tmp_path, monkeypatch):
    monkeypatch.setattr(program_cache, "cache_dir", lambda: str(tmp_path))
    TRACES.clear()
    return tmp_path


def _args(n=4):
    return Pair(jnp.arange(n, dtype=jnp.float32), jnp.ones((2, n))), jnp.float32(0.5)


def _entries(folder):
    return sorted(p for p in os.listdir(folder) if p.endswith(".exported"))


def test_a_hit_skips_tracing_and_computes_the_same(folder):
    args = _args()
    want = F(*args, scale=3.0)
    jax.clear_caches()  # JAX's in-memory caches would skip the traces counted here
    TRACES.clear()
    first = program_cache.lower(F, args, dict(scale=3.0), "f").compile()(*args)
    assert len(_entries(folder)) == 1 and TRACES == [3.0]  # traced for the export
    jax.clear_caches()
    TRACES.clear()
    again = program_cache.lower(F, args, dict(scale=3.0), "f").compile()(*args)
    assert TRACES == []  # deserialized, not traced
    for out in (first, again):
        assert jax.tree_util.tree_structure(out) == jax.tree_util.tree_structure(want)
        for got, ref in zip(jax.tree_util.tree_leaves(out), jax.tree_util.tree_leaves(want)):
            np.testing.assert_array_equal(np.asarray(got), np.asarray(ref))


def test_abstract_arguments_and_other_programs(folder):
    args = _args()
    abstract = jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), args)
    exe = program_cache.lower(F, abstract, dict(scale=2.0), "f").compile()
    np.testing.assert_array_equal(np.asarray(exe(*args)["sum"]),
                                  np.asarray(F(*args, scale=2.0)["sum"]))
    program_cache.lower(F, args, dict(scale=5.0), "f")  # another static argument
    program_cache.lower(F, _args(6), dict(scale=2.0), "f")  # another shape
    assert len(_entries(folder)) == 3


def test_a_damaged_entry_is_lowered_anew(folder):
    args = _args()
    program_cache.lower(F, args, dict(scale=3.0), "f")
    (path,) = _entries(folder)
    (folder / path).write_bytes(b"not a program")
    jax.clear_caches()
    TRACES.clear()
    out = program_cache.lower(F, args, dict(scale=3.0), "f").compile()(*args)
    assert TRACES  # traced again
    np.testing.assert_array_equal(np.asarray(out["sum"]), np.asarray(F(*args, scale=3.0)["sum"]))
    assert (folder / path).read_bytes() != b"not a program"  # and replaced


def test_off_without_the_persistent_cache():
    assert jax.config.jax_compilation_cache_dir is None  # conftest keeps it off in the tests
    assert program_cache.cache_dir() is None
    args = _args()
    lowered = program_cache.lower(F, args, dict(scale=1.0), "f")
    assert isinstance(lowered, jax.stages.Lowered)
