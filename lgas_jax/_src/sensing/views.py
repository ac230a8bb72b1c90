"""Viewpoints: the initial overview (Alg. 2, line 2), the search box and feasibility.

A viewpoint is 6 numbers: camera position p then look-at point f, world frame (docs/DESIGN.md,
"Conventions").
Feasible (``feasible``): p in front of the shelf opening or in observed free space inside the
shelf (with a voxel of clearance), f inside the interior, and f not too close to p; and the
arm can take it. With ``ViewConfig.reach_model = "arm"`` (default) the arm's test is
``arm.view_feasible``: view IK finds a configuration that is collision-free on the belief (the
arm layer, above this one, adds it). ``"sphere"`` keeps the earlier proxy for comparison: p
within ``reach`` of ``reach_origin``, tested here.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from flax import struct

from lgas_jax._src.runtime.checks import check_choice, check_number, check_type, is_number
from lgas_jax._src.scene import arm_model
from lgas_jax._src.scene.arm_model import IKConfig
from lgas_jax._src.sensing.voxels import FREE, VoxelState

REACH_MODELS = ("arm", "sphere")
# the planner's IK budget per candidate view (view_ik's default IKConfig is the thorough one)
SEARCH_IK = IKConfig(restarts=2, iterations=10)


@struct.dataclass
class ViewConfig:
    """Static limits of the viewpoint search.

    reach_model: "arm" (a view is reachable when the arm's view IK finds a collision-free
    configuration, ``arm.view_feasible``) or "sphere" (the camera within ``reach`` of
    ``reach_origin``, the proxy kept for comparison); ik: the IK budget of that test per
    candidate (restarts, iterations, tolerances); arm_in_search: False (default): the search
    filters every sample with ``feasible``, whose reach test for "arm" is the necessary
    condition ``wrist_in_reach``, and the arm's full test (view IK, collision on the belief)
    picks the best of the search's elites the arm can take; True: the full test runs on every
    sample inside the search (about 3x the decision's time on a CPU, bench/arm.py);
    reach: arm-reach radius (m) around reach_origin (the shoulder of a Franka-like arm,
    0.333 m above the base), used by reach_model "sphere"; standoff: how far in front of the
    opening the camera may go (m);
    min_range: least distance from camera to look-at point (m); overview_distance: how far in
    front of the opening the initial viewpoint stands (m), but never nearer the robot base than
    overview_min_x (m, along +x): a Panda-class arm folds badly to hold a camera right above
    its base, so with the shelf 30-70 cm away the overview of a near shelf stands closer to
    its opening (its reach on every sampled scene is tested in tests/test_arm.py).
    """

    reach_model: str = struct.field(pytree_node=False, default="arm")
    ik: IKConfig = struct.field(pytree_node=False, default=SEARCH_IK)
    arm_in_search: bool = struct.field(pytree_node=False, default=False)
    reach: float = struct.field(pytree_node=False, default=0.85)
    reach_origin: tuple = struct.field(pytree_node=False, default=(0.0, 0.0, 0.333))
    standoff: float = struct.field(pytree_node=False, default=0.45)
    min_range: float = struct.field(pytree_node=False, default=0.10)
    overview_distance: float = struct.field(pytree_node=False, default=0.30)
    overview_min_x: float = struct.field(pytree_node=False, default=0.25)

    def __post_init__(self):
        check_choice("ViewConfig", "reach_model", self.reach_model, REACH_MODELS)
        check_type("ViewConfig", "ik", self.ik, IKConfig)
        check_type("ViewConfig", "arm_in_search", self.arm_in_search, bool)
        check_number("ViewConfig", "overview_min_x", self.overview_min_x, unit="m")
        for name in ("reach", "standoff", "min_range", "overview_distance"):
            check_number("ViewConfig", name, getattr(self, name), 0, lo_open=True, unit="m")
        if len(self.reach_origin) != 3 or not all(is_number(v) for v in self.reach_origin):
            raise ValueError(f"ViewConfig.reach_origin must be 3 finite numbers, got "
                             f"{self.reach_origin!r}")



def initial_viewpoint(scene, cfg: ViewConfig | None = None):
    """v0 (6,): from in front of the opening (``overview_distance``, at least
    ``overview_min_x`` from the base), a little above mid-height, at the interior centre."""
    cfg = ViewConfig() if cfg is None else cfg
    lo, hi = scene.shelf_lo, scene.shelf_hi
    centre = (lo + hi) / 2
    x = jnp.maximum(lo[..., 0] - cfg.overview_distance, cfg.overview_min_x)
    p = jnp.stack([x, centre[..., 1],
                   centre[..., 2] + 0.25 * (hi[..., 2] - lo[..., 2])], -1)
    return jnp.concatenate([p, centre], -1)


def search_bounds(scene, cfg: ViewConfig | None = None):
    """Box (lower (6,), upper (6,)) that holds every feasible viewpoint of ``scene``."""
    cfg = ViewConfig() if cfg is None else cfg
    lo, hi = scene.shelf_lo, scene.shelf_hi
    p_lo = jnp.stack([lo[0] - cfg.standoff, lo[1], lo[2]])
    return jnp.concatenate([p_lo, lo]), jnp.concatenate([hi, hi])


def feasible(views, scene, state: VoxelState, cfg: ViewConfig | None = None):
    """(B, 6) viewpoints -> (B,) bool: the module doc's rule without the arm's IK test (which
    ``arm.view_feasible`` adds for reach_model "arm"); with "sphere", the reach sphere."""
    cfg = ViewConfig() if cfg is None else cfg
    p, f = views[..., :3], views[..., 3:]
    lo, hi = scene.shelf_lo, scene.shelf_hi
    in_yz = jnp.all((p[..., 1:] >= lo[1:]) & (p[..., 1:] <= hi[1:]), -1)
    in_front = in_yz & (p[..., 0] <= lo[0]) & (p[..., 0] >= lo[0] - cfg.standoff)
    inside = _in_free_space(p, state)
    f_in = jnp.all((f > lo) & (f < hi), -1)
    if cfg.reach_model == "sphere":
        reach = jnp.linalg.norm(p - jnp.asarray(cfg.reach_origin), axis=-1) <= cfg.reach
    else:
        reach = wrist_in_reach(views)
    far_enough = jnp.linalg.norm(f - p, axis=-1) >= cfg.min_range
    return (in_front | inside) & f_in & reach & far_enough


def wrist_in_reach(views):
    """(B, 6) -> (B,) bool: the arm's necessary reach condition (``arm_model.WRIST_REACH``):
    the point ``WRIST_AXIS_OFFSET`` behind the camera on its optical axis near the shoulder."""
    p, f = views[..., :3], views[..., 3:]
    d = f - p
    u = d / jnp.maximum(jnp.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
    w = p - arm_model.WRIST_AXIS_OFFSET * u
    return jnp.linalg.norm(w - jnp.asarray(arm_model.SHOULDER), axis=-1) <= arm_model.WRIST_REACH


def _in_free_space(p, state: VoxelState):
    """Camera centre in an observed-free voxel whose 26 neighbours are free too."""
    labels = state.labels
    idx = jnp.floor((p - state.origin) / state.voxel).astype(jnp.int32)
    shape = jnp.asarray(labels.shape)
    ok = jnp.ones(p.shape[:-1], bool)
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                q = idx + jnp.asarray([dx, dy, dz])
                inb = jnp.all((q >= 0) & (q < shape), -1)
                qc = jnp.clip(q, 0, shape - 1)
                ok = ok & inb & (labels[qc[..., 0], qc[..., 1], qc[..., 2]] == FREE)
    return ok


def candidate_views(key, scene, m: int, cfg: ViewConfig | None = None):
    """(m, 6) random candidates in the search box: half put the camera in front of the
    opening, half anywhere in the box (so cameras inside observed free space come up once
    there is some)."""
    cfg = ViewConfig() if cfg is None else cfg
    lower, upper = search_bounds(scene, cfg)
    k1, k2 = jax.random.split(key)
    u = jax.random.uniform(k1, (m, 6))
    v = lower + u * (upper - lower)
    front_x = scene.shelf_lo[0] - u[:, 0] * cfg.standoff
    return v.at[:, 0].set(jnp.where(jax.random.bernoulli(k2, 0.5, (m,)), front_x, v[:, 0]))


@functools.partial(jax.jit, static_argnames=("n", "cfg", "oversample"))
def sample_feasible_views(key, scene, state: VoxelState, n: int, cfg: ViewConfig | None = None,
                          oversample: int = 8):
    """Draw ``n`` viewpoints that pass ``feasible``: -> (views (n, 6), ok (n,) bool).

    Candidates from ``candidate_views``; the first ``n`` that pass are returned, ``ok`` is
    False where fewer were found. The arm's IK test is not applied here
    (``arm.sample_reachable_views`` applies it).
    """
    cfg = ViewConfig() if cfg is None else cfg
    v = candidate_views(key, scene, n * oversample, cfg)
    ok = feasible(v, scene, state, cfg)
    order = jnp.argsort(~ok, stable=True)[:n]
    return v[order], ok[order]
