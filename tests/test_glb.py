"""3D out: ``export_glb`` loaded back with trimesh has the nodes, colours and extents of the
scene (object boxes against closed-form bounds of the MuJoCo primitives), the ROI box, one
frustum per viewpoint whose corners project back onto the image corners, and the observed ROI
voxels whose share is the episode's coverage."""

import numpy as np
import pytest
import trimesh

import lgas_jax as lg
from lgas_jax._src.evaluation.result import episode_belief
from lgas_jax._src.interface.glb import FRUSTUM_DEPTH, ROOT, Z_UP_TO_Y_UP
from lgas_jax._src.scene import catalog
from lgas_jax._src.scene.scene import SHELF_PART_NAMES, quat_to_mat, shelf_boxes
from lgas_jax._src.sensing.voxels import coverage


def primitive_bounds(scene, k):
    """(2, 3) world AABB of object k in closed form: box corners |R| h; a cylinder / capsule
    of axis a, half length h, radius r: |a_i| h + r sqrt(1 - a_i^2) / |a_i| h + r."""
    rot = np.asarray(quat_to_mat(np.asarray(scene.obj_quat[k])), np.float64)
    size, pos = np.asarray(scene.obj_size[k], np.float64), np.asarray(scene.obj_pos[k])
    geom = scene.slot_types[k]
    if geom == catalog.BOX:
        ext = np.abs(rot) @ size
    elif geom == catalog.SPHERE:
        ext = np.full(3, size[0])
    else:
        a = np.abs(rot[:, 2])
        side = np.sqrt(np.clip(1 - a * a, 0, 1)) if geom == catalog.CYLINDER else 1.0
        ext = a * size[1] + size[0] * side
    return np.stack([pos - ext, pos + ext])


def _world_bounds(glb):
    """Bounds of the loaded scene in the robot's z-up world (undoing the root node)."""
    corners = trimesh.bounds.corners(glb.bounds)
    w = trimesh.transform_points(corners, np.linalg.inv(Z_UP_TO_Y_UP))
    return np.stack([w.min(0), w.max(0)])


def test_scene_alone(tmp_path):
    scene = lg.default_scene()
    path = lg.export_glb(scene, tmp_path / "s.glb")
    glb = trimesh.load(path)
    active = np.flatnonzero(np.asarray(scene.active))
    assert sorted(glb.geometry) == sorted(list(SHELF_PART_NAMES) + [f"obj_{k}" for k in active])
    np.testing.assert_array_equal(glb.graph[ROOT][0], Z_UP_TO_Y_UP)
    kinds = {scene.slot_types[k] for k in active}
    assert {catalog.BOX, catalog.CYLINDER} <= kinds  # the closed forms below are exercised
    for k in active:
        g = glb.geometry[f"obj_{k}"]
        # polygonal circles (32 sections) and an icosphere fall inside the true surface by
        # < r (1 - cos(pi / 32)) < 0.5 mm for these radii
        np.testing.assert_allclose(g.bounds, primitive_bounds(scene, k), atol=6e-4)
        want = np.asarray(scene.obj_rgb[k], np.float64) * 255  # 8-bit colour in glTF
        np.testing.assert_allclose(g.visual.material.baseColorFactor[:3], want, atol=0.5 + 1e-6)
        assert g.visual.material.alphaMode == "OPAQUE"
    centres, halves = (np.asarray(a) for a in shelf_boxes(scene))
    for name, c, h in zip(SHELF_PART_NAMES, centres, halves):
        np.testing.assert_allclose(glb.geometry[name].bounds, [c - h, c + h], atol=1e-6)
    np.testing.assert_allclose(_world_bounds(glb), [(centres - halves).min(0),
                                                    (centres + halves).max(0)], atol=1e-6)
    with pytest.raises(ValueError, match=".glb"):
        lg.export_glb(scene, tmp_path / "s.gltf")


@pytest.mark.slow
def test_episode_scene(small_episode, tmp_path):
    scene, key, cfg, res = small_episode
    glb = trimesh.load(lg.export_glb(scene, tmp_path / "e.glb", res, cfg=cfg))
    removed = sorted({k for v in res.removed_per_view for k in v})
    active = np.flatnonzero(np.asarray(scene.active))
    assert removed and set(removed) <= set(active.tolist())
    n_views = res.views.shape[0]
    clouds = {k for k in glb.geometry if k.startswith("voxels_")}
    assert {"voxels_occupied", "voxels_roi_seen"} <= clouds
    assert len(glb.geometry) == 5 + active.size + 2 + (1 + n_views) + len(clouds)
    assert sorted(k for k in glb.geometry if k.startswith("removed_obj_")) == sorted(
        f"removed_obj_{k}" for k in removed)
    for k in removed:  # translucent, where it stood
        g = glb.geometry[f"removed_obj_{k}"]
        assert g.visual.material.alphaMode == "BLEND"
        np.testing.assert_allclose(g.bounds, primitive_bounds(scene, k), atol=6e-4)
    np.testing.assert_allclose(glb.geometry["roi_box"].bounds, np.asarray(res.roi.box),
                               atol=1e-6)
    np.testing.assert_allclose(glb.geometry["roi_edges"].bounds, np.asarray(res.roi.box),
                               atol=1e-6)
    views = [res.v0] + list(res.views)
    corners_px = {(-0.5, -0.5), (cfg.cam.width - 0.5, -0.5), (-0.5, cfg.cam.height - 0.5),
                  (cfg.cam.width - 0.5, cfg.cam.height - 0.5)}
    for i, view in enumerate(views):
        pts = np.unique(np.round(glb.geometry[f"frustum_v{i}"].vertices, 9), axis=0)
        apex = np.asarray(view[:3], np.float64)
        far = pts[np.linalg.norm(pts - apex, axis=1) > 1e-6]
        assert len(pts) == 5 and len(far) == 4  # the optical centre and four image corners
        u, v, z = (np.asarray(a, np.float64) for a in lg.project(far.astype(np.float32),
                                                                 np.asarray(view), cfg.cam))
        np.testing.assert_allclose(z, FRUSTUM_DEPTH, atol=1e-5)
        got = {(round(a, 2), round(b, 2)) for a, b in zip(u, v)}
        assert got == corners_px, (i, got)
    # the points are the belief: its ROI share is the episode's final coverage (kept frames:
    # the very images the episode integrated)
    state = episode_belief(scene, res, cfg)
    assert float(coverage(state, res.roi.mask)) == pytest.approx(res.final_coverage, abs=1e-7)
    seen = len(glb.geometry["voxels_roi_seen"].vertices)
    unseen = len(glb.geometry["voxels_roi_unseen"].vertices) if (
        "voxels_roi_unseen" in clouds) else 0
    assert seen + unseen == int(np.asarray(res.roi.mask).sum())
    assert seen / (seen + unseen) == pytest.approx(res.final_coverage, abs=1e-6)
    box = np.asarray(res.roi.box)
    pts = glb.geometry["voxels_roi_seen"].vertices
    assert np.all((pts > box[0] - 1e-6) & (pts < box[1] + 1e-6))
    lo, hi = _world_bounds(glb)
    np.testing.assert_allclose(lo, np.minimum.reduce([g.bounds[0] for g in glb.geometry.values()]),
                               atol=1e-6)
    np.testing.assert_allclose(hi, np.maximum.reduce([g.bounds[1] for g in glb.geometry.values()]),
                               atol=1e-6)
