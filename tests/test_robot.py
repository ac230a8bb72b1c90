"""The robot path: the step-wise session, record / replay, the sensor model.

Small like test_pipeline: 4 cm voxels, an 80x45 camera, a tiny random ROI-ScoreNet and a small
GMM-MPC budget; c_max 0.95 so that episodes use several viewpoints and removal phases.
"""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lgas_jax as lg
from lgas_jax._src.language import DIRECTION_AXIS, DIRECTION_SIGN, DIRECTIONS
from lgas_jax._src.models.nets import NetConfig, init_variables, make_net
from lgas_jax._src.planning.config import SensingConfig
from lgas_jax._src.evaluation.runner import run_episode
from lgas_jax._src.planning.removal import frame_objects
from lgas_jax._src.sensing.render import Render
from lgas_jax._src.robot.frames import FrameError, Intrinsics, SessionError
from lgas_jax._src.sensing.noise import (SEG_UNLABELLED, SENSOR_PRESETS, SensorNoise,
                                       apply_sensor_noise, frame_noise_key)
from lgas_jax._src.robot.recording import (RecordingError, load_recording, record_episode,
                                           replay, replay_mismatches, save_recording)
from lgas_jax._src.robot.session import SensingSession

from lgas_jax._src.arm.robot_time import RobotTimeModel

# robot time from straight joint segments: these tests check the episodes, not the planner
FAST_ROBOT = RobotTimeModel(plan_motions=False)

GRID = lg.GridConfig(voxel=0.04)
CAM = lg.CameraConfig(width=80, height=45)
# staging: the replayed session orders every visible object; relocated ones would stay in view;
# no grasp test: a session leaves what the arm can pick to the robot's driver
CFG = SensingConfig(c_max=0.95, max_views=3, max_removals_per_view=3, min_block_score=0.25,
                    grid=GRID, cam=CAM, arm=lg.ArmConfig(relocation="staging", grasp=None),
                    mpc=lg.MPCConfig(num_uniform=64, iterations=2, num_samples=32,
                                     num_elites=16))
TINY = NetConfig(grid_shape=GRID.shape, voxel=GRID.voxel, channels=(4,), latent_channels=2,
                 latent=16, pose_hidden=(16,), head_hidden=(16,))


@pytest.fixture(scope="module")
def roi_net():
    net = make_net("roi", TINY)
    return net, init_variables(net, jax.random.PRNGKey(0))


@pytest.fixture(scope="module")
def recorded(scenes, roi_net, tmp_path_factory):
    """(scene, key, cfg, EpisodeResult, Recording loaded back from disk) for two scenes
    noiseless and one with the heavy sensor model; scene 1's frames are re-rendered by
    record_episode, the others are the episode's own (keep_frames)."""
    out, d = [], tmp_path_factory.mktemp("rec")
    for i, noise in ((0, None), (1, None), (2, SENSOR_PRESETS["heavy"])):
        cfg = CFG.replace(sensor_noise=noise, keep_frames=i != 1)
        sc = scenes[i]
        text, _, _ = lg.make_prompt(jax.random.PRNGKey(100 + i), sc, grid=GRID)
        key = jax.random.PRNGKey(7 + i)
        res = run_episode(key, sc, text, cfg=cfg, nets={"roi": roi_net},
                          images=False, robot=FAST_ROBOT)
        path = save_recording(d / f"ep{i}.npz", record_episode(key, sc, res, cfg))
        out.append((sc, key, cfg, res, load_recording(path)))
    return out


def _futile_at(rec, s, cfg) -> set:
    """NumPy re-check of the futile-removal rule at frame s of a recording: objects whose
    latest removal (before frame s) from a viewpoint near frame s's gained too little."""
    last = {}
    for i in range(1, s + 1):
        if rec.removed[i] >= 0:
            last[int(rec.removed[i])] = (rec.view[i], np.float32(rec.coverage[i])
                                         - np.float32(rec.coverage[i - 1]))
    v = np.asarray(rec.view[s], np.float64)
    out = set()
    for k, (u, gain) in last.items():
        u = np.asarray(u, np.float64)
        d0, d1 = v[3:] - v[:3], u[3:] - u[:3]
        cos = d0 @ d1 / (np.linalg.norm(d0) * np.linalg.norm(d1))
        if (gain < cfg.min_removal_gain and np.linalg.norm(v[:3] - u[:3]) < cfg.near_view_radius
                and cos > np.cos(np.deg2rad(cfg.near_view_angle_deg))):
            out.add(k)
    return out


def test_session_leaves_out_futile_removals(recorded, roi_net):
    """A session that counts every removal as futile everywhere (gain threshold 1, any
    viewpoint near) never offers an object it saw removed again; with the rule off the order
    is the plain eq. (4) heap."""
    offered_again = 0
    for sc, key, cfg, res, rec in recorded[:2]:
        strict = rec.sensing_config().replace(min_removal_gain=1.0, near_view_radius=2.0,
                                              near_view_angle_deg=180.0)
        rp_strict = replay(rec, cfg=strict)
        rp_off = replay(rec, cfg=rec.sensing_config().replace(min_removal_gain=0.0))
        gone = set()
        for s in range(1, rec.num_frames):
            if rec.removed[s] >= 0:
                gone.add(int(rec.removed[s]))
            assert not gone & set(rp_strict.blocking[s]), (s, gone, rp_strict.blocking[s])
            assert set(rp_strict.blocking[s]) <= set(rp_off.blocking[s])
            offered_again += len(gone & set(rp_off.blocking[s]))
    assert offered_again > 0  # the rule had something to leave out


def test_replay_equals_the_simulated_episode_step_by_step(recorded, roi_net):
    removals = 0
    for sc, key, cfg, res, rec in recorded:
        assert rec.num_frames == 1 + int(res.record.n_steps)
        rp = replay(rec, scorenet=roi_net)
        assert replay_mismatches(rec, rp) == []
        # the same ROI as the simulated run's grounding, bit for bit
        assert rp.roi.anchor == res.roi.anchor and rp.roi.direction == res.roi.direction
        np.testing.assert_array_equal(np.asarray(rp.roi.box), np.asarray(res.roi.box))
        np.testing.assert_array_equal(np.asarray(rp.roi.mask), np.asarray(res.roi.mask))
        # the same coverage after every step (exactly: the same voxels were seen)
        np.testing.assert_array_equal(rp.coverage[0], np.float32(res.coverage0))
        np.testing.assert_array_equal(rp.coverage[1:], res.coverage.astype(np.float32))
        # the whole blocking order, against the simulator's own per-frame summary
        state = lg.init_grid(sc, GRID)
        for s in range(1, rec.num_frames):
            info = frame_objects(jnp.asarray(rec.depth[s]), jnp.asarray(rec.labels[s]),
                                 jnp.asarray(rec.view[s]), CAM, state, res.roi.box,
                                 sc.num_slots)
            vis = np.asarray(info.points) >= cfg.min_visible_points
            vis &= ~np.isin(np.arange(sc.num_slots), list(_futile_at(rec, s, cfg)))
            want = lg.blocking_order(np.where(vis, np.asarray(info.blocking), 0.0),
                                     cfg.min_block_score)
            assert rp.blocking[s] == want.tolist(), (s, rp.blocking[s], want)
        removals += res.objects_moved
        assert rp.session.images and len(rp.session.images) == rec.num_frames
    assert removals > 0  # the removal phase was exercised


def test_kept_frames_are_the_ones_the_episode_integrated(recorded):
    sc, key, cfg, res, rec = recorded[0]
    assert cfg.keep_frames and res.record.frame_depth is not None
    n = rec.num_frames
    np.testing.assert_array_equal(rec.depth, np.asarray(res.record.frame_depth)[:n])
    np.testing.assert_array_equal(rec.labels, np.where(np.asarray(res.record.frame_seg)[:n] >= 0,
                                                       np.asarray(res.record.frame_seg)[:n], -1))
    assert not np.asarray(res.record.frame_depth)[n:].any()  # nothing past the last step
    # a re-render of the same episode is the same picture, up to 0.1 mm of depth at a few
    # grazing pixels (the jitted episode and the eager renderer round the hit differently)
    again = record_episode(key, sc, res, cfg, rerender=True)
    np.testing.assert_allclose(again.depth, rec.depth, atol=1e-4)
    assert (again.labels != rec.labels).mean() < 1e-3


def test_noisy_episode_is_finite_and_differs(recorded):
    _, _, cfg, res, rec = recorded[2]
    assert cfg.sensor_noise is not None
    assert np.all(np.isfinite(res.coverage)) and np.isfinite(res.final_coverage)
    assert np.all(np.isfinite(rec.depth)) and (rec.depth == 0).mean() > 0.05  # dropout
    valid = rec.depth > 0
    assert np.allclose(rec.depth[valid] * 1000, np.round(rec.depth[valid] * 1000), atol=1e-3)


def test_recording_file_errors(recorded, tmp_path):
    rec = recorded[0][4]
    p = save_recording(tmp_path / "r.npz", rec)
    data = open(p, "rb").read()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingError, match="not a readable recording"):
        load_recording(tmp_path / "cut.npz")
    with pytest.raises(RecordingError, match="no recording"):
        load_recording(tmp_path / "missing.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(RecordingError, match="not an lgas-recording"):
        load_recording(tmp_path / "other.npz")
    again = load_recording(p)
    assert again.detections == rec.detections and again.prompt == rec.prompt
    np.testing.assert_array_equal(again.depth, rec.depth)


@pytest.fixture
def session(recorded, roi_net):
    """A session after the overview frame and the prompt of the first recording."""
    rec = recorded[0][4]
    s = SensingSession(rec.shelf_lo, rec.shelf_hi, rec.intrinsics, cfg=CFG, scorenet=roi_net)
    s.integrate(rec.depth[0], rec.labels[0], rec.pose[0], rgb=rec.rgb[0])
    s.set_prompt(rec.prompt, rec.detections)
    return s, rec


def _snapshot(s):
    return (np.asarray(s.state.labels).copy(), len(s.frames), s.coverage, s.roi, s.command,
            s.detections, dict(s._extents))


def _same(a, b):
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1:6] == b[1:6] and a[6].keys() == b[6].keys()


def test_bad_frames_are_refused_and_leave_the_session_unchanged(session):
    s, rec = session
    d, lab, pose = rec.depth[1], rec.labels[1], rec.pose[1]
    rot = pose.copy()
    rot[:3, :3] *= 1.01
    refl = pose.copy()
    refl[:3, 0] *= -1
    nan_pose = pose.copy()
    nan_pose[0, 3] = np.nan
    bad_row = pose.copy()
    bad_row[3, 0] = 0.5
    m_a, m_b = lab == lab[lab >= 0][0], np.zeros_like(lab, bool)
    m_b |= m_a  # overlaps m_a
    cases = [
        (dict(depth=d[:-1]), "intrinsics say 80x45"),
        (dict(depth=np.zeros((90, 160), np.float32)), "intrinsics say"),
        (dict(depth=d.astype(np.int32)), "uint16 millimetres or float"),
        (dict(depth=np.where(d > 0, d, np.nan)), "NaN/inf"),
        (dict(depth=d * 1000), "float depth must be in metres"),
        (dict(depth=-d), "negative"),
        (dict(pose=nan_pose), "NaN or inf"),
        (dict(pose=pose[:3]), r"\(4, 4\)"),
        (dict(pose=rot), "not orthonormal"),
        (dict(pose=refl), "reflection"),
        (dict(pose=bad_row), "last row"),
        (dict(masks={1: m_a, 2: m_b}), "overlap"),
        (dict(masks={1: m_a[:-1]}), "mask of object 1 has shape"),
        (dict(masks={-1: m_a}), "object ids"),
        (dict(masks=lab.astype(np.float32)), "must be integer"),
        (dict(masks=np.stack([m_a, m_b])), "pass a dict"),
        (dict(rgb=np.zeros((45, 80), np.uint8)), "rgb must be"),
    ]
    before = _snapshot(s)
    for change, msg in cases:
        args = dict(depth=d, masks=lab, pose=pose, rgb=None)
        args.update(change)
        with pytest.raises(FrameError, match=msg):
            s.integrate(args["depth"], args["masks"], args["pose"], rgb=args["rgb"])
        _same(before, _snapshot(s))
    assert issubclass(FrameError, ValueError)
    # a good frame then goes through, as uint16 mm too (0 stays invalid)
    mm = np.round(d * 1000).astype(np.uint16)
    assert s.integrate(mm, {int(k): lab == k for k in np.unique(lab[lab >= 0])}, pose) >= \
        before[2]
    assert len(s.frames) == 2


def test_bad_prompts_and_detections_leave_the_session_unchanged(session):
    s, rec = session
    dets = list(rec.detections)
    before = _snapshot(s)
    bad = [
        ("show me behind the purple unicorn", dets, lg.PromptError, "unicorn"),
        ("", dets, lg.PromptError, "empty"),
        (rec.prompt, dets + [dets[0]], SessionError, "unique"),
        (rec.prompt, [dict(id=1, label="cup", colour="plaid")], SessionError, "colour"),
        (rec.prompt, [dict(id=1, label="cup", centre=(0, 0, 9))], SessionError, "outside"),
        (rec.prompt, [dict(id=1, label=" ")], SessionError, "label"),
        (rec.prompt, [dict(id=1.5, label="cup")], SessionError, "ids"),
        (rec.prompt, "red cup", SessionError, "list of detections"),
    ]
    for text, objs, err, msg in bad:
        with pytest.raises(err, match=msg):
            s.set_prompt(text, objs)
        _same(before, _snapshot(s))


def test_session_construction_and_order_of_calls(recorded, roi_net):
    rec = recorded[0][4]
    lo, hi, intr = rec.shelf_lo, rec.shelf_hi, rec.intrinsics
    with pytest.raises(SessionError, match="fit the voxel grid"):
        SensingSession(lo, hi + np.float32([1.0, 0, 0]), intr, cfg=CFG, scorenet=roi_net)
    with pytest.raises(SessionError, match="lo < hi"):
        SensingSession(hi, lo, intr, cfg=CFG, scorenet=roi_net)
    with pytest.raises(SessionError, match="expects a grid"):
        SensingSession(lo, hi, intr, cfg=CFG.replace(grid=lg.GridConfig()), scorenet=roi_net)
    with pytest.raises(SessionError, match="principal point"):
        SensingSession(lo, hi, (60.0, 60.0, 40.0, 60.0, 80, 45), cfg=CFG, scorenet=roi_net)
    with pytest.raises(SessionError, match="focal"):
        Intrinsics.of(dict(fx=-1.0, fy=60.0, cx=40.0, cy=22.0, width=80, height=45))
    s = SensingSession(lo, hi, intr, cfg=CFG, scorenet=roi_net)
    assert s.coverage is None and not s.done and s.images == []
    with pytest.raises(SessionError, match="set_prompt"):
        s.next_viewpoint(jax.random.PRNGKey(0))
    with pytest.raises(SessionError, match="set_prompt"):
        s.blocking_order()
    s.set_prompt(rec.prompt, rec.detections)  # centres given: no frame needed
    with pytest.raises(SessionError, match="no frame"):
        s.blocking_order()
    with pytest.raises(SessionError, match="key"):
        s.next_viewpoint(3)
    blind = SensingSession(lo, hi, intr, cfg=CFG, scorenet=False)
    blind.set_prompt(rec.prompt, rec.detections)
    with pytest.raises(SessionError, match="no planner"):
        blind.next_viewpoint(jax.random.PRNGKey(0))


def test_next_viewpoint_is_the_simulators_plan(recorded, roi_net):
    """Same belief, same key: the session plans the simulated run's first viewpoint."""
    sc, key, cfg, res, rec = recorded[0]
    s = SensingSession(rec.shelf_lo, rec.shelf_hi, rec.intrinsics, cfg=cfg, scorenet=roi_net)
    s.integrate(rec.depth[0], rec.labels[0], rec.pose[0])
    s.set_prompt(rec.prompt, rec.detections)
    _, k_plan, _ = jax.random.split(jnp.asarray(key), 3)  # the episode's first decision
    view, pose = s.next_viewpoint(k_plan)
    assert view.shape == (6,) and pose.shape == (4, 4)
    np.testing.assert_allclose(view, res.views[0], atol=1e-5)
    np.testing.assert_allclose(pose, np.asarray(lg.camera_pose(jnp.asarray(view))), atol=1e-6)
    again, _ = s.next_viewpoint(k_plan)
    np.testing.assert_array_equal(view, again)
    assert np.isfinite(s.last_plan_score)
    assert bool(lg.feasible(jnp.asarray(view)[None], sc, s.state, cfg.views)[0])


def test_centres_estimated_from_points_and_open_vocabulary_labels(recorded, roi_net):
    checked = 0
    for sc, _, _, res, rec in recorded:
        s = SensingSession(rec.shelf_lo, rec.shelf_hi, rec.intrinsics, cfg=CFG,
                           scorenet=roi_net)
        s.integrate(rec.depth[0], rec.labels[0], rec.pose[0])
        anchor = res.roi.anchor
        if anchor not in set(rec.labels[0][rec.labels[0] >= 0].tolist()):
            continue  # the overview does not show the anchor: no points to estimate from
        dets = [dict(id=d.id, label=d.label, color=d.color) for d in rec.detections]
        roi = s.set_prompt(rec.prompt, dets)  # no centres: estimated from the points
        assert roi.anchor == anchor and roi.direction == res.roi.direction
        d = DIRECTIONS.index(roi.direction)
        axis, side = DIRECTION_AXIS[d], 0 if DIRECTION_SIGN[d] > 0 else 1
        start = float(np.asarray(roi.box)[side, axis])
        assert abs(start - float(np.asarray(sc.obj_pos)[anchor, axis])) < 0.12
        checked += 1
    assert checked
    # objects a segmenter calls by names the catalog never heard of
    mid = tuple(float(v) for v in (rec.shelf_lo + rec.shelf_hi) / 2)
    toaster, cyl = dict(id=100, label="silver toaster"), dict(id=101, label="pink cylinder")
    with pytest.raises(SessionError, match="no centre"):
        s.set_prompt("show me behind the toaster", [toaster, cyl])
    roi = s.set_prompt("show me behind the grey toaster", [dict(toaster, centre=mid), cyl])
    assert roi.anchor == 100 and roi.direction == "behind"
    roi = s.set_prompt("to the left of the pink cylinder", [toaster, dict(cyl, centre=mid)])
    assert roi.anchor == 101 and roi.direction == "left"
    with pytest.raises(lg.PromptError) as err:
        s.set_prompt("left of the cylinder", [dict(cyl, centre=mid), dict(cyl, id=102)])
    assert err.value.kind == "ambiguous" and set(err.value.candidates) == {101, 102}


def test_session_pose_path_follows_the_opencv_convention(scenes):
    """A camera rolled by 180 degrees about its optical axis sees the image turned by 180
    degrees: integrating that (pose, image) pair gives the same belief as the look-at view."""
    sc = scenes[3]
    cam = CAM
    view = lg.initial_viewpoint(sc)
    r = lg.render(sc, view, cam)
    direct = lg.integrate(lg.init_grid(sc, GRID), r.depth, view, cam)
    pose = np.asarray(lg.camera_pose(view)) @ np.diag([-1.0, -1.0, 1.0, 1.0])
    s = SensingSession(sc.shelf_lo, sc.shelf_hi, cam, cfg=CFG, scorenet=False)
    s.integrate(np.asarray(r.depth)[::-1, ::-1].copy(), np.asarray(r.seg)[::-1, ::-1].copy(),
                pose)
    a, b = np.asarray(direct.labels), np.asarray(s.state.labels)
    # a few pixel-rounding ties at most; the overview of a scene whose front row spans the
    # opening observes about a hundred and fifty of these 4 cm voxels
    assert (a != b).sum() <= 3 and (a >= 1).sum() > 100


def _render(depth, seg):
    return Render(depth=jnp.asarray(depth, jnp.float32), seg=jnp.asarray(seg, jnp.int32),
                  rgb=jnp.zeros(depth.shape + (3,), jnp.uint8))


def test_sensor_noise_model():
    h, w = 120, 160
    z = np.full((h, w), 2.0, np.float32)
    z[:, : w // 2] = 0.5
    seg = np.full((h, w), -1, np.int32)
    seg[30:90, 20:60] = 4
    r = _render(z, seg)
    key = jax.random.PRNGKey(0)
    off = SensorNoise(depth_a=0.0, depth_step=0.0)
    same = apply_sensor_noise(key, r, off)
    np.testing.assert_array_equal(np.asarray(same.depth), z)
    np.testing.assert_array_equal(np.asarray(same.seg), seg)
    # sigma(z) = a z^2, on 1 um steps so that quantisation does not hide it
    n = apply_sensor_noise(key, r, SensorNoise(depth_a=0.01, depth_step=1e-6))
    dz = np.asarray(n.depth) - z
    near, far = dz[:, 5: w // 2 - 5].std(), dz[:, w // 2 + 5: -5].std()
    assert near == pytest.approx(0.01 * 0.25, rel=0.1) and far == pytest.approx(0.04, rel=0.1)
    q = np.asarray(apply_sensor_noise(key, r, SensorNoise()).depth)
    np.testing.assert_array_equal(q, np.round(q / np.float32(0.001)).astype(np.uint16)
                                  .astype(np.float32) * np.float32(0.001))
    # dropout: random everywhere, near-certain at the depth edge x = w / 2
    d = np.asarray(apply_sensor_noise(key, r, SensorNoise(dropout=0.2, edge_dropout=1.0)).depth)
    assert (d[:, 5:w // 2 - 5] == 0).mean() == pytest.approx(0.2, abs=0.02)
    assert np.all(d[:, w // 2 - 1: w // 2 + 1] == 0)
    # erosion: 2 px off the mask's border, the inside kept, the rest untouched
    e = np.asarray(apply_sensor_noise(key, r, SensorNoise(mask_erosion=2)).seg)
    assert np.all(e[32:88, 22:58] == 4) and np.all(e[30:32, 20:60] == SEG_UNLABELLED)
    assert (e == 4).sum() == 56 * 36 and np.all(e[seg < 0] == -1)
    # deterministic in the key; frame keys differ per frame
    np.testing.assert_array_equal(np.asarray(n.depth), np.asarray(
        apply_sensor_noise(key, r, SensorNoise(depth_a=0.01, depth_step=1e-6)).depth))
    k = jnp.asarray(jax.random.PRNGKey(1))
    assert not np.array_equal(frame_noise_key(k, 0), frame_noise_key(k, 1))
    for bad in (dict(dropout=1.5), dict(depth_a=-1.0), dict(mask_erosion=1.5),
                dict(edge_jump=float("nan"))):
        with pytest.raises(ValueError, match="SensorNoise"):
            SensorNoise(**bad)
    with pytest.raises(ValueError, match="sensor_noise"):
        SensingConfig(sensor_noise="realsense")


def test_the_robot_path_needs_no_simulator():
    """With MuJoCo unimportable (a robot host), the package imports and a session fuses a frame,
    grounds a prompt against detections and plans a viewpoint."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent("""
        import sys
        sys.modules["mujoco"] = None  # any `import mujoco` now raises ImportError
        import jax, numpy as np
        import lgas_jax as lg
        from lgas_jax._src.models.nets import NetConfig, init_variables, make_net
        grid, cam = lg.GridConfig(voxel=0.04), lg.CameraConfig(width=80, height=45)
        cfg = lg.SensingConfig(grid=grid, cam=cam, mpc=lg.MPCConfig(
            num_uniform=64, iterations=2, num_samples=32, num_elites=16))
        net = make_net("roi", NetConfig(grid_shape=grid.shape, voxel=grid.voxel, channels=(4,),
                                        latent_channels=2, latent=16, pose_hidden=(16,),
                                        head_hidden=(16,)))
        scene = lg.default_scene()
        v0 = lg.initial_viewpoint(scene)
        r = lg.render(scene, v0, cam)
        s = lg.SensingSession(scene.shelf_lo, scene.shelf_hi, cam, cfg=cfg,
                              scorenet=(net, init_variables(net, jax.random.PRNGKey(0))))
        s.integrate(np.round(np.asarray(r.depth) * 1000).astype(np.uint16), np.asarray(r.seg),
                    np.asarray(lg.camera_pose(v0)))
        roi = s.set_prompt("show me behind the purple cylinder",
                           [dict(id=8, label="purple cylinder"), dict(id=7, label="pink cylinder")])
        view, pose = s.next_viewpoint(jax.random.PRNGKey(0))
        assert roi.anchor == 8 and 0 < s.coverage < 1 and np.isfinite(view).all()
        try:
            lg.to_mjx
        except ImportError:
            print("no-mujoco-ok")
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=600, env=dict(os.environ, JAX_PLATFORMS="cpu"))
    assert out.returncode == 0, out.stderr[-3000:]
    assert "no-mujoco-ok" in out.stdout
