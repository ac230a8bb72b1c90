"""A step-wise sensing session for a robot loop that owns no simulator (paper §V-B).

The robot drives; the session holds the belief S^t, the ROI and the last frame, and answers:

    s = SensingSession(shelf_lo, shelf_hi, intrinsics)          # shipped ROI-ScoreNet
    s.integrate(depth0, masks0, pose0, rgb=rgb0)                 # I^0, the overview
    s.set_prompt("show me behind the pink cylinder", detections)  # -> Roi (§III-B)
    while not s.done:
        view, pose = s.next_viewpoint(key)                       # Alg. 2 line 7 (GMM-MPC)
        ... move the camera to pose, capture ...
        s.integrate(depth, masks, pose)                          # line 8
        for obj in s.blocking_order(): ...                       # lines 9-16, eq. (4)

An object that vanished between two frames from the same pose was removed; what coverage that
frame gained is remembered, and ``blocking_order`` leaves out an object whose latest removal,
from a viewpoint near the last frame's, gained less than cfg.min_removal_gain (the simulated
episode's futile-removal rule, ``episode.futile_removals``).

It runs the simulator pipeline's own pieces: the belief update is ``voxels.integrate_rt`` (the
rule of ``integrate``), the object points ``blocking.object_points_rt``, the scores
``blocking_scores`` and ``blocking_order`` with the SensingConfig's thresholds, the plan
``planning.episode.plan_viewpoint`` over ROI-ScoreNet, the ROI ``language.roi_region``
grounded by ``language.ground_request`` over the detections (``language.labels``); a later
prompt may refer back to the last one ("now to its left", "the other one"). The grid is the
SensingConfig's (and must be the net's), anchored at the interior's front-bottom-centre like a simulated shelf's. Every input
is checked first; a refused call raises SessionError / FrameError / PromptError (all
ValueError) and leaves the session as it was.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from lgas_jax._src.planning.blocking import blocking_order, blocking_scores, object_points_rt
from lgas_jax._src.geometry.camera import camera_pose
from lgas_jax._src.language import (
    Roi, combine, ground_request, parse_prompt, roi_region)
from lgas_jax._src.language.ground import lazy_example
from lgas_jax._src.language.labels import labels_vocabulary
from lgas_jax._src.models.predict import grid_mismatch
from lgas_jax._src.planning.config import SensingConfig
from lgas_jax._src.planning.episode import futile_removals, plan_viewpoint
from lgas_jax._src.planning.methods import default_config
from lgas_jax._src.planning.scorers import SCORE_FUNCTIONS, Scorer
from lgas_jax._src.robot import detections as det_lib
from lgas_jax._src.robot.frames import Frame, Intrinsics, SessionError, check_frame
from lgas_jax._src.sensing.voxels import coverage, init_grid, integrate_rt


def _pose_view(pose) -> np.ndarray:
    """(6,) float32 viewpoint of a camera-to-world pose: its position and a point 1 m along the
    optical axis (the revisit and near-view tests read position and direction only)."""
    pose = np.asarray(pose, np.float32)
    return np.concatenate([pose[:3, 3], pose[:3, 3] + pose[:3, 2]])


@struct.dataclass
class _Shelf:
    """What the simulator's functions read of a Scene: the interior box (3,) + (3,), for
    ``roi_box`` the anchor's centre as obj_pos (1, 3), and for the arm's collision test on the
    belief the boards' thickness (m, the simulator's default: only the interior is measured)."""

    shelf_lo: jax.Array
    shelf_hi: jax.Array
    obj_pos: jax.Array
    board: float = struct.field(pytree_node=False, default=0.02)


# Intrinsics and voxel are static: baked in as constants exactly as the simulated episode bakes
# its CameraConfig, so that a replayed frame gives the simulated run's numbers bit for bit.
@functools.partial(jax.jit, static_argnames=("intr", "zero_is_free"))
def _integrate(state, depth, rotation, position, intr, zero_is_free):
    return integrate_rt(state, depth, rotation, position, intr.fx, intr.fy, intr.cx, intr.cy,
                        zero_is_free=zero_is_free)


@functools.partial(jax.jit, static_argnames=("intr", "voxel"))
def _points(depth, labels, rotation, position, origin, intr, voxel):
    return object_points_rt(depth, labels, rotation, position, intr, jnp.float32(voxel), origin)


_init_grid = jax.jit(init_grid, static_argnums=1)
_coverage = jax.jit(coverage)
_plan = jax.jit(plan_viewpoint, static_argnames=("scorer", "cfg"))


def _as_box(shelf_lo, shelf_hi):
    try:
        lo, hi = np.asarray(shelf_lo, np.float64), np.asarray(shelf_hi, np.float64)
    except (TypeError, ValueError):
        raise SessionError("shelf_lo and shelf_hi must be 3 numbers each") from None
    if lo.shape != (3,) or hi.shape != (3,):
        raise SessionError(f"shelf_lo and shelf_hi must have shape (3,), got {lo.shape} and "
                           f"{hi.shape}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))) or np.any(hi <= lo):
        raise SessionError(f"the shelf interior box needs finite lo < hi on every axis, got "
                           f"{lo.tolist()} and {hi.tolist()}")
    return lo.astype(np.float32), hi.astype(np.float32)


def _check_key(key):
    k = jnp.asarray(key)
    if not ((jnp.issubdtype(k.dtype, jax.dtypes.prng_key) and k.shape == ())
            or (k.dtype == jnp.uint32 and k.shape == (2,))):
        raise SessionError(f"key must be one jax.random key (PRNGKey or key), got dtype "
                           f"{k.dtype} shape {k.shape}")
    return k


class SensingSession:
    """Language-guided active sensing, one call per robot step (module doc).

    shelf_lo, shelf_hi: (3,) world-frame corners of the shelf interior (m; x = the opening,
    +x deeper, +z up); intrinsics: the depth camera's (fx, fy, cx, cy, width, height) as an
    Intrinsics, a CameraConfig, a dict or 6 numbers; cfg: SensingConfig (grid, viewpoint
    limits, GMM-MPC budget, c_max, blocking thresholds; its cam is not used); scorenet:
    (net, variables) of an ROIScoreNet for cfg.grid, default the shipped weights
    (``load_scorenet("roi")``), False: no planner (``next_viewpoint`` refuses);
    zero_depth: what a depth of 0 means: "invalid" (default, a real sensor: no information
    about the voxels behind the pixel) or "free" (a perfect simulator's "no return within
    range": the ray is free; replaying a noiseless simulated episode needs it).
    """

    def __init__(self, shelf_lo, shelf_hi, intrinsics, *, cfg: SensingConfig | None = None,
                 scorenet=None, zero_depth: str = "invalid"):
        cfg = SensingConfig() if cfg is None else cfg
        if not isinstance(cfg, SensingConfig):
            raise SessionError(f"cfg must be a SensingConfig, got {type(cfg).__name__}")
        if zero_depth not in ("invalid", "free"):
            raise SessionError(f"zero_depth must be 'invalid' or 'free', got {zero_depth!r}")
        self._zero_is_free = zero_depth == "free"
        lo, hi = _as_box(shelf_lo, shelf_hi)
        size, extent = hi - lo, np.asarray(cfg.grid.extent)
        if np.any(size > extent + 1e-6):
            raise SessionError(f"the shelf interior ({size.round(3).tolist()} m deep x wide x "
                               f"high) does not fit the voxel grid ({extent.tolist()} m); the "
                               "ScoreNets are trained for that grid")
        self._intr = Intrinsics.of(intrinsics)
        self._cfg = cfg
        self._scorer, self._variables = self._resolve_scorenet(scorenet, cfg)
        self._shelf = _Shelf(jnp.asarray(lo), jnp.asarray(hi), jnp.zeros((1, 3), jnp.float32))
        self._state = _init_grid(self._shelf, cfg.grid)
        self._frames: tuple[Frame, ...] = ()
        self._extents: dict = {}  # object id -> (lo, hi) box of its points so far
        self._roi: Roi | None = None
        self._command = None
        self._detections: tuple = ()
        self._coverages: list = []  # after each frame (None before a prompt)
        self._removals: dict = {}  # object id -> (viewpoint (6,), coverage gained), latest
        self.last_plan_score: float | None = None

    @staticmethod
    def _resolve_scorenet(scorenet, cfg):
        if scorenet is False:
            return None, None
        if scorenet is None:
            from lgas_jax._src.models.checkpoint import load_scorenet

            scorenet = load_scorenet("roi")
        try:
            net, variables = scorenet
        except (TypeError, ValueError):
            raise SessionError("scorenet must be (net, variables), None (the shipped weights) "
                               "or False (no planner)") from None
        if not getattr(net, "use_roi", False):
            raise SessionError(f"scorenet must be an ROIScoreNet, got {type(net).__name__}")
        why = grid_mismatch(net, cfg.grid)
        if why is not None:
            raise SessionError(f"ROIScoreNet: {why}: pass a SensingConfig with the net's grid")
        # the registry's "ours" planner: its score function and its own settings
        scorer = Scorer(fn=SCORE_FUNCTIONS["roi"], net=net, config=default_config("ours"))
        return scorer, variables

    # ---- what the session holds ------------------------------------------------------------
    @property
    def cfg(self) -> SensingConfig:
        return self._cfg

    @property
    def intrinsics(self) -> Intrinsics:
        return self._intr

    @property
    def shelf_box(self) -> np.ndarray:
        """(2, 3) float32 interior corners lo, hi."""
        return np.stack([np.asarray(self._shelf.shelf_lo), np.asarray(self._shelf.shelf_hi)])

    @property
    def state(self):
        """The belief S^t: a VoxelState on cfg.grid (labels -1/0/1/2)."""
        return self._state

    @property
    def roi(self) -> Roi | None:
        """The Roi of the prompt (anchor = the detection id), None before ``set_prompt``."""
        return self._roi

    @property
    def command(self):
        """The parsed prompt (a Command), None before ``set_prompt``."""
        return self._command

    @property
    def detections(self) -> tuple:
        return self._detections

    @property
    def frames(self) -> tuple:
        """Every integrated frame (Frame: depth m, ids, labels, pose, rgb), oldest first."""
        return self._frames

    @property
    def images(self) -> list:
        """The colour images of the frames so far (those given with rgb=), oldest first: the
        image set I_t the user is shown (paper §III-A)."""
        return [f.rgb for f in self._frames if f.rgb is not None]

    @property
    def coverage(self) -> float | None:
        """ROI coverage of the belief (eq. 1) in [0, 1]; None before ``set_prompt``."""
        if self._roi is None:
            return None
        return float(_coverage(self._state, self._roi.mask))

    @property
    def done(self) -> bool:
        """Coverage has reached cfg.c_max (False before a prompt)."""
        c = self.coverage
        return c is not None and c >= self._cfg.c_max

    # ---- the steps ---------------------------------------------------------------------------
    def integrate(self, depth, instance_masks, camera_pose, *, rgb=None) -> float | None:
        """Fuse one frame into the belief (Alg. 2 ``observe``); returns the new coverage.

        depth: (H, W) uint16 mm or float m, 0 = invalid; instance_masks: (H, W) int label
        image (id >= 0, negative = none) or {id: (H, W) bool}, without overlaps; camera_pose:
        (4, 4) camera-to-world, OpenCV axes; rgb: optional (H, W, 3) uint8, kept for
        ``images``. FrameError for a bad frame (the session is unchanged).
        """
        f = check_frame(depth, instance_masks, camera_pose, self._intr, rgb)
        rot, pos = jnp.asarray(f.pose[:3, :3]), jnp.asarray(f.pose[:3, 3])
        state = _integrate(self._state, jnp.asarray(f.depth), rot, pos, self._intr,
                           self._zero_is_free)
        extents = self._extents
        if f.ids.size:
            pts, obj = self._frame_points(f)
            extents = det_lib.update_extents(extents, pts, obj, f.ids)
        prev = self._frames[-1] if self._frames else None
        self._state, self._extents, self._frames = state, extents, self._frames + (f,)
        cov = self.coverage
        if prev is not None and np.array_equal(prev.pose, f.pose) and cov is not None \
                and self._coverages[-1] is not None:  # same pose, objects gone: removed
            gain = np.float32(cov) - np.float32(self._coverages[-1])  # as the episode's
            for k in set(prev.ids.tolist()) - set(f.ids.tolist()):
                self._removals[int(k)] = (_pose_view(f.pose), gain)
        self._coverages.append(cov)
        return cov

    def _frame_points(self, f: Frame):
        rot, pos = jnp.asarray(f.pose[:3, :3]), jnp.asarray(f.pose[:3, 3])
        return _points(jnp.asarray(f.depth), jnp.asarray(f.labels), rot, pos,
                       self._state.origin, self._intr, self._cfg.grid.voxel)

    def set_prompt(self, text, objects, *, backend: str = "auto", follow_up: bool = True) -> Roi:
        """Paper §III-B against the user's detections: parse ``text``, ground its anchor among
        ``objects`` (Detection / dicts with id, label, optional color and centre, or {id:
        label}), build the ROI from the anchor's centre (given, else estimated from its points
        so far) to the interior wall. Returns the Roi (anchor = detection id). PromptError for
        a prompt that names no / several / an unknown detection or gives an empty ROI;
        SessionError for bad detections. A new prompt replaces the old ROI; the belief stays.

        Every form of ``roi_from_prompt`` works ("the left blue bottle", "between A and B",
        "the back of the shelf"), and with follow_up (the default) a second prompt may refer
        to the last one: "now to its left" (the last anchor), "the other one" (its
        look-alike, same direction), "and behind the mug too" (the union of both ROIs).
        """
        dets = det_lib.check_detections(objects, *self.shelf_box)
        objs = det_lib.grounding_objects(dets, self._extents, self._cfg.grid.voxel)
        lo, hi = self.shelf_box
        example = lazy_example(objs, lo, hi)
        after = self._roi if follow_up else None
        if after is not None and after.anchor >= 0 and not any(o.slot == after.anchor
                                                               for o in objs):
            after = None  # the last anchor is not among these detections: nothing to refer to
        cmd = parse_prompt(text, backend=backend, vocabulary=labels_vocabulary(objs),
                           example=example, follow_up=after is not None)
        kind, anchors, directions = ground_request(objs, cmd, after, example)
        centres = np.stack([det_lib.anchor_centre(next(d for d in dets if d.id == a),
                                                  self._extents) for a in anchors]) \
            if anchors else np.zeros((0, 3), np.float32)
        roi = roi_region(self._shelf, kind, anchors, directions, self._cfg.grid,
                         centres=centres)
        self._roi = combine(after, roi) if cmd.additive and after is not None else roi
        self._command, self._detections = cmd, dets
        self._removals = {}  # the gains were of the old ROI
        if self._coverages:
            self._coverages[-1] = self.coverage
        return self._roi

    def blocking_scores(self) -> dict:
        """Eq. (4) over the last frame: {object id: (score in m, voxelized points seen)} of
        every object its instance masks show."""
        f = self._last_frame()
        if not f.ids.size:
            return {}
        pts, obj = self._frame_points(f)
        n = max(8, 1 << int(f.ids.size - 1).bit_length())  # few sizes, few compiles
        box = self._roi.box
        scores = np.asarray(blocking_scores(pts, obj, jnp.asarray(f.pose[:3, 3]),
                                            (box[0], box[1]), n))
        count = np.bincount(np.asarray(obj)[np.asarray(obj) >= 0], minlength=n)
        return {int(k): (float(scores[i]), int(count[i])) for i, k in enumerate(f.ids)}

    def blocking_order(self) -> list:
        """Object ids of the last frame to remove, most blocking first (Alg. 2 lines 9 / 15:
        the max heap of eq. 4): those with at least cfg.min_visible_points points and a score
        above cfg.min_block_score, ties to the lower id, less the futile ones (module doc).
        Empty: nothing blocks the ROI."""
        sc = self.blocking_scores()
        ids = sorted(sc)
        futile = self._futile(ids)
        s = np.asarray([sc[k][0] if sc[k][1] >= self._cfg.min_visible_points and not bad
                        else 0.0 for k, bad in zip(ids, futile)], np.float32)
        return [ids[i] for i in blocking_order(s, self._cfg.min_block_score)]

    def _futile(self, ids) -> list:
        """Per id: its latest removal, near the last frame's viewpoint, gained too little."""
        known = [k for k in ids if k in self._removals]
        if not known:
            return [False] * len(ids)
        views = jnp.asarray(np.stack([self._removals[k][0] for k in known]))
        gains = jnp.asarray(np.asarray([self._removals[k][1] for k in known], np.float32))
        bad = np.asarray(futile_removals(jnp.asarray(_pose_view(self._frames[-1].pose)), views,
                                         gains, self._cfg))
        flag = dict(zip(known, bad.tolist()))
        return [flag.get(k, False) for k in ids]

    def _visited(self):
        """(capacity, 6) viewpoints of the distinct frame poses so far (camera position, a
        point 1 m along the optical axis: the revisit test reads position and direction
        only), zero-padded to a few sizes (few compiles), and their number."""
        poses = []
        for f in self._frames:
            if not any(np.array_equal(f.pose, q) for q in poses):
                poses.append(f.pose)
        cap = max(16, 1 << max(len(poses) - 1, 0).bit_length())
        out = np.zeros((cap, 6), np.float32)
        for i, q in enumerate(poses):
            out[i] = _pose_view(q)
        return jnp.asarray(out), jnp.int32(len(poses))

    def _last_frame(self) -> Frame:
        if self._roi is None:
            raise SessionError("no ROI yet: call set_prompt(text, objects) first")
        if not self._frames:
            raise SessionError("no frame yet: integrate(depth, masks, pose) first")
        return self._frames[-1]

    def next_viewpoint(self, key):
        """Alg. 2 line 7: GMM-MPC over ROI-ScoreNet on the current belief (the trunk once, all
        candidates through the head), within the search box and feasibility rule of
        ``views`` (in front of the opening or in observed free space, within reach).
        Returns (view (6,) camera position + look-at point, pose (4, 4) camera-to-world,
        OpenCV) as NumPy float32. Candidates that repeat the viewpoint of a frame integrated
        so far (``episode.revisits``: cfg.revisit_radius / revisit_angle_deg) are excluded, as
        in the simulated episode. When no feasible candidate is found it is the overview
        viewpoint v0 and ``last_plan_score`` is -inf."""
        k = _check_key(key)
        if self._scorer is None:
            raise SessionError("this session has no planner (scorenet=False)")
        if self._roi is None:
            raise SessionError("no ROI yet: call set_prompt(text, objects) first")
        visited, n_visited = self._visited()
        view, score = _plan(k, self._shelf, self._state, self._roi.mask, self._variables,
                            scorer=self._scorer, cfg=self._cfg, visited=visited,
                            n_visited=n_visited)
        self.last_plan_score = float(score)
        return np.asarray(view, np.float32), np.asarray(camera_pose(view), np.float32)
