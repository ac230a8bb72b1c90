"""A scene and its episode in 3D as a glTF binary (.glb), with trimesh: opens in any glTF viewer
(Blender, three.js / gltf-viewer, MeshLab, Windows 3D Viewer, RViz2 via a mesh marker).

Every node hangs below one root node ``world_z_up`` that turns the robot's world frame (metres,
+x into the shelf, +z up) into glTF's +y up, so the shelf stands upright in a viewer; each
geometry itself holds world-frame coordinates (``trimesh.load(path).geometry[name]``). Nodes:
    shelf_bottom, shelf_top, shelf_left, shelf_right, shelf_back   the boards (wood, opaque)
    obj_K                   each object present at the end, its own colour
    removed_obj_K           each object the episode relocated, where it stood (translucent)
    roi_box, roi_edges      the ROI box (translucent red) and its twelve edges
    frustum_v0, frustum_vI  the overview's and each planned viewpoint's camera frustum (lines)
    voxels_occupied         observed occupied voxel centres (points, dark grey)
    voxels_roi_seen         ROI voxels observed so far (points, green): coverage, eq. (1)
    voxels_roi_unseen       ROI voxels still unknown (points, red)
"""

from __future__ import annotations

import os

import numpy as np

from lgas_jax._src.interface.plots.style import ROI_COLOR, VIEW_COLOR
from lgas_jax._src.runtime import fileio
from lgas_jax._src.scene import catalog

WOOD = (0.72, 0.56, 0.38, 1.0)
V0_COLOR = (0.45, 0.45, 0.45, 1.0)
OCCUPIED_COLOR = (0.25, 0.25, 0.25, 1.0)
SEEN_COLOR = (0.17, 0.63, 0.17, 1.0)
FRUSTUM_DEPTH = 0.12  # m from the optical centre to the drawn image rectangle
ROOT = "world_z_up"
# world (x, y, z) -> glTF (x, z, -y): a rotation of -90 degrees about x
Z_UP_TO_Y_UP = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])


def _rgba(color, alpha=None) -> np.ndarray:
    """A hex string or 3/4 floats in [0, 1] -> (4,) float RGBA."""
    if isinstance(color, str):
        from matplotlib.colors import to_rgba

        color = to_rgba(color)
    c = np.ones(4)
    c[:len(color)] = np.clip(np.asarray(color, np.float64), 0, 1)
    if alpha is not None:
        c[3] = alpha
    return c


def _material(mesh, rgba):
    """Give ``mesh`` a PBR material of that colour (blended where it is translucent)."""
    import trimesh

    mesh.visual = trimesh.visual.TextureVisuals(material=trimesh.visual.material.PBRMaterial(
        baseColorFactor=(np.asarray(rgba) * 255).round().astype(np.uint8),
        metallicFactor=0.0, roughnessFactor=0.8, doubleSided=True,
        alphaMode="BLEND" if rgba[3] < 1 else "OPAQUE"))
    return mesh


def primitive_mesh(geom: int, size, sections: int = 32):
    """trimesh of one MuJoCo primitive in its local frame (size conventions of MuJoCo: box half
    extents, cylinder radius + half height, sphere radius, capsule radius + half length)."""
    import trimesh

    s = np.asarray(size, np.float64)
    if geom == catalog.BOX:
        return trimesh.creation.box(extents=2 * s)
    if geom == catalog.CYLINDER:
        return trimesh.creation.cylinder(radius=s[0], height=2 * s[1], sections=sections)
    if geom == catalog.SPHERE:
        return trimesh.creation.icosphere(subdivisions=3, radius=s[0])
    return trimesh.creation.capsule(height=2 * s[1], radius=s[0], count=[sections, sections])


def object_mesh(scene, k: int):
    """trimesh of object slot k in the world frame."""
    from trimesh.transformations import quaternion_matrix

    m = primitive_mesh(scene.slot_types[k], np.asarray(scene.obj_size[k]))
    t = quaternion_matrix(np.asarray(scene.obj_quat[k], np.float64))  # wxyz, as MuJoCo's
    t[:3, 3] = np.asarray(scene.obj_pos[k], np.float64)
    return m.apply_transform(t)


def _box_edges(lo, hi) -> np.ndarray:
    """(12, 2, 3) edges of the axis-aligned box lo..hi."""
    c = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                  for z in (lo[2], hi[2])])
    pairs = [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5),
             (2, 6), (3, 7)]
    return np.stack([c[[a, b]] for a, b in pairs])


def frustum_segments(view, cam, depth: float = FRUSTUM_DEPTH) -> np.ndarray:
    """(8, 2, 3) world segments of a viewpoint's frustum: the optical centre to the four image
    corners at z-depth ``depth``, and the image rectangle there (OpenCV camera, cam's pinhole)."""
    from lgas_jax._src.geometry.camera import camera_pose

    pose = np.asarray(camera_pose(np.asarray(view, np.float32)), np.float64)
    u = np.array([-0.5, cam.width - 0.5, cam.width - 0.5, -0.5])  # the pixel grid's corners
    v = np.array([-0.5, -0.5, cam.height - 0.5, cam.height - 0.5])
    local = np.stack([(u - cam.cx) / cam.fx * depth, (v - cam.cy) / cam.fy * depth,
                      np.full(4, depth)], -1)
    corners = local @ pose[:3, :3].T + pose[:3, 3]
    apex = pose[:3, 3]
    return np.stack([np.stack([apex, c]) for c in corners]
                    + [np.stack([corners[i], corners[(i + 1) % 4]]) for i in range(4)])


def _lines(segments, rgba):
    import trimesh

    path = trimesh.load_path(np.asarray(segments, np.float64))
    path.colors = np.tile((np.asarray(rgba) * 255).round().astype(np.uint8),
                          (len(path.entities), 1))
    return path


def _points(xyz, rgba):
    import trimesh

    xyz = np.asarray(xyz, np.float64).reshape(-1, 3)
    return trimesh.PointCloud(xyz, colors=np.tile((np.asarray(rgba) * 255).round()
                                                  .astype(np.uint8), (len(xyz), 1)))


def build_scene(scene, result=None, *, state=None, cfg=None):
    """The trimesh.Scene that ``export_glb`` writes (module doc for its nodes).

    scene: one Scene; result: an EpisodeResult of it (ROI, viewpoints, relocated objects,
    observed voxels) or None (the shelf and objects only); state: the belief to draw as
    points (default with a result: ``episode_belief`` of it); cfg: the episode's SensingConfig
    (camera for the frusta, grid; default SensingConfig())."""
    import trimesh

    from lgas_jax._src.evaluation.result import episode_belief
    from lgas_jax._src.planning.config import SensingConfig
    from lgas_jax._src.scene.scene import SHELF_PART_NAMES, shelf_boxes
    from lgas_jax._src.sensing.labels import FREE, OCCUPIED, UNKNOWN

    cfg = SensingConfig() if cfg is None else cfg
    out = trimesh.Scene()
    out.graph.update(frame_from=out.graph.base_frame, frame_to=ROOT, matrix=Z_UP_TO_Y_UP)

    def add(geom, name):
        out.add_geometry(geom, node_name=name, geom_name=name, parent_node_name=ROOT)

    centres, halves = (np.asarray(a, np.float64) for a in shelf_boxes(scene))
    for name, c, h in zip(SHELF_PART_NAMES, centres, halves):
        add(_material(trimesh.creation.box(extents=2 * h).apply_translation(c), WOOD), name)
    removed = set()
    if result is not None:
        removed = {int(k) for v in result.removed_per_view for k in v}
    rgb = np.asarray(scene.obj_rgb, np.float64)
    for k in np.flatnonzero(np.asarray(scene.active)):
        k = int(k)
        gone = k in removed
        add(_material(object_mesh(scene, k), _rgba(rgb[k], 0.35 if gone else 1.0)),
            f"removed_obj_{k}" if gone else f"obj_{k}")
    if result is None:
        return out

    box = np.asarray(result.roi.box, np.float64)
    add(_material(trimesh.creation.box(extents=box[1] - box[0])
                  .apply_translation(box.mean(0)), _rgba(ROI_COLOR, 0.12)), "roi_box")
    add(_lines(_box_edges(box[0], box[1]), _rgba(ROI_COLOR)), "roi_edges")
    add(_lines(frustum_segments(result.v0, cfg.cam), V0_COLOR), "frustum_v0")
    for i, view in enumerate(np.asarray(result.views).reshape(-1, 6)):
        add(_lines(frustum_segments(view, cfg.cam), _rgba(VIEW_COLOR)), f"frustum_v{i + 1}")

    state = episode_belief(scene, result, cfg) if state is None else state
    labels = np.asarray(state.labels)
    origin = np.asarray(state.origin, np.float64)
    roi = np.asarray(result.roi.mask, bool)
    for name, sel, color in (("voxels_occupied", labels == OCCUPIED, OCCUPIED_COLOR),
                             ("voxels_roi_seen", roi & (labels >= FREE), SEEN_COLOR),
                             ("voxels_roi_unseen", roi & (labels == UNKNOWN), _rgba(ROI_COLOR))):
        if sel.any():  # glTF has no empty point set
            add(_points(origin + (np.argwhere(sel) + 0.5) * state.voxel, color), name)
    return out


def export_glb(scene, path, result=None, *, state=None, cfg=None) -> str:
    """Write ``build_scene(scene, result, state=state, cfg=cfg)`` to ``path`` as a glTF binary
    (atomically); returns the path. Load it back with ``trimesh.load(path)``."""
    path = os.fspath(path)
    if not path.lower().endswith(".glb"):
        raise ValueError(f"export_glb writes a glTF binary: give a path ending in .glb, got "
                         f"{path!r}")
    data = build_scene(scene, result, state=state, cfg=cfg).export(file_type="glb")
    fileio.atomic_write_bytes(path, data)
    return path
