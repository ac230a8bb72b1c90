"""Write a Recording as a ROS 2 bag with rosbags, the way a robot's drivers would have logged it:
depth (16UC1 mm or 32FC1 m), CameraInfo, instance masks, rgb8, and the camera pose as a
PoseStamped topic or as /tf (a moving arm link) + /tf_static (the robot's place in the world,
the camera's optical frame on its link, REP 103). Knobs break it in the ways a real bag is
broken (the bad-bag tests)."""

from __future__ import annotations

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from trimesh.transformations import quaternion_from_matrix, rotation_matrix

TS = get_typestore(Stores.ROS2_HUMBLE)
T = TS.types
DEPTH, INFO, MASKS, RGB, POSE = ("/camera/depth/image_rect_raw", "/camera/depth/camera_info",
                                 "/detector/instance_mask", "/camera/color/image_raw",
                                 "/camera/pose")
OPTICAL = "camera_depth_optical_frame"
# the robot base in the world, and the optical frame on the camera link (x forward, z up ->
# z forward, x right, y down)
BASE_IN_WORLD = rotation_matrix(0.3, (0, 0, 1)) @ np.array(
    [[1, 0, 0, -0.4], [0, 1, 0, 0.1], [0, 0, 1, 0.05], [0, 0, 0, 1.0]])
OPTICAL_IN_LINK = np.array([[0, 0, 1, 0.01], [-1, 0, 0, 0.02], [0, -1, 0, 0.0], [0, 0, 0, 1.0]])


def _time(ns: int):
    return T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _header(ns: int, frame: str):
    return T["std_msgs/msg/Header"](stamp=_time(ns), frame_id=frame)


def image(arr: np.ndarray, encoding: str, ns: int, frame: str = OPTICAL):
    a = np.ascontiguousarray(arr)
    h, w = a.shape[:2]
    return T["sensor_msgs/msg/Image"](header=_header(ns, frame), height=h, width=w,
                                      encoding=encoding, is_bigendian=0,
                                      step=a.nbytes // h, data=a.view(np.uint8).reshape(-1))


def camera_info(intr, ns: int, width=None, height=None, d=(0.0,) * 5):
    k = np.array([intr.fx, 0, intr.cx, 0, intr.fy, intr.cy, 0, 0, 1], np.float64)
    p = np.array([intr.fx, 0, intr.cx, 0, 0, intr.fy, intr.cy, 0, 0, 0, 1, 0], np.float64)
    roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                do_rectify=False)
    return T["sensor_msgs/msg/CameraInfo"](
        header=_header(ns, OPTICAL), height=height or intr.height, width=width or intr.width,
        distortion_model="plumb_bob", d=np.asarray(d, np.float64), k=k,
        r=np.eye(3).reshape(-1), p=p, binning_x=0, binning_y=0, roi=roi)


def _pose_parts(m):
    q = quaternion_from_matrix(m)  # w, x, y, z
    pos = T["geometry_msgs/msg/Point"](x=float(m[0, 3]), y=float(m[1, 3]), z=float(m[2, 3]))
    rot = T["geometry_msgs/msg/Quaternion"](x=float(q[1]), y=float(q[2]), z=float(q[3]),
                                            w=float(q[0]))
    return pos, rot


def pose_stamped(m, ns: int, frame="world"):
    pos, rot = _pose_parts(m)
    return T["geometry_msgs/msg/PoseStamped"](
        header=_header(ns, frame), pose=T["geometry_msgs/msg/Pose"](position=pos,
                                                                    orientation=rot))


def transform(m, ns: int, parent: str, child: str):
    pos, rot = _pose_parts(m)
    tr = T["geometry_msgs/msg/Vector3"](x=pos.x, y=pos.y, z=pos.z)
    return T["geometry_msgs/msg/TransformStamped"](
        header=_header(ns, parent), child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](translation=tr, rotation=rot))


def write_bag(path, rec, *, pose="topic", depth_encoding="16UC1", mask_encoding="32SC1",
              t0=100.0, dt=0.5, mask_offset=0.003, pose_offset=-0.002, stray_depth=True,
              skip=(), info_size=None, info_d=(0.0,) * 5, mask_scale=1, storage="sqlite3"):
    """Write ``rec`` (a Recording) to a new bag folder ``path``; returns the frame stamps (ns).

    pose: "topic" (PoseStamped on /camera/pose), "tf" (/tf + /tf_static) or None; stamps of
    frame i are t0 + i * dt, the masks' and poses' offset by mask_offset / pose_offset s;
    stray_depth: one more depth image between frames 0 and 1, with no mask (a real camera
    runs faster than the detector); skip: topics not to write; info_size: (w, h) for a
    CameraInfo of another resolution; mask_scale: masks at that many times the resolution;
    mask_encoding 16UC1: ids + 1, 0 = none."""
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    stamps = [int(round((t0 + i * dt) * 1e9)) for i in range(rec.num_frames)]
    with Writer(path, version=9, storage_plugin=plugin) as w:
        con = {}
        for topic, typ in ((DEPTH, "sensor_msgs/msg/Image"), (INFO, "sensor_msgs/msg/CameraInfo"),
                           (MASKS, "sensor_msgs/msg/Image"), (RGB, "sensor_msgs/msg/Image"),
                           (POSE, "geometry_msgs/msg/PoseStamped"),
                           ("/tf", "tf2_msgs/msg/TFMessage"),
                           ("/tf_static", "tf2_msgs/msg/TFMessage")):
            if topic in skip or (topic == POSE and pose != "topic") or (
                    topic.startswith("/tf") and pose != "tf"):
                continue
            con[topic] = w.add_connection(topic, typ, typestore=TS)

        def put(topic, msg, ns):
            if topic in con:
                w.write(con[topic], ns, TS.serialize_cdr(msg, msg.__msgtype__))

        if pose == "tf":
            tfm = T["tf2_msgs/msg/TFMessage"]
            put("/tf_static", tfm(transforms=[
                transform(BASE_IN_WORLD, 0, "world", "robot_base"),
                transform(OPTICAL_IN_LINK, 0, "camera_link", OPTICAL)]), stamps[0] - 10**8)
        for i, ns in enumerate(stamps):
            d = rec.depth[i]
            if depth_encoding == "16UC1":
                d = np.round(d * 1000).astype(np.uint16)
            elif depth_encoding == "rgb8":
                d = np.repeat(np.round(d * 100).astype(np.uint8)[..., None], 3, -1)
            else:
                d = d.astype(np.float32)
            m = rec.labels[i]
            m = (m + 1).astype(np.uint16) if mask_encoding == "16UC1" else m.astype(np.int32)
            m = np.repeat(np.repeat(m, mask_scale, 0), mask_scale, 1)
            pw = rec.pose[i].astype(np.float64)
            put(INFO, camera_info(rec.intrinsics, ns, *(info_size or (None, None)), info_d), ns)
            if pose == "topic":
                put(POSE, pose_stamped(pw, ns + int(pose_offset * 1e9)), ns)
            elif pose == "tf":
                link = np.linalg.inv(BASE_IN_WORLD) @ pw @ np.linalg.inv(OPTICAL_IN_LINK)
                pns = ns + int(pose_offset * 1e9)
                put("/tf", T["tf2_msgs/msg/TFMessage"](
                    transforms=[transform(link, pns, "robot_base", "camera_link")]), pns)
            put(DEPTH, image(d, depth_encoding, ns), ns + 1000)
            put(RGB, image(rec.rgb[i], "rgb8", ns), ns + 2000)
            mns = ns + int(mask_offset * 1e9)
            put(MASKS, image(m, mask_encoding, mns), mns + 30_000_000)
            if stray_depth and i == 0:
                put(DEPTH, image(d, depth_encoding, ns + int(dt / 2 * 1e9)),
                    ns + int(dt / 2 * 1e9))
    return stamps
