"""Training samples: determinism, scene ids, and labels recomputed independently."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lgas_jax._src.datagen import SampleConfig, make_samples
from lgas_jax._src.language.roi import roi_mask
from lgas_jax._src.scene import sample_scenes
from lgas_jax._src.voxels import VoxelState, coverage, interior_mask, observe

CFG = SampleConfig(situations=2, views_per_situation=3, max_history=2)


@pytest.fixture(scope="module")
def samples():
    return make_samples(jax.random.PRNGKey(3), 18, CFG, scene_offset=7, batch_scenes=3)


def test_shapes_ids_and_ranges(samples):
    assert samples.grid.shape == (18, 50, 70, 20) and samples.grid.dtype == np.int8
    assert samples.roi.shape == samples.grid.shape and samples.roi.dtype == bool
    np.testing.assert_array_equal(samples.scene_id, np.repeat(np.arange(7, 10), 6))
    assert np.all((samples.coverage >= 0) & (samples.coverage <= 1))
    assert np.all((samples.scene_coverage >= 0) & (samples.scene_coverage <= 1))
    # each situation's 3 views share S^t and the ROI; situations differ
    np.testing.assert_array_equal(samples.grid[0], samples.grid[2])
    assert not np.array_equal(samples.roi[0], samples.roi[3]) or \
        not np.array_equal(samples.grid[0], samples.grid[3])
    assert np.all(samples.roi.reshape(18, -1).sum(1) > 0)


def test_same_key_same_samples(samples):
    again = make_samples(jax.random.PRNGKey(3), 18, CFG, scene_offset=7, batch_scenes=2)
    for a, b in zip(jax.tree_util.tree_leaves(samples), jax.tree_util.tree_leaves(again)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_labels_match_an_independent_observation(samples):
    """Re-observing each view from S^t with the public observe gives the stored labels; the
    ROI-coverage label is never below the coverage S^t already has."""
    scenes = sample_scenes(jax.random.split(jax.random.PRNGKey(3))[0], CFG.scene, 3)
    for i in (0, 4, 11, 17):
        scene = scenes[i // 6]
        state = VoxelState(labels=jnp.asarray(samples.grid[i]),
                           origin=jnp.asarray(samples.origin[i]), voxel=0.02)
        _, after = observe(scene, state, samples.view[i], CFG.cam)
        roi = jnp.asarray(samples.roi[i])
        assert abs(float(coverage(after, roi)) - samples.coverage[i]) < 1e-6
        assert abs(float(coverage(after, interior_mask(scene))) - samples.scene_coverage[i]) < 1e-6
        assert samples.coverage[i] >= float(coverage(state, roi)) - 1e-6
        # the ROI is an axis-aligned box of the interior
        idx = np.argwhere(samples.roi[i])
        lo, hi = idx.min(0), idx.max(0)
        box = np.zeros_like(samples.roi[i])
        box[lo[0]:hi[0] + 1, lo[1]:hi[1] + 1, lo[2]:hi[2] + 1] = True
        np.testing.assert_array_equal(samples.roi[i], box & np.asarray(interior_mask(scene)))


def test_bad_arguments():
    with pytest.raises(ValueError, match="n must"):
        make_samples(jax.random.PRNGKey(0), 0)
    with pytest.raises(ValueError, match="situations"):
        SampleConfig(situations=0)
