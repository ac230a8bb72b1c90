"""Viewpoint score functions for GMM-MPC: ROI-ScoreNet, ScoreNet, IG, Oracle, Random.

Each ``score_fn(views (B, 6)) -> (B,)`` is built for ONE belief of ONE scene at one decision
(Alg. 2 line 7) and handed to ``gmm_mpc``; higher is better.

* "roi" / "scene": the learned nets. The 3D-CNN trunk runs once per decision on (S^t, S_ROI)
  (``predict.viewpoint_scorer``) and every candidate goes through the small head only.
* "ig": classic volumetric information gain -- the number of distinct unknown ROI voxels a
  candidate would see, by marching its camera rays (a low-resolution camera, ``ig_cam``)
  through the current labels: free voxels let a ray pass; unknown, occupied and outside-the-
  interior voxels (walls) stop it; an unknown ROI voxel where a ray stops counts. No learning.
* "oracle": the true ROI coverage after the candidate's observation, by rendering the real scene
  with the simulator (low-resolution ``oracle_cam``) and integrating into a copy of the belief.
  It knows the hidden geometry, so it is an upper bound for viewpoint choice, not a method.
* "random": a constant score, so GMM-MPC returns its first feasible uniform sample -- a random
  feasible viewpoint (a floor for the others).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from lgas_jax._src.sensing import render as render_lib
from lgas_jax._src.geometry.primitives import slab_intersect
from lgas_jax._src.geometry.camera import camera_rays
from lgas_jax._src.models.predict import viewpoint_scorer
from lgas_jax._src.sensing.voxels import FREE, UNKNOWN, VoxelState, coverage, integrate

SCORER_KINDS = ("roi", "scene", "ig", "oracle", "random")


@struct.dataclass
class Scorer:
    """Static description of a viewpoint scorer: kind (SCORER_KINDS) and, for "roi"/"scene",
    the flax module (its variables travel as a traced argument, never baked into the program)."""

    kind: str = struct.field(pytree_node=False, default="roi")
    net: object = struct.field(pytree_node=False, default=None)

    def __post_init__(self):
        if self.kind not in SCORER_KINDS:
            raise ValueError(f"Scorer.kind must be one of {SCORER_KINDS}, got {self.kind!r}")
        if (self.kind in ("roi", "scene")) != (self.net is not None):
            raise ValueError(f"Scorer {self.kind!r}: a net is needed exactly for 'roi'/'scene'")
        if self.net is not None and bool(getattr(self.net, "use_roi", None)) != (
                self.kind == "roi"):
            raise ValueError(f"Scorer {self.kind!r} got a {type(self.net).__name__}: 'roi' needs "
                             "an ROIScoreNet, 'scene' a ScoreNet")

    @property
    def learned(self) -> bool:
        return self.net is not None


def ig_gain(views, state: VoxelState, roi_mask, cam, step: float = 0.5):
    """Volumetric information gain of each view: distinct unknown ROI voxels its rays stop at.

    views (B, 6) world frame; state: belief (labels (X, Y, Z), origin (3,)); roi_mask
    (X, Y, Z) bool; cam: CameraConfig of the rays; step: march step in voxels.
    Returns (B,) float32 voxel counts. Rays march from where they enter the grid box to where
    they leave it (a ray that starts inside starts at the camera).
    """
    labels, origin, voxel = state.labels, state.origin, state.voxel
    shape = jnp.asarray(labels.shape, jnp.int32)
    hi = origin + shape * voxel
    h = step * voxel
    n_steps = int(math.ceil(math.sqrt(sum((n * voxel) ** 2 for n in labels.shape)) / h)) + 1
    flat_labels = labels.reshape(-1)
    n_vox = flat_labels.shape[0]
    target = (jnp.asarray(roi_mask, bool) & (labels == UNKNOWN)).reshape(-1)

    def one(view):
        _, dirs = camera_rays(view, cam)
        d = dirs.reshape(-1, 3)
        p0 = view[:3]
        s_near, s_far, hit = slab_intersect(p0, d, origin, hi)
        start = jnp.maximum(s_near, 0.0)
        alive0 = hit & (s_far > start)

        def march(carry, k):
            alive, stop = carry
            t = start + (k + 0.5) * h
            inside = alive & (t < s_far)
            ijk = jnp.floor((p0 + t[:, None] * d - origin) / voxel).astype(jnp.int32)
            ijk = jnp.clip(ijk, 0, shape - 1)
            idx = (ijk[:, 0] * shape[1] + ijk[:, 1]) * shape[2] + ijk[:, 2]
            blocked = inside & (flat_labels[idx] != FREE)
            stop = jnp.where(blocked, idx, stop)
            return (inside & ~blocked, stop), None

        (_, stop), _ = jax.lax.scan(march, (alive0, jnp.full(d.shape[0], n_vox, jnp.int32)),
                                    jnp.arange(n_steps, dtype=jnp.float32))
        seen = jnp.zeros(n_vox, bool).at[stop].set(True, mode="drop")
        return (seen & target).sum().astype(jnp.float32)

    return jax.vmap(one)(views)


def oracle_coverage(views, scene, state: VoxelState, roi_mask, cam):
    """True ROI coverage after observing each view of the real ``scene`` from ``state``:
    views (B, 6) -> (B,) in [0, 1]. Renders with ``cam`` (simulator access)."""

    def one(view):
        r = render_lib.render_jit(scene, view, cam)
        return coverage(integrate(state, r.depth, view, cam), roi_mask)

    return jax.vmap(one)(views)


def make_score_fn(scorer: Scorer, variables, scene, state: VoxelState, roi_mask, cfg):
    """``score_fn(views (B, 6)) -> (B,)`` for one decision (see the module doc).

    variables: the net's {"params", "batch_stats"} (ignored by the other kinds); scene: the
    scene as it stands when planning (all objects in place); cfg: SensingConfig.
    """
    if scorer.kind == "roi":
        return viewpoint_scorer(scorer.net, variables, state, roi_mask,
                                trunk_dtype=cfg.trunk_dtype)
    if scorer.kind == "scene":
        return viewpoint_scorer(scorer.net, variables, state, trunk_dtype=cfg.trunk_dtype)
    if scorer.kind == "ig":
        return lambda v: ig_gain(v, state, roi_mask, cfg.ig_cam, cfg.ig_step)
    if scorer.kind == "oracle":
        return lambda v: oracle_coverage(v, scene, state, roi_mask, cfg.oracle_cam)
    return lambda v: jnp.zeros(v.shape[0], jnp.float32)
