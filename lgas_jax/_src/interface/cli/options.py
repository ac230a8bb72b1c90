"""The flags that mean the same in every ``lgas`` command, and what they select."""

from __future__ import annotations

from lgas_jax._src.interface.cli.errors import UsageError


def add_out(p, default: str):
    p.add_argument("--out", default=default, help=f"output folder (default: {default})")


def add_seed(p, what: str):
    p.add_argument("--seed", type=int, default=0, help=f"random seed of {what} (default: 0)")


def add_scene(p):
    p.add_argument("--scene-seed", type=int, default=None,
                   help="use a random scene from this seed instead of the embedded default scene")


def add_camera(p, width=320, height=180):
    p.add_argument("--width", type=int, default=width, help=f"image width in pixels ({width})")
    p.add_argument("--height", type=int, default=height, help=f"image height in pixels ({height})")


def add_devices(p):
    p.add_argument("--devices", type=int, default=None, metavar="N",
                   help="data-parallel over the first N devices JAX sees (default: one device, "
                        "no mesh)")


def add_progress(p):
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


ROBOT_TIMES = ("planned", "straight")


def add_gripper(p):
    from lgas_jax._src.scene.gripper import DEFAULT_GRIPPER, GRIPPER_NAMES

    p.add_argument("--gripper", choices=GRIPPER_NAMES, default=None,
                   help=f"the tool on the arm: the Franka Hand (80 mm stroke), a long-stroke "
                        f"jaw (140 mm, Robotiq 2F-140 class) or a suction cup (default: "
                        f"{DEFAULT_GRIPPER})")


def with_gripper(cfg, args):
    """``cfg`` (a SensingConfig) with the ``--gripper`` preset, when given."""
    from lgas_jax._src.scene.gripper import gripper

    name = getattr(args, "gripper", None)
    return cfg if name is None else cfg.replace(arm=cfg.arm.replace(gripper=gripper(name)))


def add_robot_time(p):
    p.add_argument("--robot-time", choices=ROBOT_TIMES, default="planned",
                   help="robot time from RRT-Connect motions (planned, default) or from straight "
                        "joint-space segments (straight: unplanned, a lower bound, faster)")


def add_manipulation(p):
    from lgas_jax._src.planning.config import MANIPULATIONS

    p.add_argument("--manipulation", choices=MANIPULATIONS, default="arm",
                   help="removals by the arm (arm, default: grasp test, a place on the board "
                        "or the side table) or idealized (ideal: any selected visible object "
                        "is taken out, the paper's evaluation as written)")


def robot_from_args(args):
    """The RobotTimeModel that ``--robot-time`` selects (planned when the flag is absent)."""
    from lgas_jax._src.arm.robot_time import RobotTimeModel

    return RobotTimeModel(plan_motions=getattr(args, "robot_time", "planned") == "planned")


def add_restart(p, what: str):
    p.add_argument("--restart", action="store_true",
                   help=f"delete the {what} in --out and start over instead of continuing it")


def check_devices(args):
    """Start the multi-host runtime when launched as several processes (before any JAX work),
    then validate ``--devices`` against the devices JAX sees. Returns N or None (one device)."""
    from lgas_jax._src.runtime.distributed import make_mesh, maybe_initialize_distributed

    maybe_initialize_distributed()
    n = getattr(args, "devices", None)
    if n is None:
        return None
    make_mesh(n)  # ValueError with what is visible -> exit 2, one line
    return n


def scene_from_args(args):
    """The embedded default scene, or the random scene of ``--scene-seed``."""
    import jax

    from lgas_jax._src.scene.scene import default_scene, sample_scene

    if args.scene_seed is None:
        return default_scene()
    return sample_scene(jax.random.PRNGKey(args.scene_seed))


def camera_from_args(args):
    """The CameraConfig of ``--width``/``--height``; a bad size is a UsageError."""
    from lgas_jax._src.geometry.camera import CameraConfig

    try:
        return CameraConfig(width=args.width, height=args.height)
    except ValueError as e:
        raise UsageError(f"lgas {args.command}: {e}") from None
