"""Arguments that cannot succeed are refused before any work, with the smallest value that
works; a folder left by a failed or interrupted run can be finished or cleanly restarted; the
messages say one thing."""

import json
import os
import sys
import time

import pytest

from lgas_jax._src.data import samples as S
from lgas_jax._src.interface.cli.main import main

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from synthetic_data import make_synthetic  # noqa: E402


def _make_fn(key, i):
    return make_synthetic(key, 8, samples_per_scene=4, scene_id_offset=2 * i)


def _gen(d, n, **kw):
    return S.generate_dataset(d, _make_fn, n, 8, seed=1, config={"voxel": 0.05}, progress=False,
                              **kw)


def _listing(d) -> dict:
    return {f: open(os.path.join(d, f), "rb").read() for f in sorted(os.listdir(d))}


def _refused(argv, capsys) -> str:
    t0 = time.perf_counter()
    assert main(argv) == 2
    assert time.perf_counter() - t0 < 10  # refused before any compile
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def test_too_few_samples_for_the_split_is_refused_with_the_smallest_that_works(tmp_path,
                                                                                capsys):
    out = tmp_path / "data"
    err = _refused(["generate", "--samples", "20", "--out", str(out)], capsys)
    assert "--samples 20 makes 2 scene(s) of 10 samples" in err
    assert "use --samples 30 or more" in err
    err = _refused(["generate", "--samples", "5", "--situations", "1", "--views", "2",
                    "--shard-size", "4", "--out", str(out)], capsys)
    assert "use --samples 6 or more" in err
    assert not out.exists()  # nothing was written
    from lgas_jax._src.data.datagen import SampleConfig, generate, min_samples

    assert min_samples(SampleConfig()) == 30
    with pytest.raises(ValueError, match="use n_samples >= 30"):
        generate(out, 29)


def test_shard_size_refusal_names_a_size_that_works(tmp_path, capsys):
    err = _refused(["generate", "--shard-size", "505", "--out", str(tmp_path)], capsys)
    assert "e.g. --shard-size 500" in err
    err = _refused(["generate", "--shard-size", "7", "--out", str(tmp_path)], capsys)
    assert "e.g. --shard-size 10" in err


def test_batch_larger_than_the_train_split_is_refused_before_loading(tmp_path, capsys):
    d = tmp_path / "data"
    _gen(d, 40)
    n_train = S.load_manifest(d)["counts"]["train"]
    err = _refused(["train", "--data", str(d), "--out", str(tmp_path / "run"), "--batch",
                    str(n_train + 1)], capsys)
    assert f"{n_train} training samples is fewer than one batch ({n_train + 1})" in err
    assert f"--batch {n_train}" in err
    assert not (tmp_path / "run").exists()


def test_a_dataset_the_split_refused_is_finished_with_more_samples(tmp_path, capsys):
    """The folder a too-small run left (all samples there, 2 scenes, never finished) says what
    to do, and doing it finishes it to what a fresh run of that size makes."""
    d = tmp_path / "left"
    with pytest.raises(S.DatasetError, match="need at least 3 distinct scenes"):
        _gen(d, 8)  # one shard, 2 scenes: the split fails after the work
    with pytest.raises(S.DatasetError) as e:
        S.load_split(d, "train")
    msg = str(e.value)
    assert "has all 8 samples but only 2 scenes" in msg
    assert "at least 12 samples" in msg and "incomplete" not in msg
    said = []
    _gen(d, 12, log=said.append)  # the value the message named
    assert said[0] == f"finishing the unfinished dataset in {d} with 12 samples instead of 8"
    assert "1 of 2 shards intact, kept" in said[1]
    _gen(tmp_path / "fresh", 12)
    assert _listing(d) == _listing(tmp_path / "fresh")


def test_an_interrupted_dataset_is_finished_with_another_count_or_restarted(tmp_path):
    fresh = tmp_path / "fresh"
    _gen(fresh, 24)
    d = tmp_path / "d"
    _gen(d, 40)
    m = json.loads((d / S.MANIFEST).read_text())
    m.update(shards=m["shards"][:2], complete=False, splits=None, counts=None)
    (d / S.MANIFEST).write_text(json.dumps(m))  # stopped after two of five shards
    with pytest.raises(S.DatasetError) as e:
        S.load_split(d, "val")
    assert "incomplete (16 of 40 samples); rerun the same generate command" in str(e.value)
    _gen(d, 24)  # finished with fewer samples: shards 0, 1 kept, the rest made or dropped
    assert _listing(d) == _listing(fresh)
    with pytest.raises(S.DatasetError) as e:
        S.generate_dataset(d, _make_fn, 24, 8, seed=2, config={"voxel": 0.05}, progress=False)
    msg = str(e.value)
    assert "holds a complete dataset made with a different seed 1 (now 2)" in msg
    assert "lgas generate --restart" in msg
    said = []
    S.generate_dataset(d, _make_fn, 24, 8, seed=1, config={"voxel": 0.05, "extra": 1},
                       progress=False, restart=True, log=said.append)
    assert said[0].startswith("restart: deleted 4 files")
    assert S.check_dataset(d)["problems"] == []


def test_config_difference_names_the_setting(tmp_path):
    d = tmp_path / "d"
    S.generate_dataset(d, _make_fn, 16, 8, seed=1, config={"voxel": 0.05, "width": 320},
                       progress=False)
    with pytest.raises(S.DatasetError, match=r"config\.width 320 \(now 160\)"):
        S.generate_dataset(d, _make_fn, 16, 8, seed=1, config={"voxel": 0.05, "width": 160},
                           progress=False)


def test_train_run_of_other_settings_says_how_to_continue_or_restart(tmp_path):
    from lgas_jax._src.models.checkpoint import CheckpointError
    from lgas_jax._src.models.training import TrainConfig, fit
    from lgas_jax._src.models.nets import NetConfig
    from synthetic_data import TINY_NET

    run = tmp_path / "run"
    run.mkdir()
    (run / "epoch_0001.json").write_text("{}")
    s = make_synthetic(__import__("jax").random.PRNGKey(0), 32)
    with pytest.raises(CheckpointError, match=r"already holds a training run.*lgas train "
                                              r"--restart"):
        fit(s, s, run, "roi", NetConfig(**TINY_NET), TrainConfig(batch=16), resume=False,
            progress=False)


def test_evaluate_journal_of_other_settings_is_refused_then_restartable(tmp_path):
    from lgas_jax._src.evaluation import journal as J

    path = tmp_path / J.JOURNAL
    assert J.open_journal(path, {"n_scenes": 3, "methods": ["Random"]}, print) == {}
    rows = [{"method": "Random", "scene": 0}]
    (path.open("a")).write(json.dumps({"method": "Random", "start": 0, "rows": rows}) + "\n")
    with path.open("a") as f:
        f.write('{"method": "Random", "start": 1, "ro')  # a line cut by a kill
    said = []
    done = J.open_journal(path, {"n_scenes": 3, "methods": ["Random"]}, said.append)
    assert done == {("Random", 0): rows}
    assert said == [f"resuming from {path}: 1 episodes already run are kept"]
    assert path.read_text().endswith("}\n")  # the torn line is cut off
    with pytest.raises(ValueError, match=r"other n_scenes; rerun with its arguments to finish "
                                         r"it, or delete it and start over \(lgas evaluate "
                                         r"--restart\)"):
        J.open_journal(path, {"n_scenes": 4, "methods": ["Random"]}, print)
