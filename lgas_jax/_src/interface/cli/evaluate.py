"""``lgas evaluate``: arguments, the sensing config they select, and the run that writes Table I,
the episodes and the density figure (``evaluation.evaluate.evaluate`` does the work)."""

from __future__ import annotations

import shlex
import sys

import jax

from lgas_jax._src.planning import methods as methods_lib
from lgas_jax._src.evaluation import report
from lgas_jax._src.planning.config import CHEAP_MPC, SensingConfig
from lgas_jax._src.arm.placement import RELOCATIONS
from lgas_jax._src.evaluation.evaluate import TIMINGS
from lgas_jax._src.interface.cli import options
from lgas_jax._src.interface.cli.errors import UsageError

PRESETS = ("paper", "smoke")
HELP = "the paper's Table I and region-density figure"
DESCRIPTION = ("Run every sensing method on N seeded random scenes with generated prompts (paper "
               "section V) and write table.md, table.csv (beside the paper's Table I), "
               "episodes.csv, density.png and run.json to --out.")


def add_args(p) -> None:
    """Arguments of ``lgas evaluate`` (includes --out, --seed and its own --devices: episodes
    are sharded over the batch)."""
    p.add_argument("--n-scenes", type=int, default=100, help="seeded scenes (default: 100)")
    p.add_argument("--methods", default="all",
                   help=f"comma-separated registry names, 'all' or 'paper' (one compiled "
                        f"episode program runs them all): {methods_lib.help_lines()}")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument("--out", default="results",
                   help="output folder (default: results); episodes are journaled there as "
                        "they finish, so a rerun of a stopped evaluation continues it")
    options.add_restart(p, "episodes an unfinished run left")
    p.add_argument("--batch-size", type=int, default=None,
                   help="scenes per vmapped call (default: 1 on a CPU, 100 on a GPU)")
    p.add_argument("--timing", choices=TIMINGS, default="batched",
                   help="planning time: amortized over a batch, or per episode run alone")
    p.add_argument("--preset", choices=PRESETS, default="paper",
                   help="paper: 320x180 camera, full GMM-MPC budget; smoke: 160x90 camera and "
                        "smaller budgets (CPU checks)")
    p.add_argument("--width", type=int, default=None, help="camera width (overrides preset)")
    p.add_argument("--height", type=int, default=None, help="camera height (overrides preset)")
    p.add_argument("--c-max", type=float, default=None,
                   help="coverage that counts as success (default: the paper's 0.8)")
    p.add_argument("--empty-s0", action="store_true",
                   help="Alg. 2 line 1 read literally: S^0 = empty, the overview image is not "
                        "integrated into the belief (default: it is, as in the training data)")
    p.add_argument("--staging", type=int, default=None,
                   help="objects the staging area holds, i.e. most removals per viewpoint "
                        "(default: 3; 0 = unlimited)")
    p.add_argument("--relocation", choices=RELOCATIONS, default=None,
                   help="where removed objects go: a free spot on the shelf board outside the "
                        "ROI, else the side table beside the robot (default: "
                        "shelf_or_staging); the board only (shelf: an object with no spot "
                        "stays); or always the side table (staging)")
    options.add_manipulation(p)
    p.add_argument("--all-scenes", action="store_true",
                   help="every sampled scene (default: the paper's scene set, scenes whose ROI "
                        "views alone cannot cover: evaluation/scene_set.py)")
    p.add_argument("--compile-workers", type=int, default=None,
                   help="threads compiling the methods' programs at the start (default: one "
                        "per program up to the CPU count; 1 = one after the other)")
    p.add_argument("--robot-workers", type=int, default=None,
                   help="processes planning the arm motions of the robot time beside the "
                        "episodes (default: one per CPU core; 0 = in the main process, for "
                        "planning seconds measured on otherwise idle cores)")
    p.add_argument("--xla-option", action="append", default=[], metavar="NAME=VALUE",
                   help="an XLA compiler option of the episode programs, repeatable (e.g. "
                        "xla_gpu_autotune_level=0: see BENCHMARKS.md)")
    p.add_argument("--devices", type=int, default=None,
                   help="split each batch of scenes over N devices (batch-size per device)")
    p.add_argument("--trunk-dtype", choices=("float32", "bfloat16"), default="float32",
                   help="dtype of the learned scorers' 3D-CNN trunk (bfloat16 was not faster "
                        "on an H100: see BENCHMARKS.md)")
    p.add_argument("--allow-untrained", action="store_true",
                   help="run learned methods with random nets when no weights are shipped")
    options.add_robot_time(p)
    options.add_gripper(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def config_from_args(args) -> SensingConfig:
    from lgas_jax._src.geometry.camera import CameraConfig
    from lgas_jax._src.planning.gmm import MPCConfig

    if args.preset == "smoke":
        cfg = SensingConfig(cam=CameraConfig(width=160, height=90),
                            mpc=MPCConfig(num_uniform=300, iterations=3, num_samples=150,
                                          num_elites=50))
    else:
        cfg = SensingConfig()
    if args.c_max is not None:
        cfg = cfg.replace(c_max=args.c_max)
    if args.empty_s0:
        cfg = cfg.replace(integrate_overview=False)
    if args.staging is not None:
        if args.staging < 0:
            raise ValueError(f"--staging must be >= 0, got {args.staging}")
        cfg = cfg.replace(max_removals_per_view=args.staging or None)
    if getattr(args, "relocation", None) is not None:
        cfg = cfg.replace(arm=cfg.arm.replace(relocation=args.relocation))
    cfg = options.with_gripper(cfg, args)
    if getattr(args, "manipulation", "arm") != "arm":
        cfg = cfg.replace(manipulation=args.manipulation)
    if args.width is not None or args.height is not None:
        cfg = cfg.replace(cam=CameraConfig(width=args.width or cfg.cam.width,
                                           height=args.height or cfg.cam.height))
    return cfg


def xla_options_from_args(items) -> dict:
    """{"name": "value"} of repeated --xla-option NAME=VALUE (leading dashes dropped)."""
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip().lstrip("-")
        if not sep or not name or not value.strip():
            raise ValueError(f"--xla-option wants NAME=VALUE, got {item!r}")
        out[name] = value.strip()
    return out


# the smoke preset's budget of the methods that bring their own (IG, Oracle, Random)
SMOKE_OWN_MPC = CHEAP_MPC.replace(num_uniform=48, num_samples=24, num_elites=12)


def methods_from_args(args) -> list:
    """The registry entries --methods names, with the preset's and --trunk-dtype's settings."""
    text = args.methods
    if text == "all":
        names = list(methods_lib.METHODS)
    elif text == "paper":
        names = [n for n, m in methods_lib.METHODS.items() if m.paper]
    else:
        names = [s.strip() for s in text.split(",") if s.strip()]
    out = []
    for name in names:
        m = methods_lib.get_method(name)
        over = {}
        if args.preset == "smoke" and m.default_config.mpc is not None:
            over["mpc"] = SMOKE_OWN_MPC
        if m.net_kind and getattr(args, "trunk_dtype", "float32") != "float32":
            over["trunk_dtype"] = args.trunk_dtype
        out.append(methods_lib.load(m, over))
    return out


def cmd_evaluate(args, command: str | None = None) -> int:
    """Run ``evaluate`` from parsed ``add_evaluate_args`` arguments and write ``args.out``.

    command: the command line recorded beside the results (default: ``lgas`` + sys.argv[1:]).
    """
    from lgas_jax._src.evaluation.evaluate import evaluate_into

    cfg = config_from_args(args)
    if command is None:
        command = shlex.join(["lgas"] + sys.argv[1:])
    res, paths = evaluate_into(
        args.out, jax.random.PRNGKey(args.seed), args.n_scenes, methods_from_args(args),
        restart=getattr(args, "restart", False), command=command,
        settings=dict(seed=args.seed, preset=args.preset, devices=args.devices),
        log=lambda m: print(f"lgas evaluate: {m}", file=sys.stderr, flush=True),
        cfg=cfg, batch_size=args.batch_size, timing=args.timing,
        allow_untrained=args.allow_untrained, progress=not args.no_progress,
        robot=options.robot_from_args(args),
        devices=args.devices, compile_workers=args.compile_workers,
        scene_rule=not getattr(args, "all_scenes", False),
        robot_workers=getattr(args, "robot_workers", None),
        xla_options=xla_options_from_args(getattr(args, "xla_option", [])))
    print(report.markdown_table(res))
    st = res.settings
    print(f"wall time: {st['startup_wall_seconds']:.1f} s before the first episode (setup "
          f"{st['setup_wall_seconds']:.1f} s: scenes, prompts, weights; compile "
          f"{st['compile_wall_seconds']:.1f} s; they overlap), episodes "
          f"{st['episodes_wall_seconds']:.1f} s")
    print("wrote " + ", ".join(paths))
    return 0


def run(args) -> int:
    """``lgas evaluate``: positive counts, the devices, then ``cmd_evaluate``."""
    for name in ("n_scenes", "batch_size", "compile_workers"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            raise UsageError(f"lgas evaluate: --{name.replace('_', '-')} must be positive")
    if args.robot_workers is not None and args.robot_workers < 0:
        raise UsageError("lgas evaluate: --robot-workers must be 0 or more")
    options.check_devices(args)
    return cmd_evaluate(args, command=shlex.join(["lgas"] + sys.argv[1:]))
