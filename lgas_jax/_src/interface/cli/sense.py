"""``lgas sense``: a sensing session over a recorded ROS bag (robot.bag -> SensingSession).

Every matched frame of the bag is integrated in order; after the first, the prompt is grounded
among the user's detections (a JSON file); after every frame the ROI coverage, the blocking
order (eq. 4 over that frame) and, unless ``--no-plan``, the next viewpoint GMM-MPC would send
the camera to are printed and written to ``OUT/sense.json``.
"""

from __future__ import annotations

import importlib.util
import json
import os

from lgas_jax._src.interface.cli.errors import UsageError

HELP = "run a sensing session over a ROS 1/2 bag: coverage, blocking order, next viewpoint"
DESCRIPTION = ("Read depth, CameraInfo, instance masks and camera poses (a pose topic or /tf) "
               "from a ROS 1 or ROS 2 bag (sqlite3 or MCAP), match them by header stamp, feed "
               "them to a SensingSession with the prompt grounded among --detections, and print "
               "per frame the ROI coverage, the blocking order and the planned next viewpoint "
               "(shipped ROI-ScoreNet + GMM-MPC). Writes OUT/sense.json.")


def add_args(p) -> None:
    p.add_argument("bag", metavar="BAG", help="ROS 2 bag folder (or its .db3/.mcap) or ROS 1 .bag")
    p.add_argument("--prompt", required=True, help='e.g. "show me behind the pink cylinder"')
    p.add_argument("--detections", required=True, metavar="JSON",
                   help='the segmenter\'s objects: a JSON list of {"id", "label", optional '
                        '"color", "centre" [x, y, z] world m} or an object {"id": "label"}; '
                        "the ids are the values of the mask image")
    p.add_argument("--shelf", required=True, nargs=6, type=float,
                   metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"),
                   help="world-frame corners of the shelf interior (m; +x into the shelf, +z up)")
    p.add_argument("--depth-topic", required=True, help="sensor_msgs/Image, 16UC1 mm or 32FC1 m")
    p.add_argument("--camera-info-topic", required=True, help="sensor_msgs/CameraInfo of the depth")
    p.add_argument("--mask-topic", default=None,
                   help="instance-id image registered to the depth (default: no masks)")
    p.add_argument("--rgb-topic", default=None, help="colour image registered to the depth")
    pose = p.add_mutually_exclusive_group(required=True)
    pose.add_argument("--pose-topic", default=None,
                      help="PoseStamped / TransformStamped / Odometry of the optical frame")
    pose.add_argument("--world-frame", default=None,
                      help="look the camera pose up in /tf + /tf_static from this frame")
    p.add_argument("--camera-frame", default=None,
                   help="the optical frame for --world-frame (default: the depth header's)")
    p.add_argument("--tolerance", type=float, default=0.01,
                   help="seconds allowed between matched stamps (0.01)")
    p.add_argument("--mask-none", type=int, default=None,
                   help="mask value of no object (default 0 unsigned, negative signed)")
    p.add_argument("--zero-depth", choices=("invalid", "free"), default="invalid",
                   help="what a depth of 0 means (invalid: a real sensor, the default)")
    p.add_argument("--allow-distortion", action="store_true",
                   help="use CameraInfo's K even when it reports lens distortion")
    p.add_argument("--no-plan", action="store_true", help="no next-viewpoint planning")
    p.add_argument("--voxel", type=float, default=None,
                   help="voxel edge in m (default: the shipped ROI-ScoreNet's grid; another "
                        "one needs --no-plan)")
    p.add_argument("--seed", type=int, default=0, help="planner random seed (default: 0)")
    p.add_argument("--out", default="out/sense", help="output folder (default: out/sense)")


def _detections(path: str):
    try:
        with open(path) as f:
            dets = json.load(f)
    except FileNotFoundError:
        raise UsageError(f"lgas sense: no detections file {path}") from None
    except (OSError, json.JSONDecodeError) as e:
        raise UsageError(f"lgas sense: {path} is not readable JSON ({e})") from None
    if isinstance(dets, dict):  # JSON object keys are text: the ids as ints
        try:
            dets = {int(k): v for k, v in dets.items()}
        except ValueError:
            raise UsageError(f"lgas sense: the keys of {path} must be object ids") from None
    return dets


def _vec(v) -> str:
    return "(" + ", ".join(f"{x:.2f}" for x in v) + ")"


def run(args) -> int:
    import jax
    import numpy as np

    from lgas_jax._src.planning.config import SensingConfig
    from lgas_jax._src.robot.bag import read_bag
    from lgas_jax._src.robot.session import SensingSession
    from lgas_jax._src.runtime.fileio import atomic_write_json
    from lgas_jax._src.sensing.voxels import GridConfig

    dets = _detections(args.detections)
    cfg = SensingConfig()
    if args.voxel is not None:
        cfg = cfg.replace(grid=GridConfig(voxel=args.voxel, extent=cfg.grid.extent))
    if importlib.util.find_spec("rosbags") is None:
        raise UsageError("lgas sense: reading ROS bags needs the rosbags package: pip install "
                         "'lgas-jax[ros]'")
    bag = read_bag(args.bag, depth=args.depth_topic, camera_info=args.camera_info_topic,
                   masks=args.mask_topic, rgb=args.rgb_topic, pose=args.pose_topic,
                   world_frame=args.world_frame, camera_frame=args.camera_frame,
                   tolerance=args.tolerance, mask_none=args.mask_none,
                   allow_distortion=args.allow_distortion)
    intr = bag.intrinsics
    nouns = {"masks": "mask image", "rgb": "colour image", "pose": "pose"}
    skipped = ", ".join(f"{n} without a {nouns[k]}" for k, n in bag.skipped.items() if n)
    print(f"bag {bag.path}: {len(bag)} frames{f' (skipped {skipped})' if skipped else ''}, "
          f"{intr.width}x{intr.height} depth, fx {intr.fx:.1f} fy {intr.fy:.1f}, camera frame "
          f"{bag.camera_frame}", flush=True)
    s = SensingSession(args.shelf[:3], args.shelf[3:], intr, cfg=cfg,
                       scorenet=False if args.no_plan else None, zero_depth=args.zero_depth)
    key = jax.random.PRNGKey(args.seed)
    frames, roi = [], None
    for i, f in enumerate(bag):
        s.integrate(f.depth, f.masks, f.pose, rgb=f.rgb)
        if i == 0:
            roi = s.set_prompt(args.prompt, dets)
            label = next(d.label for d in s.detections if d.id == roi.anchor)
            print(f'prompt "{args.prompt}": anchor {roi.anchor} ({label}), direction '
                  f"{roi.direction}, ROI {roi.num_voxels} voxels", flush=True)
        cov, order = s.coverage, s.blocking_order()
        entry = dict(index=i, stamp=f.stamp, coverage=cov, done=s.done, blocking_order=order,
                     position=np.asarray(f.pose[:3, 3], float).tolist())
        line = (f"frame {i:<3d} t={f.stamp:.3f} s  coverage {100 * cov:5.1f}%  blocking "
                f"{order}")
        if not args.no_plan and not s.done:
            view, pose = s.next_viewpoint(jax.random.fold_in(key, i))
            entry.update(next_view=view.tolist(), next_pose=pose.tolist(),
                         plan_score=s.last_plan_score)
            line += f"  next viewpoint {_vec(view[:3])} looking at {_vec(view[3:])}"
        elif s.done:
            line += f"  (c_max {100 * cfg.c_max:.0f}% reached)"
        print(line, flush=True)
        frames.append(entry)
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "sense.json")
    atomic_write_json(path, dict(
        bag=str(bag.path), topics=bag.topics, intrinsics=intr.as_array().tolist(),
        camera_frame=bag.camera_frame, skipped=bag.skipped, prompt=args.prompt,
        roi=dict(anchor=int(roi.anchor), direction=roi.direction, voxels=int(roi.num_voxels),
                 box=np.asarray(roi.box).tolist()),
        c_max=cfg.c_max, voxel=cfg.grid.voxel, frames=frames))
    print(f"wrote {path}")
    return 0
