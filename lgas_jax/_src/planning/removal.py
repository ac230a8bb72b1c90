"""Which object to remove next (paper §III-E, §V): VB (blocking score), RB (random), NB (nearest).

All three read the same voxelized object points of the latest frame (depth + seg, voxel lattice
of the belief grid, ``blocking.object_points``) and choose among ACTIVE objects VISIBLE in it
(at least ``min_visible_points`` points). Exact definitions:

* VB -- eq. (4) blocking score of every visible object (``blocking.blocking_scores``), kept in a
  max heap with a minimum threshold (``blocking.blocking_order_padded``, the in-JAX twin of
  Alg. 2's heap): the top object is removed; none above the threshold ends the phase. The heap is
  rebuilt from the new frame after every removal (Alg. 2 line 15).
* RB -- uniformly at random among the visible objects that overlap the ROI's view: at least one
  of the object's points lies on a camera ray that meets the ROI box in front of the camera
  (slab test over the whole line, exit s_far > 0). That is the object's image footprint meeting
  the ROI's image footprint -- it includes objects in front of, inside and behind the ROI, and
  ignores eq. (4)'s "does the ROI continue beyond the point" test.
* NB -- among the same candidates as RB, the one whose nearest visible point is closest to the
  camera centre.

A removal phase ends when the chosen policy has no candidate. One scene, one frame; vmapped at
the episode edge.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from lgas_jax._src.geometry.primitives import slab_intersect
from lgas_jax._src.planning.blocking import blocking_order_padded, blocking_scores, object_points

POLICIES = ("VB", "RB", "NB")


@struct.dataclass
class FrameObjects:
    """What one frame tells about each object slot (all (K,)).

    blocking: eq. (4) score (m, summed over points); points: voxelized points seen;
    overlap: some point's camera ray meets the ROI box in front of the camera;
    nearest: distance (m) from the camera to the object's closest point (inf if unseen).
    """

    blocking: jax.Array
    points: jax.Array
    overlap: jax.Array
    nearest: jax.Array


def frame_objects(depth, seg, view, cam, state, roi_box, num_objects: int) -> FrameObjects:
    """Per-object summary of one RGB-D frame.

    depth (H, W) z-depth (m); seg (H, W) slot ids; view (6,); cam: CameraConfig;
    state: VoxelState (its lattice voxelizes the points); roi_box (2, 3) world lo/hi.
    """
    pts, obj = object_points(depth, seg, view, cam, state.voxel, state.origin)
    lo, hi = roi_box[0], roi_box[1]
    c = view[:3]
    scores = blocking_scores(pts, obj, c, (lo, hi), num_objects)
    valid = obj >= 0
    ids = jnp.where(valid, obj, 0)
    count = jax.ops.segment_sum(valid.astype(jnp.int32), ids, num_segments=num_objects)
    _, s_far, hit = slab_intersect(c, pts - c, lo, hi)
    meets = valid & hit & (s_far > 0)
    overlap = jax.ops.segment_max(meets.astype(jnp.int32), ids, num_segments=num_objects) > 0
    dist = jnp.where(valid, jnp.linalg.norm(pts - c, axis=-1), jnp.inf)
    nearest = jax.ops.segment_min(dist, ids, num_segments=num_objects)
    return FrameObjects(blocking=scores, points=count, overlap=overlap,
                        nearest=jnp.where(count > 0, nearest, jnp.inf))


def candidates(info: FrameObjects, active, policy, min_block_score: float,
               min_visible_points: int):
    """(K,) bool: the objects ``policy`` would choose among (VB: visible with an eq. (4) score
    at or above the heap's threshold; RB / NB: visible and overlapping the ROI's view)."""
    visible = active & (info.points >= min_visible_points)
    vb = visible & (info.blocking > min_block_score)  # blocking_order_padded's test
    return jnp.where(policy == 0, vb, visible & info.overlap)


def select_object(key, info: FrameObjects, active, policy, min_block_score: float,
                  min_visible_points: int, graspable=None):
    """The next object to remove under ``policy`` (traced int: index into POLICIES).

    active: (K,) bool slots present now; graspable: (K,) bool objects the arm can grasp now
    (arm.grasp; None = all): the others are skipped, as if not there. Returns (slot () int32,
    found () bool); slot is -1 when nothing qualifies (the removal phase ends).
    """
    if graspable is not None:
        active = active & graspable
    visible = active & (info.points >= min_visible_points)
    order, count = blocking_order_padded(jnp.where(visible, info.blocking, 0.0),
                                         min_block_score)
    vb_slot, vb_ok = order[0], count > 0
    cand = visible & info.overlap
    rb_slot = jax.random.categorical(key, jnp.where(cand, 0.0, -jnp.inf)).astype(jnp.int32)
    nb_slot = jnp.argmin(jnp.where(cand, info.nearest, jnp.inf)).astype(jnp.int32)
    any_cand = cand.any()
    slot = jnp.select([policy == 0, policy == 1], [vb_slot, rb_slot], nb_slot)
    found = jnp.select([policy == 0, policy == 1], [vb_ok, any_cand], any_cand)
    return jnp.where(found, slot, -1).astype(jnp.int32), found
