"""Voxel belief: closed-form cases, monotone integration, coverage (eq. 1), batching."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lgas_jax._src.scene import catalog
from lgas_jax._src.geometry.camera import CameraConfig
from lgas_jax._src.scene.scene import make_scene
from lgas_jax._src.sensing.views import initial_viewpoint, sample_feasible_views
from lgas_jax._src.sensing.voxels import (FREE, OCCUPIED, OUTSIDE, UNKNOWN, GridConfig, coverage,
                                  init_grid, interior_mask, observe, voxel_centers)

CAM = CameraConfig(width=160, height=90)
LO, HI = (0.5, -0.4, 0.5), (1.1, 0.4, 0.8)


def _shelf(objects=None):
    """A 0.6 x 0.8 x 0.3 m shelf; with no objects, one parked inactive slot."""
    if objects:
        return make_scene(LO, HI, objects)
    s = make_scene(LO, HI, [dict(type=catalog.SPHERE, size=(0.01, 0, 0), pos=(0, 5, -5))])
    return s.with_active([False])


def test_grid_layout():
    s = _shelf()
    g = GridConfig()
    assert g.shape == (50, 70, 20)
    c = np.asarray(voxel_centers(s, g))
    assert c.shape == (50, 70, 20, 3)
    np.testing.assert_allclose(c[0, 0, 0], [0.51, -0.69, 0.51], atol=1e-6)
    labels = np.asarray(init_grid(s, g).labels)
    inside = np.all((c > LO) & (c < HI), -1)
    np.testing.assert_array_equal(labels == UNKNOWN, inside)
    np.testing.assert_array_equal(labels == OUTSIDE, ~inside)
    assert inside.sum() == 30 * 40 * 15


def test_wall_across_the_opening_gives_zero_coverage():
    wall = dict(type=catalog.BOX, size=(0.005, 0.6, 0.3), pos=(LO[0] - 0.03, 0.0, 0.65))
    s = _shelf([wall])
    state = init_grid(s)
    _, after = observe(s, state, initial_viewpoint(s), CAM)
    assert float(coverage(after, interior_mask(s))) == 0.0
    assert int((np.asarray(after.labels) >= FREE).sum()) == 0


def test_empty_shelf_head_on_observes_the_frustum():
    """Every interior voxel whose centre projects into the image is seen (the opening and the
    interior form one convex box, so nothing occludes it); occupied ones hug the boards."""
    s = _shelf()
    view = initial_viewpoint(s)
    r, after = observe(s, init_grid(s), view, CAM)
    labels = np.asarray(after.labels)
    c = np.asarray(voxel_centers(s), np.float64).reshape(-1, 3)
    # independent projection in NumPy
    from lgas_jax._src.geometry.camera import look_at_rotation
    rot = np.asarray(look_at_rotation(view), np.float64)
    pc = (c - np.asarray(view[:3], np.float64)) @ rot
    u = CAM.fx * pc[:, 0] / pc[:, 2] + CAM.cx
    v = CAM.fy * pc[:, 1] / pc[:, 2] + CAM.cy
    ui, vi = np.round(u), np.round(v)
    in_img = (pc[:, 2] > 0) & (ui >= 0) & (ui < CAM.width) & (vi >= 0) & (vi < CAM.height)
    inside = np.asarray(interior_mask(s)).ravel()
    expected = (in_img & inside).reshape(labels.shape)
    np.testing.assert_array_equal(labels >= FREE, expected)
    assert 0.2 < expected.sum() / inside.sum() < 0.95
    occ = (labels == OCCUPIED).reshape(-1)
    gap = np.min(np.concatenate([c - np.asarray(LO), np.asarray(HI) - c], 1), 1)
    assert occ.sum() > 100
    assert gap[occ].max() <= 1.5 * 0.02 + 1e-6


def test_observe_never_removes_information(scenes):
    s = scenes[3]
    state = init_grid(s)
    views, ok = sample_feasible_views(jax.random.PRNGKey(5), s, state, 5)
    prev = np.asarray(state.labels)
    for v in views:
        _, state = observe(s, state, v, CAM)
        now = np.asarray(state.labels)
        assert np.all(now >= prev)
        np.testing.assert_array_equal(now == OUTSIDE, prev == OUTSIDE)
        prev = now
    # removing an object and looking again reveals more, never less
    k = int(np.flatnonzero(np.asarray(s.active))[0])
    _, again = observe(s.with_active(np.asarray(s.active) & (np.arange(s.num_slots) != k)),
                       state, views[0], CAM)
    assert np.all(np.asarray(again.labels) >= prev)


def test_batch_equals_loop(scenes):
    batch = scenes[:3]
    states = jax.vmap(init_grid)(batch)
    views = jax.vmap(initial_viewpoint)(batch)
    rb, sb = jax.vmap(observe, in_axes=(0, 0, 0, None))(batch, states, views, CAM)
    for i in range(3):
        r, st1 = observe(batch[i], init_grid(batch[i]), views[i], CAM)
        np.testing.assert_array_equal(np.asarray(sb.labels[i]), np.asarray(st1.labels))


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2 ** 31 - 1), p_roi=st.floats(0.0, 1.0))
def test_coverage_is_a_fraction(seed, p_roi):
    rng = np.random.default_rng(seed)
    labels = rng.integers(-1, 3, size=(6, 7, 5)).astype(np.int8)
    roi = rng.random((6, 7, 5)) < p_roi
    c = float(coverage(jnp.asarray(labels), jnp.asarray(roi)))
    assert 0.0 <= c <= 1.0
    valid = roi & (labels >= 0)
    expect = (valid & (labels >= 1)).sum() / valid.sum() if valid.sum() else 0.0
    assert abs(c - expect) < 1e-6


@pytest.mark.parametrize("kw", [dict(voxel=0.0), dict(voxel=float("nan")), dict(voxel=-0.02),
                                dict(extent=(1.0, -1.0, 0.4)), dict(extent=(1.0, 1.0))])
def test_invalid_grid_config(kw):
    with pytest.raises(ValueError, match="GridConfig"):
        GridConfig(**kw)


PALLAS_FORMS = [dict(order="xyz"), dict(order="yzx"), dict(tile=(128, 8)), dict(tile=(32, 16)),
                dict(masked_gather=True), dict(order="yzx", storage="yzx"),
                dict(order="xyz", storage="yzx"), dict(round_asm=True),
                dict(rows=16), dict(rows=8, storage="yzx", masked_gather=True),
                dict(block=128, run=10), dict(block=128, run=25, masked_gather=True, lean=True),
                dict(block=512, run=5, lean=True),
                dict(block=128, run=25, masked_gather=True, lean=True, traced_intrinsics=True),
                dict(block=64, run=25, group=10, preload=True, masked_gather=True, lean=True,
                     traced_intrinsics=True)]


@pytest.mark.parametrize("form", PALLAS_FORMS)
def test_pallas_integration_kernel_lowers_for_cuda_through_triton(form):
    """The Pallas kernel passes the Pallas Triton lowering for CUDA, on this CPU (jax.export
    lowers for a platform it does not have): the two H100 runs failed there, on a (15,)
    vector (Triton wants powers of two) and on ``round``; this would have caught both."""
    import os
    import sys

    from jax import export

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "bench"))
    from integrate_pallas import integrate_batch, to_storage

    import lgas_jax as lg

    cam = lg.CameraConfig(width=64, height=36)
    scenes = lg.sample_scenes(jax.random.PRNGKey(3), lg.SceneConfig(), 2)
    states = jax.vmap(lg.init_grid)(scenes)
    states = states.replace(labels=to_storage(states.labels, form.get("storage", "xyz")))
    views = jax.vmap(lg.initial_viewpoint)(scenes)
    depths = jnp.zeros((2, cam.height, cam.width), jnp.float32)
    target = "__gpu$xla.gpu.triton"
    exp = export.export(jax.jit(lambda s, d, v: integrate_batch(s, d, v, cam, **form)),
                        platforms=["cuda"],
                        disabled_checks=[export.DisabledSafetyCheck.custom_call(target)])(
        states, depths, views)
    assert exp.mlir_module().count(f"@{target}") == 1


@pytest.mark.parametrize("form", PALLAS_FORMS)
def test_pallas_integration_kernel_equals_integrate(form):
    """The Pallas candidate of bench/integrate_pallas.py (one pass: projection, depth gather,
    label update), run in interpret mode on the CPU, gives vmap(integrate)'s labels exactly,
    on a grid whose voxel count BLOCK does not divide and on states already observed once."""
    import os
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "bench"))
    from integrate_pallas import BLOCK, from_storage, integrate_batch, to_storage

    import lgas_jax as lg

    cam = lg.CameraConfig(width=64, height=36)
    scenes = lg.sample_scenes(jax.random.PRNGKey(3), lg.SceneConfig(), 2)
    states = jax.vmap(lg.init_grid)(scenes)
    assert int(np.prod(states.labels.shape[1:])) % BLOCK
    views = jax.vmap(lg.initial_viewpoint)(scenes)
    integ = jax.vmap(lg.integrate, in_axes=(0, 0, 0, None))
    render = jax.vmap(lg.render, in_axes=(0, 0, None))
    depths = render(scenes, views, cam).depth
    ref = integ(states, depths, views, cam)
    storage = form.get("storage", "xyz")

    def run(st, d, v):
        st = st.replace(labels=to_storage(st.labels, storage))
        return from_storage(np.asarray(integrate_batch(st, d, v, cam, interpret=True,
                                                       **form).labels), storage)

    np.testing.assert_array_equal(run(states, depths, views), np.asarray(ref.labels))
    # a second frame from elsewhere on top: labels only rise, as in integrate
    views2 = views.at[:, 1].add(0.15)
    depths2 = render(scenes, views2, cam).depth
    np.testing.assert_array_equal(run(ref, depths2, views2),
                                  np.asarray(integ(ref, depths2, views2, cam).labels))


def test_library_pallas_kernel_equals_integrate_under_vmap():
    """integrate_gpu.integrate_rt_pallas (one scene, vmapped at the edge, intrinsics traced
    from its parameter row), in interpret mode, gives integrate's labels on two frames and
    under a nested vmap; the rule is exact, so any float change to either side fails it."""
    import lgas_jax as lg
    from lgas_jax._src.geometry.camera import look_at_rotation
    from lgas_jax._src.sensing.integrate_gpu import integrate_rt_pallas

    cam = lg.CameraConfig(width=64, height=36)
    scenes = lg.sample_scenes(jax.random.PRNGKey(5), lg.SceneConfig(), 2)
    states = jax.vmap(lg.init_grid)(scenes)
    views = jax.vmap(lg.initial_viewpoint)(scenes)
    render = jax.vmap(lg.render, in_axes=(0, 0, None))
    integ = jax.vmap(lg.integrate, in_axes=(0, 0, 0, None))

    def pallas(st, d, v):
        one = lambda s, dd, vv: integrate_rt_pallas(  # noqa: E731
            s, dd, look_at_rotation(vv), vv[:3], *cam.intrinsics, interpret=True)
        return jax.vmap(one)(st, d, v).labels

    depths = render(scenes, views, cam).depth
    ref = integ(states, depths, views, cam)
    np.testing.assert_array_equal(np.asarray(pallas(states, depths, views)),
                                  np.asarray(ref.labels))
    views2 = views.at[:, 1].add(-0.2)
    depths2 = render(scenes, views2, cam).depth
    np.testing.assert_array_equal(np.asarray(pallas(ref, depths2, views2)),
                                  np.asarray(integ(ref, depths2, views2, cam).labels))
    nested = jax.vmap(pallas)(*jax.tree.map(lambda a: jnp.stack([a, a]), (ref, depths2, views2)))
    np.testing.assert_array_equal(np.asarray(nested[1]),
                                  np.asarray(integ(ref, depths2, views2, cam).labels))


def test_integrate_kernel_choice(monkeypatch):
    """LGAS_INTEGRATE_KERNEL=pallas: a CUDA lowering of integrate holds the Triton kernel and
    no XLA gather, a CPU lowering none of it and the same labels; unset or "auto", a CPU host
    traces the XLA form; a bad name is a ValueError."""
    from jax import export

    import lgas_jax as lg
    from lgas_jax._src.sensing import voxels

    cam = lg.CameraConfig(width=64, height=36)
    scenes = lg.sample_scenes(jax.random.PRNGKey(3), lg.SceneConfig(), 2)
    states = jax.vmap(lg.init_grid)(scenes)
    views = jax.vmap(lg.initial_viewpoint)(scenes)
    depths = jax.vmap(lg.render, in_axes=(0, 0, None))(scenes, views, cam).depth
    ref = jax.vmap(lg.integrate, in_axes=(0, 0, 0, None))(states, depths, views, cam).labels

    monkeypatch.setenv("LGAS_INTEGRATE_KERNEL", "pallas")
    f = jax.jit(jax.vmap(lambda s, d, v: lg.integrate(s, d, v, cam)))
    target = "__gpu$xla.gpu.triton"
    cuda = export.export(f, platforms=["cuda"],
                         disabled_checks=[export.DisabledSafetyCheck.custom_call(target)])(
        states, depths, views).mlir_module()
    assert cuda.count(f"@{target}") == 1 and "stablehlo.gather" not in cuda
    cpu = export.export(f, platforms=["cpu"])(states, depths, views).mlir_module()
    assert target not in cpu and "stablehlo.gather" in cpu
    np.testing.assert_array_equal(np.asarray(f(states, depths, views).labels), np.asarray(ref))
    for kind in (None, "auto"):
        if kind is None:
            monkeypatch.delenv("LGAS_INTEGRATE_KERNEL")
        else:
            monkeypatch.setenv("LGAS_INTEGRATE_KERNEL", kind)
        assert voxels.integrate_kernel() == "xla"  # jax.default_backend() is "cpu" here
    monkeypatch.setenv("LGAS_INTEGRATE_KERNEL", "triton")
    with pytest.raises(ValueError, match="LGAS_INTEGRATE_KERNEL"):
        voxels.integrate_kernel()
