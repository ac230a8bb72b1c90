"""The gripper as a value (scene/gripper.py, arm/gripper.py): presets, validation, can_hold."""

from __future__ import annotations

import math

import pytest

from lgas_jax._src.arm.gripper import (GRIPPER_NAMES, REFUSAL_REASONS, ArmConfig, Gripper,
                                       can_hold, gripper, sag)
from lgas_jax._src.scene.catalog import BOX, CAPSULE, CYLINDER, SPHERE


def test_presets_have_their_published_strokes_and_are_static_values():
    assert GRIPPER_NAMES == ("franka_hand", "long_stroke", "suction")
    hand, long_stroke, cup = (gripper(n) for n in GRIPPER_NAMES)
    assert (hand.stroke, long_stroke.stroke, cup.stroke) == (0.08, 0.14, 0.0)
    assert math.isclose(hand.tcp, 0.1034)
    assert cup.kind == "suction" and set(cup.approaches) <= {"front", "top"}
    assert len({hash(g) for g in (hand, long_stroke, cup)}) == 3  # jit static arguments
    assert gripper("franka_hand") == Gripper()
    assert REFUSAL_REASONS == ("reach", "collision", "width", "no_face", "no_place")


@pytest.mark.parametrize("changes, message", [
    (dict(stroke=0.0), "Gripper.stroke must be"),
    (dict(stroke=-0.01), "Gripper.stroke must be"),
    (dict(closed_width=0.1), "fingers could not close"),
    (dict(tcp=0.0), "Gripper.tcp must be"),
    (dict(finger_radius=0.0), "Gripper.finger_radius must be"),
    (dict(finger_z=(0.1, 0.05)), "Gripper.finger_z must be"),
    (dict(palm=(((0, 0, 0), (0, 0, 0.1), -0.01),)), "radius must be"),
    (dict(approaches=("front", "behind")), "Gripper.approaches must be"),
    (dict(kind="magnet"), "Gripper.kind must be one of"),
])
def test_replace_validates(changes, message):
    with pytest.raises(ValueError, match=message):
        gripper("franka_hand").replace(**changes)


def test_suction_validation():
    with pytest.raises(ValueError, match="Gripper.cup_diameter must be"):
        gripper("suction", cup_diameter=0.0)
    with pytest.raises(ValueError, match="stroke must be 0 for a suction"):
        gripper("suction", stroke=0.05)
    with pytest.raises(ValueError, match="approaches must be"):
        gripper("suction", approaches=("side",))
    with pytest.raises(ValueError, match="unknown gripper"):
        gripper("robotiq")


def test_can_hold_width_and_faces():
    hand, long_stroke, cup = (gripper(n) for n in GRIPPER_NAMES)
    jar = (CYLINDER, (0.065, 0.09, 0.0))           # 13 cm across
    assert can_hold(hand, *jar) == (False, "width")
    assert can_hold(long_stroke, *jar) == (True, "")
    assert can_hold(cup, *jar) == (True, "")      # a flat lid, and a side of radius 6.5 cm
    # a lying box is held across its footprint, not across its standing height
    assert can_hold(hand, BOX, (0.03, 0.12, 0.035), True) == (True, "")
    assert can_hold(hand, BOX, (0.05, 0.12, 0.05), True) == (False, "width")
    # suction: a thin rod has neither a flat face as wide as the cup nor a gentle curve
    thin = (CAPSULE, (0.012, 0.05, 0.0))
    assert can_hold(cup, *thin, True) == (False, "no_face")
    assert can_hold(cup, SPHERE, (0.07, 0.0, 0.0)) == (True, "")   # sag 1.6 mm under 30 mm
    assert can_hold(gripper("suction", approaches=("front",)), SPHERE, (0.012, 0, 0)) == (
        False, "no_face")
    assert sag(0.07, 0.03) == pytest.approx(0.07 - math.sqrt(0.07 ** 2 - 0.015 ** 2))


def test_arm_config_holds_the_gripper():
    cfg = ArmConfig(gripper=gripper("long_stroke"))
    assert cfg.gripper.stroke == 0.14
    with pytest.raises(ValueError, match="ArmConfig.gripper must be"):
        ArmConfig(gripper="franka_hand")
    with pytest.raises(ValueError, match="ArmConfig.relocation must be"):
        ArmConfig(relocation="floor")


@pytest.mark.parametrize("name", GRIPPER_NAMES)
def test_preset_exports_to_mjcf_and_its_grasps_are_free_in_mujoco(name):
    """Each preset on the arm in MuJoCo: the TCP site where the JAX kinematics put it, the
    tool's capsules present; every grasp the search calls feasible on the default scene has
    its pre-grasp, grasp and pull-out free of contacts with the shelf, the side table and the
    neighbours in MuJoCo (the grasped object aside), fingers at the grasp's opening."""
    import jax
    import jax.numpy as jnp
    import mujoco
    import numpy as np

    import lgas_jax as lg
    from lgas_jax._src.arm.grasp import grasp_candidates, grasp_choice, tcp_forward
    from lgas_jax._src.scene import arm_model as am

    g = gripper(name)
    scene = lg.default_scene()
    m = mujoco.MjModel.from_xml_string(lg.scene_to_mjcf(scene, arm=True, gripper=g))
    d = mujoco.MjData(m)
    adr = [m.jnt_qposadr[m.joint(n).id] for n in am.JOINT_NAMES]
    assert m.ngeom >= len(am.capsules(g)) and m.geom("side_table").id >= 0
    d.qpos[adr] = am.Q_READY
    mujoco.mj_kinematics(m, d)
    t = np.asarray(tcp_forward(jnp.asarray(am.Q_READY, jnp.float32), g))
    np.testing.assert_allclose(d.site_xpos[m.site("tcp").id], t[:3, 3], atol=1e-5)

    grasps = jax.jit(grasp_candidates, static_argnums=(2, 3))(jax.random.PRNGKey(0), scene,
                                                              None, g)
    can, q, opening = (np.asarray(a) for a in grasp_choice(grasps, scene, scene.active))
    assert can.any(), name  # each tool takes something off the default shelf
    # every restart's solution is a candidate: never fewer objects than the most accurate
    # solution alone gives
    first = grasps.replace(q=grasps.q[:, :, :1], reach=grasps.reach[:, :, :1],
                           fixed=grasps.fixed[:, :, :1], clear=grasps.clear[:, :, :1])
    assert can.sum() >= np.asarray(grasp_choice(first, scene, scene.active)[0]).sum()
    for k in np.flatnonzero(can):
        others = scene.with_active(np.asarray(scene.active) & (np.arange(scene.num_slots) != k))
        mk = mujoco.MjModel.from_xml_string(lg.scene_to_mjcf(
            others, arm=True, gripper=g, opening=float(opening[k]) if g.parallel else None))
        dk = mujoco.MjData(mk)
        for j in range(3):
            dk.qpos[[mk.jnt_qposadr[mk.joint(n).id] for n in am.JOINT_NAMES]] = q[k, j]
            mujoco.mj_forward(mk, dk)
            bad = [(mk.geom(c.geom1).name, mk.geom(c.geom2).name, c.dist)
                   for c in dk.contact[:dk.ncon] if c.dist < 0
                   and "arm_" in mk.geom(c.geom1).name + mk.geom(c.geom2).name]
            assert not bad, (name, k, j, bad)


@pytest.mark.slow  # compiles the episode with the arm (minutes on 2 shared cores)
@pytest.mark.parametrize("name", ["long_stroke"])
def test_seeded_episodes_count_refusals_and_place_every_removal(name):
    """Episodes on seeded scenes with the arm: every object the policy wanted and the arm
    could not grasp has a reason; every removal has a real place (board or side table) where
    the object stands valid in MuJoCo (no contact over 2 mm, at rest after 200 steps)."""
    import jax
    import numpy as np

    import lgas_jax as lg
    from lgas_jax._src.arm.robot_time import RobotTimeModel
    from lgas_jax._src.planning.config import SensingConfig
    from lgas_jax._src.scene.physics import settle_mujoco

    grid = lg.GridConfig(voxel=0.04)
    cfg = SensingConfig(c_max=0.95, max_views=2, max_removals_per_view=3, min_block_score=0.25,
                        grid=grid, cam=lg.CameraConfig(width=40, height=24),
                        arm=ArmConfig(gripper=gripper(name)))
    rand = lg.load_method("Random", dict(mpc=lg.MPCConfig(num_uniform=32, iterations=1,
                                                           num_samples=16, num_elites=8)))
    scenes = lg.sample_scenes(jax.random.PRNGKey(11), lg.SceneConfig(), n=3)
    moved = placed = 0
    for i in range(3):
        sc = scenes[i]
        text, slot, direction = lg.make_prompt(jax.random.PRNGKey(i), sc, grid=grid)
        res = lg.run_episode(jax.random.PRNGKey(i), sc, lg.roi_for(sc, slot, direction, grid),
                             rand, cfg=cfg, images=False,
                             robot=RobotTimeModel(plan_motions=False))
        assert set(res.refusals) == set(REFUSAL_REASONS)
        grasp_reasons = sum(res.refusals[r] for r in REFUSAL_REASONS if r != "no_place")
        assert grasp_reasons >= res.grasp_skipped  # each skipped object has a reason
        taken = set(int(k) for k in res.removed if k >= 0)
        skipped = np.flatnonzero(np.asarray(res.record.grasp_skipped))
        assert res.grasp_skipped_standing == sum(int(k) not in taken for k in skipped)
        for p in res.placements:
            moved += 1
            if p["to"] is None:
                continue
            placed += 1
            at = res.scene_at(p["step"])
            m = mujoco_model(at)
            assert not deep_contacts(m), (i, p)
            after, _ = settle_mujoco(at, steps=200)
            assert np.linalg.norm(np.asarray(after.obj_pos - at.obj_pos)[p["slot"]]) < 5e-3
    assert placed == moved  # a removal happens only where a place was found


def mujoco_model(scene):
    import mujoco

    import lgas_jax as lg

    m = mujoco.MjModel.from_xml_string(lg.scene_to_mjcf(scene))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return m, d


def deep_contacts(md, depth=2e-3):
    m, d = md
    return [(m.geom(c.geom1).name, m.geom(c.geom2).name, c.dist)
            for c in d.contact[:d.ncon] if c.dist < -depth]


def test_standing_refusals_leave_out_objects_taken_later():
    """A refusal stands only when the object is never removed in the episode: an object
    refused at one decision (a neighbour in the way) and taken at a later one is counted in
    the raw refusals, not in the standing ones."""
    import types

    import numpy as np

    from lgas_jax._src.evaluation.result import never_removed, refusal_counts

    k, reasons = 4, len(REFUSAL_REASONS)
    refused = np.zeros((k, reasons), bool)
    refused[0, REFUSAL_REASONS.index("collision")] = True   # refused, taken at step 1
    refused[1, REFUSAL_REASONS.index("reach")] = True       # refused, never taken
    refused[2, REFUSAL_REASONS.index("no_place")] = True    # no place, taken after padding: no
    rec = types.SimpleNamespace(refused=refused, grasp_skipped=refused[:, :2].any(1),
                                step_removed=np.array([-1, 0, 3, -1, 2]), n_steps=4)
    assert never_removed(rec).tolist() == [False, True, True, False]
    raw, standing = refusal_counts(rec), refusal_counts(rec, standing=True)
    assert raw["collision"] == 1 and standing["collision"] == 0
    assert raw["reach"] == standing["reach"] == 1
    assert raw["no_place"] == standing["no_place"] == 1  # step 4 lies past n_steps
