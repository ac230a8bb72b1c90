"""Score scorer weights on a dataset none of whose scenes they were trained on (another seed):
every split and all samples pooled, for each kind and each set of weights, as JSON.

    lgas generate --samples 800 --shard-size 100 --seed 7 --out /tmp/heldout_s7
    python train/heldout.py --data /tmp/heldout_s7 --roi shipped runs/roi/best.msgpack \
        --scene shipped runs/scene/best.msgpack --out heldout_scores.json

Weights: ``shipped`` (lgas_jax/weights/), a checkpoint or a run folder. The scores are the ones
``lgas train --score-only`` prints (``training.heldout_metrics``), keyed ``kind|weights|split``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from lgas_jax._src.data import samples  # noqa: E402
from lgas_jax._src.models.training import heldout_metrics  # noqa: E402

SPLITS = samples.SPLITS + ("all",)


def score(data: str, weights: dict, batch: int = 64, splits=SPLITS) -> dict:
    """{"kind|weights|split": metrics} for weights {kind: [weights, ...]} on ``splits``."""
    out = {"data": os.path.abspath(data), "data_checksum": samples.manifest_checksum(data),
           "manifest": {k: samples.load_manifest(data)[k] for k in ("n_samples", "seed",
                                                                     "counts")}}
    for kind, ws in weights.items():
        for w in ws:
            for split in splits:
                out[f"{kind}|{w}|{split}"] = heldout_metrics(data, kind, w, split, batch)
    return out


def table(scores: dict) -> str:
    """A markdown table: RMSE points / Spearman per weights and split."""
    splits = [s for s in SPLITS if any(k.endswith(f"|{s}") for k in scores)]
    rows = ["| net | weights | " + " | ".join(f"{s} RMSE / Spearman" for s in splits) + " |",
            "| --- | --- |" + " --- |" * len(splits)]
    keys = sorted({k.rsplit("|", 1)[0] for k in scores if k.count("|") == 2})
    for key in keys:
        kind, w = key.split("|")
        cells = [f"{scores[f'{key}|{s}']['rmse_points']:.2f} / {scores[f'{key}|{s}']['spearman']:.3f}"
                 f" (n={scores[f'{key}|{s}']['n']})" for s in splits]
        rows.append(f"| {kind} | {w} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True, help="dataset folder made by 'lgas generate'")
    p.add_argument("--roi", nargs="*", default=[], metavar="WEIGHTS", help="ROI-ScoreNet weights")
    p.add_argument("--scene", nargs="*", default=[], metavar="WEIGHTS", help="ScoreNet weights")
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--splits", nargs="+", default=list(SPLITS), choices=SPLITS,
                   help="splits to score (default: every split and all pooled)")
    p.add_argument("--out", default=None, help="write the scores here (JSON)")
    a = p.parse_args(argv)
    scores = score(a.data, {"roi": a.roi, "scene": a.scene}, a.batch, a.splits)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(scores, f, indent=1)
    print(table(scores))
    return scores


if __name__ == "__main__":
    main()
