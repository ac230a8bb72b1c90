"""The MJX batch: kinematics gives the scene's poses; settling leaves objects at rest inside."""

import jax
import numpy as np
import pytest

from lgas_jax._src.scene import physics
from lgas_jax._src.scene.scene import quat_to_mat, sample_scenes


def test_mjx_kinematics_gives_the_world_poses(scenes):
    batch = scenes[:3]
    pos, rot = physics.world_poses(batch)
    act = np.asarray(batch.active)
    np.testing.assert_allclose(np.asarray(pos)[act], np.asarray(batch.obj_pos)[act], atol=1e-6)
    np.testing.assert_allclose(np.asarray(rot)[act], np.asarray(quat_to_mat(batch.obj_quat))[act],
                               atol=1e-5)
    mx, _, _ = physics.to_mjx(batch)
    # per-scene sizes and colours live in the batched model fields
    assert mx.geom_size.shape[0] == 3 and mx.geom_rgba.shape[0] == 3


def test_c_mujoco_settle_leaves_objects_at_rest_inside(scenes):
    for i in range(3):
        after, rep = physics.settle_mujoco(scenes[i], steps=250)
        assert float(rep.max_speed) < 1e-2, f"scene {i} still moving at {float(rep.max_speed)}"
        assert bool(rep.contained)
        assert float(rep.displacement) < 5e-3


@pytest.mark.slow
def test_mjx_settle_leaves_objects_at_rest_inside():
    scenes = sample_scenes(jax.random.PRNGKey(7), n=2)
    # settle_mjx's default length: at 150 steps an object of this seed still bounced at 0.12 m/s
    # on one x86 CPU and not on another (float order), at 200 and 300 both were at rest
    after, rep = physics.settle_mjx(scenes)
    assert np.all(np.asarray(rep.max_speed) < 1e-2), np.asarray(rep.max_speed)
    assert np.all(np.asarray(rep.contained))
    assert np.all(np.asarray(rep.displacement) < 5e-3)
