"""Arm motion planning (arm/motion.py): RRT-Connect paths checked by MuJoCo on a fresh copy of
the exported model, failures reported, bad input refused, durations against a simulation."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

import lgas_jax as lg
from lgas_jax._src.arm.motion import ArmScene, MotionConfig, path_duration, segment_durations
from lgas_jax._src.scene import arm_model
from lgas_jax._src.scene.mjcf import scene_to_mjcf
from lgas_jax._src.scene.scene import default_scene

LO, HI = np.asarray(arm_model.Q_LOWER), np.asarray(arm_model.Q_UPPER)


@pytest.fixture(scope="module")
def world():
    scene = default_scene()
    return scene, ArmScene(scene)


class MujocoReference:
    """MuJoCo's own verdict on the exported model as written (no contype or margin changes):
    a configuration collides when a contact with an arm geom has negative distance."""

    def __init__(self, scene):
        self.m = mujoco.MjModel.from_xml_string(scene_to_mjcf(scene, arm=True))
        self.d = mujoco.MjData(self.m)
        self.adr = [self.m.jnt_qposadr[self.m.joint(n).id] for n in arm_model.JOINT_NAMES]
        self.arm = np.array([self.m.geom(g).name.startswith("arm_") for g in range(self.m.ngeom)])

    def collides(self, q) -> bool:
        self.d.qpos[self.adr] = q
        mujoco.mj_kinematics(self.m, self.d)
        mujoco.mj_collision(self.m, self.d)
        n = self.d.ncon
        g, dist = self.d.contact.geom[:n], self.d.contact.dist[:n]
        return bool(np.any((self.arm[g[:, 0]] | self.arm[g[:, 1]]) & (dist < 0)))


def _free_near_shelf(arm, scene, n, rng):
    """n configurations 1 cm clear of everything, the hand within 25 cm of the shelf's front."""
    hand = arm.model.body("hand").id
    lo = np.asarray(scene.shelf_lo)
    out = []
    while len(out) < n:
        q = LO + rng.random(7) * (HI - LO)
        if arm.clearance(q, 0.01) >= 0.01 and arm.data.xpos[hand][0] > lo[0] - 0.25:
            out.append(q)
    return out


def test_rrt_connect_paths_are_collision_free_at_fine_interpolation(world):
    scene, arm = world
    ref = MujocoReference(scene)
    qs = _free_near_shelf(arm, scene, 6, np.random.default_rng(1))
    cfg = MotionConfig(try_direct=False, time_limit_s=2.0)
    step = 0.001  # rad (L2): no arm point moves more than ~2 mm between checks
    direct_collides = 0
    for i in range(0, 6, 2):
        a, b = qs[i], qs[i + 1]
        plan = arm.plan(a, b, cfg, seed=i)
        assert plan.ok and plan.status == "rrt_connect", plan.status
        assert np.allclose(plan.path[0], a) and np.allclose(plan.path[-1], b)
        assert np.all(plan.path >= LO - 1e-9) and np.all(plan.path <= HI + 1e-9)
        for u, v in zip(plan.path[:-1], plan.path[1:]):
            n = max(1, math.ceil(np.linalg.norm(v - u) / step))
            assert not any(ref.collides(u + t * (v - u)) for t in np.linspace(0, 1, n + 1))
        n = math.ceil(np.linalg.norm(b - a) / 0.005)
        direct_collides += any(ref.collides(a + t * (b - a)) for t in np.linspace(0, 1, n + 1))
        assert plan.duration >= path_duration(np.stack([a, b]), *_limits(cfg)) - 1e-9
    assert direct_collides >= 1  # at least one query needed a detour


def _limits(cfg):
    return (np.asarray(arm_model.QD_MAX) * cfg.velocity_scale,
            np.asarray(arm_model.QDD_MAX) * cfg.accel_scale)


def test_same_seed_same_path(world):
    scene, arm = world
    a, b = _free_near_shelf(arm, scene, 2, np.random.default_rng(5))
    cfg = MotionConfig(try_direct=False)
    p1, p2 = arm.plan(a, b, cfg, seed=7), arm.plan(a, b, cfg, seed=7)
    assert p1.ok and np.array_equal(p1.path, p2.path)


def test_direct_segment_when_free(world):
    scene, arm = world
    a = np.asarray(arm_model.Q_READY) * 0.5 + np.asarray([1.5, 0, 0, -0.9, 0, 0.6, 0])
    a = np.clip(a, LO, HI)
    b = a.copy()
    b[0] += 0.3
    if arm.in_collision(a) or arm.in_collision(b):
        pytest.skip("this scene's shelf reaches the sideways posture")
    plan = lg.plan_motion(a, b, scene)
    assert plan.ok and plan.status == "direct" and plan.path.shape == (2, 7)


def test_failed_plan_is_reported(world):
    scene, arm = world
    ref = MujocoReference(scene)
    rng = np.random.default_rng(2)
    good = _free_near_shelf(arm, scene, 1, rng)[0]
    bad = next(q for q in (LO + rng.random((500, 7)) * (HI - LO)) if ref.collides(q))
    plan = arm.plan(good, bad)
    assert not plan.ok and plan.status == "invalid goal"
    assert math.isnan(plan.duration) and plan.path.shape == (1, 7)
    plan = arm.plan(bad, good)
    assert not plan.ok and plan.status == "invalid start"


def test_bad_input_names_the_fix(world):
    scene, arm = world
    q = np.asarray(arm_model.Q_READY)
    with pytest.raises(ValueError, match="shape"):
        arm.plan(q[:6], q)
    with pytest.raises(ValueError, match="NaN"):
        arm.plan(q, np.where(np.arange(7) == 2, np.nan, q))
    with pytest.raises(ValueError, match="joint4.*limits"):
        arm.plan(q, np.where(np.arange(7) == 3, 0.5, q))
    with pytest.raises(ValueError, match="velocity_scale"):
        MotionConfig(velocity_scale=1.5)


def test_durations_match_the_distance_a_profile_covers():
    """Rest-to-rest trapezoid per segment, the slowest joint sets the time: against the
    inverse problem, the least T whose fastest rest-to-rest motion (accelerate, cruise at
    vmax if reached, brake) covers the joint's distance, found by bisection."""
    vmax, amax = np.array([1.0, 2.0]), np.array([4.0, 1.0])

    def reach(t, v, a):  # farthest rest-to-rest distance in time t
        return v * (t - v / a) if t >= 2 * v / a else a * t * t / 4

    def least_time(dist, v, a):
        lo, hi = 0.0, 100.0
        for _ in range(80):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if reach(mid, v, a) < dist else (lo, mid)
        return hi

    path = np.array([[0.0, 0.0], [2.0, 0.1], [2.05, -0.3], [2.05, -0.3]])
    got = segment_durations(path, vmax, amax)
    for s in range(3):
        d = np.abs(path[s + 1] - path[s])
        want = max(least_time(d[j], vmax[j], amax[j]) for j in range(2))
        assert got[s] == pytest.approx(want, abs=1e-9)
    assert path_duration(path, vmax, amax) == pytest.approx(got.sum())
