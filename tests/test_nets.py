"""ROI-ScoreNet / ScoreNet: shapes, range, trunk/head split, view frame, size budget."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import serialization

from lgas_jax._src.models import nets
from lgas_jax._src.models import predict
from lgas_jax._src.models.nets import NetConfig, ROIScoreNet, ScoreNet
from lgas_jax._src.sensing.voxels import VoxelState
from synthetic_data import TINY_NET, make_synthetic

CFG = NetConfig(**TINY_NET)


@pytest.fixture(scope="module")
def roi_net():
    net = ROIScoreNet(CFG)
    variables = nets.init_variables(net, jax.random.PRNGKey(0))
    # non-trivial BatchNorm statistics, so that inference mode is really exercised
    stats = variables["batch_stats"]
    variables["batch_stats"] = jax.tree_util.tree_map(
        lambda x: x + 0.3 * jnp.arange(x.size, dtype=x.dtype).reshape(x.shape) / x.size, stats)
    return net, variables


@pytest.fixture(scope="module")
def data():
    return make_synthetic(jax.random.PRNGKey(1), 6)


def test_shapes_and_range(roi_net, data):
    net, v = roi_net
    c = predict.predict_coverage(net, v, data.grid, data.roi, data.view, origin=data.origin)
    assert c.shape == (6,) and c.dtype == jnp.float32
    assert bool(jnp.all((c >= 0) & (c <= 1)))
    feats = net.apply(v, data.grid, data.roi, method=ROIScoreNet.trunk)
    assert feats.shape == (6, CFG.latent)
    # extreme views still give a valid probability
    far = jnp.asarray(data.view) * 1e3
    c = predict.predict_coverage(net, v, data.grid, data.roi, far, origin=data.origin)
    assert bool(jnp.all(jnp.isfinite(c) & (c >= 0) & (c <= 1)))


def test_trunk_once_head_many_equals_full_forward(roi_net, data):
    net, v = roi_net
    full = net.apply(v, data.grid, data.roi, data.view, data.origin)
    batched = predict.predict_coverage(net, v, data.grid, data.roi, data.view, origin=data.origin)
    np.testing.assert_allclose(full, batched, rtol=1e-5, atol=1e-6)
    # one belief, many views: the trunk once, the head over all views
    rng = np.random.default_rng(0)
    views = jnp.asarray(data.view[0] + rng.normal(0, 0.1, (50, 6)), jnp.float32)
    score = predict.viewpoint_scorer(net, v, data.grid[0], data.roi[0], origin=data.origin[0])
    many = jax.jit(score)(views)
    state = VoxelState(labels=jnp.asarray(data.grid[0]), origin=jnp.asarray(data.origin[0]))
    shared = predict.predict_coverage(net, v, state, data.roi[0], views)
    one_by_one = jnp.stack([net.apply(v, data.grid[:1], data.roi[:1], views[i:i + 1],
                                      data.origin[:1])[0] for i in range(0, 50, 7)])
    np.testing.assert_allclose(many, shared, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(many[::7], one_by_one, rtol=1e-5, atol=1e-6)


def test_views_are_relative_to_the_grid(roi_net, data):
    # the same belief and the same relative view give the same score wherever the shelf stands
    net, v = roi_net
    shift = np.array([0.21, -0.4, 0.13], np.float32)
    a = predict.predict_coverage(net, v, data.grid, data.roi, data.view, origin=data.origin)
    b = predict.predict_coverage(net, v, data.grid, data.roi, data.view + np.tile(shift, 2),
                              origin=data.origin + shift)
    np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)


def test_scene_net_ignores_roi():
    net = ScoreNet(CFG)
    v = nets.init_variables(net, jax.random.PRNGKey(2))
    d = make_synthetic(jax.random.PRNGKey(3), 4)
    a = predict.predict_coverage(net, v, d.grid, None, d.view, origin=d.origin)
    b = predict.predict_coverage(net, v, d.grid, ~d.roi, d.view, origin=d.origin)
    np.testing.assert_array_equal(a, b)
    assert v["params"]["trunk_net"]["Conv3D_0"]["kernel"].shape[-2] == 3  # one-hot S only


def test_conv_fold2d_matches_native():
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.normal(size=(2, 6, 5, 7, 3)), jnp.float32)
    w = jnp.asarray(rng.normal(size=(4, 4, 4, 3, 5)), jnp.float32)
    for k in (4, 3):
        wk = w[:k, :k, :k]
        np.testing.assert_allclose(nets.conv3d_same(x, wk, "fold2d"),
                                   nets.conv3d_same(x, wk, "native"), rtol=1e-4, atol=1e-4)
    g = [jax.grad(lambda x, w: (nets.conv3d_same(x, w, impl) ** 2).sum(), (0, 1))(x, w)
         for impl in ("fold2d", "native")]
    for a, b in zip(*g):
        np.testing.assert_allclose(a, b, rtol=1e-3, atol=1e-3)


@pytest.mark.parametrize("kind", ["roi", "scene"])
def test_default_weights_under_10mb(kind):
    net = nets.make_net(kind)
    v = nets.init_variables(net, jax.random.PRNGKey(0))
    size = len(serialization.to_bytes(v))
    assert 1e6 < size < 10e6, size
    assert all(x.dtype == jnp.float32 for x in jax.tree_util.tree_leaves(v))
    assert v["params"]["head_net"]["Dense_3"]["kernel"].shape == (1024, 256)  # [Z_S, Z_v]


def test_default_grid_forward():
    # the full-size net runs on the default (50, 70, 20) grid
    net = nets.make_net("roi")
    v = nets.init_variables(net, jax.random.PRNGKey(0))
    g = jnp.zeros((1, 50, 70, 20), jnp.int8)
    c = predict.predict_coverage(net, v, g, g > 0, jnp.ones((1, 6)), origin=jnp.zeros((1, 3)))
    assert c.shape == (1,) and 0 <= float(c[0]) <= 1


def test_input_validation(roi_net, data):
    net, v = roi_net
    with pytest.raises(ValueError, match="origin"):
        predict.predict_coverage(net, v, data.grid, data.roi, data.view)
    with pytest.raises(ValueError, match="roi"):
        predict.predict_coverage(net, v, data.grid, None, data.view, origin=data.origin)
    with pytest.raises(ValueError, match="grid_shape"):
        predict.predict_coverage(net, v, data.grid[:, :5], data.roi[:, :5], data.view,
                              origin=data.origin)
    with pytest.raises(ValueError, match="views"):
        predict.predict_coverage(net, v, data.grid, data.roi, data.view[:, :5], origin=data.origin)
    with pytest.raises(ValueError, match="non-finite"):
        predict.predict_coverage(net, v, data.grid, data.roi, data.view * np.nan, origin=data.origin)
    with pytest.raises(ValueError, match="grids but"):
        predict.predict_coverage(net, v, data.grid, data.roi, data.view[:2], origin=data.origin)
    with pytest.raises(ValueError, match="kind"):
        nets.make_net("vpformer")
    with pytest.raises(ValueError, match="channels"):
        NetConfig(channels=(16, 0))
    with pytest.raises(ValueError, match="voxel"):
        NetConfig(voxel=-1.0)
    assert NetConfig.from_dict(CFG.to_dict()) == CFG
