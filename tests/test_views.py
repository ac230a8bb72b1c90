"""Viewpoints: the overview, feasibility rules, the feasible sampler."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lgas_jax._src.geometry.camera import camera_pose
from lgas_jax._src.sensing.views import (ViewConfig, feasible, initial_viewpoint, sample_feasible_views,
                                 search_bounds)
from lgas_jax._src.sensing.voxels import FREE, init_grid


def test_overview_is_feasible_and_looks_at_the_centre(scenes):
    for i in range(20):
        s = scenes[i]
        v0 = initial_viewpoint(s)
        assert bool(feasible(v0[None], s, init_grid(s))[0])
        np.testing.assert_allclose(np.asarray(v0[3:]), np.asarray((s.shelf_lo + s.shelf_hi) / 2))
        assert float(v0[0]) < float(s.shelf_lo[0])


def test_sampled_views_obey_the_rules(scenes):
    cfg = ViewConfig(reach_model="sphere")  # the reach-sphere proxy, kept for comparison
    s = scenes[2]
    state = init_grid(s)
    vs, ok = sample_feasible_views(jax.random.PRNGKey(0), s, state, 256, cfg)
    assert bool(ok.all())
    vs = np.asarray(vs)
    lo, hi = np.asarray(s.shelf_lo), np.asarray(s.shelf_hi)
    assert np.all(np.linalg.norm(vs[:, :3] - np.asarray(cfg.reach_origin), axis=1) <= cfg.reach)
    assert np.all((vs[:, 3:] > lo) & (vs[:, 3:] < hi))
    # nothing observed yet: every camera stands in front of the opening
    assert np.all(vs[:, 0] <= lo[0])
    lower, upper = search_bounds(s, cfg)
    assert np.all((vs >= np.asarray(lower) - 1e-6) & (vs <= np.asarray(upper) + 1e-6))
    # same key, same views
    again, _ = sample_feasible_views(jax.random.PRNGKey(0), s, state, 256, cfg)
    np.testing.assert_array_equal(vs, np.asarray(again))


def test_camera_inside_only_in_observed_free_space(scenes):
    s = scenes[4]
    state = init_grid(s)
    lo, hi = np.asarray(s.shelf_lo), np.asarray(s.shelf_hi)
    inside = np.concatenate([lo + np.array([0.05, 0, 0]) + [0, (hi - lo)[1] / 2, (hi - lo)[2] / 2],
                             (lo + hi) / 2 + [0.2, 0, 0]])
    assert not bool(feasible(jnp.asarray(inside)[None], s, state)[0])
    labels = state.labels.at[:].set(jnp.where(state.labels >= 0, FREE, state.labels))
    assert bool(feasible(jnp.asarray(inside)[None], s, state.replace(labels=labels))[0])
    behind = inside.copy()
    behind[0] = hi[0] + 0.2
    assert not bool(feasible(jnp.asarray(behind)[None], s, state.replace(labels=labels))[0])


def test_pose_is_opencv_and_orthonormal(scenes):
    v = initial_viewpoint(scenes[0])
    pose = np.asarray(camera_pose(v))
    rot = pose[:3, :3]
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-6)
    assert np.linalg.det(rot) > 0.99
    fwd = np.asarray(v[3:] - v[:3])
    np.testing.assert_allclose(rot[:, 2], fwd / np.linalg.norm(fwd), atol=1e-6)
    assert rot[2, 1] < 0  # image down points down in the world
    np.testing.assert_allclose(pose[:3, 3], np.asarray(v[:3]))


def test_reach_limits_views():
    with pytest.raises(ValueError, match="reach"):
        ViewConfig(reach=-1.0)
