"""``lgas generate``: training samples from many random simulated shelves, sharded and resumable."""

from __future__ import annotations

import json
import sys

from lgas_jax._src.interface.cli import options
from lgas_jax._src.interface.cli.errors import UsageError

HELP = "make a training dataset (shards + manifest, resumable)"
DESCRIPTION = ("Generate ROI-ScoreNet/ScoreNet training samples (S^t, S_ROI, v, c) from many "
               "random simulated shelves at once (paper section IV). An interrupted run "
               "continues where it stopped when rerun with the same arguments (it says what it "
               "kept and rebuilt); the result is identical. --verify checks a dataset without "
               "writing.")


def add_args(p) -> None:
    options.add_out(p, "data/samples")
    options.add_seed(p, "the scenes and samples")
    p.add_argument("--samples", type=int, default=10000, help="number of samples (10000)")
    p.add_argument("--shard-size", type=int, default=500,
                   help="samples per shard file; a multiple of situations x views (500)")
    p.add_argument("--batch-scenes", type=int, default=16,
                   help="scenes simulated at once (vmap); raise it on a GPU (16)")
    options.add_camera(p)
    p.add_argument("--situations", type=int, default=2, help="situations per scene (2)")
    p.add_argument("--views", type=int, default=5, help="labelled views per situation (5)")
    p.add_argument("--writers", type=int, default=None,
                   help="threads that compress and write shards while the next one is made "
                        "(default min(4, CPUs) with a GPU, 1 = inline on a CPU backend)")
    options.add_devices(p)
    options.add_progress(p)
    p.add_argument("--verify", action="store_true",
                   help="only check the dataset in --out (every shard against its checksum) and "
                        "say what a rerun would rebuild; writes nothing; exit 1 if it is not "
                        "complete and intact")
    options.add_restart(p, "dataset (finished or not)")


def verify(out: str) -> int:
    """``lgas generate --verify``: the dataset's state, one line per problem; 0 when intact."""
    from lgas_jax._src.data.samples import check_dataset

    rep = check_dataset(out)
    if not rep["problems"]:
        print(f"{out}: complete and intact: {rep['num_shards']} shards, {rep['samples_ok']} "
              f"samples, every sha256 matches the manifest")
        return 0
    state = "complete" if rep["complete"] else "unfinished"
    print(f"{out}: {state}, {len(rep['ok'])} of {rep['num_shards']} shards intact "
          f"({rep['samples_ok']} of {rep['n_samples']} samples):")
    for line in rep["problems"]:
        print(f"  {line}")
    print("rerun the generate command that made it to rebuild what is missing or damaged")
    return 1


def run(args) -> int:
    from lgas_jax._src.data.datagen import SampleConfig, generate, min_samples

    if args.verify:
        return verify(args.out)

    if args.samples < 1 or args.shard_size < 1 or args.batch_scenes < 1 or (
            args.writers is not None and args.writers < 1):
        raise UsageError("lgas generate: --samples, --shard-size, --batch-scenes and --writers "
                         "must be positive")
    try:
        cfg = SampleConfig(cam=options.camera_from_args(args), situations=args.situations,
                           views_per_situation=args.views)
    except ValueError as e:
        raise UsageError(f"lgas generate: {e}") from None
    if args.shard_size % cfg.per_scene:
        fit = max(cfg.per_scene, args.shard_size // cfg.per_scene * cfg.per_scene)
        raise UsageError(f"lgas generate: --shard-size {args.shard_size} must be a multiple of "
                         f"--situations x --views = {cfg.per_scene} (no scene spans two "
                         f"shards), e.g. --shard-size {fit}")
    if args.samples < min_samples(cfg):
        raise UsageError(f"lgas generate: --samples {args.samples} makes "
                         f"{-(-args.samples // cfg.per_scene)} scene(s) of {cfg.per_scene} "
                         f"samples (--situations x --views), but the split by scene needs one "
                         f"for each of train, val and test: use --samples {min_samples(cfg)} "
                         f"or more")
    devices = options.check_devices(args)
    manifest = generate(args.out, args.samples, args.seed, cfg, args.shard_size,
                        args.batch_scenes, progress=not args.no_progress, devices=devices,
                        writers=args.writers, restart=args.restart,
                        log=lambda m: print(f"lgas generate: {m}", file=sys.stderr, flush=True))
    print(json.dumps({k: manifest.get(k) for k in ("n_samples", "num_shards", "counts",
                                                    "complete")}))
    print(f"wrote {args.out}/manifest.json")
    return 0
