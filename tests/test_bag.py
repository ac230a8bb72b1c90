"""ROS 2 bags in: a simulated episode written as a bag (rosbags, tests/rosbag_writer.py), read
back with ``read_bag`` and replayed through SensingSession gives the recording's coverage after
every frame; each way a bag can be broken raises one BagError that names the problem.

The recorded episode is conftest's small_episode (4 cm voxels, an 80x45 camera, the realsense
sensor model, whose depth is quantised to millimetres, so a 16UC1 image holds it exactly);
compiling it takes minutes on 2 CPU cores: those tests are slow. The bad bags and the exact
round trip of every field use synthetic frames (no simulator) and take seconds.
"""

import json
from types import SimpleNamespace

import numpy as np
import pytest

import lgas_jax as lg

pytest.importorskip("rosbags")  # the "ros" extra

from lgas_jax._src.planning.config import SensingConfig  # noqa: E402
from lgas_jax._src.robot.bag import BagError  # noqa: E402
from lgas_jax._src.robot.recording import record_episode  # noqa: E402
from lgas_jax._src.robot.session import SensingSession  # noqa: E402
from lgas_jax._src.sensing.labels import FREE, OCCUPIED  # noqa: E402

import rosbag_writer as rw  # noqa: E402

GRID = lg.GridConfig(voxel=0.04)
CAM = lg.CameraConfig(width=80, height=45)


@pytest.fixture(scope="module")
def rec(small_episode):
    """The Recording of conftest's small noisy episode (random viewpoints, blocking removal)."""
    scene, key, cfg, res = small_episode
    r = record_episode(key, scene, res, cfg)
    assert r.num_frames >= 3 and r.settings["zero_depth"] == "invalid"
    return r


def _replay_bag(bag, r, id_shift=0):
    """Coverage after every frame and the blocking orders of a session fed by ``bag``."""
    s = SensingSession(r.shelf_lo, r.shelf_hi, bag.intrinsics, cfg=r.sensing_config(),
                       scorenet=False, zero_depth=r.settings["zero_depth"])
    cov, blocking = [], []
    dets = [dict(id=d.id + id_shift, label=d.label, color=d.color, centre=d.centre)
            for d in r.detections]
    for i, f in enumerate(bag):
        s.integrate(f.depth, f.masks, f.pose, rgb=f.rgb)
        if i == 0:
            s.set_prompt(r.prompt, dets)
        cov.append(s.coverage)
        blocking.append([k - id_shift for k in s.blocking_order()])
    return np.asarray(cov, np.float32), blocking, s


@pytest.fixture(scope="module")
def synth():
    """Three synthetic frames in the default scene's shelf (what write_bag reads of a
    Recording): a back wall and two objects as boxes of depth, their ids, mm depth, a little
    dropout, colour, poses of three viewpoints in front of the shelf."""
    sc = lg.default_scene()
    intr = lg.Intrinsics.of(CAM)
    rng = np.random.default_rng(0)
    views = np.array([[0.06, 0.0, 0.65, 0.67, 0.0, 0.56], [0.1, 0.2, 0.6, 0.7, -0.05, 0.5],
                      [0.1, -0.2, 0.7, 0.7, 0.05, 0.5]], np.float32)
    depth = np.full((3, CAM.height, CAM.width), 0.95, np.float32)
    labels = np.full(depth.shape, -1, np.int32)
    for i in range(3):
        for k, (r0, c0, z) in enumerate(((10, 20 + 5 * i, 0.62), (20, 45 - 4 * i, 0.71))):
            depth[i, r0:r0 + 15, c0:c0 + 12] = z
            labels[i, r0:r0 + 15, c0:c0 + 12] = k
    depth = np.round(depth * 1000 + rng.integers(-3, 4, depth.shape)) * np.float32(0.001)
    depth[rng.random(depth.shape) < 0.03] = 0.0
    return SimpleNamespace(
        num_frames=3, intrinsics=intr, depth=depth.astype(np.float32), labels=labels,
        rgb=rng.integers(0, 256, depth.shape + (3,), dtype=np.uint8),
        pose=np.asarray(lg.camera_pose(views), np.float32), shelf_lo=np.asarray(sc.shelf_lo),
        shelf_hi=np.asarray(sc.shelf_hi))


@pytest.mark.parametrize("pose,storage", [("topic", "sqlite3"), ("tf", "mcap")])
def test_synthetic_frames_round_trip_exactly(synth, tmp_path, pose, storage):
    """Every field comes back as written, and the session's belief equals the one integrated
    from the original arrays."""
    r = synth
    stamps = rw.write_bag(tmp_path / "b", r, pose=pose, storage=storage, mask_encoding="16UC1")
    kw = dict(pose=rw.POSE) if pose == "topic" else dict(world_frame="/world")
    bag = lg.read_bag(tmp_path / "b", depth=rw.DEPTH, camera_info=rw.INFO, masks=rw.MASKS,
                      rgb=rw.RGB, **kw)
    assert len(bag) == 3 and bag.skipped["masks"] == 1 and bag.intrinsics == r.intrinsics
    np.testing.assert_allclose(bag.stamps, np.asarray(stamps) * 1e-9)
    cfg = SensingConfig(grid=GRID)
    a = SensingSession(r.shelf_lo, r.shelf_hi, bag.intrinsics, cfg=cfg, scorenet=False)
    b = SensingSession(r.shelf_lo, r.shelf_hi, r.intrinsics, cfg=cfg, scorenet=False)
    for i, f in enumerate(bag):
        assert f.depth.dtype == np.uint16 and f.masks.dtype == np.int32
        np.testing.assert_array_equal(f.depth * np.float32(0.001), r.depth[i])
        np.testing.assert_array_equal(f.masks, np.where(r.labels[i] >= 0, r.labels[i] + 1, -1))
        np.testing.assert_array_equal(f.rgb, r.rgb[i])
        np.testing.assert_allclose(f.pose, r.pose[i], atol=3e-7)  # through quaternions
        a.integrate(f.depth, f.masks, f.pose, rgb=f.rgb)
        b.integrate(r.depth[i], r.labels[i], r.pose[i])
        np.testing.assert_array_equal(np.asarray(a.state.labels), np.asarray(b.state.labels))
    seen = np.asarray(a.state.labels)
    assert (seen == FREE).sum() > 100 and (seen == OCCUPIED).sum() > 10  # something was seen


def test_a_ros1_bag_reads_like_the_ros2_bag(synth, tmp_path):
    """The same frames from a ROS 1 .bag (converted with rosbags) as from the ROS 2 bag."""
    from pathlib import Path

    from rosbags.convert import convert

    rw.write_bag(tmp_path / "ros2", synth, pose="tf")
    convert([tmp_path / "ros2"], Path(tmp_path / "run.bag"), "sqlite3", 8, None, "file", rw.TS,
            None, [], [], [], [])
    kw = dict(depth=rw.DEPTH, camera_info=rw.INFO, masks=rw.MASKS, rgb=rw.RGB,
              world_frame="world")
    a, b = lg.read_bag(tmp_path / "ros2", **kw), lg.read_bag(tmp_path / "run.bag", **kw)
    assert len(a) == len(b) == 3 and a.intrinsics == b.intrinsics
    for fa, fb in zip(a, b):
        assert fa.stamp == fb.stamp
        for x, y in zip(fa[1:], fb[1:]):
            np.testing.assert_array_equal(x, y)


@pytest.mark.slow
@pytest.mark.parametrize("pose,depth_enc,mask_enc,storage", [
    ("topic", "16UC1", "32SC1", "sqlite3"), ("tf", "16UC1", "16UC1", "mcap"),
    ("topic", "32FC1", "16UC1", "sqlite3")])
def test_bag_replays_the_recorded_episode(rec, tmp_path, pose, depth_enc, mask_enc, storage):
    r = rec
    path = tmp_path / "run"
    stamps = rw.write_bag(path, r, pose=pose, depth_encoding=depth_enc, mask_encoding=mask_enc,
                          storage=storage)
    kw = dict(pose=rw.POSE) if pose == "topic" else dict(world_frame="world")
    bag = lg.read_bag(path, depth=rw.DEPTH, camera_info=rw.INFO, masks=rw.MASKS, rgb=rw.RGB,
                      **kw)
    assert len(bag) == r.num_frames and bag.intrinsics == r.intrinsics
    assert bag.skipped == {"masks": 1, "rgb": 0, "pose": 0}  # the stray depth image
    assert bag.camera_frame == rw.OPTICAL
    np.testing.assert_allclose(bag.stamps, np.asarray(stamps) * 1e-9)
    frames = list(bag)
    for i, f in enumerate(frames):
        want_depth = np.round(r.depth[i] * 1000) if depth_enc == "16UC1" else r.depth[i]
        np.testing.assert_array_equal(f.depth, want_depth)
        shift = 1 if mask_enc == "16UC1" else 0
        np.testing.assert_array_equal(f.masks, np.where(r.labels[i] >= 0, r.labels[i] + shift,
                                                        -1))
        np.testing.assert_array_equal(f.rgb, r.rgb[i])
        np.testing.assert_allclose(f.pose, r.pose[i], atol=2e-7)
    cov, blocking, s = _replay_bag(bag, r, id_shift=1 if mask_enc == "16UC1" else 0)
    # the same voxels were seen: the session's coverage equals the simulated run's, frame by frame
    np.testing.assert_array_equal(cov, r.coverage)
    assert len(s.images) == r.num_frames
    lg.replay(r)  # and the recording's own replay agrees on the blocking orders
    assert blocking == lg.replay(r).blocking


@pytest.mark.slow
def test_bag_cli_sense_prints_and_writes_the_coverage(rec, tmp_path, capsys):
    from lgas_jax._src.interface.cli.main import main

    r = rec
    rw.write_bag(tmp_path / "run", r)
    dets = tmp_path / "dets.json"
    dets.write_text(json.dumps([dict(id=d.id, label=d.label, centre=d.centre)
                                for d in r.detections]))
    shelf = [str(v) for v in (*r.shelf_lo, *r.shelf_hi)]
    rc = main(["sense", str(tmp_path / "run"), "--prompt", r.prompt, "--detections", str(dets),
               "--shelf", *shelf, "--depth-topic", rw.DEPTH, "--camera-info-topic", rw.INFO,
               "--mask-topic", rw.MASKS, "--pose-topic", rw.POSE, "--no-plan",
               "--voxel", "0.04", "--out", str(tmp_path / "out")])
    assert rc == 0, capsys.readouterr()
    out = json.loads((tmp_path / "out" / "sense.json").read_text())
    np.testing.assert_allclose([f["coverage"] for f in out["frames"]], r.coverage, atol=1e-6)
    assert out["roi"]["anchor"] == r.roi_anchor and out["skipped"]["masks"] == 1
    text = capsys.readouterr().out
    assert f"frame {r.num_frames - 1}" in text and "coverage" in text


BAD = [
    # (what breaks, writer options, reader options, words the message must hold)
    ("missing topic", dict(skip=(rw.MASKS,)), {}, ["no masks topic", rw.DEPTH]),
    ("no camera info", dict(skip=(rw.INFO,)), {}, ["no camera_info topic"]),
    ("wrong type", {}, dict(camera_info=rw.DEPTH), ["carries sensor_msgs/msg/Image"]),
    ("wrong encoding", dict(depth_encoding="rgb8"), {}, ["'rgb8'", "16UC1"]),
    ("unsynchronised", dict(mask_offset=0.8), {},
     ["no depth image has a mask image within tolerance", "100.800"]),
    ("camera info of another size", dict(info_size=(160, 90)), {}, ["160x90", "80x45"]),
    ("masks of another size", dict(mask_scale=2), {}, ["differ in size", "160x90", "80x45"]),
    ("distortion", dict(info_d=(0.1, 0, 0, 0, 0)), {}, ["distortion", "rectified"]),
    ("no pose frame", dict(pose="tf"), dict(pose=None, world_frame="map"),
     ["'map'", "robot_base", "world"]),
    ("tf without the link", dict(pose="tf", skip=("/tf",)), dict(pose=None, world_frame="world"),
     ["separate transform trees"]),
    ("no tf at all", dict(pose=None), dict(pose=None, world_frame="world"), ["/tf"]),
    ("pose stamps far off", dict(pose_offset=0.3), {},
     ["has a pose within tolerance 0.01 s", "100.300"]),
]


@pytest.mark.parametrize("case,write,read,words", BAD, ids=[b[0] for b in BAD])
def test_bad_bags_raise_one_clear_error(synth, tmp_path, case, write, read, words):
    rw.write_bag(tmp_path / "bad", synth, **write)
    kw = dict(depth=rw.DEPTH, camera_info=rw.INFO, masks=rw.MASKS, pose=rw.POSE)
    kw.update(read)
    with pytest.raises(BagError) as err:
        bag = lg.read_bag(tmp_path / "bad", **kw)
        list(bag)
    for w in words:
        assert w in str(err.value), (case, str(err.value))
    assert isinstance(err.value, ValueError)  # the CLI's one-line user error


def test_bad_arguments_and_paths(synth, tmp_path):
    with pytest.raises(BagError, match="no bag at"):
        lg.read_bag(tmp_path / "none", depth="/d", camera_info="/i", pose="/p")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "metadata.yaml").write_text("not: [a bag")
    with pytest.raises(BagError, match="not a readable"):
        lg.read_bag(tmp_path / "junk", depth="/d", camera_info="/i", pose="/p")
    rw.write_bag(tmp_path / "ok", synth)
    with pytest.raises(BagError, match="either as pose=TOPIC"):
        lg.read_bag(tmp_path / "ok", depth=rw.DEPTH, camera_info=rw.INFO, pose=rw.POSE,
                    world_frame="world")
    with pytest.raises(BagError, match="tolerance"):
        lg.read_bag(tmp_path / "ok", depth=rw.DEPTH, camera_info=rw.INFO, pose=rw.POSE,
                    tolerance=-1)


def test_cli_sense_on_synthetic_frames_and_a_broken_bag(synth, tmp_path, capsys):
    from lgas_jax._src.interface.cli.main import main

    rw.write_bag(tmp_path / "run", synth)
    dets = tmp_path / "dets.json"
    dets.write_text(json.dumps({"0": "red box", "1": "blue can"}))  # centres from the points
    shelf = [str(v) for v in (*synth.shelf_lo, *synth.shelf_hi)]
    argv = ["sense", str(tmp_path / "run"), "--prompt", "show me behind the red box",
            "--detections", str(dets), "--shelf", *shelf, "--depth-topic", rw.DEPTH,
            "--camera-info-topic", rw.INFO, "--mask-topic", rw.MASKS, "--rgb-topic", rw.RGB,
            "--pose-topic", rw.POSE, "--no-plan", "--voxel", "0.04", "--out",
            str(tmp_path / "out")]
    assert main(argv) == 0, capsys.readouterr()
    out = json.loads((tmp_path / "out" / "sense.json").read_text())
    assert out["roi"]["anchor"] == 0 and out["roi"]["direction"] == "behind"
    cov = [f["coverage"] for f in out["frames"]]
    assert len(cov) == 3 and 0 < cov[0] <= cov[1] <= cov[2] <= 1  # observing only adds
    text = capsys.readouterr().out
    assert "skipped 1 without a mask image" in text and "frame 2" in text
    # a broken bag: exit 2 and one line naming the problem, no traceback
    argv[argv.index(rw.MASKS)] = "/no/such/topic"
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "no masks topic '/no/such/topic'" in err
