"""Write lgas_jax/weights/MODEL_CARD.md from the shipped checkpoints' metadata and the dataset
manifests of the runs that made them.

    python train/model_card.py --roi results/gpu_run_7 --scene results/gpu_run_7 [--note TEXT]

Each run folder holds the dataset's ``manifest.json`` and the run's ``run.log`` (the output of
``train/gpu_run.sh``, whose first ``NVIDIA ...`` line names the GPU).
"""

from __future__ import annotations

import argparse
import json
import os
import re

from lgas_jax._src.data import samples

WEIGHTS = os.path.join(os.path.dirname(__file__), "..", "lgas_jax", "weights")
FILES = {"roi": ("roi_scorenet.json", "ROI-ScoreNet", "ROI coverage after the view"),
         "scene": ("scorenet.json", "ScoreNet", "whole-interior coverage")}


def _row(name, d, target):
    t, v = d["test"], d["val"]
    return (f"| {name} | {target} | {t['rmse_points']:.2f} | {t['mae_points']:.2f} | "
            f"{t['spearman']:.3f} | {t['mean_baseline_rmse_points']:.2f} | {v['rmse_points']:.2f}"
            f" | {d['epoch']} of {d['epochs_run']} |")


def _data_section(run_dir: str, meta: dict) -> tuple[str, dict]:
    """(the Data paragraph of one net, its dataset's sampler config)."""
    m = samples.load_manifest(run_dir)
    checksum = samples.manifest_checksum(run_dir)
    log = open(os.path.join(run_dir, "run.log")).read()
    gen = re.search(r"generate_seconds ([0-9.]+)", log)
    readme = os.path.join(run_dir, "README.md")
    notes = log + (open(readme).read() if os.path.exists(readme) else "")
    gpu = re.search(r"(NVIDIA [A-Z][^,\n:]*?)(?:,|:| in | jax|\n)", notes)
    commit = re.search(r"generator_commit ([0-9a-f]{7,40})", log)
    c = m["config"]
    if checksum != meta["data_checksum"]:
        raise SystemExit(f"{run_dir}/manifest.json is not the dataset the weights were trained on")
    return f"""`lgas generate --samples {m['n_samples']} --shard-size {m['shard_size']} --seed {m['seed']}` (in
`train/gpu_run.sh`) on one {gpu.group(1) if gpu else 'NVIDIA GPU'}: {m['n_samples']} samples from
{m['n_samples'] // (c['situations'] * c['views_per_situation'])} random scenes ({c['situations']} situations x {c['views_per_situation']} views each), split by scene
0.8/0.1/0.1 -> {m['counts']}{f", scene generator of commit `{commit.group(1)}`" if commit else ""}. Data checksum `{checksum}`; `lgas generate` took
{float(gen.group(1)) if gen else float('nan'):.1f} s for all of it, compile and shard writing included. Log: `{run_dir}/`.""", c


def _test_data(meta: dict) -> str:
    """Where the test metrics come from when not from the training dataset's test split, and
    the training dataset's own test split beside them (``run_test``, train/ship.py)."""
    lines = []
    tests = {k: meta[k].get("test_data") for k in FILES}
    for k, t in tests.items():
        if t and (k == "roi" or t != tests["roi"]):
            where = ("all samples" if t["split"] == "all" else f"the {t['split']} split")
            who = ("Both nets'" if k == "roi" and t == tests["scene"] else f"{FILES[k][1]}'s")
            lines.append(f"{who} test metrics are on {where} of "
                         f"`{t['command']}` (data checksum `{t['data_checksum']}`): {t['why']}.")
    for k in FILES:
        r = meta[k].get("run_test")
        if r:
            lines.append(f"{FILES[k][1]} on its training dataset's own test split ({r['n']} "
                         f"samples of scenes never trained on): RMSE {r['rmse_points']:.2f}, MAE "
                         f"{r['mae_points']:.2f}, Spearman {r['spearman']:.3f}, predict-the-mean "
                         f"RMSE {r['mean_baseline_rmse_points']:.2f}.")
    return "\n\n".join(lines)


def main(runs: dict, note: str = "") -> str:
    meta = {k: json.load(open(os.path.join(WEIGHTS, FILES[k][0]))) for k in FILES}
    sections = {k: _data_section(runs[k], meta[k]) for k in FILES}
    c = sections["roi"][1]  # the sampler settings shared by both datasets
    if sections["roi"][0] == sections["scene"][0]:  # one dataset trained both nets
        data = (" and ".join(f"**{FILES[k][1]}** (`{FILES[k][0][:-5]}.*`)" for k in FILES)
                + f", both on one dataset: {sections['roi'][0]}")
        same = "The dataset's sampler"
    else:
        data = "\n\n".join(f"**{FILES[k][1]}** (`{FILES[k][0][:-5]}.*`): {sections[k][0]}"
                           for k in FILES)
        same = "Both datasets use the same sampler"
    training = "\n".join(f"- {FILES[k][1]}: `{meta[k]['command']}`" for k in FILES)
    card = f"""# Shipped scorer weights

`roi_scorenet.*` (ROI-ScoreNet, paper §III-C) and `scorenet.*` (the predecessor's whole-scene
ScoreNet, used by the S-* baselines). Load with `lgas_jax.load_scorenet("roi" | "scene")`. Each
`.json` holds the architecture (`net_config`), the training config, the data manifest checksum,
the metrics and the command; its `sha256` field checks the `.msgpack` (flax msgpack state dict).

## Data

{data}

{same}: per situation, ROI from a random (anchor, direction) with a
non-empty ROI; S^t after v0 plus 0-{c['max_history']} feasible views with 0-{c['max_removed']} objects removed and
restored; candidate views from the feasible sampler (half with the look-at point in the ROI box).
Camera {c['width']}x{c['height']}, hfov {c['hfov_deg']:.2f} deg; voxels {c['voxel']} m over {c['grid_extent']} m.

## Training

{training}

MSE, keyed shuffling, validation every epoch, best-validation checkpoint, early stop
(`--schedule cosine --weight-decay W`: cosine decay of the learning rate to 1/100 over
`--epochs`, AdamW; otherwise Adam at a constant rate).

## Held-out metrics (scenes never seen in training)

| net | target | test RMSE (points) | test MAE | test Spearman | predict-the-mean RMSE | val RMSE | best epoch |
| --- | --- | --- | --- | --- | --- | --- | --- |
{_row(FILES['roi'][1], meta['roi'], FILES['roi'][2])}
{_row(FILES['scene'][1], meta['scene'], FILES['scene'][2])}

{_test_data(meta)}
Targets, on a dataset whose seed is disjoint from the training data's: test RMSE <= 4.5 coverage
points and Spearman >= 0.95.
{note}

Architecture: 3 x (Conv3d k4 -> ReLU -> BatchNorm -> MaxPool 2) with 16/32/64 channels, a 1x1x1
conv to 16 channels and Dense 512 (the trunk, once per planning step); pose MLP 9 -> 64 -> 256 ->
512; head 1024 -> 256 -> 64 -> 1 with sigmoid. Inputs: one-hot (unknown, free, occupied) voxel
labels plus the ROI mask (ROI-ScoreNet: 4 channels; ScoreNet: 3); views relative to the grid
centre. 2,146,113 parameters, {meta['roi']['bytes'] / 1e6:.2f} MB per file.
"""
    path = os.path.join(WEIGHTS, "MODEL_CARD.md")
    with open(path, "w") as f:
        f.write(card)
    return path


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--roi", required=True, help="run folder of the shipped ROI-ScoreNet")
    p.add_argument("--scene", required=True, help="run folder of the shipped ScoreNet")
    p.add_argument("--note", default="", help="a paragraph after the metrics table")
    a = p.parse_args()
    print(main({"roi": a.roi, "scene": a.scene}, a.note))
