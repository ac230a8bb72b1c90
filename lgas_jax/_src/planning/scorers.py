"""Viewpoint score functions for GMM-MPC: ROI-ScoreNet, ScoreNet, IG, Oracle, Random.

Each ``score_fn(views (B, 6)) -> (B,)`` is built for ONE belief of ONE scene at one decision
(Alg. 2 line 7) and handed to ``gmm_mpc``; higher is better.

Each is a module-level builder ``fn(scorer, variables, scene, state, roi_mask) -> score_fn`` in
``SCORE_FUNCTIONS``; a method's entry (methods.py) names one with its ``MethodConfig``.

* "roi" / "scene": the learned nets. The 3D-CNN trunk runs once per decision on (S^t, S_ROI)
  (``predict.viewpoint_scorer``) and every candidate goes through the small head only.
* "ig": classic volumetric information gain -- the number of distinct unknown ROI voxels a
  candidate would see, by marching its camera rays (a low-resolution camera, the method's ``score_cam``)
  through the current labels: free voxels let a ray pass; unknown, occupied and outside-the-
  interior voxels (walls) stop it; an unknown ROI voxel where a ray stops counts. No learning.
* "oracle": the true ROI coverage after the candidate's observation, by rendering the real scene
  with the simulator (low-resolution ``score_cam``) and integrating into a copy of the belief.
  It knows the hidden geometry, so it is an upper bound for viewpoint choice, not a method.
* "random": a constant score, so GMM-MPC returns its first feasible uniform sample -- a random
  feasible viewpoint (a floor for the others).
"""

from __future__ import annotations

import hashlib
import math
from typing import Callable

import jax
import jax.numpy as jnp
from flax import struct

from lgas_jax._src.sensing import render as render_lib
from lgas_jax._src.geometry.primitives import slab_intersect
from lgas_jax._src.geometry.camera import camera_rays
from lgas_jax._src.models.predict import viewpoint_scorer
from lgas_jax._src.planning.config import MethodConfig
from lgas_jax._src.sensing.voxels import FREE, UNKNOWN, VoxelState, coverage, integrate



@struct.dataclass
class Scorer:
    """One entry of an episode's table of planners (static): the score-function builder ``fn``
    (``SCORE_FUNCTIONS`` or a registered method's own), its flax module ``net`` (None for the
    unlearned ones; its variables travel as a traced argument, never baked into the program)
    and the method's ``MethodConfig``. ``fn(scorer, variables, scene, state, roi_mask)`` returns
    ``score_fn(views (B, 6)) -> (B,)``."""

    fn: Callable = struct.field(pytree_node=False, default=None)
    net: object = struct.field(pytree_node=False, default=None)
    config: MethodConfig = struct.field(pytree_node=False, default_factory=MethodConfig)

    def __post_init__(self):
        if not callable(self.fn):
            raise ValueError(f"Scorer.fn must be a score-function builder, got {self.fn!r}")
        need = getattr(self.fn, "net_kind", None)  # set on the learned builders below
        if (need is not None) != (self.net is not None):
            raise ValueError(f"Scorer {getattr(self.fn, '__name__', self.fn)}: a net is needed "
                             "exactly for the learned scorers")
        if need is not None and bool(getattr(self.net, "use_roi", None)) != (need == "roi"):
            raise ValueError(f"Scorer {need!r} got a {type(self.net).__name__}: 'roi' needs "
                             "an ROIScoreNet, 'scene' a ScoreNet")

    def __repr__(self):
        # the disk cache of lowered programs keys a program by the repr of its static
        # arguments (runtime/program_cache.py): a function's default repr holds its address,
        # another in every process, so it is named by where it is defined and its code
        return f"Scorer(fn={_function_name(self.fn)}, net={self.net!r}, config={self.config!r})"

    @property
    def learned(self) -> bool:
        return self.net is not None

    def mpc(self, cfg):
        """The GMM-MPC budget of this planner: its method's, else the episode's."""
        return cfg.mpc if self.config.mpc is None else self.config.mpc


def _function_name(fn) -> str:
    """``module.qualname`` of ``fn`` and a digest of its code (two lambdas of one module differ
    there; what a closure holds does not show: a builder's settings belong in its config)."""
    code = getattr(fn, "__code__", None)
    digest = "" if code is None else _code_digest(code)[:16]
    return f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', repr(fn))}:{digest}"


def _code_digest(code) -> str:
    """sha256 of a code object's bytecode, names and constants, nested code (a lambda's)
    by its own digest: a code object's repr holds its address."""
    h = hashlib.sha256(code.co_code + repr(code.co_names).encode())
    for c in code.co_consts:
        h.update((_code_digest(c) if hasattr(c, "co_code") else repr(c)).encode())
    return h.hexdigest()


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


def roi_net_score(scorer: Scorer, variables, scene, state: VoxelState, roi_mask):
    """ROI-ScoreNet (paper §III-D, eq. 2): the trunk on (S^t, S_ROI) once, candidates through
    the head."""
    return viewpoint_scorer(scorer.net, variables, state, roi_mask,
                            trunk_dtype=scorer.config.trunk_dtype)


def scene_net_score(scorer: Scorer, variables, scene, state: VoxelState, roi_mask):
    """Whole-scene ScoreNet (paper §V baseline S-*): the trunk on S^t alone."""
    return viewpoint_scorer(scorer.net, variables, state, trunk_dtype=scorer.config.trunk_dtype)


def ig_score(scorer: Scorer, variables, scene, state: VoxelState, roi_mask):
    """Volumetric information gain (``ig_gain``) with the method's camera and step."""
    return lambda v: ig_gain(v, state, roi_mask, scorer.config.score_cam, scorer.config.ig_step)


def oracle_score(scorer: Scorer, variables, scene, state: VoxelState, roi_mask):
    """True coverage from the simulator (``oracle_coverage``): an upper bound."""
    return lambda v: oracle_coverage(v, scene, state, roi_mask, scorer.config.score_cam)


def random_score(scorer: Scorer, variables, scene, state: VoxelState, roi_mask):
    """A constant: GMM-MPC returns its first feasible uniform sample (a floor)."""
    return lambda v: jnp.zeros(v.shape[0], jnp.float32)


roi_net_score.net_kind = "roi"
scene_net_score.net_kind = "scene"

# The built-in score functions by name, as MJX's collision table keys its functions by type:
# a method names its builder here (or brings its own), nothing branches on a kind.
SCORE_FUNCTIONS = {"roi": roi_net_score, "scene": scene_net_score, "ig": ig_score,
                   "oracle": oracle_score, "random": random_score}


def make_score_fn(scorer: Scorer, variables, scene, state: VoxelState, roi_mask):
    """``score_fn(views (B, 6)) -> (B,)`` for one decision (see the module doc).

    variables: the net's {"params", "batch_stats"} (ignored by the unlearned scorers); scene:
    the scene as it stands when planning (all objects in place).
    """
    return scorer.fn(scorer, variables, scene, state, roi_mask)
