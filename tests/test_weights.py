"""The shipped weights on fresh held-out scenes generated here (never seen in training)."""
# The shipped nets were fine-tuned on 60,000 samples (seed 0) of the current scene generator
# (lgas_jax/weights/MODEL_CARD.md, results/gpu_run_7/). On 800 held-out samples (80 scenes,
# seed 7) they measure RMSE 3.58 (roi) and 2.33 (scene) points, Spearman 0.985 and 0.991: the
# targets (RMSE <= 4.5, Spearman >= 0.95) are met. The 60 samples here (6 scenes, seed 4242)
# measure 4.02 / 0.943 (roi) and 2.51 / 0.954 (scene) on CPU, against 8.90 / 0.88 and
# 8.10 / 0.82 for the nets trained on the previous generator; with full front rows
# (SceneConfig.front_span) 3.18 / 0.955 and 2.53 / 0.966. The bounds below hold for both with
# room for the arithmetic's platform noise. Six scenes are too few for a rank
# correlation at the target's precision: the slow test checks the targets on 30 scenes.

import jax
import numpy as np
import pytest

from lgas_jax._src.models.checkpoint import load_scorenet
from lgas_jax._src.data.datagen import make_samples
from lgas_jax._src.models.predict import TRUNK_DTYPES, predict_coverage
from lgas_jax._src.models.training import regression_metrics

BOUNDS = {"roi": 4.3, "scene": 2.8}  # RMSE points, the 60 samples
SPEARMAN = 0.93  # the 60 samples (6 scenes)
TARGET_RMSE, TARGET_SPEARMAN = 4.5, 0.95  # on a dataset of another seed than the training data's


def _predictions(seed: int, n: int):
    """{kind: ({dtype: predictions (n,)}, target (n,))} on n fresh samples (10 per scene)."""
    s = make_samples(jax.random.PRNGKey(seed), n, batch_scenes=6)
    out = {}
    for kind, target in (("roi", s.coverage), ("scene", s.scene_coverage)):
        net, variables = load_scorenet(kind)
        preds = {dtype: np.concatenate([np.asarray(predict_coverage(
            net, variables, s.grid[sl], s.roi[sl] if kind == "roi" else None, s.view[sl],
            origin=s.origin[sl], trunk_dtype=dtype))
            for sl in (slice(i, i + 20) for i in range(0, len(s), 20))])
            for dtype in TRUNK_DTYPES}
        out[kind] = (preds, np.asarray(target))
    return out


@pytest.fixture(scope="module")
def predictions():
    return _predictions(4242, 60)


def test_bfloat16_trunk_predicts_as_float32(predictions):
    """A bfloat16 trunk (the planner's fast option) predicts within a point of float32."""
    for kind, (preds, target) in predictions.items():
        assert np.abs(preds["bfloat16"] - preds["float32"]).max() < 0.01, kind
        m, m16 = (regression_metrics(preds[d], target) for d in ("float32", "bfloat16"))
        assert abs(m16["rmse_points"] - m["rmse_points"]) < 0.2, (kind, m, m16)


def _check(predictions, rmse: dict, spearman: float):
    for kind, (preds, target) in predictions.items():
        m = regression_metrics(preds["float32"], target)
        base = float(np.sqrt(np.mean((target - target.mean()) ** 2))) * 100
        assert m["rmse_points"] < rmse[kind], (kind, m)
        assert m["rmse_points"] < 0.3 * base, (kind, m, base)
        assert m["spearman"] > spearman, (kind, m)


def test_shipped_scorers_predict_held_out_coverage(predictions):
    _check(predictions, BOUNDS, SPEARMAN)


@pytest.mark.slow
def test_shipped_scorers_meet_the_targets_on_30_scenes():
    """The targets on 300 fresh samples (30 scenes of a seed no training set used)."""
    _check(_predictions(4343, 300), {"roi": TARGET_RMSE, "scene": TARGET_RMSE}, TARGET_SPEARMAN)
