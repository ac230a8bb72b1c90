"""Copy a run's best checkpoints into lgas_jax/weights/ with their held-out metrics.

    python train/ship.py --run RUN_DIR --scores heldout_scores.json \
        --test-command "lgas generate --samples 800 --shard-size 100 --seed 7" --why TEXT

RUN_DIR is what train/gpu_run.sh left in $OUT (``roi_best.msgpack`` + ``roi_best.json`` and the
same for ``scene``, meta.tgz unpacked beside them); the scores are train/heldout.py's JSON on a
dataset of another seed than the training data's. Each net's ``test`` metrics become that
dataset's pooled ("all") scores, and ``test_data`` names the dataset (train/model_card.py prints
both). The msgpack is copied byte for byte, and its sha256 is checked against the run's JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from lgas_jax._src.models import checkpoint  # noqa: E402
from lgas_jax._src.runtime import fileio  # noqa: E402

SPLIT = "all"


def ship(run: str, scores: dict, command: str, why: str, kinds=("roi", "scene"),
         weights: str | None = None) -> dict:
    """Copy ``run``'s ``KIND_best`` checkpoints into ``weights``; returns {kind: new meta}."""
    weights = weights or checkpoint.weights_dir()
    out = {}
    for kind in kinds:
        src = os.path.join(run, f"{kind}_best")
        meta = checkpoint.read_meta(src)
        with open(src + ".msgpack", "rb") as f:
            if fileio.sha256_bytes(f.read()) != meta["sha256"]:
                raise SystemExit(f"{src}.msgpack does not match {src}.json")
        if meta.get("kind") != kind:
            raise SystemExit(f"{src}.json holds a {meta.get('kind')!r} net, not {kind!r}")
        key = f"{kind}|{src}.msgpack|{SPLIT}"
        if key not in scores:
            raise SystemExit(f"no '{key}' in the scores (train/heldout.py --{kind} {src}.msgpack)")
        s = scores[key]
        if "test" in meta:  # the run's own test split, kept beside the held-out one
            meta["run_test"] = meta["test"]
        meta["test"] = {k: s[k] for k in ("n", "rmse_points", "mae_points", "spearman",
                                          "mean_baseline_rmse_points")}
        meta["test_data"] = {"command": command, "data_checksum": scores["data_checksum"],
                             "split": SPLIT, "why": why}
        stem = os.path.join(weights, checkpoint.WEIGHT_FILES[kind])
        shutil.copyfile(src + ".msgpack", stem + ".msgpack")
        fileio.atomic_write_json(stem + ".json", meta)
        checkpoint.load_checkpoint(stem)  # the copy loads and checks
        out[kind] = meta
    return out


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", required=True, help="train/gpu_run.sh's output folder")
    p.add_argument("--scores", required=True, help="train/heldout.py's JSON")
    p.add_argument("--test-command", required=True, help="the held-out dataset's lgas generate")
    p.add_argument("--why", required=True, help="why these are the test metrics (one clause)")
    p.add_argument("--kinds", nargs="+", default=["roi", "scene"])
    a = p.parse_args()
    with open(a.scores) as f:
        scores = json.load(f)
    metas = ship(a.run, scores, a.test_command, a.why, a.kinds)
    for k, m in metas.items():
        print(k, json.dumps(m["test"]))
