"""``lgas generate``: training samples from many random simulated shelves, sharded and resumable."""

from __future__ import annotations

import json

from lgas_jax._src.interface.cli import options
from lgas_jax._src.interface.cli.errors import UsageError

HELP = "make a training dataset (shards + manifest, resumable)"
DESCRIPTION = ("Generate ROI-ScoreNet/ScoreNet training samples (S^t, S_ROI, v, c) from many "
               "random simulated shelves at once (paper section IV). An interrupted run "
               "continues where it stopped when rerun with the same arguments; the result is "
               "identical.")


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


def run(args) -> int:
    from lgas_jax._src.data.datagen import SampleConfig, generate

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
        raise UsageError(f"lgas generate: --shard-size {args.shard_size} must be a multiple of "
                         f"--situations x --views = {cfg.per_scene} (no scene spans two shards)")
    devices = options.check_devices(args)
    manifest = generate(args.out, args.samples, args.seed, cfg, args.shard_size,
                        args.batch_scenes, progress=not args.no_progress, devices=devices,
                        writers=args.writers)
    print(json.dumps({k: manifest.get(k) for k in ("n_samples", "num_shards", "counts",
                                                    "complete")}))
    print(f"wrote {args.out}/manifest.json")
    return 0
