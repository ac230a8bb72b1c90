"""Grasp feasibility (arm/grasp.py) against MuJoCo and NumPy references, the removal heap's
grasp mask, and robot time from planned motions (arm/robot_time.py)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from lgas_jax._src.arm.grasp import (POS_TOL, GraspConfig, grasp_candidates, grasp_choice,
                                     grasp_poses, graspable, half_extent, tcp_forward)
from lgas_jax._src.arm.gripper import gripper
from lgas_jax._src.arm.robot_time import ROBOT, RobotTimeModel, robot_seconds
from lgas_jax._src.planning.removal import FrameObjects, candidates, select_object
from lgas_jax._src.scene import arm_model, catalog
from lgas_jax._src.scene.mjcf import scene_to_mjcf
from lgas_jax._src.scene.scene import default_scene, quat_to_mat


@pytest.fixture(scope="module")
def world():
    scene = default_scene()
    grasps = jax.jit(grasp_candidates)(jax.random.PRNGKey(0), scene)
    return scene, grasps


def _arm_contacts(scene, q, g=None, opening=None) -> list:
    """MuJoCo's contacts of the arm at q on the exported model as written (names, distance),
    gripper g with its fingers at ``opening``."""
    m = mujoco.MjModel.from_xml_string(scene_to_mjcf(scene, arm=True, gripper=g,
                                                     opening=opening))
    d = mujoco.MjData(m)
    d.qpos[[m.jnt_qposadr[m.joint(n).id] for n in arm_model.JOINT_NAMES]] = q
    mujoco.mj_forward(m, d)
    out = []
    for i in range(d.ncon):
        c = d.contact[i]
        names = (m.geom(c.geom[0]).name, m.geom(c.geom[1]).name)
        if any(n.startswith("arm_") for n in names) and c.dist < 0:
            out.append((names, c.dist))
    return out


def test_half_extent_matches_sampled_surfaces():
    rng = np.random.default_rng(0)
    types = (catalog.BOX, catalog.CYLINDER, catalog.SPHERE, catalog.CAPSULE)
    size = np.array([[0.03, 0.05, 0.08], [0.04, 0.07, 0.0], [0.05, 0.0, 0.0], [0.02, 0.06, 0.0]])
    quat = rng.normal(size=(4, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    rot = np.asarray(quat_to_mat(jnp.asarray(quat)))
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    got = np.asarray(half_extent(jnp.asarray(types), jnp.asarray(size), jnp.asarray(rot),
                                 jnp.asarray(u)))
    # NumPy reference: the largest projection of many surface points in the local frame
    ang = rng.uniform(0, 2 * np.pi, 20000)
    zs = rng.uniform(-1, 1, 20000)
    for k, t in enumerate(types):
        r, hl = size[k, 0], size[k, 1]
        if t == catalog.BOX:
            pts = np.array(np.meshgrid(*[[-1, 1]] * 3)).reshape(3, -1).T * size[k]
        elif t == catalog.CYLINDER:
            pts = np.stack([r * np.cos(ang), r * np.sin(ang), np.sign(zs) * hl], -1)
        elif t == catalog.SPHERE:
            v = rng.normal(size=(20000, 3))
            pts = r * v / np.linalg.norm(v, axis=1, keepdims=True)
        else:
            v = rng.normal(size=(20000, 3))
            pts = r * v / np.linalg.norm(v, axis=1, keepdims=True) + np.outer(np.sign(zs), [0, 0, hl])
        want = (pts @ rot[k].T @ u).max()
        assert got[k] == pytest.approx(want, abs=2e-4)


def test_tcp_forward_matches_mujoco_hand():
    scene = default_scene()
    m = mujoco.MjModel.from_xml_string(scene_to_mjcf(scene, arm=True))
    d = mujoco.MjData(m)
    adr = [m.jnt_qposadr[m.joint(n).id] for n in arm_model.JOINT_NAMES]
    rng = np.random.default_rng(1)
    lo, hi = np.asarray(arm_model.Q_LOWER), np.asarray(arm_model.Q_UPPER)
    qs = lo + rng.random((20, 7)) * (hi - lo)
    got = np.asarray(tcp_forward(jnp.asarray(qs)))
    hand = m.body("hand").id
    for q, t in zip(qs, got):
        d.qpos[adr] = q
        mujoco.mj_kinematics(m, d)
        rot = d.xmat[hand].reshape(3, 3)
        np.testing.assert_allclose(t[:3, :3], rot, atol=1e-5)
        np.testing.assert_allclose(t[:3, 3], d.xpos[hand] + gripper().tcp * rot[:, 2],
                                   atol=1e-5)
        np.testing.assert_allclose(t[:3, 3], d.site_xpos[m.site("tcp").id], atol=1e-5)


def test_grasp_poses_are_frames_and_respect_the_hand():
    scene = default_scene()
    cfg = GraspConfig()
    poses, fits, opening = (np.asarray(a) for a in grasp_poses(scene, cfg))
    pre, grasp, pull = poses[:, :, 0], poses[:, :, 1], poses[:, :, 2]
    rot = grasp[..., :3, :3]
    np.testing.assert_allclose(np.einsum("kaji,kajl->kail", rot, rot),
                               np.broadcast_to(np.eye(3), rot.shape), atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-5)
    # the pre-grasp stands cfg.retreat back along the approach (tool z)
    np.testing.assert_allclose(grasp[..., :3, 3] - pre[..., :3, 3], cfg.retreat * rot[..., :, 2],
                               atol=1e-5)
    # the top grasp comes straight down; an object wider than the hand never fits
    np.testing.assert_allclose(rot[:, 4:6, :, 2], np.broadcast_to([0, 0, -1.0], (24, 2, 3)),
                               atol=1e-6)
    # the pull-out slides back toward the opening (-x) and up by cfg.lift, orientation kept
    d = pull[..., :3, 3] - grasp[..., :3, 3]
    np.testing.assert_allclose(d[..., 2], cfg.lift, atol=1e-6)
    assert np.all(d[:, :4, 0] < 0) and np.all(d[:, 6:, 0] < 0)
    np.testing.assert_allclose(pull[..., :3, :3], rot, atol=1e-6)
    # fingers open 1 cm each side of the width, never past the stroke
    hand = gripper()  # the default, which grasp_poses used
    assert np.all(opening <= hand.stroke + 1e-6) and np.all(opening[fits] > 0)
    small = gripper("franka_hand", stroke=0.001)
    assert not np.asarray(grasp_poses(scene, cfg, small)[1]).any()


def test_graspable_grasps_are_reached_and_free_per_mujoco(world):
    scene, grasps = world
    can, q, opening = (np.asarray(a) for a in grasp_choice(grasps, scene, scene.active))
    assert can.any()  # the default scene has a graspable object
    grasp_pose = np.asarray(grasp_poses(scene)[0])[:, :, 1]
    for k in np.flatnonzero(can):
        others = scene.with_active(np.asarray(scene.active) & (np.arange(24) != k))
        for j in range(3):
            assert _arm_contacts(others, q[k, j], opening=float(opening[k])) == []
        t = np.asarray(tcp_forward(jnp.asarray(q[k, 1])))
        dist = np.linalg.norm(t[:3, 3] - grasp_pose[k, :, :3, 3], axis=-1)
        assert dist.min() < POS_TOL
    # nothing is graspable where no object is
    inactive = ~np.asarray(scene.active)
    assert not np.asarray(graspable(grasps, scene, jnp.zeros(24, bool))[0]).any()
    assert not (can & inactive).any()


def test_removal_heap_skips_ungraspable_objects():
    info = FrameObjects(blocking=jnp.array([5.0, 9.0, 0.0, 3.0]),
                        points=jnp.array([10, 10, 10, 10]),
                        overlap=jnp.array([True, True, False, True]),
                        nearest=jnp.array([0.5, 0.3, 0.2, 0.9]))
    active = jnp.ones(4, bool)
    grasp_ok = jnp.array([True, False, True, True])
    for policy in (0, 1, 2):
        want = np.asarray(candidates(info, active, policy, 1.0, 3))
        for seed in range(5):
            slot, found = select_object(jax.random.PRNGKey(seed), info, active, policy, 1.0, 3,
                                        graspable=grasp_ok)
            assert bool(found) and int(slot) != 1 and want[int(slot)]
    slot, _ = select_object(jax.random.PRNGKey(0), info, active, 0, 1.0, 3)
    assert int(slot) == 1  # without the mask VB takes the top of the heap
    none = jnp.array([False, False, False, False])
    slot, found = select_object(jax.random.PRNGKey(0), info, active, 0, 1.0, 3, graspable=none)
    assert not bool(found) and int(slot) == -1


@pytest.mark.slow  # view_ik's compile and ten planned motions: ~1 min on 2 busy cores
def test_robot_seconds_from_planned_motions(world):
    scene, grasps = world
    can, q = (np.asarray(a) for a in graspable(grasps, scene, scene.active))
    k = int(np.flatnonzero(can)[0])
    from lgas_jax._src.arm.ik import view_ik
    from lgas_jax._src.sensing.views import initial_viewpoint

    v0 = initial_viewpoint(scene)
    qv, ok = (np.asarray(a) for a in view_ik(jax.random.PRNGKey(1), v0[None], scene))
    assert ok[0]
    m = RobotTimeModel(capture_s=1.0, grasp_s=2.0, release_s=0.5)
    t = robot_seconds(scene, qv[0], [qv[0]], [[(k, q[k, 0], q[k, 1], None, q[k, 2])]], m)
    plans = t["plans"]
    assert len(plans) == 1 + 6 + 4 and t["failed"] == 0
    assert any("pull out" in p["label"] for p in plans)
    assert t["capture"] == pytest.approx(2 * 1.0) and t["gripper"] == pytest.approx(2 * 2.5)
    moves = sum(p["seconds"] for p in plans)
    assert t["move"] + t["pick_place"] + t["restore"] == pytest.approx(moves)
    assert t["total"] == pytest.approx(moves + 2.0 + 5.0)
    assert t["pick_place"] > 0 and t["restore"] > 0
    # relocated on the board (here: set down where it stood): carry, set down, leave, and
    # on restore fetch, pick up, lift, carry back -- no staging move
    from lgas_jax._src.arm.motion import ArmScene

    arm = ArmScene(scene)
    place = (np.asarray(scene.obj_pos[k]) + [0.0, 0.0, 0.0], q[k, 0], q[k, 1])
    t3 = robot_seconds(scene, qv[0], [qv[0]], [[(k, q[k, 0], q[k, 1], place)]], m, arm=arm)
    labels = [p["label"] for p in t3["plans"]]
    assert len(labels) == 1 + 7 + 6 and t3["failed"] == 0, labels
    assert any("set down" in x for x in labels) and any("pick up" in x for x in labels)
    assert t3["gripper"] == pytest.approx(2 * 2.5)
    adr = arm.object_qadr[k]  # the object is back where it stood
    np.testing.assert_allclose(arm.data.qpos[adr:adr + 3], np.asarray(scene.obj_pos[k]), atol=1e-6)
    with pytest.raises(ValueError, match="not in this scene's model"):
        arm.move_object(10 ** 6, (0.0, 0.0, 0.0))
    # a viewpoint without IK is a reported failure, not a silent zero
    t2 = robot_seconds(scene, qv[0], [None], [[]], ROBOT)
    assert t2["failed"] == 1 and t2["plans"][0]["status"] == "no configuration"
    with pytest.raises(ValueError, match="one list of removals per view"):
        robot_seconds(scene, qv[0], [qv[0]], [])
    with pytest.raises(ValueError, match="capture_s"):
        RobotTimeModel(capture_s=-1.0)
    assert math.isfinite(t["total"])


@pytest.mark.slow  # compiles the episode program with the grasp test (minutes on 2 cores)
def test_episode_removes_only_graspable_objects():
    """With SensingConfig.grasp the episode's removals are objects the arm could grasp then,
    with the recorded joint angles; skipped ones are marked; robot time plans every motion."""
    import lgas_jax as lg
    from lgas_jax._src.evaluation.runner import run_episode
    from lgas_jax._src.planning.config import SensingConfig

    grid = lg.GridConfig(voxel=0.04)
    cfg = SensingConfig(c_max=0.99, max_views=2, max_removals_per_view=2, min_block_score=0.25,
                        grid=grid, cam=lg.CameraConfig(width=40, height=24))
    ig = lg.load_method("IG", dict(mpc=lg.MPCConfig(num_uniform=32, iterations=1, num_samples=16,
                                                    num_elites=8),
                                   score_cam=lg.CameraConfig(width=16, height=9)))
    scene = default_scene()
    key = jax.random.PRNGKey(4)
    res = run_episode(key, scene, "show me behind the blue cereal box", ig, cfg=cfg, images=False)
    rec = res.record
    grasps = jax.jit(grasp_candidates)(jax.random.fold_in(key, 0x67726173), scene)
    removed = 0
    for s in range(int(rec.n_steps)):
        slot = int(rec.step_removed[s])
        if slot < 0:
            continue
        removed += 1
        before = res.scene_at(s - 1)  # relocated objects where they were put
        can, q = (np.asarray(a) for a in graspable(grasps, before, before.active))
        assert can[slot]
        np.testing.assert_allclose(rec.step_grasp[s], q[slot], atol=1e-5)
    assert removed == res.objects_moved
    assert res.grasp_skipped == int(np.asarray(rec.grasp_skipped).sum())
    rb = res.robot_breakdown
    assert len(rb["plans"]) == res.unique_viewpoints + 9 * res.objects_moved
    assert res.robot_seconds == pytest.approx(rb["total"]) and rb["total"] > 0
