"""The shipped weights on fresh held-out scenes generated here (never seen in training)."""
# 60 fresh samples (6 scenes): the shipped nets measure 5.60 (roi) and 2.36 (scene) RMSE points here
# on CPU (on 400 held-out samples of 40 scenes: 4.38 and 3.19, lgas_jax/weights/MODEL_CARD.md);
# the bounds leave room for the sampling noise of 60 samples.

import jax
import numpy as np

from lgas_jax._src.models.checkpoint import load_scorenet
from lgas_jax._src.data.datagen import make_samples
from lgas_jax._src.models.predict import TRUNK_DTYPES, predict_coverage
from lgas_jax._src.models.training import regression_metrics


def test_shipped_scorers_predict_held_out_coverage():
    s = make_samples(jax.random.PRNGKey(4242), 60, batch_scenes=6)
    for kind, target, rmse_max in (("roi", s.coverage, 6.0), ("scene", s.scene_coverage, 5.0)):
        net, variables = load_scorenet(kind)
        preds = {}
        for dtype in TRUNK_DTYPES:
            preds[dtype] = np.concatenate([np.asarray(predict_coverage(
                net, variables, s.grid[sl], s.roi[sl] if kind == "roi" else None, s.view[sl],
                origin=s.origin[sl], trunk_dtype=dtype))
                for sl in (slice(i, i + 20) for i in range(0, len(s), 20))])
        m = regression_metrics(preds["float32"], target)
        # a bfloat16 trunk (the planner's fast option) predicts within a point of float32
        assert np.abs(preds["bfloat16"] - preds["float32"]).max() < 0.01, kind
        m16 = regression_metrics(preds["bfloat16"], target)
        assert abs(m16["rmse_points"] - m["rmse_points"]) < 0.2, (kind, m, m16)
        base = float(np.sqrt(np.mean((target - target.mean()) ** 2))) * 100
        assert m["rmse_points"] < rmse_max, (kind, m)
        assert m["rmse_points"] < 0.6 * base, (kind, m, base)
        assert m["spearman"] > 0.85, (kind, m)
