"""Training: learns a held-out target, metrics, checkpoints, resume, CLI."""

import json
import os
import shutil

import jax
import numpy as np
import pytest

from lgas_jax._src.models import checkpoint as ckpt
from lgas_jax._src.models import nets
from lgas_jax._src.models import predict
from lgas_jax._src.data import samples as S
from lgas_jax._src.models import training as T
from lgas_jax._src.models.nets import NetConfig
from synthetic_data import SMALL_VOXEL, TINY_NET, make_synthetic

CFG = NetConfig(**TINY_NET)


def by_scene(data, seed=0):
    sp = S.split_scenes(data.scene_id, seed)
    return [data.take(np.isin(data.scene_id, sp[k])) for k in S.SPLITS]


def leaves_equal(a, b):
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(la) == len(lb) and all(np.array_equal(np.asarray(x), np.asarray(y))
                                      for x, y in zip(la, lb))


def test_spearman_matches_scipy():
    stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = rng.integers(0, 6, 40).astype(float)  # many ties
        b = a + rng.normal(0, 2, 40)
        assert T.spearman(a, b) == pytest.approx(stats.spearmanr(a, b)[0], abs=1e-12)
        np.testing.assert_allclose(T.rankdata(a), stats.rankdata(a))
    assert T.spearman(np.ones(5), np.arange(5)) == 0.0
    m = T.regression_metrics([0.1, 0.5], [0.2, 0.5], mean_baseline=0.35)
    assert m["rmse_points"] == pytest.approx(100 * np.sqrt(0.005))
    assert m["mae_points"] == pytest.approx(5.0)
    assert m["mean_baseline_rmse_points"] == pytest.approx(15.0)


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    """A tiny ROI-ScoreNet trained on 1,000 synthetic samples of ~250 scenes."""
    train, val, test = by_scene(make_synthetic(jax.random.PRNGKey(0), 1000))
    out = tmp_path_factory.mktemp("learn")
    meta = T.fit(train, val, out, "roi", CFG, T.TrainConfig(lr=3e-3, batch=32, epochs=10,
                                                             patience=10, seed=0),
                 test=test, progress=False)
    return meta, out, test


def test_beats_mean_baseline_on_held_out_scenes(learned):
    meta, _, _ = learned
    t = meta["test"]
    # unseen scenes; the baseline predicts the training mean
    assert t["rmse_points"] < 0.7 * t["mean_baseline_rmse_points"], t
    assert t["spearman"] > 0.6, t
    assert meta["val"]["rmse_points"] < 0.7 * meta["val"]["mean_baseline_rmse_points"]


def test_checkpoint_round_trip(learned):
    meta, out, test = learned
    net, variables = ckpt.load_checkpoint(out)
    assert isinstance(net, nets.ROIScoreNet) and net.cfg == CFG
    pred = predict.predict_coverage(net, variables, test.grid, test.roi, test.view,
                                    origin=test.origin)
    m = T.regression_metrics(pred, test.coverage)
    assert m["rmse_points"] == pytest.approx(meta["test"]["rmse_points"], rel=1e-4)
    # the train-state checkpoint holds the same best model
    last = sorted(p for p in os.listdir(out) if p.startswith("epoch_"))[-1]
    _, v2 = ckpt.load_checkpoint(out / last)
    assert leaves_equal(variables, v2)
    assert len([p for p in os.listdir(out) if p.startswith("epoch_")]) == 4  # last two kept
    best = json.loads((out / "best.json").read_text())
    assert best["kind"] == "roi" and best["net_config"] == CFG.to_dict()
    assert best["epoch"] == meta["epoch"] and "spearman" in best["val"]


@pytest.mark.parametrize("damage", ["flip", "truncate", "json"])
def test_damaged_checkpoint_names_file(learned, tmp_path, damage):
    _, out, _ = learned
    for ext in (".msgpack", ".json"):
        (tmp_path / ("best" + ext)).write_bytes((out / ("best" + ext)).read_bytes())
    if damage == "json":
        p = tmp_path / "best.json"
        p.write_text(p.read_text()[:40])
        name = "best.json"
    else:
        p = tmp_path / "best.msgpack"
        raw = bytearray(p.read_bytes())
        if damage == "flip":
            raw[len(raw) // 2] ^= 0x10
        else:
            raw = raw[: len(raw) // 2]
        p.write_bytes(bytes(raw))
        name = "best.msgpack"
    with pytest.raises(ckpt.CheckpointError, match=name):
        ckpt.load_checkpoint(tmp_path / "best")
    with pytest.raises(ckpt.CheckpointError, match="does not exist"):
        ckpt.load_checkpoint(tmp_path / "missing")


def test_resume_equals_uninterrupted(tmp_path):
    train, val, _ = by_scene(make_synthetic(jax.random.PRNGKey(5), 160))
    cfg2 = T.TrainConfig(lr=3e-3, batch=32, epochs=3, patience=5, seed=1)
    T.fit(train, val, tmp_path / "a", "roi", CFG, cfg2, progress=False)
    # "killed" after one epoch, then the same command again
    T.fit(train, val, tmp_path / "b", "roi", CFG, cfg2.replace(epochs=1), progress=False)
    meta_b = T.fit(train, val, tmp_path / "b", "roi", CFG, cfg2, progress=False)
    assert meta_b["epochs_run"] == 3
    _, raw_a = ckpt.read_checkpoint(tmp_path / "a" / "epoch_0003")
    _, raw_b = ckpt.read_checkpoint(tmp_path / "b" / "epoch_0003")
    assert leaves_equal(raw_a, raw_b)
    ha = json.loads((tmp_path / "a" / "epoch_0003.json").read_text())["history"]
    hb = json.loads((tmp_path / "b" / "epoch_0003.json").read_text())["history"]
    untimed = lambda h: [{k: v for k, v in e.items() if k != "wall_s"} for e in h]  # noqa: E731
    assert untimed(ha) == untimed(hb) and all(e["wall_s"] > 0 for e in ha + hb)
    with pytest.raises(ckpt.CheckpointError, match="train_config"):
        T.fit(train, val, tmp_path / "b", "roi", CFG, cfg2.replace(lr=1e-2), progress=False)
    with pytest.raises(ckpt.CheckpointError, match="already holds"):
        T.fit(train, val, tmp_path / "b", "roi", CFG, cfg2, resume=False, progress=False)
    with pytest.raises(ValueError, match="fewer than one batch"):
        T.fit(train.take(np.arange(8)), val, tmp_path / "c", "roi", CFG, cfg2, progress=False)


def test_cli_on_generated_dataset(tmp_path, capsys):
    from lgas_jax._src.interface.cli.train import main

    def make_fn(key, index):
        return make_synthetic(key, 24, samples_per_scene=3, scene_id_offset=100 * index)

    data = tmp_path / "data"
    S.generate_dataset(data, make_fn, 144, 24, seed=0, config={"voxel": SMALL_VOXEL},
                       progress=False)
    net_json = json.dumps({k: v for k, v in CFG.to_dict().items()
                           if k not in ("grid_shape", "voxel")})
    meta = main(["--data", str(data), "--kind", "scene", "--out", str(tmp_path / "run"),
                 "--epochs", "1", "--batch", "32", "--net", net_json, "--no-progress"])
    assert meta["kind"] == "scene" and meta["epoch"] == 1 and "test" in meta
    assert meta["data_checksum"] == S.manifest_checksum(data)
    assert "train/train_scorenet.py" in meta["command"]
    assert json.loads(capsys.readouterr().out)["kind"] == "scene"
    net, _ = ckpt.load_checkpoint(tmp_path / "run")
    assert isinstance(net, nets.ScoreNet)
    # --score-only: the same held-out numbers from the weights alone, nothing trained
    capsys.readouterr()
    scored = main(["--data", str(data), "--kind", "scene", "--score-only", str(tmp_path / "run")])
    for k in ("rmse_points", "spearman", "n"):
        assert scored[k] == pytest.approx(meta["test"][k], rel=1e-5), k
    assert json.loads(capsys.readouterr().out)["split"] == "test"
    with pytest.raises(ValueError, match="not a 'roi' net"):
        T.heldout_metrics(data, "roi", str(tmp_path / "run"))
    # train/heldout.py pools every split ("all"); train/ship.py copies the run into a weights
    # folder with those scores as its test metrics
    heldout, ship = (_script(name) for name in ("heldout", "ship"))
    best = str(tmp_path / "run" / "best.msgpack")
    scores = heldout.score(str(data), {"scene": [best]})
    assert scores[f"scene|{best}|all"]["n"] == 144
    assert scores[f"scene|{best}|test"]["rmse_points"] == pytest.approx(meta["test"]["rmse_points"])
    run = tmp_path / "shipped_run"
    run.mkdir()
    for ext in (".msgpack", ".json"):
        shutil.copyfile(tmp_path / "run" / f"best{ext}", run / f"scene_best{ext}")
    scores[f"scene|{run}/scene_best.msgpack|all"] = scores[f"scene|{best}|all"]
    (tmp_path / "w").mkdir()
    shipped = ship.ship(str(run), scores, "lgas generate --seed 7", "another seed", ("scene",),
                        weights=str(tmp_path / "w"))["scene"]
    assert shipped["test"]["n"] == 144 and shipped["run_test"] == meta["test"]
    assert shipped["test_data"]["split"] == "all"
    assert isinstance(ckpt.load_checkpoint(tmp_path / "w" / "scorenet")[0], nets.ScoreNet)


def _script(name):
    """train/NAME.py as a module."""
    import importlib.util

    path = os.path.join(os.path.dirname(__file__), "..", "train", f"{name}.py")
    spec = importlib.util.spec_from_file_location(f"train_{name}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_load_scorenet_shipped_or_clear_error():
    for kind in ("roi", "scene"):
        stem = os.path.join(ckpt.weights_dir(), ckpt.WEIGHT_FILES[kind])
        if os.path.exists(stem + ".msgpack"):
            net, _ = ckpt.load_scorenet(kind)
            assert isinstance(net, nets.NETS[kind])
        else:
            with pytest.raises(FileNotFoundError, match="train_scorenet.py"):
                ckpt.load_scorenet(kind)
    with pytest.raises(ValueError, match="kind"):
        ckpt.load_scorenet("vpformer")


def test_fine_tune_starts_from_the_given_weights(learned, tmp_path):
    """init=: the run starts from those weights (a negligible step keeps the learned net's
    held-out RMSE; a random start is far worse), and a net of another shape is refused."""
    meta, out, test = learned
    train, val, _ = by_scene(make_synthetic(jax.random.PRNGKey(0), 1000))
    still = T.TrainConfig(lr=1e-9, batch=32, epochs=1, patience=1, seed=3)
    tuned = T.fit(train, val, tmp_path / "ft", "roi", CFG, still, test=test, progress=False,
                  init=str(out))
    assert tuned["test"]["rmse_points"] == pytest.approx(meta["test"]["rmse_points"], rel=0.05)
    assert tuned["init_weights"] == ckpt.read_meta(out)["sha256"]
    fresh = T.fit(train, val, tmp_path / "fresh", "roi", CFG, still, test=test, progress=False)
    assert fresh["test"]["rmse_points"] > 1.2 * meta["test"]["rmse_points"]
    other = NetConfig(**dict(TINY_NET, channels=(4, 4)))
    with pytest.raises(ValueError, match="init weights"):
        T.fit(train, val, tmp_path / "bad", "roi", other, still, progress=False, init=str(out))
