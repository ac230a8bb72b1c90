"""Samples, shards, manifest, splits and the resumable dataset writer."""

import json
import os

import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lgas_jax._src.data import samples as S
from synthetic_data import SMALL_VOXEL, make_synthetic

SHARD = 12


def make_fn(key, index):
    # 3 scenes x 4 samples per shard; ids offset so that they are unique across shards
    return make_synthetic(key, SHARD, samples_per_scene=4, scene_id_offset=100 * index)


def assert_samples_equal(a, b):
    for name in ("grid", "roi", "view", "coverage", "scene_coverage", "scene_id", "origin"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        np.testing.assert_array_equal(x, y, err_msg=name)


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 3), st.tuples(st.integers(1, 5), st.integers(1, 5), st.integers(1, 5)),
       st.integers(0, 2**31 - 1))
def test_shard_round_trip_any_shape(n, shape, seed):
    rng = np.random.default_rng(seed)
    s = S.Samples(grid=rng.integers(-1, 3, (n,) + shape).astype(np.int8),
                  roi=rng.random((n,) + shape) < 0.5, view=rng.normal(size=(n, 6)),
                  coverage=rng.random(n), scene_coverage=rng.random(n),
                  scene_id=np.arange(n), origin=rng.normal(size=(n, 3)))
    data = S.shard_bytes(s)
    assert data == S.shard_bytes(s)  # byte-deterministic: no timestamps
    assert_samples_equal(S.shard_from_bytes(data), S.to_numpy(s))


def test_write_read_shard(tmp_path):
    s = make_synthetic(jax.random.PRNGKey(3), 10)
    path = tmp_path / "a.npz"
    sha = S.write_shard(path, s)
    assert_samples_equal(S.read_shard(path, sha), S.to_numpy(s))
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


@pytest.mark.parametrize("damage", ["flip", "truncate"])
@pytest.mark.parametrize("with_sha", [True, False])
def test_damaged_shard_names_file(tmp_path, damage, with_sha):
    s = make_synthetic(jax.random.PRNGKey(4), 8)
    path = tmp_path / "shard_00007.npz"
    sha = S.write_shard(path, s)
    data = bytearray(path.read_bytes())
    if damage == "flip":
        data[len(data) // 3] ^= 0xFF
    else:
        data = data[: len(data) // 2]
    path.write_bytes(bytes(data))
    with pytest.raises(S.DatasetError, match="shard_00007.npz"):
        S.read_shard(path, sha if with_sha else None)


def test_missing_shard_is_dataset_error(tmp_path):
    with pytest.raises(S.DatasetError, match="nope.npz"):
        S.read_shard(tmp_path / "nope.npz")


def test_samples_validation():
    s = make_synthetic(jax.random.PRNGKey(5), 4)
    with pytest.raises(ValueError, match="labels"):
        S.to_numpy(s.replace(grid=s.grid + 3))
    with pytest.raises(ValueError, match="coverage"):
        S.to_numpy(s.replace(coverage=s.coverage + 2))
    with pytest.raises(ValueError, match="view"):
        S.to_numpy(s.replace(view=s.view[:, :5]))
    with pytest.raises(ValueError, match="non-finite"):
        S.to_numpy(s.replace(origin=s.origin * np.nan))


def test_storage_is_at_most_3_bits_per_voxel():
    # incompressible worst case on the default grid: 10,000 samples stay under ~265 MB
    n, shape = 4, (50, 70, 20)
    rng = np.random.default_rng(0)
    s = S.Samples(grid=rng.integers(-1, 3, (n,) + shape).astype(np.int8),
                  roi=rng.random((n,) + shape) < 0.5, view=np.zeros((n, 6)),
                  coverage=np.zeros(n), scene_coverage=np.zeros(n), scene_id=np.arange(n),
                  origin=np.zeros((n, 3)))
    per_sample = len(S.shard_bytes(s)) / n
    assert per_sample * 10_000 < 270e6
    # realistic grids (long runs of one label) compress far better
    real = make_synthetic(jax.random.PRNGKey(0), 16, shape=shape, voxel=0.02)
    assert len(S.shard_bytes(real)) / 16 * 10_000 < 100e6


def test_split_scenes_disjoint_and_sized():
    ids = np.arange(1000, 1100)
    sp = S.split_scenes(np.repeat(ids, 3), seed=1)
    sets = [set(sp[k]) for k in S.SPLITS]
    assert set.union(*sets) == set(ids.tolist())
    assert sum(len(x) for x in sets) == len(ids)
    assert [len(x) for x in sets] == [80, 10, 10]
    assert sp == S.split_scenes(ids[::-1], seed=1)  # order-independent
    assert sp != S.split_scenes(ids, seed=2)
    with pytest.raises(S.DatasetError, match="at least 3"):
        S.split_scenes([1, 1, 2], seed=0)


def _listing(d):
    return {p: (d / p).read_bytes() for p in sorted(os.listdir(d)) if not p.endswith(".tmp")}


@pytest.mark.parametrize("writers", [1, 3])
def test_generate_resume_identical(tmp_path, writers):
    """A kill after three shards, a damaged shard and a stray temp file; the rerun makes only
    what is missing and ends byte-identical, with shards written in the background or not."""
    cfg = {"voxel": SMALL_VOXEL, "note": "synthetic"}
    full = tmp_path / "full"
    m = S.generate_dataset(full, make_fn, 58, SHARD, seed=7, config=cfg, progress=False,
                           writers=4 - writers)
    assert m["complete"] and m["num_shards"] == 5 and sum(m["counts"].values()) == 58
    assert [sh["count"] for sh in m["shards"]] == [12, 12, 12, 12, 10]

    part = tmp_path / "part"
    calls = []

    def dying(key, index):
        if index == 3:
            raise KeyboardInterrupt  # a kill after three shards
        calls.append(index)
        return make_fn(key, index)

    with pytest.raises(KeyboardInterrupt):
        S.generate_dataset(part, dying, 58, SHARD, seed=7, config=cfg, progress=False,
                           writers=writers)
    assert [sh["index"] for sh in S.load_manifest(part)["shards"]] == [0, 1, 2]
    assert not S.load_manifest(part)["complete"]
    with pytest.raises(S.DatasetError, match="incomplete"):
        S.load_split(part, "train")
    # damage one finished shard and leave a stray temp file, as a kill mid-write would
    bad = part / "shard_00001.npz"
    bad.write_bytes(bad.read_bytes()[:100])
    (part / ".shard_00003.npz.x.tmp").write_bytes(b"partial")
    calls.clear()
    S.generate_dataset(part, lambda k, i: calls.append(i) or make_fn(k, i), 58, SHARD, seed=7,
                       config=cfg, progress=False, writers=writers)
    assert calls == [1, 3, 4]  # only the damaged and the missing shards were made again
    os.unlink(part / ".shard_00003.npz.x.tmp")
    assert _listing(part) == _listing(full)  # same shards, same manifest, byte for byte
    assert S.manifest_checksum(part) == S.manifest_checksum(full)


def test_generate_rejects_mismatch_and_bad_make_fn(tmp_path):
    cfg = {"voxel": SMALL_VOXEL}
    S.generate_dataset(tmp_path / "a", make_fn, 24, SHARD, seed=0, config=cfg, progress=False)
    with pytest.raises(S.DatasetError, match="different"):
        S.generate_dataset(tmp_path / "a", make_fn, 24, SHARD, seed=1, config=cfg,
                           progress=False)
    with pytest.raises(S.DatasetError, match="expected shard_size"):
        S.generate_dataset(tmp_path / "b", lambda k, i: make_synthetic(k, 5), 24, SHARD, 0, cfg,
                           progress=False)
    with pytest.raises(S.DatasetError, match="unique scene ids"):
        S.generate_dataset(tmp_path / "c", lambda k, i: make_synthetic(k, SHARD), 24, SHARD, 0,
                           cfg, progress=False)
    with pytest.raises(ValueError, match="voxel"):
        S.generate_dataset(tmp_path / "d", make_fn, 24, SHARD, 0, {"x": 1}, progress=False)
    with pytest.raises(ValueError, match="n_samples"):
        S.generate_dataset(tmp_path / "d", make_fn, 0, SHARD, 0, cfg, progress=False)
    with pytest.raises(ValueError, match="writers"):
        S.generate_dataset(tmp_path / "d", make_fn, 24, SHARD, 0, cfg, progress=False, writers=0)


def test_load_split_by_scene(tmp_path):
    d = tmp_path / "ds"
    m = S.generate_dataset(d, make_fn, 120, SHARD, seed=3, config={"voxel": SMALL_VOXEL},
                           progress=False)
    parts = {k: S.load_split(d, k) for k in S.SPLITS}
    ids = {k: set(parts[k].scene_id.tolist()) for k in S.SPLITS}
    assert not (ids["train"] & ids["val"] or ids["train"] & ids["test"] or ids["val"] & ids["test"])
    assert {k: len(parts[k]) for k in S.SPLITS} == m["counts"]
    assert sum(m["counts"].values()) == 120
    assert ids["train"] == set(m["splits"]["train"])
    manifest = json.loads((d / "manifest.json").read_text())
    assert all(len(sh["sha256"]) == 64 for sh in manifest["shards"])
    # corrupting a shard surfaces in load_split with the file's name
    victim = next(sh for sh in m["shards"] if set(sh["scene_ids"]) & ids["val"])
    p = d / victim["file"]
    raw = bytearray(p.read_bytes())
    raw[-200] ^= 1
    p.write_bytes(bytes(raw))
    with pytest.raises(S.DatasetError, match=victim["file"]):
        S.load_split(d, "val")
    with pytest.raises(ValueError, match="split"):
        S.load_split(d, "training")


def test_a_failed_background_write_stops_the_run_and_resumes(tmp_path, monkeypatch):
    cfg = {"voxel": SMALL_VOXEL}
    full = tmp_path / "full"
    S.generate_dataset(full, make_fn, 58, SHARD, seed=7, config=cfg, progress=False, writers=1)
    real = S.write_shard

    def disk_full(path, samples):
        if path.endswith("shard_00002.npz"):
            raise OSError(28, "No space left on device")
        return real(path, samples)

    part = tmp_path / "part"
    monkeypatch.setattr(S, "write_shard", disk_full)
    with pytest.raises(OSError, match="No space"):
        S.generate_dataset(part, make_fn, 58, SHARD, seed=7, config=cfg, progress=False,
                           writers=3)
    listed = [sh["index"] for sh in S.load_manifest(part)["shards"]]
    assert 2 not in listed and {0, 1} <= set(listed)
    assert all((part / sh["file"]).exists() for sh in S.load_manifest(part)["shards"])
    monkeypatch.setattr(S, "write_shard", real)
    S.generate_dataset(part, make_fn, 58, SHARD, seed=7, config=cfg, progress=False, writers=3)
    assert _listing(part) == _listing(full)
