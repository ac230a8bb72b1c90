"""The arm: model export, kinematics and collision against MuJoCo, view IK, feasibility, v0."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import lgas_jax as lg
from lgas_jax._src.arm import collision as col
from lgas_jax._src.arm.ik import view_ik_unchecked
from lgas_jax._src.scene import arm_model as am
from lgas_jax._src.scene.scene import make_scene

LO, HI = np.asarray(am.Q_LOWER), np.asarray(am.Q_UPPER)
ARM_GEOMS = tuple(f"arm_c{k}" for k in range(len(am.capsules())))


def _random_q(n, seed=0):
    return (LO + np.random.default_rng(seed).random((n, 7)) * (HI - LO)).astype(np.float32)


def _model(scene):
    m = mujoco.MjModel.from_xml_string(lg.scene_to_mjcf(scene, arm=True))
    return m, mujoco.MjData(m), m.joint("joint1").qposadr[0]


def _far_scene():
    """A shelf far behind the robot: only the arm itself can be in the way."""
    return make_scene((5.0, -0.5, 0.3), (5.5, 0.5, 0.6),
                      [dict(type=lg.CATALOG[0].geom, size=(0.03, 0.03, 0.05), pos=(5.2, 0, 0.35))])


def test_exported_arm_has_the_named_joints_camera_and_limits():
    m, _, _ = _model(lg.default_scene())
    for i, name in enumerate(am.JOINT_NAMES):
        j = m.joint(name)
        np.testing.assert_allclose(m.jnt_range[j.id], (am.Q_LOWER[i], am.Q_UPPER[i]), atol=1e-9)
    assert m.camera("wrist_cam").id >= 0
    assert all(m.geom(g).type == mujoco.mjtGeom.mjGEOM_CAPSULE for g in ARM_GEOMS)


def test_forward_matches_mujoco():
    m, d, adr = _model(lg.default_scene())
    cam = m.camera("wrist_cam").id
    q = _random_q(200)
    poses = np.asarray(lg.arm_forward(q))
    for qi, t in zip(q, poses):
        d.qpos[adr:adr + 7] = qi
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        rot = d.cam_xmat[cam].reshape(3, 3).copy()
        rot[:, 1:] *= -1  # MuJoCo's camera looks along -z with y up; OpenCV: +z, y down
        assert np.abs(d.cam_xpos[cam] - t[:3, 3]).max() <= 1e-5
        assert np.abs(rot - t[:3, :3]).max() <= 1e-5
    # the camera frame is a rotation, and the OpenCV image "down" is world down at the seeds
    np.testing.assert_allclose(poses[:, :3, :3] @ poses[:, :3, :3].transpose(0, 2, 1),
                               np.broadcast_to(np.eye(3), (200, 3, 3)), atol=1e-5)


@pytest.mark.slow
def test_view_ik_round_trip():
    """Targets made by arm_forward of random self-collision-free q are solved again."""
    q = _random_q(400, seed=1)
    a, b = col.capsule_segments([jnp.asarray(q[:, i]) for i in range(7)])
    q = q[~np.asarray(col.self_collision(a, b))][:120]
    t = np.asarray(lg.arm_forward(q))
    views = np.concatenate([t[:, :3, 3], t[:, :3, 3] + 0.4 * t[:, :3, 2]], 1)
    sol, ok = lg.view_ik(jax.random.PRNGKey(0), views, _far_scene())
    got = np.asarray(lg.arm_forward(sol))
    err = np.linalg.norm(got[:, :3, 3] - views[:, :3], axis=1)
    ang = np.degrees(np.arccos(np.clip((got[:, :3, 2] * t[:, :3, 2]).sum(1), -1, 1)))
    solved = (err <= 0.005) & (ang <= 1.0)
    assert solved.mean() >= 0.95, solved.mean()
    assert np.all(solved[np.asarray(ok)])  # ok never claims an unsolved view
    assert np.all((np.asarray(sol) >= LO - 1e-6) & (np.asarray(sol) <= HI + 1e-6))


def test_wrist_reach_is_necessary():
    """Every view the arm can take (arm_forward of random q, a fresh sample of the joint
    limits) passes the search's cheap reach condition; views beyond it do not."""
    from lgas_jax._src.sensing.views import wrist_in_reach

    t = np.asarray(lg.arm_forward(_random_q(20000, seed=5)))
    views = np.concatenate([t[:, :3, 3], t[:, :3, 3] + 0.3 * t[:, :3, 2]], 1)
    assert np.asarray(wrist_in_reach(jnp.asarray(views))).all()
    far = views + np.asarray([1.2, 0.0, 0.0, 1.2, 0.0, 0.0], np.float32)  # beyond 0.875 + 0.333
    reach = np.asarray(wrist_in_reach(jnp.asarray(far)))
    w = far[:, :3] - am.WRIST_AXIS_OFFSET * t[:, :3, 2]
    np.testing.assert_array_equal(reach, np.linalg.norm(w - np.asarray(am.SHOULDER), axis=1)
                                  <= am.WRIST_REACH)
    assert not reach.all()


def _near_shelf_q(scene, n):
    """Random configurations with the hand near the shelf opening or inside it."""
    q = _random_q(20 * n, seed=2)
    hand = np.asarray(lg.link_poses(q))[:, 8, :3, 3]
    near = (hand[:, 0] > float(scene.shelf_lo[0]) - 0.25) & (hand[:, 2] > 0.2)
    return q[near][:n]


def _mujoco_contacts(m, d, adr, q):
    ids = {m.geom(g).id for g in ARM_GEOMS}
    out = []
    for qi in q:
        d.qpos[:] = m.qpos0
        d.qpos[adr:adr + 7] = qi
        mujoco.mj_forward(m, d)
        out.append(any((c.geom1 in ids or c.geom2 in ids) and c.dist < 0
                       for c in d.contact[:d.ncon]))
    return np.asarray(out)


def test_collision_agrees_with_mujoco():
    scene = lg.default_scene()
    m, d, adr = _model(scene)
    q = _near_shelf_q(scene, 1000)
    assert len(q) == 1000
    ours = np.asarray(lg.arm_in_collision(q, scene))
    ref = _mujoco_contacts(m, d, adr, q)
    assert 0.1 < ref.mean() < 0.9  # both outcomes are well represented
    assert (ours == ref).mean() >= 0.995, (ours == ref).mean()


@pytest.mark.slow
def test_belief_collision_is_conservative():
    """Free on the belief (after the overview) implies free in the true scene."""
    scene = lg.default_scene()
    state = lg.init_grid(scene, lg.GridConfig())
    _, state = lg.observe(scene, state, lg.initial_viewpoint(scene), lg.CameraConfig())
    q = _near_shelf_q(scene, 300)
    belief = np.asarray(lg.arm_in_collision(q, scene, state))
    true = np.asarray(lg.arm_in_collision(q, scene))
    assert not np.any(true & ~belief)
    assert (~belief).sum() >= 10  # the test says "free" somewhere


@pytest.mark.slow
def test_overview_is_reachable_on_sampled_scenes(scenes):
    """v0 has a collision-free IK solution on every sampled scene (the planner's fallback)."""
    v0 = jax.vmap(lg.initial_viewpoint)(scenes)
    solve = jax.jit(jax.vmap(lambda k, v, s: view_ik_unchecked(k, v[None], s)))
    _, ok = solve(jax.random.split(jax.random.PRNGKey(0), v0.shape[0]), v0, scenes)
    assert bool(np.all(ok)), np.flatnonzero(~np.asarray(ok)[:, 0])


@pytest.mark.slow
def test_feasible_views_have_collision_free_arm_poses_in_mujoco():
    scene = lg.default_scene()
    state = lg.init_grid(scene, lg.GridConfig())
    _, state = lg.observe(scene, state, lg.initial_viewpoint(scene), lg.CameraConfig())
    cfg = lg.ViewConfig()
    views, ok = lg.sample_reachable_views(jax.random.PRNGKey(3), scene, state, 24, cfg)
    views = np.asarray(views)[np.asarray(ok)]
    assert len(views) >= 8
    q, ok = lg.view_ik(jax.random.PRNGKey(4), views, scene, state, cfg.ik)
    m, d, adr = _model(scene)
    assert not np.any(_mujoco_contacts(m, d, adr, np.asarray(q)[np.asarray(ok)]))
    # the sphere proxy stays available and differs from the arm's test
    sphere = lg.ViewConfig(reach_model="sphere")
    far = np.asarray([[float(scene.shelf_lo[0]) - 0.1, 0.0, 1.25, *np.asarray(
        (scene.shelf_lo + scene.shelf_hi) / 2)]], np.float32)
    assert not bool(lg.feasible(far, scene, state, sphere)[0])


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="shape"):
        lg.arm_forward(np.zeros(6))
    with pytest.raises(ValueError, match="NaN"):
        lg.arm_forward(np.full(7, np.nan))
    q = np.asarray(am.Q_READY)
    q[3] = 0.5
    with pytest.raises(ValueError, match="joint4"):
        lg.arm_in_collision(q[None], lg.default_scene())
    with pytest.raises(ValueError, match=r"\(B, 6\)"):
        lg.view_ik(jax.random.PRNGKey(0), np.zeros((2, 5)), lg.default_scene())
    with pytest.raises(ValueError, match="NaN"):
        lg.view_ik(jax.random.PRNGKey(0), np.full((1, 6), np.nan), lg.default_scene())
    with pytest.raises(ValueError, match="reach_model"):
        lg.ViewConfig(reach_model="cone")
    with pytest.raises(ValueError, match="restarts"):
        lg.IKConfig(restarts=0)


@pytest.mark.slow  # 4 scenes x 64 targets, about a minute on 2 shared cores
def test_view_ik_solves_95_percent_of_reachable_targets_near_the_shelf():
    """The independent check (bench/ik_rate.py): targets are the camera poses of uniform
    configurations free of the scene and of the arm itself, camera within 15 cm of the shelf's
    box; view_ik must reach 95% of them within 5 mm and 1 degree, collision-free."""
    g = lg.gripper()
    scenes = lg.sample_scenes(jax.random.PRNGKey(7), lg.SceneConfig(), n=4)
    rng = np.random.default_rng(3)
    solved = total = 0
    for i in range(4):
        sc = scenes[i]
        lo = np.asarray(sc.shelf_lo) - sc.board
        hi = np.asarray(sc.shelf_hi) + sc.board
        views = []
        while sum(len(v) for v in views) < 64:
            q = _random_q(4096, int(rng.integers(1 << 30)))
            t = np.asarray(lg.arm_forward(q, g))
            c = t[:, :3, 3]
            near = np.linalg.norm(np.maximum(np.maximum(lo - c, c - hi), 0), axis=-1) <= 0.15
            free = near & ~np.asarray(lg.arm_in_collision(q, sc, gripper=g))
            views.append(np.concatenate([c, c + 0.4 * t[:, :3, 2]], 1)[free])
        v = np.concatenate(views)[:64].astype(np.float32)
        q, ok = lg.view_ik(jax.random.PRNGKey(i), jnp.asarray(v), sc, gripper=g)
        t = np.asarray(lg.arm_forward(np.asarray(q), g))
        want = (v[:, 3:] - v[:, :3]) / 0.4
        good = ((np.linalg.norm(t[:, :3, 3] - v[:, :3], axis=-1) <= 0.005)
                & (np.degrees(np.arccos(np.clip((t[:, :3, 2] * want).sum(-1), -1, 1))) <= 1.0)
                & ~np.asarray(lg.arm_in_collision(np.asarray(q), sc, gripper=g)))
        assert good[np.asarray(ok)].all()  # what it calls solved is solved
        solved += int(good.sum())
        total += len(v)
    assert solved / total >= 0.95, (solved, total)
