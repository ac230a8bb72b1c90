"""The scene figure: shelf, objects, ROI box, chosen viewpoints and removed objects.

Two panels, because a 3D view alone hides depth: a perspective from behind the robot and a
plan view from above (robot at the bottom, +x up the page, +y = the robot's left to the left).
Objects are drawn from their MuJoCo primitives (box, cylinder, sphere, capsule) in NumPy.
"""

from __future__ import annotations

import numpy as np

from lgas_jax._src.scene import catalog
from lgas_jax._src.interface.plots.style import ROI_COLOR, VIEW_COLOR, box_edges, pyplot as _plt


def _quat_to_mat(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, np.float64)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _latlong(radius: float, half: float, n: int) -> list:
    """Quads of a sphere (half = 0) or capsule (segment half length ``half``) around local z."""
    lat = np.linspace(-np.pi / 2, np.pi / 2, n // 2 + 1)
    lon = np.linspace(0, 2 * np.pi, n + 1)
    rows = []
    for a in lat:  # the equator row twice for a capsule: its cylinder band
        for shift in ((-half, half) if a == 0 and half > 0 else (np.sign(a) * half,)):
            rows.append(np.stack([radius * np.cos(a) * np.cos(lon),
                                  radius * np.cos(a) * np.sin(lon),
                                  np.full_like(lon, radius * np.sin(a) + shift)], -1))
    return [np.stack([r0[j], r0[j + 1], r1[j + 1], r1[j]]) for r0, r1 in zip(rows[:-1], rows[1:])
            for j in range(n)]


def primitive_faces(geom: int, size, n: int = 16) -> list:
    """Faces (each (V, 3)) of one primitive in its local frame, MuJoCo size conventions."""
    s = np.asarray(size, np.float64)
    if geom == catalog.BOX:
        c = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * s
        quads = ((0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4),
                 (1, 3, 7, 5))
        return [c[list(q)] for q in quads]
    if geom == catalog.CYLINDER:
        r, h = s[0], s[1]
        t = np.linspace(0, 2 * np.pi, n + 1)
        ring = np.stack([r * np.cos(t), r * np.sin(t)], -1)
        side = [np.array([[*ring[j], -h], [*ring[j + 1], -h], [*ring[j + 1], h], [*ring[j], h]])
                for j in range(n)]
        caps = [np.column_stack([ring[:-1], np.full(n, z)]) for z in (-h, h)]
        return side + caps
    if geom == catalog.SPHERE:
        return _latlong(s[0], 0.0, n)
    return _latlong(s[0], s[1], n)  # capsule


def object_faces(scene, k: int, n: int = 16) -> list:
    """World-frame faces of object slot k."""
    rot = _quat_to_mat(np.asarray(scene.obj_quat[k]))
    pos = np.asarray(scene.obj_pos[k], np.float64)
    return [f @ rot.T + pos for f in primitive_faces(scene.slot_types[k],
                                                     np.asarray(scene.obj_size[k]), n)]


def _cross2(a, b) -> float:
    """z of the cross product of two 2D vectors (np.cross of 2D vectors is deprecated)."""
    return float(a[0] * b[1] - a[1] * b[0])


def _footprint(scene, k: int):
    """(M, 2) outline of slot k seen from above: the convex hull of its faces' x-y points."""
    pts = np.concatenate(object_faces(scene, k, 24))[:, :2]
    c = pts.mean(0)
    ang = np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0])
    order = np.argsort(ang)
    pts = pts[order]
    hull = []  # monotone chain on angle-sorted points is enough for these convex primitives
    for p in np.concatenate([pts, pts[:1]]):
        while len(hull) >= 2 and _cross2(hull[-1] - hull[-2], p - hull[-2]) <= 0:
            hull.pop()
        hull.append(p)
    return np.array(hull)


# Where a label may go around its point, in offset points, nearest first (place_labels):
# beside it, then on rings further out (joined to the point by a leader line).
_NEAR = [(6, 3), (6, -13), (-6, 3), (-6, -13), (0, 9), (0, -20)]
_RINGS = [(round(r * np.cos(a)), round(r * np.sin(a) - 5)) for r in (20, 32, 44, 56)
          for a in np.deg2rad([30, -30, 150, -150, 90, -90, 0, 180])]


def place_labels(ax, points, texts, fontsize: float = 9, leaders: bool = False, **kw) -> list:
    """Annotate ``points`` (N, 2) in ``ax``'s data coordinates (for a 3D axes: its projected
    2D coordinates) with ``texts``, each at the first of _OFFSETS whose box, in the layout
    drawn last, meets no label placed before: no two labels overprint however close their
    points; leaders: labels further out than beside their point get a line to it (crowded
    3D views). Returns the Annotations."""
    scale = ax.figure.dpi / 72.0  # points -> pixels
    points = np.asarray(points, np.float64).reshape(-1, 2)
    marks = ax.transData.transform(points)
    m = 4.0 * scale  # every point's marker is an obstacle too
    placed = [(x - m, y - m, x + m, y + m) for x, y in marks]
    out = []
    for p, (x, y), text in zip(points, marks, texts):
        w = (0.62 * fontsize * max(len(t) for t in text.split("\n")) + 4) * scale
        h = (1.25 * fontsize * (text.count("\n") + 1) + 2) * scale
        for dx, dy in _NEAR + _RINGS:
            ha = "left" if dx > 0 else ("right" if dx < 0 else "center")
            x0 = x + dx * scale - (w if ha == "right" else w / 2 if ha == "center" else 0)
            y0 = y + dy * scale
            box = (x0, y0, x0 + w, y0 + h)
            if not any(box[0] < b[2] and b[0] < box[2] and box[1] < b[3] and b[1] < box[3]
                       for b in placed):
                break
        placed.append(box)
        far = leaders and (dx, dy) not in _NEAR
        out.append(ax.annotate(text, tuple(p), xycoords="data", textcoords="offset points",
                               xytext=(dx, dy), ha=ha, va="bottom", fontsize=fontsize,
                               annotation_clip=False, zorder=1000,
                               arrowprops=dict(arrowstyle="-", lw=0.6, color="0.3",
                                               shrinkA=0, shrinkB=2) if far else None, **kw))
    return out


def scene_figure(scene, roi_box=None, views=None, v0=None, removed=(), anchor=None,
                 labels: dict | None = None, title: str | None = None):
    """Shelf, objects, ROI box, viewpoints and removed objects, in 3D and from above.

    scene: one Scene; roi_box (2, 3) world lo/hi; views (n, 6) chosen viewpoints in order
    (camera position, look-at); v0 (6,) the overview viewpoint; removed: slots taken out
    during the episode, once per removal (drawn hatched with a red edge, numbered on the plan
    in order of first removal, named with their removal count in its key); anchor: the
    prompt's object slot (black edge, "A"); labels: slot -> name for the key. Every
    viewpoint is labelled in both panels, labels never overprint.
    """
    import collections

    plt = _plt()
    from mpl_toolkits.mplot3d import proj3d
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection
    from matplotlib.patches import Polygon, Rectangle

    from lgas_jax._src.scene.scene import shelf_boxes

    labels = labels or {}
    times = collections.Counter(int(r) for r in removed)
    order = list(dict.fromkeys(int(r) for r in removed))  # first removal first
    views = np.zeros((0, 6)) if views is None else np.asarray(views, np.float64).reshape(-1, 6)
    lo, hi = np.asarray(scene.shelf_lo, np.float64), np.asarray(scene.shelf_hi, np.float64)
    active = np.asarray(scene.active, bool)
    rgb = np.clip(np.asarray(scene.obj_rgb, np.float64), 0, 1)
    fig = plt.figure(figsize=(14, 6.2))
    gs = fig.add_gridspec(1, 2, width_ratios=(1.25, 1), wspace=0.04)
    ax3 = fig.add_subplot(gs[0], projection="3d")
    ax2 = fig.add_subplot(gs[1])

    # shelf boards: light, see-through, so the objects stay visible
    centres, halves = (np.asarray(a, np.float64) for a in shelf_boxes(scene))
    for c, h in zip(centres, halves):
        faces = primitive_faces(catalog.BOX, h)
        ax3.add_collection3d(Poly3DCollection([f + c for f in faces], facecolor=(0.7, 0.55, 0.38),
                                              alpha=0.06, edgecolor=(0.55, 0.4, 0.25, 0.25),
                                              lw=0.3), autolim=False)
    # autolim=False: the limits are set once from the shelf and the views (below)
    ax3.add_collection3d(Line3DCollection(box_edges(np.stack([lo, hi])), colors="0.35", lw=0.8),
                         autolim=False)
    ax2.add_patch(Rectangle((lo[1], lo[0]), hi[1] - lo[1], hi[0] - lo[0], fill=False,
                            ec="0.35", lw=1.0, label="shelf interior"))

    tags, key = [], []  # plan-view tags (slot, text) and key entries (patch, label)
    for k in np.flatnonzero(active):
        gone = k in times
        ec = ROI_COLOR if gone else ("black" if k == anchor else (0, 0, 0, 0.25))
        ax3.add_collection3d(Poly3DCollection(object_faces(scene, k), facecolor=rgb[k],
                                              alpha=0.35 if gone else 0.95, edgecolor=ec,
                                              lw=1.0 if gone or k == anchor else 0.2),
                             autolim=False)
        fp = _footprint(scene, k)
        ax2.add_patch(Polygon(fp[:, ::-1], closed=True, fc=rgb[k], alpha=0.45 if gone else 0.9,
                              ec=ec, lw=2.0 if gone or k == anchor else 0.5,
                              hatch="///" if gone else None))
    for i, k in enumerate(order, start=1):
        tags.append((k, str(i), ROI_COLOR))
        key.append((Rectangle((0, 0), 0, 0, fc=rgb[k], alpha=0.6, ec=ROI_COLOR, hatch="///"),
                    f"{i}: {labels.get(k, f'obj_{k}')}, removed {times[k]}×"
                    + (" (the anchor)" if k == anchor else "")))
    if anchor is not None and anchor not in times and active[anchor]:
        tags.append((anchor, "A", "black"))
        key.append((Rectangle((0, 0), 0, 0, fc=rgb[anchor], ec="black", lw=2.0),
                    f"A: {labels.get(anchor, f'obj_{anchor}')} (the anchor)"))

    if roi_box is not None:
        rb = np.asarray(roi_box, np.float64)
        ax3.add_collection3d(Poly3DCollection(
            [f + rb.mean(0) for f in primitive_faces(catalog.BOX, (rb[1] - rb[0]) / 2)],
            facecolor=ROI_COLOR, alpha=0.05, edgecolor="none"), autolim=False)
        ax3.add_collection3d(Line3DCollection(box_edges(rb), colors=ROI_COLOR, lw=1.6),
                             autolim=False)
        ax2.add_patch(Rectangle((rb[0, 1], rb[0, 0]), rb[1, 1] - rb[0, 1], rb[1, 0] - rb[0, 0],
                                fc=(0.84, 0.15, 0.16, 0.10), ec=ROI_COLOR, lw=1.8, ls="--",
                                zorder=0.5, label="ROI box"))  # under the objects: no tint

    cams = ([("v0", np.asarray(v0, np.float64), "0.45")] if v0 is not None else []) + [
        (f"v{i + 1}", v, VIEW_COLOR) for i, v in enumerate(views)]
    for name, v, col in cams:
        p, f = v[:3], v[3:]
        ax3.plot(*np.stack([p, f]).T, color=col, lw=1.2, ls=":")
        ax3.scatter(*p, color=col, s=40, marker="^", depthshade=False)
        ax2.annotate("", xy=(f[1], f[0]), xytext=(p[1], p[0]),
                     arrowprops=dict(arrowstyle="->", color=col, lw=1.3, ls=":"))
        ax2.scatter([p[1]], [p[0]], color=col, s=55, marker="^", zorder=5)

    pts = np.concatenate([np.stack([lo, hi]), views[:, :3], views[:, 3:]] +
                         ([np.asarray(v0, np.float64)[None, :3]] if v0 is not None else []))
    mn, mx = pts.min(0) - 0.03, pts.max(0) + 0.03
    ax3.set_xlim(mn[0], mx[0]), ax3.set_ylim(mn[1], mx[1]), ax3.set_zlim(mn[2], mx[2])
    ax3.set_box_aspect(mx - mn)  # true proportions, nothing cut at the panel's edge
    from matplotlib.ticker import MaxNLocator

    ax3.zaxis.set_major_locator(MaxNLocator(3))  # the shelf is shallow: few z ticks
    ax3.view_init(elev=28, azim=-150)
    ax3.set_xlabel("x: depth (m)"), ax3.set_ylabel("y: left (m)"), ax3.set_zlabel("z (m)")
    ax3.set_title("3D (seen from behind and above the robot)", fontsize=10)

    ax2.set_xlim(mx[1] + 0.02, mn[1] - 0.02)  # +y (the robot's left) on the left of the page
    ax2.set_ylim(mn[0] - 0.02, mx[0] + 0.02)
    ax2.set_aspect("equal")
    ax2.set_xlabel("y (m)  ← robot's left | robot's right →")
    ax2.set_ylabel("x: depth from the robot base (m)")
    ax2.set_title("from above (robot at the bottom; arrows: camera → look-at)", fontsize=10)
    ax2.grid(alpha=0.2)
    ax2.scatter([], [], marker="^", color=VIEW_COLOR, label="chosen viewpoints")
    if v0 is not None:
        ax2.scatter([], [], marker="^", color="0.45", label="overview v0")
    handles, names = ax2.get_legend_handles_labels()
    ax2.legend(handles + [h for h, _ in key], names + [t for _, t in key], fontsize=8,
               loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False,
               title="removed objects are put back" if order else None, title_fontsize=8)
    if title:
        fig.suptitle(title, fontsize=11)
    # fixed margins (tight_layout cannot size a 3D axes): the key right of the plan view
    fig.subplots_adjust(left=0.0, right=0.80, bottom=0.09, top=0.90)

    # labels last, in pixels of the final layout: every viewpoint and tag, none overprinting
    fig.canvas.draw()
    M = ax3.get_proj()
    xy3 = [proj3d.proj_transform(*v[:3], M)[:2] for _, v, _ in cams]
    for (name, _, col), a in zip(cams, place_labels(ax3, xy3, [n for n, _, _ in cams],
                                                    leaders=True)):
        a.set_color(col)  # on a white ground: readable over the objects
        a.set_bbox(dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.8))
    xy2 = [(v[1], v[0]) for _, v, _ in cams]
    for (name, _, col), a in zip(cams, place_labels(ax2, xy2, [n for n, _, _ in cams],
                                                    leaders=True)):
        a.set_color(col)
    centre = [_footprint(scene, k)[:, ::-1].mean(0) for k, _, _ in tags]
    for (_, text, col), a in zip(tags, place_labels(ax2, centre, [t for _, t, _ in tags], 8)):
        a.set_color(col)
        a.set_bbox(dict(boxstyle="circle,pad=0.15", fc="white", ec=col, lw=0.8, alpha=0.9))
    return fig
