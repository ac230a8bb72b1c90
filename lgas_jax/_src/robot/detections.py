"""The user's detections (paper §V-B: an open-vocabulary segmenter's objects) at the edge.

A detection is an object id (the id its instance masks carry), a label text ("pink cylinder"),
optionally a colour word and a 3-D centre (world frame, m). Without a centre the session
estimates one from the object's voxelized points integrated so far: the midpoint of their
bounding box. A camera sees the front surface only, so that estimate sits in front of the true
centre by up to half the object's depth (an ROI "behind" it then starts a little earlier).
The same box gives the volume and height that relative size words ("the taller can") compare.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lgas_jax._src.language.labels import label_object
from lgas_jax._src.robot.frames import SessionError, _int_id


@dataclass(frozen=True)
class Detection:
    """id: object id (>= 0, as in the instance masks); label: text; color: a colour word or
    None; centre: (3,) world-frame centre in metres or None (estimated from the points)."""

    id: int
    label: str
    color: str | None = None
    centre: tuple | None = None


def _one(d) -> Detection:
    if isinstance(d, Detection):
        d = dict(id=d.id, label=d.label, color=d.color, centre=d.centre)
    if not isinstance(d, dict):
        raise SessionError(f"a detection must be a Detection or a dict with id and label, got "
                           f"{type(d).__name__}")
    unknown = set(d) - {"id", "label", "color", "colour", "centre", "center"}
    if unknown or "id" not in d or "label" not in d:
        raise SessionError(f"a detection dict has keys id, label and optionally color, centre; "
                           f"got {sorted(d)}")
    try:
        k = _int_id(d["id"])
    except ValueError:
        raise SessionError(f"detection ids must be integers >= 0, got {d['id']!r}") from None
    label = d["label"]
    if not isinstance(label, str) or not label.strip():
        raise SessionError(f"detection {k}: the label must be non-empty text, got {label!r}")
    color = d.get("color", d.get("colour"))
    centre = d.get("centre", d.get("center"))
    if centre is not None:
        c = np.asarray(centre, np.float64)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise SessionError(f"detection {k}: centre must be 3 finite numbers (world frame, "
                               f"m), got {centre!r}")
        centre = tuple(float(v) for v in c)
    try:
        label_object(k, label, color)  # the label and colour must be readable
    except ValueError as err:
        raise SessionError(str(err)) from None
    return Detection(k, label, color, centre)


def check_detections(objects, shelf_lo, shelf_hi, margin: float = 0.05) -> tuple:
    """Detections as a list of Detection / dicts, or a dict {id: label}, -> tuple of Detection
    sorted by id. SessionError on duplicate ids, bad fields, or a centre more than ``margin``
    metres outside the shelf interior (a frame or calibration error, not an object on it)."""
    if isinstance(objects, dict):
        objects = [dict(id=k, label=v) if isinstance(v, str) else dict(v, id=k)
                   for k, v in objects.items()]
    if isinstance(objects, (str, bytes)) or not hasattr(objects, "__iter__"):
        raise SessionError("objects must be a list of detections (Detection or dict) or a dict "
                           "{id: label}")
    dets = sorted((_one(d) for d in objects), key=lambda d: d.id)
    ids = [d.id for d in dets]
    if len(set(ids)) != len(ids):
        dup = sorted({k for k in ids if ids.count(k) > 1})
        raise SessionError(f"detection ids must be unique, {dup} appear twice")
    lo, hi = np.asarray(shelf_lo) - margin, np.asarray(shelf_hi) + margin
    for d in dets:
        if d.centre is not None and not np.all((np.asarray(d.centre) >= lo)
                                               & (np.asarray(d.centre) <= hi)):
            raise SessionError(f"detection {d.id} ({d.label!r}): centre {list(d.centre)} lies "
                               f"outside the shelf interior {np.asarray(shelf_lo).tolist()} - "
                               f"{np.asarray(shelf_hi).tolist()}; check the camera pose or "
                               "the frame of the centres (world, metres)")
    return tuple(dets)


def update_extents(extents: dict, points, point_object, ids) -> dict:
    """A new {id: (lo (3,), hi (3,))} with the frame's object points merged in. points (P, 3)
    world, point_object (P,) index into ``ids`` (-1 = padding)."""
    out = dict(extents)
    po = np.asarray(point_object)
    pts = np.asarray(points)
    for i in np.unique(po[po >= 0]):
        p = pts[po == i]
        k = int(ids[i])
        lo, hi = p.min(0), p.max(0)
        if k in out:
            lo, hi = np.minimum(lo, out[k][0]), np.maximum(hi, out[k][1])
        out[k] = (lo, hi)
    return out


def grounding_objects(dets, extents: dict, voxel: float) -> list:
    """``label_object`` of each detection, with volume and height of its points' box (each
    side one voxel longer: the points are voxel centres; NaN where it was never seen) and its
    centre (given, else of that box; None where neither is known)."""
    objs = []
    for d in dets:
        vol = height = math.nan
        if d.id in extents:
            size = extents[d.id][1] - extents[d.id][0] + voxel
            vol, height = float(np.prod(size)), float(size[2])
        pos = anchor_centre(d, extents) if d.centre is not None or d.id in extents else None
        objs.append(label_object(d.id, d.label, d.color, vol, height, pos))
    return objs


def anchor_centre(det: Detection, extents: dict) -> np.ndarray:
    """(3,) float32 centre of the anchor: given, else the midpoint of its points' box."""
    if det.centre is not None:
        return np.asarray(det.centre, np.float32)
    if det.id not in extents:
        raise SessionError(f"detection {det.id} ({det.label!r}) has no centre and no frame "
                           "integrated so far showed it (no pixels in its masks with valid "
                           "depth); pass its centre, or integrate a frame where it is visible")
    lo, hi = extents[det.id]
    return ((np.asarray(lo, np.float64) + hi) / 2).astype(np.float32)
