"""``lgas train`` and ``python train/train_scorenet.py``: train ROI-ScoreNet or ScoreNet on a
generated dataset. Both call ``training.train_from_dir``; the CLI adds its one-line errors."""

from __future__ import annotations

import argparse
import json
import shlex
import sys

from lgas_jax._src.interface.cli import options
from lgas_jax._src.interface.cli.errors import UsageError

HELP = "train ROI-ScoreNet or ScoreNet on a generated dataset"
DESCRIPTION = ("Train a viewpoint scorer with Adam on MSE, validating every epoch and keeping the "
               "best model (OUT/best.msgpack + best.json) with its held-out test metrics. "
               "Rerunning the same command resumes from the latest intact epoch checkpoint (to "
               "the same parameters as an uninterrupted run); --restart starts over.")


def add_train_args(p) -> None:
    """The training arguments ``lgas train`` and train/train_scorenet.py share."""
    from lgas_jax._src.models.training import TrainConfig

    d = TrainConfig()
    p.add_argument("--data", required=True, metavar="DIR",
                   help="dataset folder made by 'lgas generate' (with manifest.json)")
    p.add_argument("--kind", choices=("roi", "scene"), default="roi",
                   help="roi: ROI-ScoreNet, target ROI coverage (the paper's); scene: the "
                        "whole-scene ScoreNet baseline, target interior coverage (default: roi)")
    p.add_argument("--out", default="runs/train",
                   help="run folder: epoch checkpoints and best.msgpack/best.json "
                        "(default: runs/train)")
    p.add_argument("--seed", type=int, default=d.seed,
                   help=f"random seed of the initialisation and shuffling ({d.seed})")
    p.add_argument("--epochs", type=int, default=d.epochs, help=f"most epochs ({d.epochs})")
    p.add_argument("--init", default=None, metavar="WEIGHTS",
                   help="fine-tune: start from these weights (a checkpoint, a run folder, or "
                        "'shipped' for lgas_jax/weights/) instead of a random net")
    p.add_argument("--score-only", default=None, metavar="WEIGHTS",
                   help="train nothing: print these weights' metrics (a checkpoint, a run "
                        "folder, or 'shipped') on the dataset's held-out test split")
    p.add_argument("--batch", type=int, default=d.batch, help=f"batch size ({d.batch})")
    p.add_argument("--lr", type=float, default=d.lr, help=f"Adam learning rate ({d.lr:g})")
    p.add_argument("--patience", type=int, default=d.patience,
                   help=f"stop after this many epochs without a better validation RMSE "
                        f"({d.patience})")
    p.add_argument("--schedule", choices=("constant", "cosine"), default=d.schedule,
                   help=f"learning-rate schedule: constant, or cosine decay to lr/100 over "
                        f"--epochs ({d.schedule})")
    p.add_argument("--weight-decay", type=float, default=d.weight_decay,
                   help=f"decoupled weight decay (AdamW); 0 = plain Adam ({d.weight_decay:g})")
    p.add_argument("--net", default=None, metavar="JSON",
                   help='NetConfig overrides, e.g. \'{"channels": [8, 16, 32]}\' (grid shape '
                        "and voxel always come from the dataset)")
    p.add_argument("--no-resume", action="store_true",
                   help="refuse to continue a run found in --out (default: resume it)")
    options.add_restart(p, "training run (its checkpoints)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def config_from_args(args):
    """(TrainConfig, NetConfig overrides or None) from ``add_train_args`` arguments; raises
    ValueError on a bad value."""
    from lgas_jax._src.models.training import TrainConfig

    cfg = TrainConfig(lr=args.lr, batch=args.batch, epochs=args.epochs, patience=args.patience,
                      seed=args.seed, schedule=args.schedule, weight_decay=args.weight_decay)
    try:
        overrides = json.loads(args.net) if args.net else None
    except json.JSONDecodeError as e:
        raise ValueError(f"--net is not JSON: {e}") from None
    if overrides is not None and not isinstance(overrides, dict):
        raise ValueError("--net must be a JSON object, e.g. '{\"channels\": [8]}'")
    return cfg, overrides


def add_args(p) -> None:
    add_train_args(p)
    options.add_devices(p)


def _logger(prefix: str):
    """What a resumed run found (damaged checkpoints, the epoch it continues after), on stderr."""
    return lambda m: print(f"{prefix}: {m}", file=sys.stderr, flush=True)


def _summary(meta) -> dict:
    return {k: meta.get(k) for k in ("kind", "epoch", "epochs_run", "stopped_early", "val",
                                     "test", "data_checksum")}


def _score_only(args) -> dict:
    """--score-only: the weights' held-out test metrics, printed as JSON."""
    from lgas_jax._src.models.training import heldout_metrics

    m = heldout_metrics(args.data, args.kind, args.score_only, "test", args.batch)
    print(json.dumps(m, indent=1))
    return m


def run(args) -> int:
    """``lgas train``: the validated arguments -> a trained run folder."""
    from lgas_jax._src.models.training import train_from_dir

    if args.score_only:
        _score_only(args)
        return 0
    devices = options.check_devices(args)
    try:
        cfg, overrides = config_from_args(args)
    except ValueError as e:
        raise UsageError(f"lgas train: {' '.join(str(e).split())}") from None
    meta = train_from_dir(args.data, args.out, args.kind, cfg, net_overrides=overrides,
                          extra_meta={"command": shlex.join(["lgas"] + sys.argv[1:])},
                          resume=not args.no_resume, progress=not args.no_progress,
                          devices=devices, restart=args.restart, log=_logger("lgas train"),
                          init=args.init)
    print(json.dumps(_summary(meta), indent=1))
    print(f"best model: {args.out}/best.msgpack + best.json")
    return 0


def build_parser(prog: str = "train_scorenet.py") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description=(
        "Train ROI-ScoreNet (--kind roi, target: ROI coverage) or ScoreNet (--kind scene, "
        "target: whole-interior coverage) on a dataset made by generate_dataset. Resumes from "
        "the latest epoch checkpoint in --out; the best model is OUT/best.msgpack + best.json."))
    add_train_args(p)
    p.add_argument("--devices", type=int, default=None, metavar="N",
                   help="data-parallel over the first N devices (--batch must be a multiple of "
                        "N); default: one device")
    return p


def main(argv=None, prog: str = "train/train_scorenet.py") -> dict:
    """``python train/train_scorenet.py``: argparse's own errors, returns the run's meta."""
    from lgas_jax._src.models.training import train_from_dir
    from lgas_jax._src.runtime.distributed import maybe_initialize_distributed, resolve_mesh

    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(prog).parse_args(argv)
    maybe_initialize_distributed()  # multi-host launches (srun, mpirun): before any JAX work
    try:
        cfg, overrides = config_from_args(args)
        mesh = resolve_mesh(args.devices)
        if mesh is not None and args.batch % mesh.size:
            raise ValueError(f"--batch {args.batch} must be a multiple of --devices {mesh.size}")
    except ValueError as e:
        build_parser(prog).error(str(e))
    if args.score_only:
        return _score_only(args)
    meta = train_from_dir(args.data, args.out, args.kind, cfg, net_overrides=overrides,
                          extra_meta={"command": shlex.join(["python", prog] + argv)},
                          resume=not args.no_resume, progress=not args.no_progress, mesh=mesh,
                          restart=args.restart, log=_logger(prog), init=args.init)
    print(json.dumps(_summary(meta), indent=1))
    return meta
