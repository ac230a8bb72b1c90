"""The evaluation's scene set: scenes that need manipulation (paper §III-E, §IV).

The paper builds its test scenes so that "the ROI cannot be fully covered by simply changing
viewpoints but requires object manipulation" (§III-E), with large objects in front "to block
a majority of the view for any camera angle" (§IV). The generator (``scene.sample_scene``)
builds such shelves -- rows of tall objects along the opening -- but a randomized shelf still
now and then leaves its ROI in sight: a row with a gap in front of it, a region beside the
row's end. ``dense_views_coverage`` measures that without any planner: the ROI coverage that a
fixed, dense set of arm-feasible viewpoints reaches together, with no object moved.
``needs_manipulation`` is the acceptance rule built on it: a (scene, prompt) pair enters the
evaluation's scene set (``lgas evaluate``, Table I) only when those views together stay below
c_max by a margin (``DENSE_MARGIN``: a search finds a little more than a fixed grid).
Training data does not go through it (the nets learn from every scene).

The candidate views do not depend on any method's search: camera positions on a grid in front
of the opening (``DENSE_STANDOFFS`` x ``DENSE_COLUMNS`` across the width x ``DENSE_LEVELS``
heights), each looking at four points of the ROI box (``DENSE_AIMS``), kept when the arm can
take them on the overview's belief (``arm.view_feasible``, as the planners test their views),
observed with the robot's camera after the overview. Deterministic: the arm's IK restarts use a
fixed key.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from lgas_jax._src.arm.feasibility import view_feasible
from lgas_jax._src.evaluation.tasks import load_parser, make_task, make_tasks
from lgas_jax._src.language import PromptError
from lgas_jax._src.planning.config import SensingConfig
from lgas_jax._src.scene.scene import sample_scenes
from lgas_jax._src.sensing import render as render_lib
from lgas_jax._src.sensing.views import initial_viewpoint
from lgas_jax._src.sensing.voxels import coverage, init_grid, integrate

# Camera positions: this far (m) in front of the opening (the viewpoints' standoff is 0.45 m),
# in DENSE_COLUMNS columns across the opening from wall to wall (1 cm in) and at these
# fractions of its height, from just above the floor to just below the top: the planners'
# views stand anywhere in that box, and the Oracle's best views-alone sequences use its
# corners (low cameras beside a wall looking across the shelf).
DENSE_STANDOFFS = (0.05, 0.17, 0.30, 0.43)
DENSE_COLUMNS = 5
DENSE_LEVELS = (0.03, 0.5, 0.97)
# Look-at points, as (fraction along the ROI box's longer floor axis, fraction of its height):
# its centre, and its centre low (what the floor's objects hide lies low). Two more aims a
# quarter of the box to either side changed the union by under a point on 3 scenes and cost
# twice the time.
DENSE_AIMS = ((0.5, 0.5), (0.5, 0.2))
# The union of a fixed grid of views is a little below what a search over the same region
# finds: on the first 40 evaluation scenes (seed 0) the Oracle's 8 searched views without a
# removal covered 0.03 more than the dense set's union at the median, 0.07 more at the 75th
# percentile (up to 0.20). A scene is kept only when the union stays this far below c_max.
DENSE_MARGIN = 0.08
_IK_KEY = 0x5E7  # fixed: the set is the same on every run


def dense_views(scene, roi_box):
    """The fixed candidate viewpoints of one scene and ROI box: (N, 6) camera position then
    look-at point, N = len(DENSE_STANDOFFS) * DENSE_COLUMNS * len(DENSE_LEVELS) *
    len(DENSE_AIMS). Pure JAX."""
    lo, hi = jnp.asarray(scene.shelf_lo), jnp.asarray(scene.shelf_hi)
    box = jnp.asarray(roi_box, jnp.float32)
    xs = lo[0] - jnp.asarray(DENSE_STANDOFFS, jnp.float32)
    ys = jnp.linspace(lo[1] + 0.01, hi[1] - 0.01, DENSE_COLUMNS)
    zs = lo[2] + jnp.asarray(DENSE_LEVELS, jnp.float32) * (hi[2] - lo[2])
    p = jnp.stack(jnp.meshgrid(xs, ys, zs, indexing="ij"), -1).reshape(-1, 3)
    eps = 1e-3  # look-at points strictly inside the interior (views.feasible)
    ext = box[1] - box[0]
    long_x = ext[0] >= ext[1]  # the longer floor axis: x (depth) or y (width)
    aims = []
    for along, up in DENSE_AIMS:
        a = box[0] + 0.5 * ext
        a = jnp.where(long_x, a.at[0].set(box[0, 0] + along * ext[0]),
                      a.at[1].set(box[0, 1] + along * ext[1]))
        aims.append(a.at[2].set(box[0, 2] + up * ext[2]))
    aims = jnp.clip(jnp.stack(aims), lo + eps, hi - eps)
    p = jnp.repeat(p, aims.shape[0], axis=0)
    f = jnp.tile(aims, (p.shape[0] // aims.shape[0], 1))
    return jnp.concatenate([p, f], -1)


@functools.partial(jax.jit, static_argnames=("cfg",))
def dense_views_coverage(scene, roi_box, roi_mask, cfg: SensingConfig):
    """ROI coverage of the overview and every arm-feasible ``dense_views`` together, no object
    moved, on ONE scene: -> (coverage (), best single view's coverage (), feasible views ()).

    The belief after the overview (as every episode starts, ``integrate_overview``) is what the
    arm's feasibility test sees; the views are observed with ``cfg.cam`` from the true scene.
    "Best single view": the highest coverage of the overview plus one of these views.
    """
    state0 = init_grid(scene, cfg.grid)
    v0 = initial_viewpoint(scene, cfg.views)
    state0 = integrate(state0, render_lib.render_jit(scene, v0, cfg.cam).depth, v0, cfg.cam)
    views = dense_views(scene, roi_box)
    ok = view_feasible(jax.random.PRNGKey(_IK_KEY), views, scene, state0, cfg.views,
                       cfg.arm.gripper)

    def step(carry, x):
        state, best = carry
        view, use = x
        depth = render_lib.render_jit(scene, view, cfg.cam).depth
        one = coverage(integrate(state0, depth, view, cfg.cam), roi_mask)
        new = integrate(state, depth, view, cfg.cam)
        state = jax.tree_util.tree_map(lambda a, b: jnp.where(use, a, b), new, state)
        return (state, jnp.where(use, jnp.maximum(best, one), best)), None

    (state, best), _ = jax.lax.scan(step, (state0, coverage(state0, roi_mask)), (views, ok))
    return coverage(state, roi_mask), best, ok.sum()


def needs_manipulation(scene, roi, cfg: SensingConfig | None = None) -> bool:
    """The acceptance rule of the evaluation's scene set (paper §III-E: "the ROI cannot be
    fully covered by simply changing viewpoints but requires object manipulation"): True when
    the overview and every arm-feasible view of the fixed dense set (``dense_views``) together,
    with no object moved, cover less than ``cfg.c_max - DENSE_MARGIN`` of the ROI (the margin:
    what a search finds beyond a fixed grid, calibrated against the Oracle). ``roi``: a
    ``language.roi.Roi`` of ONE scene."""
    cfg = SensingConfig() if cfg is None else cfg
    return _views_fall_short(dense_views_coverage(scene, roi.box, roi.mask, cfg)[0], cfg)


def _views_fall_short(dense_coverage, cfg: SensingConfig) -> bool:
    """The rule's test on the dense views' coverage (``needs_manipulation``)."""
    return bool(np.asarray(dense_coverage) < cfg.c_max - DENSE_MARGIN)


# Candidate scenes come in blocks of the set's size; a set whose rule rejects more than this
# many blocks' worth stops with an error instead of sampling on (about 1 in 10 is rejected on
# the default generator).
MAX_BLOCKS = 8


def evaluation_scenes(k_scene, k_prompt, scene_cfg, n: int, cfg: SensingConfig | None = None,
                      backend: str = "auto", rule: bool = True, log=None):
    """The evaluation's ``n`` scenes and prompts (``lgas evaluate``, Table I): -> (scenes (a
    batch of n), tasks (list of ``tasks.Task``), stats dict).

    Block 0 is ``sample_scenes(k_scene, scene_cfg, n)`` with ``make_task`` prompts from
    ``fold_in(k_prompt, i)``, the set without the rule. With ``rule`` (default), a scene of it
    that ``needs_manipulation`` rejects, or that has no object to ask about, gives its place
    to the next accepted candidate of block b = 1, 2, ... (scenes from ``fold_in(k_scene, b)``,
    prompts from ``fold_in(fold_in(k_prompt, b), i)``), in order: the accepted scenes of block
    0 keep their places, and the same key gives the same set. stats: candidates tried,
    rejected because views alone reach c_max (``rejected_views``) or for want of a prompt
    (``rejected_prompt``), each kept scene's dense-view coverage (``dense_coverage``) and
    source (block, index), and every candidate's (block, index, coverage, accepted)
    (``tried``).
    """
    cfg = SensingConfig() if cfg is None else cfg
    log = log or (lambda m: None)
    block0 = sample_scenes(k_scene, scene_cfg, n)
    if not rule:
        return block0, make_tasks(k_prompt, block0, n, cfg.grid, backend), dict(rule=False)
    load_parser(backend)
    kept, tasks, dense, source = [], [], [], []
    stats = dict(rule=True, candidates=0, rejected_views=0, rejected_prompt=0)
    want = []  # places of block 0 whose scene was rejected, in order
    tried = []  # (block, index, dense coverage or None without a prompt, accepted)
    for b in range(MAX_BLOCKS + 1):
        if b and not want:
            break
        scenes = block0 if b == 0 else sample_scenes(jax.random.fold_in(k_scene, b), scene_cfg,
                                                     n)
        kp = k_prompt if b == 0 else jax.random.fold_in(k_prompt, b)
        for i in range(n):
            if b and not want:
                break
            place = i if b == 0 else want[0]
            stats["candidates"] += 1
            sc = scenes[i]
            try:
                t = make_task(jax.random.fold_in(kp, i), sc, cfg.grid, backend, place)
                cov = float(dense_views_coverage(sc, t.roi.box, t.roi.mask, cfg)[0])
                accept = _views_fall_short(cov, cfg)
                stats["rejected_views"] += not accept
            except PromptError:
                stats["rejected_prompt"] += 1
                cov, accept = None, False
            tried.append((b, i, cov, accept))
            if not accept:
                if b == 0:
                    want.append(i)
                continue
            if b:
                want.pop(0)
            kept.append((place, sc)), tasks.append(t), dense.append(cov), source.append((b, i))
        if b == 0:
            log(f"scene set: {n - len(want)} of {n} scenes kept, {len(want)} to replace")
    if want:
        raise RuntimeError(f"the evaluation's scene rule rejected too many candidates: "
                           f"{len(want)} of {n} places unfilled after {stats['candidates']} "
                           f"(needs_manipulation, paper §III-E)")
    order = np.argsort([p for p, _ in kept])
    scenes = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs),
                                    *[kept[j][1] for j in order])
    stats.update(dense_coverage=[dense[j] for j in order], source=[source[j] for j in order],
                 tried=tried)
    return scenes, [tasks[j] for j in order], stats
