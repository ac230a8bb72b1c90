"""Command line for training a scorer: ``python train/train_scorenet.py`` (and ``lgas train``)."""

from __future__ import annotations

import argparse
import json
import shlex
import sys

from lgas_jax._src.cli_train import add_train_args, config_from_args
from lgas_jax._src.distributed import maybe_initialize_distributed, resolve_mesh
from lgas_jax._src.training import train_from_dir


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
    meta = train_from_dir(args.data, args.out, args.kind, cfg, net_overrides=overrides,
                          extra_meta={"command": shlex.join(["python", prog] + argv)},
                          resume=not args.no_resume, progress=not args.no_progress, mesh=mesh)
    summary = {k: meta.get(k) for k in ("kind", "epoch", "epochs_run", "stopped_early", "val",
                                        "test", "data_checksum")}
    print(json.dumps(summary, indent=1))
    return meta
