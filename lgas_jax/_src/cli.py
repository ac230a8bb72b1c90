"""The ``lgas`` command line. Bad arguments or prompts: exit code 2 and one line, no traceback."""

from __future__ import annotations

import argparse
import json
import os
import sys


class UsageError(Exception):
    """A user mistake: printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line instead of usage + message
        raise UsageError(f"{self.prog}: {message} (see --help)")


def _add_common(p, out_default: str):
    p.add_argument("--out", default=out_default, help=f"output folder (default: {out_default})")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")


def _add_scene(p):
    p.add_argument("--scene-seed", type=int, default=None,
                   help="render a random scene from this seed instead of the default scene")


def _add_camera(p, width=320, height=180):
    p.add_argument("--width", type=int, default=width, help=f"image width in pixels ({width})")
    p.add_argument("--height", type=int, default=height, help=f"image height in pixels ({height})")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="lgas", description=(
        "Language-guided active sensing of confined, cluttered shelves (JAX + MuJoCo)."))
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    p = sub.add_parser("render", help="write the overview image I0 of a scene and list what it shows",
                       description="Render the overview image I0 (Alg. 2, line 3) of the default "
                                   "scene, or of a random scene with --scene-seed, and print the "
                                   "objects it shows.")
    _add_common(p, "out/render")
    _add_scene(p)
    _add_camera(p)

    p = sub.add_parser("generate", help="make a training dataset (shards + manifest, resumable)",
                       description="Generate ROI-ScoreNet/ScoreNet training samples from many "
                                   "random simulated shelves at once (paper section IV). An "
                                   "interrupted run continues where it stopped when rerun with "
                                   "the same arguments; the result is identical.")
    _add_common(p, "data/samples")
    p.add_argument("--samples", type=int, default=10000, help="number of samples (10000)")
    p.add_argument("--shard-size", type=int, default=500, help="samples per shard file (500)")
    p.add_argument("--batch-scenes", type=int, default=16,
                   help="scenes simulated at once (vmap); raise it on a GPU (16)")
    _add_camera(p)
    p.add_argument("--situations", type=int, default=2, help="situations per scene (2)")
    p.add_argument("--views", type=int, default=5, help="labelled views per situation (5)")

    p = sub.add_parser("train", help="train ROI-ScoreNet or ScoreNet on a generated dataset",
                       description="Train a scorer; see the options below. Resumes a run found "
                                   "in --out.", add_help=False)
    p.add_argument("rest", nargs=argparse.REMAINDER)
    return parser


def _scene(args):
    import jax

    from lgas_jax._src.scene import default_scene, sample_scene

    if args.scene_seed is None:
        return default_scene()
    return sample_scene(jax.random.PRNGKey(args.scene_seed))


def _camera(args):
    from lgas_jax._src.camera import CameraConfig

    try:
        return CameraConfig(width=args.width, height=args.height)
    except ValueError as e:
        raise UsageError(str(e)) from None


def object_label(scene, k: int) -> str:
    """A short human label of slot k (colour and item name)."""
    from lgas_jax._src import catalog

    item = catalog.CATALOG[int(scene.obj_item[k])]
    return f"{catalog.COLOR_NAMES[int(scene.obj_color[k])]} {item.name} ({item.shape})"


def cmd_render(args) -> int:
    import numpy as np

    from lgas_jax._src.plots import save_image
    from lgas_jax._src.render import render
    from lgas_jax._src.views import initial_viewpoint

    scene, cam = _scene(args), _camera(args)
    view = initial_viewpoint(scene)
    r = render(scene, view, cam)
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "overview.png")
    save_image(path, np.asarray(r.rgb))
    seg = np.asarray(r.seg)
    lo, hi = np.asarray(scene.shelf_lo), np.asarray(scene.shelf_hi)
    print(f"shelf interior {hi[0] - lo[0]:.2f} m deep x {hi[1] - lo[1]:.2f} m wide x "
          f"{hi[2] - lo[2]:.2f} m high, front face {lo[0]:.2f} m from the robot, "
          f"{int(np.asarray(scene.active).sum())} objects")
    ids, counts = np.unique(seg[seg >= 0], return_counts=True)
    print(f"I0 from viewpoint {np.round(np.asarray(view), 3).tolist()} shows {len(ids)} objects "
          f"({100 * (seg == -1).mean():.0f}% shelf, {100 * (seg == -2).mean():.0f}% nothing):")
    visible = []
    for k, c in sorted(zip(ids, counts), key=lambda kc: -kc[1]):
        label = object_label(scene, int(k))
        visible.append(dict(slot=int(k), label=label, pixels=int(c)))
        print(f"  obj_{k:<3d} {label:<32s} {100 * c / seg.size:5.1f}% of the image")
    with open(os.path.join(args.out, "overview.json"), "w") as f:
        json.dump(dict(view=np.asarray(view).tolist(), visible=visible), f, indent=1)
    print(f"wrote {path}")
    return 0


def cmd_generate(args) -> int:
    from lgas_jax._src.datagen import SampleConfig, generate

    try:
        cfg = SampleConfig(cam=_camera(args), situations=args.situations,
                           views_per_situation=args.views)
    except ValueError as e:
        raise UsageError(str(e)) from None
    if args.samples < 1 or args.shard_size < 1 or args.batch_scenes < 1:
        raise UsageError("lgas generate: --samples, --shard-size and --batch-scenes must be "
                         "positive")
    manifest = generate(args.out, args.samples, args.seed, cfg, args.shard_size,
                        args.batch_scenes)
    print(json.dumps({k: manifest.get(k) for k in ("n_samples", "num_shards", "counts",
                                                    "complete")}))
    print(f"wrote {args.out}/manifest.json")
    return 0


def cmd_train(args) -> int:
    from lgas_jax._src import train_cli

    try:
        train_cli.main(args.rest, prog="lgas train")
    except SystemExit as e:  # argparse inside train_cli: --help (0) or a bad argument (2)
        return int(e.code or 0)
    return 0


COMMANDS = {"render": cmd_render, "generate": cmd_generate, "train": cmd_train}


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 2
        return COMMANDS[args.command](args)
    except UsageError as e:
        print(str(e), file=sys.stderr)
        return 2
    except _user_errors() as e:
        if os.environ.get("LGAS_DEBUG"):
            raise
        print(f"lgas {args.command}: {e}".replace("\n", " "), file=sys.stderr)
        return 2


def _user_errors():
    errors = [UsageError, ValueError, FileNotFoundError]
    try:
        from lgas_jax._src.language import PromptError
        errors.insert(0, PromptError)
    except ImportError:
        pass
    return tuple(errors)


if __name__ == "__main__":
    sys.exit(main())
