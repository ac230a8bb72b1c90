"""Training samples (S^t, S_ROI, v, c^{t+1}) and their sharded, checksummed, resumable datasets.

On disk a dataset is a directory with ``manifest.json`` and ``shard_00000.npz`` ... Each shard
stores the labels 2 bits per voxel and the ROI 1 bit per voxel before deflate, so even
incompressible data stays at 3 bits per voxel: 10,000 samples of the default (50, 70, 20) grid
are at most 263 MB (and far less in practice, the grids are mostly runs of one label).
Shards are written atomically and byte-deterministically (no zip timestamps), the manifest after
each shard, so a killed ``generate_dataset`` resumes and ends with the same checksums.
Splits are by scene: every scene id goes to exactly one of train/val/test.
"""

from __future__ import annotations

import json
import math
import os
from concurrent.futures import ThreadPoolExecutor

import jax
import numpy as np
from flax import struct
from tqdm.auto import tqdm

from lgas_jax._src.runtime import fileio

SPLITS = ("train", "val", "test")
SPLIT_FRACTIONS = (0.8, 0.1, 0.1)
MANIFEST = "manifest.json"
_FORMAT, _VERSION = "lgas-samples", 1


class DatasetError(RuntimeError):
    """A dataset file or directory is missing, truncated, corrupted or inconsistent."""


@struct.dataclass
class Samples:
    """N training samples; arrays are NumPy (host) or JAX, leading axis N.

    grid: (N, X, Y, Z) int8 voxel labels S^t (-1 outside, 0 unknown, 1 free, 2 occupied);
    roi: (N, X, Y, Z) bool ROI mask; view: (N, 6) float32 camera position then look-at point,
    world frame; coverage: (N,) float32 true ROI coverage after observing ``view`` from S^t;
    scene_coverage: (N,) float32 whole-interior coverage after the view; scene_id: (N,) int32,
    unique per scene across the dataset; origin: (N, 3) float32 world position of the grid's
    (x, y, z)-min corner (``VoxelState.origin``): the nets express views relative to it, so
    that they generalise across shelf positions.
    """

    grid: np.ndarray
    roi: np.ndarray
    view: np.ndarray
    coverage: np.ndarray
    scene_coverage: np.ndarray
    scene_id: np.ndarray
    origin: np.ndarray

    def __len__(self) -> int:
        return int(self.grid.shape[0])

    def take(self, idx) -> "Samples":
        """Samples at integer indices (or a boolean mask) ``idx``."""
        return jax.tree_util.tree_map(lambda a: a[idx], self)


def to_numpy(s: Samples) -> Samples:
    """Host copy with the canonical dtypes; raises ValueError on bad shapes, labels or ranges."""
    s = jax.tree_util.tree_map(np.asarray, jax.device_get(s))
    if s.grid.ndim != 4:
        raise ValueError(f"Samples.grid must be (N, X, Y, Z), got shape {s.grid.shape}")
    n, shape = s.grid.shape[0], s.grid.shape[1:]
    want = {"roi": (n,) + shape, "view": (n, 6), "coverage": (n,), "scene_coverage": (n,),
            "scene_id": (n,), "origin": (n, 3)}
    for name, shp in want.items():
        if getattr(s, name).shape != shp:
            raise ValueError(f"Samples.{name} must have shape {shp}, got {getattr(s, name).shape}")
    out = Samples(grid=s.grid.astype(np.int8), roi=s.roi.astype(bool),
                  view=s.view.astype(np.float32), coverage=s.coverage.astype(np.float32),
                  scene_coverage=s.scene_coverage.astype(np.float32),
                  scene_id=s.scene_id.astype(np.int32), origin=s.origin.astype(np.float32))
    if out.grid.size and (out.grid.min() < -1 or out.grid.max() > 2):
        raise ValueError("Samples.grid labels must be in {-1, 0, 1, 2}")
    for name in ("view", "origin", "coverage", "scene_coverage"):
        if not np.all(np.isfinite(getattr(out, name))):
            raise ValueError(f"Samples.{name} has non-finite values")
    for name in ("coverage", "scene_coverage"):
        a = getattr(out, name)
        if a.size and (a.min() < 0 or a.max() > 1):
            raise ValueError(f"Samples.{name} must lie in [0, 1], got [{a.min()}, {a.max()}]")
    return out


def concat_samples(parts) -> Samples:
    parts = list(parts)
    if not parts:
        raise ValueError("concat_samples needs at least one Samples")
    return jax.tree_util.tree_map(lambda *a: np.concatenate(a, 0), *parts)


# ---------------------------------------------------------------- shard encoding


def _pack_labels(grid: np.ndarray) -> np.ndarray:
    """(N, X, Y, Z) labels in {-1..2} -> (N, ceil(XYZ / 4)) uint8, 2 bits per voxel."""
    n = grid.shape[0]
    u = (grid.reshape(n, -1).astype(np.int16) + 1).astype(np.uint8)
    u = np.pad(u, ((0, 0), (0, -u.shape[1] % 4)))
    return u[:, 0::4] | (u[:, 1::4] << 2) | (u[:, 2::4] << 4) | (u[:, 3::4] << 6)


def _unpack_labels(packed: np.ndarray, shape) -> np.ndarray:
    n, size = packed.shape[0], math.prod(shape)
    u = np.stack([(packed >> s) & 3 for s in (0, 2, 4, 6)], -1).reshape(n, -1)[:, :size]
    return (u.astype(np.int8) - 1).reshape((n,) + tuple(shape))


def shard_bytes(samples: Samples) -> bytes:
    """Serialized shard (deterministic bytes)."""
    s = to_numpy(samples)
    n = len(s)
    return fileio.npz_bytes({
        "format_version": np.array(_VERSION, np.int64),
        "grid_shape": np.array(s.grid.shape[1:], np.int64),
        "grid2": _pack_labels(s.grid),
        "roi_bits": np.packbits(s.roi.reshape(n, -1), axis=1),
        "view": s.view, "coverage": s.coverage, "scene_coverage": s.scene_coverage,
        "scene_id": s.scene_id, "origin": s.origin})


def write_shard(path, samples: Samples) -> str:
    """Write ``samples`` atomically to ``path`` (.npz); returns the file's sha256 hex digest."""
    data = shard_bytes(samples)
    fileio.atomic_write_bytes(path, data)
    return fileio.sha256_bytes(data)


def read_shard(path, sha256: str | None = None) -> Samples:
    """Read a shard written by ``write_shard``; with ``sha256`` the file must match it.

    Raises DatasetError naming the file when it is missing, truncated or corrupted.
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise DatasetError(f"cannot read shard {path}: {e}") from e
    if sha256 is not None and fileio.sha256_bytes(data) != sha256:
        raise DatasetError(f"shard {path} is corrupted or truncated: its sha256 does not match "
                           f"the manifest ({len(data)} bytes); delete it and rerun generation "
                           f"to rebuild it")
    return shard_from_bytes(data, path)


def shard_from_bytes(data: bytes, name: str = "<bytes>") -> Samples:
    """Decode ``shard_bytes`` output; DatasetError naming ``name`` if it is damaged."""
    path = name
    try:
        z = fileio.load_npz_bytes(data)
        if int(z["format_version"]) != _VERSION:
            raise ValueError(f"format version {int(z['format_version'])}, expected {_VERSION}")
        shape = tuple(int(v) for v in z["grid_shape"])
        n = z["grid2"].shape[0]
        roi = np.unpackbits(z["roi_bits"], axis=1, count=math.prod(shape)).astype(bool)
        return to_numpy(Samples(
            grid=_unpack_labels(z["grid2"], shape), roi=roi.reshape((n,) + shape),
            view=z["view"], coverage=z["coverage"], scene_coverage=z["scene_coverage"],
            scene_id=z["scene_id"], origin=z["origin"]))
    except Exception as e:  # zip/CRC/npy header/shape errors all mean a damaged file
        raise DatasetError(f"shard {path} is corrupted or truncated: "
                           f"{type(e).__name__}: {e}") from e


# ---------------------------------------------------------------- splits and manifest


def split_scenes(scene_ids, seed: int, fractions=SPLIT_FRACTIONS) -> dict:
    """Assign every distinct scene id to one split: {"train": [...], "val": [...], "test": [...]}.

    Deterministic in (set of ids, seed); the split sizes are the fractions of the scene count,
    rounded, with at least one scene in each split.
    """
    ids = np.unique(np.asarray(scene_ids, np.int64))
    if len(ids) < len(SPLITS):
        raise DatasetError(f"need at least {len(SPLITS)} distinct scenes to split by scene, "
                           f"got {len(ids)}")
    if len(fractions) != 3 or abs(sum(fractions) - 1) > 1e-6 or min(fractions) <= 0:
        raise ValueError(f"split fractions must be three positive numbers summing to 1, got "
                         f"{fractions!r}")
    perm = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x5EED]).permutation(ids)
    n_val = max(1, int(round(fractions[1] * len(ids))))
    n_test = max(1, int(round(fractions[2] * len(ids))))
    n_train = len(ids) - n_val - n_test
    parts = (perm[:n_train], perm[n_train:n_train + n_val], perm[n_train + n_val:])
    return {name: sorted(int(i) for i in p) for name, p in zip(SPLITS, parts)}


def load_manifest(out_dir) -> dict:
    path = os.path.join(os.fspath(out_dir), MANIFEST)
    m = fileio.read_json(path, DatasetError, "dataset manifest")
    if not isinstance(m, dict) or m.get("format") != _FORMAT or m.get("version") != _VERSION:
        raise DatasetError(f"{path} is not a {_FORMAT} v{_VERSION} manifest")
    return m


def manifest_checksum(out_dir) -> str:
    """sha256 of the manifest file; it names every shard's checksum, so it identifies the data."""
    return fileio.sha256_file(os.path.join(os.fspath(out_dir), MANIFEST))


def _incomplete_message(out_dir, m: dict) -> str:
    """Why the manifest ``m`` is not complete, and the rerun that finishes it."""
    have = sum(sh["count"] for sh in m["shards"])
    if have < m["n_samples"]:
        return (f"dataset {out_dir} is incomplete ({have} of {m['n_samples']} samples); rerun "
                f"the same generate command to finish it")
    n_scenes = sum(len(sh["scene_ids"]) for sh in m["shards"])
    per_scene = max((max(sh["scene_sizes"]) for sh in m["shards"] if sh["scene_sizes"]),
                    default=1)
    return (f"dataset {out_dir} has all {have} samples but only {n_scenes} scenes, fewer than "
            f"the {len(SPLITS)} a split by scene needs, so it was never finished; rerun "
            f"generation into it with at least {len(SPLITS) * per_scene} samples "
            f"({len(SPLITS)} scenes x {per_scene}), which keeps what fits")


def load_split(out_dir, split: str) -> Samples:
    """All samples of ``split`` ("train" | "val" | "test"), checksums verified, as NumPy."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    m = load_manifest(out_dir)
    if not m.get("complete"):
        raise DatasetError(_incomplete_message(out_dir, m))
    want = set(m["splits"][split])
    parts = []
    for sh in m["shards"]:
        if want.isdisjoint(sh["scene_ids"]):
            continue
        s = read_shard(os.path.join(os.fspath(out_dir), sh["file"]), sh["sha256"])
        parts.append(s.take(np.isin(s.scene_id, list(want))))
    if not parts:
        raise DatasetError(f"dataset {out_dir} has no samples in split {split!r}")
    return concat_samples(parts)


def _shard_key(seed: int, index: int):
    return jax.random.fold_in(jax.random.PRNGKey(seed), index)


def _checked_shard(make_fn, key, index: int, shard_size: int, n_samples: int,
                   others) -> Samples:
    """Shard ``index`` of make_fn, cut to the samples still needed; DatasetError when it has
    the wrong size or shares scene ids or grid shape with the manifest entries ``others``."""
    count = min(int(shard_size), int(n_samples) - index * int(shard_size))
    s = make_fn(key, index)
    try:
        s = to_numpy(s)
    except ValueError as e:
        raise DatasetError(f"make_fn returned bad samples for shard {index}: {e}") from e
    if len(s) != shard_size:
        raise DatasetError(f"make_fn returned {len(s)} samples for shard {index}, expected "
                           f"shard_size={shard_size}")
    s = s.take(np.arange(count))
    ids, shape = set(np.unique(s.scene_id).tolist()), list(s.grid.shape[1:])
    for other in others:
        if not ids.isdisjoint(other["scene_ids"]):
            raise DatasetError(f"shard {index} reuses scene ids of shard {other['index']}; "
                               f"make_fn must give globally unique scene ids")
        if other["grid_shape"] != shape:
            raise DatasetError(f"shard {index} has grid shape {shape}, unlike shard "
                               f"{other['index']} ({other['grid_shape']})")
    return s


def _span(indices) -> str:
    """'shard 3' / 'shards 1, 4, 7'."""
    indices = sorted(indices)
    return ("shard " if len(indices) == 1 else "shards ") + ", ".join(map(str, indices))


def _are(items, one: str = "is", many: str = "are") -> str:
    return one if len(items) == 1 else many


def _shard_count(index: int, n_samples: int, shard_size: int) -> int:
    return min(int(shard_size), int(n_samples) - index * int(shard_size))


def _dataset_files(out_dir) -> list:
    return sorted(f for f in os.listdir(out_dir)
                  if f == MANIFEST or (f.startswith("shard_") and f.endswith(".npz")))


def check_dataset(out_dir) -> dict:
    """Verify a dataset folder without writing to it: every shard the manifest lists is
    checked against its sha256.

    Returns {"complete", "n_samples", "num_shards", "samples_ok" (samples in intact shards),
    "ok", "missing", "corrupted" (shard indices), "unlisted" (shard files the manifest does not
    name: written by a run killed before it recorded them), "writer" (the process writing the
    folder now, ``fileio.lock_holder``, or None), "problems" (one sentence each; empty when the
    dataset is complete and intact)}. A missing or damaged manifest raises DatasetError.
    """
    out_dir = os.fspath(out_dir)
    m = load_manifest(out_dir)
    rep = {"complete": bool(m.get("complete")), "n_samples": m["n_samples"],
           "num_shards": m["num_shards"], "samples_ok": 0, "ok": [], "missing": [],
           "corrupted": [], "unlisted": [], "writer": fileio.lock_holder(out_dir),
           "problems": []}
    listed = set()
    for sh in m["shards"]:
        listed.add(sh["file"])
        path = os.path.join(out_dir, sh["file"])
        if not os.path.exists(path):
            rep["missing"].append(sh["index"])
        elif fileio.sha256_file(path) != sh["sha256"]:
            rep["corrupted"].append(sh["index"])
        else:
            rep["ok"].append(sh["index"])
            rep["samples_ok"] += sh["count"]
    rep["unlisted"] = [f for f in _dataset_files(out_dir) if f != MANIFEST and f not in listed]
    p = rep["problems"]
    for name, what in (("corrupted", "corrupted or truncated (sha256 differs)"),
                       ("missing", "missing")):
        if rep[name]:
            p.append(f"{_span(rep[name])} {_are(rep[name])} {what}")
    absent = [i for i in range(m["num_shards"]) if i not in {sh["index"] for sh in m["shards"]}]
    if absent:
        p.append(f"{_span(absent)} {_are(absent, 'was', 'were')} not made yet")
    if rep["unlisted"]:
        p.append(f"{', '.join(rep['unlisted'])} {_are(rep['unlisted'])} not in the manifest (a "
                 f"run was stopped before it recorded {_are(rep['unlisted'], 'it', 'them')})")
    if not rep["complete"] and not p:
        p.append(_incomplete_message(out_dir, m))
    if rep["writer"] is not None:
        p.append(f"{fileio.holder_text(rep['writer'])} is writing it now")
    return rep


def _differences(old: dict, new: dict, keys) -> list:
    """'seed 0 (now 1)', 'config.width 320 (now 160)', ... for the manifest keys that differ."""
    out = []
    for k in keys:
        if k == "num_shards":
            continue
        if k == "config" and isinstance(old.get(k), dict):
            sub = sorted(set(old[k]) | set(new[k]))
            out += [f"config.{c} {old[k].get(c)!r} (now {new[k].get(c)!r})" for c in sub
                    if old[k].get(c) != new[k].get(c)]
        else:
            out.append(f"{k} {old.get(k)!r} (now {new[k]!r})")
    return out


def _restart_hint(what: str) -> str:
    return (f"rerun with the original values to {what} it, or delete it and start over with "
            f"restart=True (lgas generate --restart), or use another output folder")


def generate_dataset(out_dir, make_fn, n_samples: int, shard_size: int, seed: int,
                     config: dict, progress: bool = True, writers: int | None = None,
                     restart: bool = False, log=None) -> dict:
    """Generate (or resume) a sharded dataset in ``out_dir``; returns the final manifest.

    make_fn(key, shard_index) -> Samples with exactly ``shard_size`` samples, deterministic in
    its key; key = fold_in(PRNGKey(seed), shard_index). Its scene ids must not repeat across
    shards (offset them by shard_index). The last shard keeps only the samples still needed.
    config: JSON-serialisable dict recorded in the manifest; must hold ``voxel`` (voxel edge, m),
    which the nets need to express views in metres relative to the grid.
    A rerun with the same arguments keeps the shards that the manifest lists with a matching
    checksum and rebuilds the rest (missing, corrupted, never made), so the result is
    byte-identical to an uninterrupted run. An unfinished dataset may also be finished with
    another ``n_samples`` (the shards that fit are kept); other differences raise DatasetError
    unless ``restart`` deletes the dataset first. One process at a time writes ``out_dir``
    (``fileio.folder_lock``; a second raises FolderBusyError). log: callable(str) told what a
    rerun found and rebuilt (default: nothing).
    writers: threads that encode, compress and write shards while ``make_fn`` makes the next
    one (default: min(4, CPUs) with an accelerator, 1 = no overlap on a CPU backend, where
    the threads slowed 2-core generation by 12%). The bytes do not depend on it; at most
    ``writers`` finished shards wait in memory.
    """
    for name, v in (("n_samples", n_samples), ("shard_size", shard_size)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
            raise ValueError(f"{name} must be a positive integer, got {v!r}")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if writers is None:  # on a CPU backend the writer threads take cores from make_fn
        writers = 1 if jax.default_backend() == "cpu" else min(4, os.cpu_count() or 1)
    if not isinstance(writers, (int, np.integer)) or isinstance(writers, bool) or writers < 1:
        raise ValueError(f"writers must be a positive integer, got {writers!r}")
    try:
        config = json.loads(json.dumps(config, sort_keys=True))
    except (TypeError, ValueError) as e:
        raise ValueError(f"config must be JSON-serialisable: {e}") from e
    if not isinstance(config, dict) or not isinstance(config.get("voxel"), (int, float)) \
            or not config["voxel"] > 0:
        raise ValueError("config must be a dict with a positive 'voxel' (voxel edge in metres)")
    out_dir = os.fspath(out_dir)
    with fileio.folder_lock(out_dir, "generate"):
        return _generate_locked(out_dir, make_fn, int(n_samples), int(shard_size), int(seed),
                                config, progress, int(writers), restart, log or (lambda m: None))


def _generate_locked(out_dir, make_fn, n_samples, shard_size, seed, config, progress, writers,
                     restart, log) -> dict:
    if restart:
        gone = _dataset_files(out_dir)
        for f in gone:
            os.unlink(os.path.join(out_dir, f))
        if gone:
            log(f"restart: deleted {len(gone)} files of the dataset in {out_dir}")
    num_shards = -(-int(n_samples) // int(shard_size))
    head = {"format": _FORMAT, "version": _VERSION, "config": config, "seed": int(seed),
            "n_samples": int(n_samples), "shard_size": int(shard_size), "num_shards": num_shards}
    done = {}
    if os.path.exists(os.path.join(out_dir, MANIFEST)):
        old = load_manifest(out_dir)
        diff = [k for k in head if old.get(k) != head[k]]
        if diff and (old.get("complete") or not set(diff) <= {"n_samples", "num_shards"}):
            shown = ", ".join(_differences(old, head, diff))
            state = "a complete" if old.get("complete") else "an unfinished"
            raise DatasetError(f"{out_dir} holds {state} dataset made with a different {shown}; "
                               + _restart_hint("keep" if old.get("complete") else "finish"))
        if diff:
            log(f"finishing the unfinished dataset in {out_dir} with {n_samples} samples "
                f"instead of {old['n_samples']}")
        found = {"kept": [], "corrupted": [], "missing": [], "resized": []}
        for sh in old["shards"]:
            path = os.path.join(out_dir, sh["file"])
            if sh["index"] >= num_shards:  # finishing with fewer samples: deleted below
                continue
            elif sh["count"] != _shard_count(sh["index"], n_samples, shard_size):
                found["resized"].append(sh["index"])
            elif not os.path.exists(path):
                found["missing"].append(sh["index"])
            elif fileio.sha256_file(path) != sh["sha256"]:
                found["corrupted"].append(sh["index"])
            else:
                done[sh["index"]] = sh
                found["kept"].append(sh["index"])
        for f in _dataset_files(out_dir):  # finishing with fewer shards: the rest is not ours
            if f.startswith("shard_") and f[6:11].isdigit() and int(f[6:11]) >= num_shards:
                os.unlink(os.path.join(out_dir, f))
        listed = {sh["file"] for sh in old["shards"]}
        found["unrecorded"] = [int(f[6:11]) for f in _dataset_files(out_dir)
                               if f.startswith("shard_") and f not in listed and f[6:11].isdigit()]
        parts = [f"{len(done)} of {num_shards} shards intact, kept"]
        for name, what in (("corrupted", "corrupted or truncated: sha256 differs"),
                           ("missing", "listed but missing"),
                           ("resized", "of another sample count"),
                           ("unrecorded", "written but not recorded before the stop")):
            if found[name]:
                parts.append(f"rebuilding {_span(found[name])} ({what})")
        todo = num_shards - len(done)
        parts.append(f"{todo} shard{'s' if todo != 1 else ''} to make" if todo
                     else "nothing to rebuild")
        log(f"resuming {out_dir}: " + "; ".join(parts))
    manifest = dict(head, grid_shape=None, shards=[], splits=None, counts=None, complete=False)

    def commit():
        manifest["shards"] = [done[i] for i in sorted(done)]
        if manifest["shards"]:
            manifest["grid_shape"] = manifest["shards"][0]["grid_shape"]
        fileio.atomic_write_json(os.path.join(out_dir, MANIFEST), manifest)

    commit()  # drops entries whose files went missing or bad, before any new work
    bar = tqdm(total=int(n_samples), initial=sum(sh["count"] for sh in done.values()),
                unit="sample", desc="generate", disable=not progress)
    pending = {}  # index -> (future of the shard's sha256, its manifest entry)
    made = []

    def finish(index):
        future, entry = pending.pop(index)
        done[index] = dict(entry, sha256=future.result())
        made.append(index)
        commit()
        bar.update(entry["count"])

    # Encoding and deflating a shard takes about as long as making it on a GPU; threads (zlib
    # and NumPy release the GIL) do it while make_fn fills the device with the next shard.
    with ThreadPoolExecutor(int(writers), thread_name_prefix="lgas-shard") as pool:
        try:
            for index in range(num_shards):
                if index in done:
                    continue
                s = _checked_shard(make_fn, _shard_key(seed, index), index, shard_size,
                                   n_samples, list(done.values())
                                   + [e for _, e in pending.values()])
                name = f"shard_{index:05d}.npz"
                ids, sizes = np.unique(s.scene_id, return_counts=True)
                entry = {"index": index, "file": name, "count": len(s), "sha256": None,
                         "scene_ids": ids.tolist(), "scene_sizes": sizes.tolist(),
                         "grid_shape": list(s.grid.shape[1:])}
                pending[index] = (pool.submit(write_shard, os.path.join(out_dir, name), s), entry)
                while len(pending) > int(writers) - 1 or (
                        pending and pending[min(pending)][0].done()):
                    finish(min(pending))
        finally:
            # an interrupted run still records every shard that reached the disk
            for index in sorted(pending):
                if pending[index][0].exception() is None:
                    finish(index)
    bar.close()
    if made:
        log(f"made {_span(made)} in {out_dir}")
    all_ids = [i for sh in done.values() for i in sh["scene_ids"]]
    manifest["splits"] = split_scenes(all_ids, seed)
    which = {i: k for k in SPLITS for i in manifest["splits"][k]}
    counts = {k: 0 for k in SPLITS}
    for sh in done.values():
        for i, c in zip(sh["scene_ids"], sh["scene_sizes"]):
            counts[which[i]] += c
    manifest["counts"] = counts
    manifest["complete"] = True
    commit()
    return manifest
