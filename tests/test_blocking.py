"""Blocking score (eq. 4), voxelized object points and the max-heap order (Alg. 2)."""

import math

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from lgas_jax._src.planning.blocking import (blocking_order, blocking_order_padded, blocking_scores,
                                    object_points)
from lgas_jax._src.geometry.camera import CameraConfig

LO = np.array([1.0, -0.5, -0.5])
HI = np.array([2.0, 0.5, 0.5])


def reference_scores(points, point_object, cam, lo, hi, num_objects):
    """Eq. (4) point by point in float64, with the paper's dot-product indicator.

    Also returns the smallest 'degeneracy margin' over the points (grazing lines, far exit
    on the point, rays almost parallel to a face) so callers can skip ill-posed draws.
    """
    h = np.zeros(num_objects)
    margin = np.inf
    for p, o in zip(points, point_object):
        if o < 0:
            continue
        d = p - cam
        n = np.linalg.norm(d)
        if n < 1e-9:
            continue
        d = d / n
        t_near, t_far, miss = -np.inf, np.inf, False
        for i in range(3):
            if d[i] == 0.0:
                miss |= not (lo[i] <= cam[i] <= hi[i])
                continue
            margin = min(margin, abs(d[i]))
            a, b = (lo[i] - cam[i]) / d[i], (hi[i] - cam[i]) / d[i]
            t_near, t_far = max(t_near, min(a, b)), min(t_far, max(a, b))
        if miss:  # parallel to a slab it lies outside of: an exact miss
            continue
        margin = min(margin, abs(t_far - t_near))
        if t_near > t_far:
            continue
        p2 = cam + t_far * d
        dot = np.dot(p2 - p, cam - p)
        margin = min(margin, abs(t_far - n))
        if dot < 0:
            h[o] += np.linalg.norm(p - p2)
    return h, margin


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n_points=st.sampled_from([1, 17, 64]),
       num_objects=st.sampled_from([1, 3, 6]), camera_inside=st.booleans(),
       axis_aligned=st.booleans())
def test_matches_numpy_reference(seed, n_points, num_objects, camera_inside, axis_aligned):
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-1, 1, 3)
    hi = lo + rng.uniform(0.05, 1.5, 3)
    cam = (rng.uniform(lo, hi) if camera_inside else rng.uniform(-2, 2, 3))
    points = rng.uniform(-2.5, 2.5, (n_points, 3))
    if axis_aligned:  # exact zero direction components: the slab parallel case
        points[::2, 1:] = cam[1:]
    obj = rng.integers(-2, num_objects, n_points)
    ref, margin = reference_scores(points, obj, cam, lo, hi, num_objects)
    assume(margin > 1e-4)  # grazing lines flip hit/miss under float32 rounding
    got = blocking_scores(jnp.asarray(points), jnp.asarray(obj), jnp.asarray(cam),
                          (jnp.asarray(lo), jnp.asarray(hi)), num_objects)
    assert got.shape == (num_objects,)
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-4)


def test_three_objects_closed_form():
    """Camera at the origin, ROI x in [1, 2], |y|, |z| <= 0.5; lines s * p through the points."""
    pts = np.array([
        [0.5, 0.0, 0.0],   # obj 0, in front on the axis: far exit (2, 0, 0)      -> 1.5
        [0.5, 0.1, 0.0],   # obj 0: exits the back face at s = 4, (2, 0.4, 0)     -> 3 |p|
        [0.5, 0.2, 0.0],   # obj 0: exits the side y = 0.5 at s = 2.5, (1.25, .5, 0) -> 1.5 |p|
        [1.5, 0.0, 0.2],   # obj 1, inside: exits the back at s = 4/3              -> |p| / 3
        [1.2, 0.0, 0.0],   # obj 1, inside on the axis                             -> 0.8
        [3.0, 0.0, 0.0],   # obj 2, behind the ROI: p2 lies before p               -> 0
        [0.5, 1.0, 0.0],   # obj 2: the line misses the box (y > 0.5 when x >= 1)  -> 0
        [0.5, 0.0, 0.0],   # ignored (object -1), would add 1.5
    ])
    obj = np.array([0, 0, 0, 1, 1, 2, 2, -1])
    expected = [1.5 + 3 * math.sqrt(0.26) + 1.5 * math.sqrt(0.29), math.sqrt(2.29) / 3 + 0.8, 0.0]
    got = blocking_scores(pts, obj, np.zeros(3), (LO, HI), 3)
    np.testing.assert_allclose(got, expected, rtol=1e-6)
    np.testing.assert_array_equal(blocking_order(got, 0.0), [0, 1])
    np.testing.assert_array_equal(blocking_order(got, 2.0), [0])  # h1 = 1.30
    order, count = blocking_order_padded(got, 0.0)
    np.testing.assert_array_equal(order, [0, 1, -1])
    assert int(count) == 2
    # Padding ids never count, wherever the padded points sit.
    pad = np.concatenate([pts, np.zeros((5, 3))])
    got_pad = blocking_scores(pad, np.concatenate([obj, -np.ones(5, int)]), np.zeros(3),
                              (LO, HI), 3)
    np.testing.assert_allclose(got_pad, expected, rtol=1e-6)


def test_camera_inside_roi_and_degenerate_points_no_nan():
    cam = np.array([1.5, 0.0, 0.0])
    pts = np.array([[0.5, 0.0, 0.0],    # behind the camera's exit at x = 1: p2 before p -> 0
                    [1.8, 0.0, 0.0],    # inside, ahead: exits at x = 2                   -> 0.2
                    [1.5, 0.0, 0.0],    # at the camera: no line                           -> 0
                    [9.0, 9.0, 9.0]])   # far outside                                      -> 0
    got = blocking_scores(pts, np.array([0, 1, 1, 0]), cam, (LO, HI), 2)
    np.testing.assert_allclose(got, [0.0, 0.2], atol=1e-6)
    # A line parallel to a face, from outside that slab, misses (no 0/0).
    got = blocking_scores(np.array([[0.5, 1.0, 0.0]]), np.array([0]), np.array([0.0, 1.0, 0.0]),
                          (LO, HI), 1)
    assert np.all(np.isfinite(got)) and float(got[0]) == 0.0
    # A flat ROI (lo == hi in z) and zero objects are fine too.
    flat = blocking_scores(pts, np.array([0, 1, 1, 0]), np.zeros(3), (LO, HI * [1, 1, -1]), 2)
    assert np.all(np.isfinite(flat))
    assert blocking_scores(pts, -np.ones(4, int), cam, (LO, HI), 0).shape == (0,)


def test_bad_inputs_raise():
    pts, obj = np.zeros((2, 3)), np.array([0, 1])
    with pytest.raises(ValueError, match="exceeds"):
        blocking_scores(pts, obj, np.zeros(3), (HI, LO), 2)
    with pytest.raises(ValueError, match="points"):
        blocking_scores(np.zeros((2, 2)), obj, np.zeros(3), (LO, HI), 2)
    with pytest.raises(ValueError, match="point_object"):
        blocking_scores(pts, np.array([0.0, 1.0]), np.zeros(3), (LO, HI), 2)
    with pytest.raises(ValueError, match="num_objects"):
        blocking_scores(pts, obj, np.zeros(3), (LO, HI), 1)
    with pytest.raises(ValueError, match="finite"):
        blocking_scores(pts * np.nan, obj, np.zeros(3), (LO, HI), 2)
    with pytest.raises(ValueError, match="roi_box"):
        blocking_scores(pts, obj, np.zeros(3), LO, 2)
    with pytest.raises(ValueError, match="scores"):
        blocking_order(np.zeros((2, 2)))


@settings(max_examples=30, deadline=None)
@given(st.lists(st.sampled_from([0.0, 0.5, 1.0, 2.0, float("nan")]), min_size=1, max_size=8),
       st.sampled_from([0.0, 0.7]))
def test_heap_order_ties_and_threshold(scores, min_score):
    order = blocking_order(scores, min_score)
    keep = [k for k, v in enumerate(scores) if v > min_score]
    assert order.tolist() == sorted(keep, key=lambda k: (-scores[k], k))
    padded, count = blocking_order_padded(jnp.asarray(scores), min_score)
    assert int(count) == len(order)
    np.testing.assert_array_equal(padded[:len(order)], order)
    assert np.all(np.asarray(padded[len(order):]) == -1)


def test_object_points_round_trip_fronto_parallel():
    cam = CameraConfig(width=40, height=30)
    view = np.array([0.0, 0.03, 0.4, 1.0, 0.03, 0.4])   # looking along +x, level
    origin, voxel = np.array([0.1, -0.5, 0.2]), 0.02
    depth = np.full((30, 40), 0.83)
    depth[5:15, 25:35] = 0.61                              # a nearer box face
    seg = np.zeros((30, 40), np.int64)
    seg[:, :12] = 2
    seg[5:15, 25:35] = 3
    seg[20:, 30:] = -1                                     # shelf structure
    depth[25:, :5] = 0.0                                   # no return (seg 2 there: ignored)
    # NumPy back-projection with the camera axes written out by hand for a +x look-at:
    # right = -y, down = -z, forward = +x (OpenCV camera frame, world up +z).
    v, u = np.mgrid[0:30, 0:40]
    xc, yc = (u - cam.cx) / cam.fx * depth, (v - cam.cy) / cam.fy * depth
    world = np.stack([view[0] + depth, view[1] - xc, view[2] - yc], -1)
    q = (world - origin) / voxel
    near_edge = np.any(np.abs(q - np.round(q)) < 1e-3, -1)  # float32 may round either way
    seg = np.where(near_edge, -1, seg)
    valid = (depth > 0) & (seg >= 0)
    ijk = np.floor(q).astype(int)
    ref = {(int(seg[r, c]), *map(int, ijk[r, c])) for r, c in zip(*np.nonzero(valid))}
    assert len(ref) > 100

    pts, pobj = object_points(depth, seg, view, cam, voxel, origin=origin)
    pts, pobj = np.asarray(pts), np.asarray(pobj)
    assert pts.shape == (1200, 3) and pobj.shape == (1200,)
    n = int((pobj >= 0).sum())
    assert np.all(pobj[:n] >= 0) and np.all(pobj[n:] == -1)     # packed to the front
    got_ijk = np.floor((pts[:n] - origin) / voxel + 1e-3).astype(int)
    got = {(int(o), *map(int, k)) for o, k in zip(pobj[:n], got_ijk)}
    assert n == len(got) == len(ref) and got == ref                # one point per voxel/object
    np.testing.assert_allclose(pts[:n], origin + (got_ijk + 0.5) * voxel, atol=1e-5)
    # Both planes sit mid-voxel in x: (0.83 - 0.1) / 0.02 = 36.5, (0.61 - 0.1) / 0.02 = 25.5.
    np.testing.assert_allclose(pts[:n][pobj[:n] == 0, 0], 0.83, atol=1e-5)
    np.testing.assert_allclose(pts[:n][pobj[:n] == 3, 0], 0.61, atol=1e-5)
    with pytest.raises(ValueError, match="shape"):
        object_points(depth[:-1], seg, view, cam, voxel)
    with pytest.raises(ValueError, match="depth"):
        object_points(-depth, seg, view, cam, voxel)
    with pytest.raises(ValueError, match="voxel"):
        object_points(depth, seg, view, cam, 0.0)
