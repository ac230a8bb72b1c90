"""A recorded robot run from a ROS 1 / ROS 2 bag (sqlite3 or MCAP), as SensingSession frames.

``read_bag`` opens the bag with ``rosbags`` (pure Python: no ROS installation) and pairs every
depth image with the instance mask, colour image and camera pose of (nearly) the same time:

    bag = read_bag("run/", depth="/camera/depth/image_rect_raw",
                   camera_info="/camera/depth/camera_info", masks="/detector/instance_mask",
                   world_frame="world")                    # or pose="/camera/pose"
    s = SensingSession(shelf_lo, shelf_hi, bag.intrinsics)
    for f in bag:                                          # decoded lazily, frame by frame
        s.integrate(f.depth, f.masks, f.pose, rgb=f.rgb)

Conventions (ROS REP 103 / 118, which are the session's, robot/frames.py): depth is 16UC1 /
mono16 millimetres or 32FC1 metres (NaN and inf = no return, read as 0 = invalid); the pose
is that of the depth image's optical frame (x right, y down, z forward: the OpenCV camera
frame), camera-to-world; the intrinsics are CameraInfo's K, for an image without distortion.
Masks are an integer label image (8/16-bit unsigned or 8/16/32-bit signed): each pixel holds
the object id its detection carries; no object is ``mask_none`` (default: 0 in an unsigned
image, and any negative value in a signed one, where 0 is an id).

Matching uses header stamps, not the time a message was logged: a depth frame takes the mask,
colour image and pose whose stamps are nearest its own, each at most ``tolerance`` seconds
away, else it is skipped (``Bag.skipped`` counts why). With ``world_frame`` the pose is the
transform chain from the world frame to the camera frame (default: the depth image's
``header.frame_id``) in /tf and /tf_static: static transforms hold at every time, each dynamic
one is taken at its nearest stamp. A bag that cannot give a single frame (a missing topic, a
wrong message type or encoding, stamps that never meet, a frame absent from the transform
tree) raises one BagError that says what to change.
"""

from __future__ import annotations

import bisect
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from lgas_jax._src.robot.frames import FrameError, Intrinsics

IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF_TOPICS = ("/tf", "/tf_static")
# message type -> where its pose lies in the message (attribute path), and the stamp's header
POSE_TYPES = {
    "geometry_msgs/msg/PoseStamped": ("pose",),
    "geometry_msgs/msg/PoseWithCovarianceStamped": ("pose", "pose"),
    "nav_msgs/msg/Odometry": ("pose", "pose"),
    "geometry_msgs/msg/TransformStamped": ("transform",),
}
DEPTH_ENCODINGS = {"16UC1": np.uint16, "mono16": np.uint16, "32FC1": np.float32}
MASK_ENCODINGS = {"8UC1": np.uint8, "mono8": np.uint8, "16UC1": np.uint16, "mono16": np.uint16,
                  "8SC1": np.int8, "16SC1": np.int16, "32SC1": np.int32}
RGB_ENCODINGS = {"rgb8": (3, (0, 1, 2)), "bgr8": (3, (2, 1, 0)), "rgba8": (4, (0, 1, 2)),
                 "bgra8": (4, (2, 1, 0))}


class BagError(FrameError):
    """A bag that cannot be read as sensing frames; the message says what to change."""


class BagFrame(NamedTuple):
    """One matched frame, as ``SensingSession.integrate`` takes it: stamp (s, the depth image's
    header stamp); depth (H, W) uint16 mm or float32 m (0 = invalid); masks (H, W) int32 object
    id per pixel (-1 = none); pose (4, 4) float64 camera-to-world, OpenCV axes; rgb (H, W, 3)
    uint8 or None."""

    stamp: float
    depth: np.ndarray
    masks: np.ndarray
    pose: np.ndarray
    rgb: np.ndarray | None


def _stamp_ns(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _pose_matrix(position, quat_xyzw, what: str) -> np.ndarray:
    """(4, 4) float64 from a ROS position and an x, y, z, w quaternion (normalised here)."""
    from trimesh.transformations import quaternion_matrix

    q = np.asarray([quat_xyzw.w, quat_xyzw.x, quat_xyzw.y, quat_xyzw.z], np.float64)
    n = float(np.linalg.norm(q))
    if not np.isfinite(n) or abs(n - 1.0) > 1e-3:
        raise BagError(f"{what}: the orientation quaternion has norm {n:.4g}, not 1; the pose "
                       "is not a rotation")
    m = quaternion_matrix(q / n)
    m[:3, 3] = (position.x, position.y, position.z)
    return m


def _msg_pose(msg, msgtype: str, what: str) -> np.ndarray:
    node = msg
    for attr in POSE_TYPES[msgtype]:
        node = getattr(node, attr)
    if msgtype.endswith("TransformStamped"):
        return _pose_matrix(node.translation, node.rotation, what)
    return _pose_matrix(node.position, node.orientation, what)


def _image(msg, dtype, channels: int, topic: str) -> np.ndarray:
    """(H, W) or (H, W, channels) array of a sensor_msgs/Image, honouring step and endianness."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    row = w * channels * np.dtype(dtype).itemsize
    buf = np.asarray(msg.data, np.uint8).reshape(-1)
    if step < row or buf.size < h * step:
        raise BagError(f"{topic}: an image of {w}x{h} {msg.encoding} needs {h} rows of at least "
                       f"{row} bytes, the message has step {step} and {buf.size} bytes")
    rows = np.ascontiguousarray(buf[:h * step].reshape(h, step)[:, :row])
    order = ">" if msg.is_bigendian else "<"
    img = rows.view(np.dtype(dtype).newbyteorder(order)).astype(dtype)
    return img.reshape((h, w) if channels == 1 else (h, w, channels))


def _check_encoding(msg, table: dict, topic: str, role: str) -> None:
    if msg.encoding not in table:
        hint = {"depth": " (millimetres as 16UC1 or mono16, metres as 32FC1)",
                "masks": " (an integer instance-id image, one channel)",
                "rgb": ""}[role]
        raise BagError(f"{topic}: {role} images have encoding {msg.encoding!r}; readable are "
                       f"{sorted(table)}{hint}")


def _decode(msg, role: str, topic: str, mask_none: int) -> np.ndarray:
    if role == "depth":
        _check_encoding(msg, DEPTH_ENCODINGS, topic, role)
        d = _image(msg, DEPTH_ENCODINGS[msg.encoding], 1, topic)
        # REP 118: NaN / inf in a float depth image mean no return; the session's invalid is 0
        return np.where(np.isfinite(d), d, 0).astype(d.dtype) if d.dtype.kind == "f" else d
    if role == "masks":
        _check_encoding(msg, MASK_ENCODINGS, topic, role)
        dtype = MASK_ENCODINGS[msg.encoding]
        m = _image(msg, dtype, 1, topic).astype(np.int64)
        if mask_none is None:
            mask_none = 0 if np.dtype(dtype).kind == "u" else -1
        return np.where((m == mask_none) | (m < 0), -1, m).astype(np.int32)
    _check_encoding(msg, RGB_ENCODINGS, topic, role)
    ch, order = RGB_ENCODINGS[msg.encoding]
    return np.ascontiguousarray(_image(msg, np.uint8, ch, topic)[..., list(order)])


class _TfTree:
    """The transform tree of /tf and /tf_static: child frame -> its parent, static transforms
    and the stamped dynamic ones (a small tf2 buffer without interpolation)."""

    def __init__(self):
        self.parent: dict = {}
        self.static: dict = {}
        self.dynamic: dict = {}  # child -> ([stamp ns, ...] sorted, [(4, 4), ...])

    def add(self, msg, static: bool) -> None:
        for t in msg.transforms:
            child, parent = t.child_frame_id.lstrip("/"), t.header.frame_id.lstrip("/")
            m = _pose_matrix(t.transform.translation, t.transform.rotation,
                             f"transform {parent} -> {child}")
            self.parent[child] = parent
            if static:
                self.static[child] = m
            else:
                stamps, mats = self.dynamic.setdefault(child, ([], []))
                i = bisect.bisect(stamps, _stamp_ns(t))
                stamps.insert(i, _stamp_ns(t)), mats.insert(i, m)

    def frames(self) -> list:
        return sorted(set(self.parent) | set(self.parent.values()))

    def _chain(self, frame: str) -> list:
        chain = [frame]
        while chain[-1] in self.parent and len(chain) <= len(self.parent):
            chain.append(self.parent[chain[-1]])
        return chain

    def check(self, world: str, camera: str) -> None:
        """BagError unless both frames are in the tree and connected."""
        known = self.frames()
        for role, f in (("world_frame", world), ("camera frame", camera)):
            if f not in known:
                raise BagError(f"the {role} {f!r} is not in the bag's /tf or /tf_static; its "
                               f"frames are {known}" if known else
                               "the bag's /tf and /tf_static hold no transform; pass pose=TOPIC")
        if not set(self._chain(world)) & set(self._chain(camera)):
            raise BagError(f"the frames {world!r} and {camera!r} are in separate transform trees "
                           f"(roots {self._chain(world)[-1]!r} and {self._chain(camera)[-1]!r}); "
                           "the bag lacks the transform that joins them")

    def _to_root(self, chain: list, t: int, tol: int):
        """(4, 4) transform from the chain's last frame to its first at time t, or None when a
        dynamic edge has no stamp within tol of t."""
        m = np.eye(4)
        for child in chain[:-1]:
            if child in self.static:
                e = self.static[child]
            else:
                stamps, mats = self.dynamic[child]
                i = bisect.bisect(stamps, t)
                near = min((j for j in (i - 1, i) if 0 <= j < len(stamps)),
                           key=lambda j: abs(stamps[j] - t))
                if abs(stamps[near] - t) > tol:
                    return None
                e = mats[near]
            m = e @ m
        return m

    def lookup(self, world: str, camera: str, t: int, tol: int):
        """(4, 4) camera-to-world at time t (ns), or None when a transform is too far in time."""
        cw, cc = self._chain(world), self._chain(camera)
        common = next(f for f in cc if f in cw)
        a = self._to_root(cc[:cc.index(common) + 1], t, tol)
        b = self._to_root(cw[:cw.index(common) + 1], t, tol)
        return None if a is None or b is None else np.linalg.inv(b) @ a


def _nearest(stamps: np.ndarray, t: int, tol: int):
    """Index of the stamp nearest t if within tol, else None (stamps sorted ascending)."""
    if not stamps.size:
        return None
    i = int(np.searchsorted(stamps, t))
    cand = [j for j in (i - 1, i) if 0 <= j < stamps.size]
    j = min(cand, key=lambda j: abs(int(stamps[j]) - t))
    return j if abs(int(stamps[j]) - t) <= tol else None


class Bag:
    """The matched frames of a bag (``read_bag``): intrinsics (Intrinsics, from CameraInfo);
    camera_frame (the optical frame the poses are of); stamps (F,) float64 s of the frames;
    skipped {"masks" | "rgb" | "pose": depth images dropped for want of one within tolerance};
    iterating decodes and yields BagFrame, oldest first (each pass reads the bag again)."""

    def __init__(self, path, topics: dict, intrinsics: Intrinsics, camera_frame: str,
                 plan: list, skipped: dict, mask_none: int, typestore):
        self.path = path
        self.topics = topics
        self.intrinsics = intrinsics
        self.camera_frame = camera_frame
        self.skipped = skipped
        self._plan = plan  # per frame: (stamp ns, {role: message index}, pose)
        self._mask_none = mask_none
        self._typestore = typestore
        self.stamps = np.asarray([p[0] for p in plan], np.float64) * 1e-9

    def __len__(self) -> int:
        return len(self._plan)

    def __iter__(self):
        from rosbags.highlevel import AnyReader

        roles = {topic: role for role, topic in self.topics.items()
                 if topic is not None and role in ("depth", "masks", "rgb")}
        uses: dict = {}  # (role, index) -> frames that still need it
        for k, (_, idx, _) in enumerate(self._plan):
            for key in idx.items():
                uses.setdefault(key, set()).add(k)
        decoded, count, nxt = {}, dict.fromkeys(roles.values(), 0), 0
        with AnyReader([Path(self.path)], default_typestore=self._typestore) as reader:
            cons = [c for c in reader.connections if c.topic in roles]
            for con, _, raw in reader.messages(connections=cons):
                role = roles[con.topic]
                key = (role, count[role])
                count[role] += 1
                if key in uses:
                    msg = reader.deserialize(raw, con.msgtype)
                    decoded[key] = _decode(msg, role, con.topic, self._mask_none)
                while nxt < len(self._plan) and all(k in decoded
                                                    for k in self._plan[nxt][1].items()):
                    stamp, idx, pose = self._plan[nxt]
                    parts = {r: decoded[(r, j)] for r, j in idx.items()}
                    masks = parts.get("masks")
                    if masks is None:
                        masks = np.full(parts["depth"].shape, -1, np.int32)
                    yield BagFrame(stamp * 1e-9, parts["depth"], masks, pose, parts.get("rgb"))
                    for k in idx.items():
                        uses[k].discard(nxt)
                        if not uses[k]:
                            decoded.pop(k)
                    nxt += 1
                if nxt == len(self._plan):
                    return


def _open(path):
    """An AnyReader over ``path`` (a ROS 2 bag folder, a .mcap/.db3 file's folder, a ROS 1 .bag)."""
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ImportError("reading ROS bags needs the rosbags package: pip install "
                          "'lgas-jax[ros]' (or pip install rosbags)") from None

    p = Path(os.fspath(path))
    if not p.exists():
        raise BagError(f"no bag at {p}")
    if p.is_file() and p.suffix in (".db3", ".mcap"):
        p = p.parent  # a ROS 2 bag is the folder with metadata.yaml
    # for bags without embedded message definitions (old ROS 2 sqlite3 bags)
    ts = get_typestore(Stores.LATEST)
    try:
        reader = AnyReader([p], default_typestore=ts)
        reader.open()
    except Exception as err:  # rosbags' reader errors: no metadata, damaged file, ...
        raise BagError(f"{p} is not a readable ROS 1 / ROS 2 bag ({err})") from None
    return reader, p, ts


def _topic_type(reader, topic: str, role: str, allowed) -> str:
    types = {c.topic: c.msgtype for c in reader.connections}
    if topic not in types:
        listing = ", ".join(f"{t} ({m})" for t, m in sorted(types.items())) or "none"
        raise BagError(f"the bag has no {role} topic {topic!r}; its topics are: {listing}")
    if types[topic] not in allowed:
        extra = (" (compressed images are not read: record the raw topic, or republish it "
                 "decompressed with image_transport)" if "Compressed" in types[topic] else "")
        raise BagError(f"{role} topic {topic!r} carries {types[topic]}, not "
                       f"{' or '.join(sorted(allowed))}{extra}")
    return types[topic]


def _intrinsics(info_msgs, topic: str, hw, allow_distortion: bool) -> Intrinsics:
    if not info_msgs:
        raise BagError(f"camera_info topic {topic!r} has no messages")
    first = info_msgs[0]
    for m in info_msgs[1:]:
        if not (np.array_equal(m.k, first.k) and (m.width, m.height) == (first.width,
                                                                          first.height)):
            raise BagError(f"{topic}: the camera intrinsics change during the bag (K "
                           f"{np.asarray(first.k).tolist()} then {np.asarray(m.k).tolist()}); "
                           "cut the bag where they are constant")
    if (int(first.height), int(first.width)) != hw:
        raise BagError(f"{topic} describes a {first.width}x{first.height} image, the depth "
                       f"images are {hw[1]}x{hw[0]}: pass the camera_info of the depth stream")
    d = np.asarray(first.d, np.float64)
    if not allow_distortion and d.size and np.abs(d).max() > 1e-9:
        raise BagError(f"{topic} reports lens distortion ({first.distortion_model}, D = "
                       f"{d.round(4).tolist()}); the session assumes a rectified pinhole image: "
                       "record the rectified depth topic, or pass allow_distortion=True to use "
                       "K as it is")
    k = np.asarray(first.k, np.float64).reshape(3, 3)
    try:
        return Intrinsics(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]),
                          int(first.width), int(first.height))
    except FrameError as err:
        raise BagError(f"{topic}: {err}") from None


def _sync_error(role: str, topic: str, depth_ns: np.ndarray, other_ns, tol: int) -> BagError:
    other = np.sort(np.asarray(other_ns, np.int64))
    gap = None
    if other.size:  # the nearest other stamp of every depth stamp: one side of its sorted slot
        i = np.searchsorted(other, depth_ns)
        gap = int(np.minimum(np.abs(other[np.clip(i, 0, other.size - 1)] - depth_ns),
                             np.abs(other[np.clip(i - 1, 0, other.size - 1)] - depth_ns)).min())
    span = lambda s: f"{s.min() * 1e-9:.3f}..{s.max() * 1e-9:.3f} s"  # noqa: E731
    noun = {"masks": "mask image", "rgb": "colour image", "pose": "pose"}[role]
    return BagError(
        f"no depth image has a {noun} within tolerance {tol * 1e-9:g} s: the depth stamps span "
        f"{span(depth_ns)}, the {noun}s ({topic}) "
        + (f"stamps span {span(other)}, nearest pair {gap * 1e-9:.4g} s apart; raise tolerance "
           "if the streams are offset, or check that both are stamped with the capture time"
           if other.size else "has no usable stamp"))


def read_bag(path, *, depth: str, camera_info: str, masks: str | None = None,
             pose: str | None = None, world_frame: str | None = None,
             camera_frame: str | None = None, rgb: str | None = None,
             tolerance: float = 0.01, mask_none: int | None = None,
             allow_distortion: bool = False) -> Bag:
    """Open a bag and match its frames (module doc) -> Bag (iterate it for BagFrame).

    path: a ROS 2 bag folder (sqlite3 or MCAP) or a ROS 1 .bag file; depth, camera_info,
    masks, rgb: topic names (masks None: every pixel "no object"; rgb None: no colour images);
    the pose either from ``pose``, a topic of PoseStamped / PoseWithCovarianceStamped /
    Odometry / TransformStamped, or from /tf + /tf_static as world_frame -> camera_frame
    (default the depth header's frame_id); tolerance: seconds between matched stamps;
    mask_none: the mask value that means no object (module doc). BagError for a bag that
    gives no frame.
    """
    if (pose is None) == (world_frame is None):
        raise BagError("give the camera pose either as pose=TOPIC (PoseStamped, "
                       "TransformStamped, Odometry, ...) or as world_frame=FRAME (looked up in "
                       "/tf), not both or neither")
    if not (isinstance(tolerance, (int, float)) and tolerance >= 0):
        raise BagError(f"tolerance must be a non-negative number of seconds, got {tolerance!r}")
    tol = int(round(tolerance * 1e9))
    reader, p, ts = _open(path)
    topics = dict(depth=depth, camera_info=camera_info, masks=masks, rgb=rgb, pose=pose)
    try:
        _topic_type(reader, depth, "depth", {IMAGE})
        _topic_type(reader, camera_info, "camera_info", {CAMERA_INFO})
        for role in ("masks", "rgb"):
            if topics[role] is not None:
                _topic_type(reader, topics[role], role, {IMAGE})
        pose_type = None if pose is None else _topic_type(reader, pose, "pose", set(POSE_TYPES))
        tf_topics = [] if pose is not None else [t for t in TF_TOPICS
                                                 if any(c.topic == t for c in reader.connections)]
        if pose is None and not tf_topics:
            raise BagError("the bag has no /tf or /tf_static topic to look world_frame up in; "
                           "pass pose=TOPIC (a pose topic of the camera's optical frame)")

        # pass 1: the stamps and sizes of the images, every camera_info, pose and transform
        wanted = {t for t in (depth, camera_info, masks, rgb, pose) if t} | set(tf_topics)
        stamps = {r: [] for r in ("depth", "masks", "rgb")}
        role_of = {topics[r]: r for r in ("depth", "masks", "rgb") if topics[r]}
        infos, poses, tree, frame_ids, sizes = [], [], _TfTree(), set(), {}
        cons = [c for c in reader.connections if c.topic in wanted]
        for con, _, raw in reader.messages(connections=cons):
            msg = reader.deserialize(raw, con.msgtype)
            if con.topic in role_of:
                role = role_of[con.topic]
                table = {"depth": DEPTH_ENCODINGS, "masks": MASK_ENCODINGS,
                         "rgb": RGB_ENCODINGS}[role]
                _check_encoding(msg, table, con.topic, role)
                sizes.setdefault((int(msg.height), int(msg.width)), con.topic)
                if role == "depth":
                    frame_ids.add(msg.header.frame_id.lstrip("/"))
                stamps[role].append(_stamp_ns(msg))
            elif con.topic == camera_info:
                infos.append(msg)
            elif con.topic == pose:
                poses.append((_stamp_ns(msg), _msg_pose(msg, pose_type, pose)))
            else:
                tree.add(msg, static=con.topic == "/tf_static")
    except BagError:
        raise
    except Exception as err:  # a message rosbags cannot deserialize: a damaged bag
        raise BagError(f"{p}: a message could not be read ({type(err).__name__}: {err})") from None
    finally:
        reader.close()

    if not stamps["depth"]:
        raise BagError(f"depth topic {depth!r} has no messages")
    if len(sizes) > 1:  # masks and colour are read pixel for pixel with the depth
        raise BagError("the images differ in size (" + ", ".join(
            f"{t}: {w}x{h}" for (h, w), t in sizes.items()) + "); depth, masks and colour "
            "must be registered to one another at one resolution")
    hw = next(iter(sizes))
    intr = _intrinsics(infos, camera_info, hw, allow_distortion)
    if camera_frame is None and pose is not None:
        camera_frame = next(iter(frame_ids)) if len(frame_ids) == 1 else None
    elif camera_frame is None:
        if len(frame_ids) != 1 or "" in frame_ids:
            raise BagError(f"the depth images name the frames {sorted(frame_ids)}; pass "
                           "camera_frame= (the optical frame whose pose the depth is taken in)")
        camera_frame = next(iter(frame_ids))
    if world_frame is not None:
        tree.check(world_frame.lstrip("/"), camera_frame.lstrip("/"))

    arr = {r: np.asarray(s, np.int64) for r, s in stamps.items()}
    order = {r: np.argsort(a, kind="stable") for r, a in arr.items()}
    srt = {r: arr[r][order[r]] for r in arr}
    pose_order = sorted(range(len(poses)), key=lambda i: poses[i][0])
    pose_ns = np.asarray([poses[i][0] for i in pose_order], np.int64)
    if pose is not None and not poses:
        raise BagError(f"pose topic {pose!r} has no messages")
    plan, skipped = [], {"masks": 0, "rgb": 0, "pose": 0}
    for i in order["depth"]:
        t = int(arr["depth"][i])
        idx = {"depth": int(i)}
        missing = None
        for role in ("masks", "rgb"):
            if topics[role] is not None:
                j = _nearest(srt[role], t, tol)
                if j is None:
                    missing = missing or role
                else:
                    idx[role] = int(order[role][j])
        if pose is not None:
            j = _nearest(pose_ns, t, tol)
            m = None if j is None else poses[pose_order[j]][1]
        else:
            m = tree.lookup(world_frame.lstrip("/"), camera_frame.lstrip("/"), t, tol)
        if m is None:
            missing = missing or "pose"
        if missing:
            skipped[missing] += 1
            continue
        plan.append((t, idx, m))
    if not plan:
        role = max(skipped, key=skipped.get)
        if role == "pose" and pose is None:
            raise BagError(f"no depth image has a {world_frame} -> {camera_frame} transform "
                           f"within tolerance {tolerance:g} s in /tf (the dynamic transforms "
                           "of the chain are stamped at other times); raise tolerance or check "
                           "the clocks of the publishers")
        other = pose_ns if role == "pose" else srt[role]
        raise _sync_error(role, topics[role], srt["depth"], other, tol)
    return Bag(p, topics, intr, camera_frame, plan, skipped, mask_none, ts)
