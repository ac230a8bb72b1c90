"""Faults survived: kill -9 at seeded random moments, damaged files, a second writer, a full disk.

generate, train and evaluate run as their own processes (fault_worker.py) and are killed with
SIGKILL at moments drawn from a seeded generator: after a random number of finished units
(shards, epochs, chunks of episodes) plus a random part of one unit's time. The rerun must give
what an uninterrupted run gives: the same bytes (dataset, weights), the same table (episodes,
timings aside). Damaged shards and checkpoints must be rebuilt or fallen back from, and said
so; a second writer is refused naming the first; a full disk (``ulimit -f`` in the worker, and
a tiny tmpfs when the tests run as root) gives a clear error and leaves nothing a rerun trusts.
``TALLY`` counts the faults injected and survived (printed at the end of the module, ``-s``).
"""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from lgas_jax._src.data import samples as S
from lgas_jax._src.runtime import fileio

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
WORKER = os.path.join(HERE, "fault_worker.py")
sys.path.insert(0, HERE)
import fault_worker as W  # noqa: E402
from synthetic_data import TINY_NET, make_synthetic  # noqa: E402

TINY_OVERRIDES = {k: v for k, v in TINY_NET.items() if k not in ("grid_shape", "voxel")}

TALLY = {"kills injected": 0, "kills survived": 0, "runs ended before their kill": 0,
         "damaged files injected": 0, "damaged files survived": 0, "second writers refused": 0,
         "full disks injected": 0, "full disks survived": 0, "outputs lost": 0}
MOMENTS = []  # where each kill landed: "generate after 3 units + 0.12 s"
TIMING_COLUMNS = {"planning_s", "total_s", "planning_s_mean", "planning_s_std", "total_s_mean",
                  "total_s_std"}


@pytest.fixture(scope="module", autouse=True)
def _tally():
    yield
    print("\nfault injection tally: " + json.dumps(TALLY) + "\nkills: " + "; ".join(MOMENTS))


def _env():
    """The workers' environment: this checkout first; the CLI's compile cache (its default or
    LGAS_COMPILE_CACHE), so that the reruns, and later test runs, skip the compiles."""
    path = os.pathsep.join(p for p in (ROOT, os.environ.get("PYTHONPATH")) if p)
    return dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=path)


def _limited(argv, kib):
    """``argv`` under ``ulimit -f kib`` (no file may grow past kib KiB), or as it is."""
    if kib is None:
        return argv
    return ["bash", "-c", f'ulimit -f {int(kib)} && exec "$@"', "bash", *argv]


def _run(args, env, kib=None, timeout=600):
    return subprocess.run(_limited([sys.executable, WORKER, *map(str, args)], kib), env=env,
                          text=True, capture_output=True, timeout=timeout)


def _kill_during(args, env, progress, more_units: int, extra_s: float) -> bool:
    """Start the worker, SIGKILL it ``extra_s`` after it finished ``more_units`` units more
    than a previous run left (0: ``extra_s`` after its WORK line); False if it ended first."""
    start = progress()
    p = subprocess.Popen([sys.executable, WORKER, *map(str, args)], env=env, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    try:
        assert p.stdout.readline().strip() == "WORK"
        while p.poll() is None and progress() < start + more_units:
            time.sleep(0.005)
        time.sleep(extra_s)
        if p.poll() is not None:
            TALLY["runs ended before their kill"] += 1
            return False
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        TALLY["kills injected"] += 1
        MOMENTS.append(f"{args[0]} after {progress()} units + {extra_s:.2f} s")
        return True
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        p.stdout.close()


def _listing(d) -> dict:
    return {f: open(os.path.join(d, f), "rb").read() for f in sorted(os.listdir(d))}


def _shards_done(d):
    def count():
        try:
            with open(os.path.join(d, S.MANIFEST)) as f:
                return len(json.load(f)["shards"])
        except (OSError, ValueError):
            return 0
    return count


def _epochs_done(d):
    def count():
        try:
            return max([int(f[6:10]) for f in os.listdir(d)
                        if f.startswith("epoch_") and f.endswith(".json")], default=0)
        except OSError:
            return 0
    return count


def _chunks_done(d):
    def count():
        try:
            with open(os.path.join(d, "episodes.partial.jsonl"), "rb") as f:
                return max(0, f.read().count(b"\n") - 1)
        except OSError:
            return W.EVAL_SCENES if os.path.exists(os.path.join(d, "table.csv")) else 0
    return count


def _timed(args, env, progress, units):
    """Run to the end; (seconds per unit after the first, from progress polling)."""
    p = subprocess.Popen([sys.executable, WORKER, *map(str, args)], env=env, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    seen = []
    while p.poll() is None:
        n = progress()
        if n > len(seen):
            seen += [time.monotonic()] * (n - len(seen))
        time.sleep(0.005)
    out, err = p.communicate()
    assert p.returncode == 0, err
    return (seen[-1] - seen[0]) / max(1, len(seen) - 1) if len(seen) > 1 else 0.5


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    """The uninterrupted dataset and its seconds per shard (train and evaluate: below)."""
    base = tmp_path_factory.mktemp("faults")
    env = _env()
    out = {"base": base, "env": env}
    out["gen"] = base / "gen"
    out["gen_unit"] = _timed(["generate", out["gen"]], env, _shards_done(out["gen"]), 12)
    return out


def _same_dataset(d, ref_dir):
    assert _listing(d) == _listing(ref_dir)  # every shard and the manifest, byte for byte


# ---------------------------------------------------------------- kill -9 and rerun


@pytest.mark.slow
def test_generate_killed_at_random_moments_resumes_byte_identical(ref):
    rng = np.random.default_rng(29)
    total = W.GEN_SAMPLES // W.GEN_SHARD
    for trial in range(3):
        d = ref["base"] / f"gen_kill{trial}"
        kills = 1 + trial % 2  # some trials are killed twice before the rerun that finishes
        for _ in range(kills):
            _kill_during(["generate", d], ref["env"], _shards_done(d),
                         int(rng.integers(0, max(1, total - _shards_done(d)()))),
                         float(rng.uniform(0, ref["gen_unit"])))
        had = _shards_done(d)()
        r = _run(["generate", d], ref["env"])
        assert r.returncode == 0, r.stderr
        if had:
            assert f"resuming {d}: {had} of {total} shards intact, kept" in r.stderr, r.stderr
        _same_dataset(d, ref["gen"])
        assert S.check_dataset(d)["problems"] == []
        TALLY["kills survived"] += kills


def _weights(d) -> dict:
    """The run folder's weights (bytes) and metadata, wall-clock times dropped."""
    out = {}
    for f in sorted(os.listdir(d)):
        data = open(os.path.join(d, f), "rb").read()
        if f.endswith(".json"):
            meta = json.loads(data)
            for h in meta.get("history", []):
                h.pop("wall_s")
            data = meta
        out[f] = data
    return out


@pytest.fixture(scope="module")
def train_ref(ref):
    d = ref["base"] / "train"
    unit = _timed(["train", d, ref["gen"]], ref["env"], _epochs_done(d), W.TRAIN["epochs"])
    return d, unit


@pytest.mark.slow
def test_train_killed_at_random_moments_resumes_bit_identical(ref, train_ref):
    ref_dir, unit = train_ref
    rng = np.random.default_rng(290)
    for trial in range(3):
        d = ref["base"] / f"train_kill{trial}"
        _kill_during(["train", d, ref["gen"]], ref["env"], _epochs_done(d),
                     int(rng.integers(0, W.TRAIN["epochs"])), float(rng.uniform(0, unit)))
        had = _epochs_done(d)()
        r = _run(["train", d, ref["gen"]], ref["env"])
        assert r.returncode == 0, r.stderr
        if had:
            assert f"resuming {d} after epoch {had}" in r.stderr, r.stderr
        assert _weights(d) == _weights(ref_dir)  # same parameters to the last bit
        TALLY["kills survived"] += 1


def _table(d) -> dict:
    """episodes.csv and table.csv without the wall-clock columns."""
    out = {}
    for name in ("episodes.csv", "table.csv"):
        with open(os.path.join(d, name)) as f:
            out[name] = [{k: v for k, v in row.items() if k not in TIMING_COLUMNS}
                         for row in csv.DictReader(f)]
    return out


@pytest.mark.slow
def test_evaluate_killed_at_random_moments_continues_to_the_same_table(ref):
    ev = ref["base"] / "eval"
    unit = _timed(["evaluate", ev], ref["env"], _chunks_done(ev), W.EVAL_SCENES)
    assert not os.path.exists(ev / "episodes.partial.jsonl")
    rng = np.random.default_rng(2929)
    d = ref["base"] / "eval_kill"
    kills = 0
    for k in range(2):  # killed twice, the resumed run after a chunk more, then finished
        left = W.EVAL_SCENES - _chunks_done(d)()
        kills += _kill_during(["evaluate", d], ref["env"], _chunks_done(d),
                              int(rng.integers(min(k, left - 1), max(1, left))),
                              float(rng.uniform(0, unit)))
    r = _run(["evaluate", d], ref["env"])
    assert r.returncode == 0, r.stderr
    assert _table(d) == _table(ev)
    assert not os.path.exists(d / "episodes.partial.jsonl")
    TALLY["kills survived"] += kills


# ---------------------------------------------------------------- damaged files


def _make_fn(key, i):
    return make_synthetic(key, 8, samples_per_scene=4, scene_id_offset=2 * i)


def _gen(d, **kw):
    return S.generate_dataset(d, _make_fn, 40, 8, seed=1, config={"voxel": 0.05},
                              progress=False, **kw)


def test_generate_rebuilds_damaged_shards_and_says_what_it_found(tmp_path, capsys):
    from lgas_jax._src.interface.cli.main import main

    _gen(tmp_path / "ref")
    d = tmp_path / "d"
    _gen(d)
    blob = bytearray((d / "shard_00001.npz").read_bytes())
    blob[100:164] = bytes(64)  # 64 zeroed bytes
    (d / "shard_00001.npz").write_bytes(bytes(blob))
    (d / "shard_00002.npz").write_bytes((d / "shard_00002.npz").read_bytes()[:500])  # truncated
    os.unlink(d / "shard_00004.npz")
    TALLY["damaged files injected"] += 3
    rep = S.check_dataset(d)
    assert (rep["ok"], rep["corrupted"], rep["missing"]) == ([0, 3], [1, 2], [4])
    before = _listing(d)
    assert main(["generate", "--verify", "--out", str(d)]) == 1
    out = capsys.readouterr().out
    assert "shards 1, 2 are corrupted or truncated" in out and "shard 4 is missing" in out
    assert _listing(d) == before  # --verify wrote nothing
    said = []
    _gen(d, log=said.append)
    assert said[0].startswith(f"resuming {d}: 2 of 5 shards intact, kept; rebuilding shards 1, 2 "
                              "(corrupted or truncated") and "rebuilding shard 4 (listed but " \
        "missing)" in said[0]
    assert said[-1] == f"made shards 1, 2, 4 in {d}"
    assert _listing(d) == _listing(tmp_path / "ref")
    assert main(["generate", "--verify", "--out", str(d)]) == 0
    assert "complete and intact: 5 shards, 40 samples" in capsys.readouterr().out
    TALLY["damaged files survived"] += 3


def test_generate_reports_a_shard_written_but_not_recorded(tmp_path):
    _gen(tmp_path / "ref")
    d = tmp_path / "d"
    _gen(d)
    m = json.loads((d / S.MANIFEST).read_text())
    m["shards"] = m["shards"][:3]
    m["complete"] = False
    (d / S.MANIFEST).write_text(json.dumps(m))  # as a kill between shard 3 and its record
    (d / ".shard_00004.npz.abcd1234.tmp").write_bytes(b"half")  # a kill inside a write
    said = []
    _gen(d, log=said.append)
    assert "rebuilding shards 3, 4 (written but not recorded before the stop)" in said[0]
    assert _listing(d) == _listing(tmp_path / "ref")  # the temp file is gone too


@pytest.fixture(scope="module")
def tiny_train(tmp_path_factory):
    d = tmp_path_factory.mktemp("tiny")
    S.generate_dataset(d / "data", lambda k, i: make_synthetic(k, 40, samples_per_scene=4,
                                                               scene_id_offset=10 * i),
                       120, 40, seed=2, config={"voxel": 0.05}, progress=False)
    return d


def _fit(data, out, epochs=3, **kw):
    from lgas_jax._src.models.training import TrainConfig, train_from_dir

    return train_from_dir(data, out, "roi", TrainConfig(batch=16, epochs=epochs,
                                                        **kw.pop("cfg", {})),
                          net_overrides=TINY_OVERRIDES, progress=False, **kw)


def test_train_falls_back_from_a_damaged_checkpoint_and_says_so(tiny_train):
    from lgas_jax._src.models.checkpoint import CheckpointError

    data = tiny_train / "data"
    _fit(data, tiny_train / "ref")
    for damage in ("msgpack", "json", "all"):
        d = tiny_train / f"fall_{damage}"
        _fit(data, d, epochs=2)
        if damage in ("msgpack", "all"):
            b = bytearray((d / "epoch_0002.msgpack").read_bytes())
            b[-64:] = bytes(64)
            (d / "epoch_0002.msgpack").write_bytes(bytes(b))
        if damage == "json":
            (d / "epoch_0002.json").write_text('{"format": "lgas-chec')  # truncated
            (d / "epoch_0007.msgpack").write_bytes(b"weights whose json never came")
        if damage == "all":
            (d / "epoch_0001.msgpack").write_bytes(b"")
        TALLY["damaged files injected"] += 1 + (damage == "all")
        said = []
        _fit(data, d, log=said.append)
        assert _weights(d) == _weights(tiny_train / "ref")  # as if never damaged
        assert said[0].startswith("epoch_0002 is damaged (checkpoint "), said
        if damage == "all":
            assert said[1].startswith("epoch_0001 is damaged")
            assert said[2] == "no intact epoch checkpoint is left; starting from epoch 0"
        else:
            assert said[1] == f"resuming {d} after epoch 1 (epoch_0001)"
        TALLY["damaged files survived"] += 1 + (damage == "all")
    with pytest.raises(CheckpointError, match="different train_config.*--restart"):
        _fit(data, tiny_train / "ref", epochs=3, cfg={"lr": 3e-3})  # not a fallback
    said = []
    _fit(data, tiny_train / "ref", cfg={"lr": 3e-3}, restart=True, log=said.append)
    assert said[0].startswith("restart: deleted")


def test_damaged_or_foreign_shipped_weights_name_the_file_and_the_restore(monkeypatch,
                                                                          tmp_path):
    import jax
    from flax import serialization

    from lgas_jax._src.models import checkpoint as C
    from lgas_jax._src.models.nets import NetConfig, init_variables, make_net

    shutil.copytree(C.weights_dir(), tmp_path / "weights")
    monkeypatch.setattr(C, "weights_dir", lambda: str(tmp_path / "weights"))
    m = tmp_path / "weights" / "roi_scorenet.msgpack"
    good = m.read_bytes()
    m.write_bytes(good[: len(good) // 2])
    with pytest.raises(C.CheckpointError, match=r"roi_scorenet\.msgpack are corrupted or "
                                                r"truncated.*git checkout -- lgas_jax/weights/"):
        C.load_scorenet("roi")
    shape = tuple(json.loads(m.with_suffix(".json").read_text())["net_config"]["grid_shape"])
    other = make_net("roi", NetConfig(**dict(TINY_NET, grid_shape=shape, voxel=0.01)))
    m.write_bytes(serialization.to_bytes(init_variables(other, jax.random.PRNGKey(0))))
    with pytest.raises(C.CheckpointError, match=r"roi_scorenet\.msgpack hold the weights of "
                                                r"another net configuration.*pip install"):
        C.load_scorenet("roi")
    m.with_suffix(".json").write_text("{")
    with pytest.raises(C.CheckpointError, match=r"roi_scorenet\.json is unreadable.*Restore"):
        C.load_scorenet("roi")
    TALLY["damaged files injected"] += 3
    TALLY["damaged files survived"] += 3  # refused, each naming the file and the restore


# ---------------------------------------------------------------- one writer per folder


def _holder(folder, env):
    """A process holding ``folder``'s lock until killed."""
    code = ("import sys, time; from lgas_jax._src.runtime import fileio\n"
            "with fileio.folder_lock(sys.argv[1], 'generate'):\n"
            "    print('held', flush=True); time.sleep(600)\n")
    p = subprocess.Popen([sys.executable, "-c", code, str(folder)], env=env, text=True,
                         stdout=subprocess.PIPE)
    assert p.stdout.readline().strip() == "held"
    return p


def test_second_writer_is_refused_naming_the_first_and_a_kill_frees_the_folder(
        tmp_path, capsys, tiny_train):
    from lgas_jax._src.interface.cli.main import main

    env = _env()
    d = tmp_path / "d"
    p = _holder(d, env)
    try:
        info = fileio.lock_holder(d)
        assert info["pid"] == p.pid and info["what"] == "generate"
        for argv in (["generate", "--samples", "30", "--shard-size", "10", "--situations", "1",
                      "--views", "10", "--out", str(d)],
                     ["train", "--data", str(tiny_train / "data"), "--out", str(d), "--net",
                      json.dumps(TINY_OVERRIDES)],
                     ["evaluate", "--n-scenes", "1", "--methods", "Random", "--out", str(d)]):
            assert main(argv) == 2
            err = capsys.readouterr().err.strip()
            assert f"is being written by pid {p.pid} on " in err and f"kill {p.pid}" in err, err
            assert len(err.splitlines()) == 1
            TALLY["second writers refused"] += 1
        with pytest.raises(fileio.FolderBusyError):
            _gen(d)
        assert not os.path.exists(d / S.MANIFEST)  # refused before writing anything
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait()
        p.stdout.close()
    assert os.path.exists(d / fileio.LOCK_FILE)  # the killed holder leaves the file ...
    assert fileio.lock_holder(d) is None  # ... but no lock
    _gen(d)  # and the next run takes it
    assert not os.path.exists(d / fileio.LOCK_FILE)  # a run that ends removes it


def test_lock_is_shared_within_one_process(tmp_path):
    with fileio.folder_lock(tmp_path, "train"):
        with fileio.folder_lock(tmp_path / ".", "train"):
            assert fileio.lock_holder(tmp_path) is not None
        assert fileio.lock_holder(tmp_path) is not None
    assert fileio.lock_holder(tmp_path) is None


# ---------------------------------------------------------------- a full disk


def test_file_size_limit_mid_generation_leaves_nothing_a_rerun_trusts(ref):
    d = ref["base"] / "gen_full"
    # ulimit -f 4 KiB: shards (3.6 KB) still fit, the growing manifest does not at some point
    r = _run(["generate", d], ref["env"], kib=4)
    TALLY["full disks injected"] += 1
    assert r.returncode != 0
    assert "DiskFullError" in r.stderr and "no space left writing" in r.stderr
    assert "manifest.json" in r.stderr and "rerun the same command" in r.stderr
    assert not [f for f in os.listdir(d) if f.endswith(".tmp")]
    m = S.check_dataset(d)
    assert m["problems"] and not m["corrupted"]  # unfinished, nothing damaged is listed
    r = _run(["generate", d], ref["env"])
    assert r.returncode == 0, r.stderr
    _same_dataset(d, ref["gen"])
    TALLY["full disks survived"] += 1


@pytest.mark.slow
def test_full_disk_in_the_cli_is_one_clear_line(tiny_train, tmp_path):
    out = tmp_path / "run"
    args = [sys.executable, "-m", "lgas_jax._src.interface.cli.main", "train", "--data",
            str(tiny_train / "data"), "--out", str(out), "--batch", "16", "--epochs", "1",
            "--net", json.dumps(TINY_OVERRIDES),
            "--no-progress"]
    env = _env()
    r = subprocess.run(_limited(args, 64), env=env, text=True, capture_output=True, timeout=600)
    TALLY["full disks injected"] += 1
    assert r.returncode == 2, r.stderr
    line = r.stderr.strip().splitlines()[-1]
    assert line.startswith("lgas train: no space left writing ") and "epoch_0001.msgpack" in line
    assert "Traceback" not in r.stderr
    assert not [f for f in os.listdir(out) if f.endswith(".tmp") or f.startswith("epoch_")]
    r = subprocess.run(args, env=env, text=True, capture_output=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert os.path.exists(out / "best.msgpack")
    TALLY["full disks survived"] += 1


def _tmpfs(path, size: str) -> bool:
    os.makedirs(path, exist_ok=True)
    return subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                          capture_output=True).returncode == 0


@pytest.mark.skipif(os.geteuid() != 0, reason="mounting a tiny tmpfs needs root")
def test_full_filesystem_then_room_again_finishes_identical(ref):
    d = ref["base"] / "tiny_fs"
    if not _tmpfs(d, "24k"):
        pytest.skip("cannot mount a tmpfs here")
    try:
        r = _run(["generate", d], ref["env"])
        TALLY["full disks injected"] += 1
        assert r.returncode != 0 and "No space left on device" in r.stderr, r.stderr
        assert 0 < S.check_dataset(d)["samples_ok"] < W.GEN_SAMPLES
        subprocess.run(["mount", "-o", "remount,size=1m", str(d)], check=True)  # room again
        r = _run(["generate", d], ref["env"])
        assert r.returncode == 0, r.stderr
        _same_dataset(d, ref["gen"])
        TALLY["full disks survived"] += 1
    finally:
        subprocess.run(["umount", str(d)], capture_output=True)
