"""Write lgas_jax/weights/MODEL_CARD.md from the shipped checkpoints' metadata and the dataset
manifest of the run that made them.  python train/model_card.py RUN_DIR  (e.g. results/gpu_run_2)
"""

from __future__ import annotations

import json
import os
import re
import sys

WEIGHTS = os.path.join(os.path.dirname(__file__), "..", "lgas_jax", "weights")


def _row(name, d, target):
    t, v = d["test"], d["val"]
    return (f"| {name} | {target} | {t['rmse_points']:.2f} | {t['mae_points']:.2f} | "
            f"{t['spearman']:.3f} | {t['mean_baseline_rmse_points']:.2f} | {v['rmse_points']:.2f}"
            f" | {d['epoch']} of {d['epochs_run']} |")


def main(run_dir: str, extra: str = "") -> str:
    m = json.load(open(os.path.join(run_dir, "manifest.json")))
    log = open(os.path.join(run_dir, "run.log")).read()
    gen = re.search(r"generate_seconds ([0-9.]+)", log)
    r = json.load(open(os.path.join(WEIGHTS, "roi_scorenet.json")))
    s = json.load(open(os.path.join(WEIGHTS, "scorenet.json")))
    c = m["config"]
    card = f"""# Shipped scorer weights

`roi_scorenet.*` (ROI-ScoreNet, paper §III-C) and `scorenet.*` (the predecessor's whole-scene
ScoreNet, used by the S-* baselines). Load with `lgas_jax.load_scorenet("roi" | "scene")`. Each
`.json` holds the architecture (`net_config`), the training config, the data manifest checksum,
the metrics and the command; its `sha256` field checks the `.msgpack` (flax msgpack state dict).
Run logs: `{run_dir}/`.

## Data

`lgas generate --samples {m['n_samples']} --shard-size {m['shard_size']} --seed {m['seed']}` (in
`train/gpu_run.sh`) on one NVIDIA H200, jax 0.11.2: {m['n_samples']} samples from
{m['n_samples'] // (c['situations'] * c['views_per_situation'])} random scenes ({c['situations']} situations x {c['views_per_situation']} views each), split by scene
0.8/0.1/0.1 -> {m['counts']}. Per situation: ROI from a random (anchor, direction) with a
non-empty ROI; S^t after v0 plus 0-{c['max_history']} feasible views with 0-{c['max_removed']} objects removed and
restored; candidate views from the feasible sampler (half with the look-at point in the ROI box).
Camera {c['width']}x{c['height']}, hfov {c['hfov_deg']:.2f} deg; voxels {c['voxel']} m over {c['grid_extent']} m.
Data checksum `{r['data_checksum']}`. `lgas generate` took {float(gen.group(1)) if gen else float('nan'):.1f} s for all of it,
compile and shard writing included.

## Training

`{r['command']}` (ROI-ScoreNet) and `{s['command']}` (ScoreNet): Adam, MSE, keyed shuffling,
validation every epoch, best-validation checkpoint, early stop. Both trained side by side on the
H200 (times in run.log).

## Held-out metrics (test split: scenes never seen in training)

| net | target | test RMSE (points) | test MAE | test Spearman | predict-the-mean RMSE | val RMSE | best epoch |
| --- | --- | --- | --- | --- | --- | --- | --- |
{_row('ROI-ScoreNet', r, 'ROI coverage after the view')}
{_row('ScoreNet', s, 'whole-interior coverage')}

Targets of the issue: ROI-ScoreNet RMSE <= 5 points and Spearman >= 0.85; ScoreNet <= 5 points.
{extra}
Architecture: 3 x (Conv3d k4 -> ReLU -> BatchNorm -> MaxPool 2) with 16/32/64 channels, a 1x1x1
conv to 16 channels and Dense 512 (the trunk, once per planning step); pose MLP 9 -> 64 -> 256 ->
512; head 1024 -> 256 -> 64 -> 1 with sigmoid. Inputs: one-hot (unknown, free, occupied) voxel
labels plus the ROI mask (ROI-ScoreNet: 4 channels; ScoreNet: 3); views relative to the grid
centre. 2,146,113 parameters, {r['bytes'] / 1e6:.2f} MB per file.
"""
    path = os.path.join(WEIGHTS, "MODEL_CARD.md")
    with open(path, "w") as f:
        f.write(card)
    return path


if __name__ == "__main__":
    print(main(sys.argv[1], " ".join(sys.argv[2:])))
