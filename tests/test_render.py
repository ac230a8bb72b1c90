"""Renderer vs MuJoCo's C ray caster, closed-form primitives, and vmap edges."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lgas_jax._src.scene import catalog
from lgas_jax._src.geometry.camera import CameraConfig, camera_rays, look_at_rotation
from lgas_jax._src.sensing.render import render
from lgas_jax._src.scene.scene import make_scene, quat_yaw_tilt
from lgas_jax._src.sensing.views import initial_viewpoint, sample_feasible_views
from lgas_jax._src.sensing.voxels import init_grid
from mj_reference import mj_render

CAM = CameraConfig(width=96, height=54)


def _views(scene, key):
    """The overview plus two random feasible viewpoints."""
    v0 = initial_viewpoint(scene)
    vs, ok = sample_feasible_views(key, scene, init_grid(scene), 2)
    assert bool(ok.all())
    return [v0, vs[0], vs[1]]


def test_matches_mj_multiray_on_random_scenes(scenes):
    """Same object on >= 99.5% of pixels; depth within 1 mm wherever both hit the same thing
    (a grazing silhouette pixel may hit an object in one caster and the board behind it in the
    other, so there the depths differ by the gap between them)."""
    agree, total, worst, close, both_n = 0, 0, 0.0, 0, 0
    for i in range(20):
        s = scenes[i]
        for view in _views(s, jax.random.PRNGKey(i)):
            r = render(s, view, CAM)
            z_ref, seg_ref = mj_render(s, np.asarray(view), CAM, CAM.max_depth)
            seg, z = np.asarray(r.seg), np.asarray(r.depth)
            agree += (seg == seg_ref).sum()
            total += seg.size
            both = (seg_ref > -2) & (seg > -2)
            same = both & (seg == seg_ref)
            worst = max(worst, np.abs(z - z_ref)[same].max())
            close += (np.abs(z - z_ref)[both] < 1e-3).sum()
            both_n += both.sum()
    assert agree / total >= 0.995, f"same object on only {100 * agree / total:.2f}% of pixels"
    assert worst < 1e-3, f"depth differs by {worst * 1000:.2f} mm on the same object"
    assert close / both_n >= 0.995


def _lonely(kind, size, pos, quat=(1.0, 0.0, 0.0, 0.0)):
    """One primitive in front of a shelf that is far away behind it."""
    obj = dict(type=kind, size=size, pos=pos, quat=quat, color=4)
    return make_scene((5.0, -1.0, -1.0), (6.0, 1.0, 1.0), [obj])


def _analytic_depth(kind, size, centre, view, cam):
    """Independent NumPy intersection per pixel (axis-aligned primitives), z-depth or 0."""
    o = np.asarray(view[:3], np.float64)
    _, d = camera_rays(jnp.asarray(view), cam)
    d = np.asarray(d, np.float64).reshape(-1, 3)
    oc = o - np.asarray(centre)
    t = np.full(len(d), np.inf)
    if kind == catalog.SPHERE:
        b, c = d @ oc, oc @ oc - size[0] ** 2
        disc = b * b - c
        t = np.where(disc >= 0, -b - np.sqrt(np.maximum(disc, 0)), np.inf)
    elif kind == catalog.BOX:
        with np.errstate(divide="ignore"):
            t1, t2 = (-np.asarray(size) - oc) / d, (np.asarray(size) - oc) / d
        tn, tf = np.minimum(t1, t2).max(1), np.maximum(t1, t2).min(1)
        t = np.where(tn <= tf, tn, np.inf)
    elif kind == catalog.CYLINDER:  # upright, camera level with it: side or caps
        r, h = size[0], size[1]
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = oc[0] * d[:, 0] + oc[1] * d[:, 1]
        c = oc[0] ** 2 + oc[1] ** 2 - r * r
        disc = b * b - a * c
        ts = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0))) / a, np.inf)
        zs = oc[2] + ts * d[:, 2]
        t = np.where(np.abs(zs) <= h, ts, np.inf)
        for zc in (h, -h):
            with np.errstate(divide="ignore", invalid="ignore"):
                tc = (zc - oc[2]) / d[:, 2]
            x, y = oc[0] + tc * d[:, 0], oc[1] + tc * d[:, 1]
            t = np.minimum(t, np.where((tc > 0) & (x * x + y * y <= r * r), tc, np.inf))
    fwd = np.asarray(look_at_rotation(jnp.asarray(view))[:, 2])
    z = t * (d @ fwd)
    return np.where(np.isfinite(z), z, 0.0).reshape(cam.height, cam.width)


@pytest.mark.parametrize("kind, size", [(catalog.SPHERE, (0.1, 0, 0)),
                                        (catalog.BOX, (0.1, 0.15, 0.05)),
                                        (catalog.CYLINDER, (0.08, 0.12, 0))])
def test_single_primitive_closed_form(kind, size):
    view = np.array([0.0, 0.02, 0.3, 1.0, 0.0, 0.0], np.float32)
    scene = _lonely(kind, size, (1.0, 0.0, 0.0))
    r = render(scene, view, CAM)
    ref = _analytic_depth(kind, size, (1.0, 0.0, 0.0), view, CAM)
    on = ref > 0
    assert on.sum() > 50
    np.testing.assert_array_equal(np.asarray(r.seg) == 0, on)
    np.testing.assert_allclose(np.asarray(r.depth)[on], ref[on], atol=5e-5)  # float32 at 1 m
    # the nearest point of a sphere straight ahead is at distance 1 - r
    if kind == catalog.SPHERE:
        head_on = _lonely(kind, size, (1.0, 0.0, 0.0))
        r2 = render(head_on, np.array([0, 0, 0, 1, 0, 0], np.float32), CameraConfig(width=5, height=5))
        assert abs(float(r2.depth[2, 2]) - 0.9) < 1e-6


def test_capsule_and_rotated_box_match_mujoco():
    objs = [dict(type=catalog.CAPSULE, size=(0.05, 0.1, 0), pos=(1.0, -0.2, 0.0),
                 quat=np.asarray(quat_yaw_tilt(0.4, 1.1))),
            dict(type=catalog.BOX, size=(0.05, 0.1, 0.07), pos=(1.2, 0.2, 0.05),
                 quat=np.asarray(quat_yaw_tilt(-0.7, 0.3)))]
    scene = make_scene((1.6, -0.8, -0.4), (2.0, 0.8, 0.4), objs)
    view = np.array([0.0, 0.0, 0.25, 1.2, 0.0, 0.0], np.float32)
    r = render(scene, view, CAM)
    z_ref, seg_ref = mj_render(scene, view, CAM)
    assert (np.asarray(r.seg) == seg_ref).mean() > 0.998
    both = seg_ref > -2
    assert np.abs(np.asarray(r.depth) - z_ref)[both].max() < 1e-4
    assert set(np.unique(seg_ref)) >= {0, 1}


def test_rgb_and_conventions(scenes):
    s = scenes[0]
    r = render(s, initial_viewpoint(s), CAM)
    assert r.depth.dtype == jnp.float32 and r.seg.dtype == jnp.int32 and r.rgb.dtype == jnp.uint8
    assert r.rgb.shape == (54, 96, 3)
    seg, rgb = np.asarray(r.seg), np.asarray(r.rgb).astype(float)
    k = np.bincount(seg[seg >= 0]).argmax()
    base = np.asarray(s.obj_rgb[k]) * 255
    mean = rgb[seg == k].mean(0)
    # shaded pixels keep the object's hue: the colour direction matches the base colour
    cos = mean @ base / (np.linalg.norm(mean) * np.linalg.norm(base))
    assert cos > 0.97
    assert np.all(np.asarray(r.depth)[seg == -2] == 0)


def test_vmap_over_scenes_and_views_equals_loop(scenes):
    batch = scenes[:3]
    views = jax.vmap(initial_viewpoint)(batch)
    rb = jax.vmap(render, in_axes=(0, 0, None))(batch, views, CAM)
    vs, _ = sample_feasible_views(jax.random.PRNGKey(0), scenes[0], init_grid(scenes[0]), 3)
    rv = jax.vmap(render, in_axes=(None, 0, None))(scenes[0], vs, CAM)
    for i in range(3):
        one = render(batch[i], views[i], CAM)
        np.testing.assert_array_equal(np.asarray(rb.seg[i]), np.asarray(one.seg))
        # a batched compile may round the elementwise ray maths 1 ulp apart from an unbatched
        # one (XLA:CPU); at a grazing hit on a curved side that moves the depth by a few um
        np.testing.assert_allclose(np.asarray(rb.depth[i]), np.asarray(one.depth), atol=1e-5)
        one_v = render(scenes[0], vs[i], CAM)
        np.testing.assert_array_equal(np.asarray(rv.seg[i]), np.asarray(one_v.seg))


def test_full_hd_resolution_works():
    from lgas_jax._src.scene.scene import default_scene

    s = default_scene()
    cam = CameraConfig(width=1280, height=720)
    assert abs(cam.fx - 910.0) < 0.5 and abs(cam.hfov_deg - 70.26) < 0.05
    r = render(s, initial_viewpoint(s), cam)
    assert r.depth.shape == (720, 1280)
    small = render(s, initial_viewpoint(s), CameraConfig(width=320, height=180))
    # the same pixel rays (every 4th, offset by the pixel-centre shift) see the same objects
    agree = (np.asarray(r.seg)[1::4, 1::4][:180, :320] == np.asarray(small.seg)).mean()
    assert agree > 0.97


def test_bad_view_shape():
    from lgas_jax._src.scene.scene import default_scene

    with pytest.raises(ValueError, match="view"):
        render(default_scene(), np.zeros(5), CAM)


def _same_render(a, b):
    """Tiled vs full path: depth and seg equal, normals to float rounding (rgb within a level)."""
    np.testing.assert_array_equal(np.asarray(a.seg), np.asarray(b.seg))
    np.testing.assert_allclose(np.asarray(a.depth), np.asarray(b.depth), rtol=0, atol=1e-5)
    drgb = np.abs(np.asarray(a.rgb).astype(int) - np.asarray(b.rgb).astype(int))
    assert drgb.max() <= 1 and (drgb > 0).mean() < 1e-3


def test_tiled_cpu_path_equals_full_path(scenes):
    """trace_tiled (tile culling, the CPU default) sees exactly what trace (every ray against
    every primitive) sees: random scenes with inactive slots, random viewpoints, image sizes
    that the tiles do not divide, and 1280 x 720 once."""
    from lgas_jax._src.sensing.render import render_jit
    from lgas_jax._src.scene.scene import default_scene

    for cam in (CAM, CameraConfig(width=50, height=37)):
        for i in range(4):
            s = scenes[i]
            for view in _views(s, jax.random.PRNGKey(100 + i)):
                _same_render(render_jit(s, view, cam, tiled=True),
                             render_jit(s, view, cam, tiled=False))
    s = default_scene()
    big = CameraConfig(width=1280, height=720)
    _same_render(render_jit(s, initial_viewpoint(s), big, tiled=True),
                 render_jit(s, initial_viewpoint(s), big, tiled=False))


@pytest.mark.slow  # the tiled renderer compiled again under vmap
def test_tiled_path_under_vmap(scenes):
    """The tiled path batched over scenes and over viewpoints equals the full path."""
    from lgas_jax._src.sensing.render import render_jit

    batch = scenes[4:7]
    views = jax.vmap(initial_viewpoint)(batch)
    vs, _ = sample_feasible_views(jax.random.PRNGKey(1), scenes[4], init_grid(scenes[4]), 3)
    for tiled in (True, False):
        rb = jax.vmap(lambda s, v, t=tiled: render_jit(s, v, CAM, tiled=t))(batch, views)
        rv = jax.vmap(lambda v, t=tiled: render_jit(scenes[4], v, CAM, tiled=t))(vs)
        if tiled:
            tb, tv = rb, rv
    for i in range(3):
        _same_render(jax.tree.map(lambda x, i=i: x[i], tb), jax.tree.map(lambda x, i=i: x[i], rb))
        _same_render(jax.tree.map(lambda x, i=i: x[i], tv), jax.tree.map(lambda x, i=i: x[i], rv))
        one = render_jit(batch[i], views[i], CAM, tiled=True)
        np.testing.assert_array_equal(np.asarray(tb.seg[i]), np.asarray(one.seg))
    # nested: scenes x viewpoints (the CPU path maps one view at a time, nested maps here)
    vv = jnp.stack([views, views[::-1]], 1)  # (3 scenes, 2 views, 6)
    rn = jax.vmap(jax.vmap(lambda s, v: render_jit(s, v, CAM), (None, 0)))(batch, vv)
    for i in range(3):
        for k in range(2):
            full = render_jit(batch[i], vv[i, k], CAM, tiled=False)
            _same_render(jax.tree.map(lambda x, i=i, k=k: x[i, k], rn), full)


def _sdf_local(kind, size, p):
    """Signed distance (float64) to one primitive at local points p (N, 3), MuJoCo sizes."""
    r, h = size[0], size[1]
    if kind == catalog.SPHERE:
        return np.linalg.norm(p, axis=1) - r
    if kind == catalog.CAPSULE:
        return np.linalg.norm(p - np.stack([0 * p[:, 2], 0 * p[:, 2],
                                            np.clip(p[:, 2], -h, h)], 1), axis=1) - r
    if kind == catalog.BOX:
        q = np.abs(p) - np.asarray(size)
    else:  # cylinder: (radial, axial) excess
        q = np.stack([np.hypot(p[:, 0], p[:, 1]) - r, np.abs(p[:, 2]) - h], 1)
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0)


def test_normals_are_signed_distance_gradients():
    """Hit normals of both ray paths (every ray x every primitive, and the tiled CPU path) are
    the numerical gradients of each primitive's closed-form signed distance (NumPy, float64),
    for rotated boxes, cylinders, capsules and spheres; edge/rim pixels, where the gradient is
    not defined, are left out."""
    import mujoco

    from lgas_jax._src.sensing.render import _trace_tiled_per_view, trace

    objs = [dict(type=catalog.BOX, size=(0.05, 0.1, 0.07), pos=(1.1, -0.25, 0.0),
                 quat=np.asarray(quat_yaw_tilt(-0.7, 0.3))),
            dict(type=catalog.CYLINDER, size=(0.06, 0.09, 0), pos=(1.1, -0.05, 0.0),
                 quat=np.asarray(quat_yaw_tilt(0.5, 0.9))),
            dict(type=catalog.CAPSULE, size=(0.05, 0.08, 0), pos=(1.1, 0.15, 0.0),
                 quat=np.asarray(quat_yaw_tilt(0.4, 1.1))),
            dict(type=catalog.SPHERE, size=(0.07, 0, 0), pos=(1.1, 0.33, 0.0))]
    scene = make_scene((1.6, -0.8, -0.4), (2.0, 0.8, 0.4), objs)
    view = jnp.asarray([0.0, 0.0, 0.1, 1.1, 0.04, 0.0], jnp.float32)
    cam = CameraConfig(width=160, height=90)
    _, dirs = camera_rays(view, cam)
    eps = 1e-5
    for path in ("full", "tiled"):
        if path == "full":
            t, seg, n = trace(scene, view[:3], dirs.reshape(-1, 3))
        else:
            t, seg, n = _trace_tiled_per_view(scene, view[:3], dirs)
        t, seg, n = np.asarray(t), np.asarray(seg), np.asarray(n, np.float64)
        d = np.asarray(dirs, np.float64).reshape(-1, 3)
        for i, o in enumerate(objs):
            on = seg == i
            assert on.sum() > 40, (path, i)
            mat = np.zeros(9)
            mujoco.mju_quat2Mat(mat, np.asarray(o.get("quat", (1, 0, 0, 0)), np.float64))
            rot = mat.reshape(3, 3)  # local -> world columns
            p = (np.asarray(view[:3], np.float64) + t[on, None] * d[on] - o["pos"]) @ rot
            grad = np.stack([(_sdf_local(o["type"], o["size"], p + eps * e)
                              - _sdf_local(o["type"], o["size"], p - eps * e)) / (2 * eps)
                             for e in np.eye(3)], 1)
            # a well-defined gradient has unit length; near an edge or rim it does not
            smooth = np.abs(np.linalg.norm(grad, axis=1) - 1) < 1e-3
            if o["type"] in (catalog.BOX, catalog.CYLINDER):
                smooth &= np.abs(_sdf_local(o["type"], o["size"], p)) < 1e-4
                shrink = np.asarray(o["size"]) * 0.97
                # points with two faces within 3% of the size: edge pixels, ambiguous
                ok_box = (np.abs(p) > shrink).sum(1) == 1 if o["type"] == catalog.BOX else \
                    (np.hypot(p[:, 0], p[:, 1]) > shrink[0]) ^ (np.abs(p[:, 2]) > shrink[1])
                smooth &= ok_box
            assert smooth.sum() > 20, (path, i)
            ref = grad[smooth] / np.linalg.norm(grad[smooth], axis=1, keepdims=True) @ rot.T
            np.testing.assert_allclose(n[on][smooth], ref, atol=2e-3, err_msg=f"{path} {i}")
            assert (np.einsum("ij,ij->i", n[on], d[on]) < 0).all()  # facing the camera
