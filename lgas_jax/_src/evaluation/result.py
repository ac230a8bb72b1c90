"""An episode as the user sees it: ``EpisodeResult`` from the jitted core's ``EpisodeRecord``,
and the images of every step re-rendered from it. Host-side (NumPy), one scene at a time.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from lgas_jax._src.sensing import render as render_lib
from lgas_jax._src.planning.config import SensingConfig
from lgas_jax._src.arm.robot_time import ROBOT, RobotTimeModel, episode_robot_seconds
from lgas_jax._src.scene.gripper import REFUSAL_REASONS
from lgas_jax._src.scene.scene import Scene

if TYPE_CHECKING:  # episode.py builds results from its records: it imports this module
    from lgas_jax._src.planning.episode import EpisodeRecord


@dataclass
class EpisodeResult:
    """One episode as the user sees it (docs/DESIGN.md, "Data flow"). Steps as in EpisodeRecord, n = n_steps.

    success: coverage >= c_max within max_views viewpoints; objects_moved: removals (each also
    restored; an object removed at two viewpoints counts twice); distinct_objects_moved: how
    many different objects were removed at least once; unique_viewpoints: planned viewpoints
    (v0 excluded); coverage0: after v0; coverage (n,): ROI coverage after each step; views
    (n_views, 6); step_view (n,): viewpoint index of each step; removed (n,): slot removed just
    before the step's image (-1: the step is a new viewpoint); removed_per_view: slots removed
    at each viewpoint, in order; images: [I^0, I^1, ..., I^n] rgb (H, W, 3) uint8, or [] when
    not rendered;
    planning_seconds: wall time of the jitted core (compile excluded, in compile_seconds, 0 when
    cached); parse_seconds: prompt parsing and grounding; robot_seconds: the episode's arm
    motions planned with RRT-Connect and timed under the joint limits, plus constants for the
    gripper and the captures (robot_time.py); robot_breakdown: its parts, "failed" (motions that
    could not be planned, each in "plans" with why); grasp_skipped: objects the removal policy
    would have taken but the arm could not grasp then; refusals: {reason: objects} for each of
    ``REFUSAL_REASONS`` (why an object the policy wanted was not taken: a grasp refused for
    reach, collision, width or no face, or no place found); grasp_skipped_standing,
    refusals_standing: the same counted only over objects never removed in the episode (an
    object refused at one decision -- a neighbour in the way -- and taken at a later one is a
    refusal that did not stand: these are the objects the policy wanted that the arm could not
    take at all); roi: the Roi; command: the parsed
    Command (None if an Roi was given); record: the raw EpisodeRecord (NumPy);
    no_reachable_view: planned viewpoints for which the search found no view the arm can take
    (the camera went back to v0; ``note`` then says so); scene: the Scene the episode ran on
    (as given, every object in place; ``scene_at`` needs it).
    """

    method: str
    prompt: str
    success: bool
    objects_moved: int
    distinct_objects_moved: int
    unique_viewpoints: int
    coverage0: float
    final_coverage: float
    coverage: np.ndarray
    views: np.ndarray
    v0: np.ndarray
    step_view: np.ndarray
    removed: np.ndarray
    removed_per_view: list
    planning_seconds: float
    compile_seconds: float
    parse_seconds: float
    robot_seconds: float
    robot_breakdown: dict
    grasp_skipped: int = 0
    refusals: dict = field(default_factory=dict)
    grasp_skipped_standing: int = 0
    refusals_standing: dict = field(default_factory=dict)
    roi: object = None
    command: object = None
    record: EpisodeRecord | None = None
    images: list = field(default_factory=list)
    no_reachable_view: int = 0

    @property
    def note(self) -> str:
        """Why the episode ended without success when the arm is the reason, else ''."""
        if self.success or self.no_reachable_view == 0:
            return ""
        if self.no_reachable_view == self.unique_viewpoints:
            return ("no feasible viewpoint (with the arm: one it can reach, collision-free on what "
                    "it has seen) was found for this ROI; the camera stayed at the overview")
        return (f"{self.no_reachable_view} of {self.unique_viewpoints} planned viewpoints found no "
                "feasible view (one the arm can reach); the camera went back to the overview")
    scene: Scene | None = None

    def scene_at(self, s: int) -> Scene:
        """The Scene as it stood when step s's image (I^{s+1}; 0 <= s < n_steps) was taken:
        objects relocated earlier in the same viewpoint's removal phase at the spot they were
        put (``placements``: on the board, or on the side table turned with the hand), staged
        ones inactive (records made before the side table), every other object where it stood.
        The overview I^0 saw ``scene`` itself."""
        if self.scene is None or self.record is None:
            raise ValueError("this EpisodeResult has no scene or record; build it with "
                             "result_from_record(..., scene=scene) (run_episode does)")
        n = len(self.removed)
        if not (isinstance(s, (int, np.integer)) and 0 <= s < n):
            raise ValueError(f"step must be an integer in [0, {n}), got {s!r}")
        from lgas_jax._src.arm.placement import turn_quat

        pos = np.array(self.scene.obj_pos, np.float32)
        quat = np.array(self.scene.obj_quat, np.float32)
        turns = getattr(self.record, "step_place_turn", None)
        for t in range(s + 1):  # this viewpoint's removals so far (restored at each new one)
            k = int(self.removed[t])
            if self.step_view[t] == self.step_view[s] and k >= 0:
                pos[k] = self.record.step_place[t]
                if turns is not None and float(turns[t]) != 0.0:
                    quat[k] = np.asarray(turn_quat(jnp.asarray(quat[k]), float(turns[t])))
        return self.scene.replace(obj_pos=jnp.asarray(pos), obj_quat=jnp.asarray(quat),
                                  active=jnp.asarray(self.record.step_active[s], bool))

    @property
    def placements(self) -> list:
        """One dict per removal step: step (its index), view (viewpoint index), slot, and
        where the object went -- ``to`` (3,) its new centre, on the board or on the side table
        (``where``: "board" | "table"; ``turn``: its turn about the vertical, rad), None only
        when nothing was found (records made before the side table: staged out of the scene) --
        with ``from`` (3,), where it stood, and ``q`` (2, 7), the arm's pre-place and place
        joint angles (zeros without an arm)."""
        out, rec = [], self.record
        if rec is None:
            return out
        pos0 = None if self.scene is None else np.asarray(self.scene.obj_pos)
        for t, k in enumerate(self.removed):
            if k < 0:
                continue
            staged = not bool(rec.step_active[t][k])
            table = getattr(rec, "step_place_table", None)
            on_table = table is not None and bool(table[t])
            turn = getattr(rec, "step_place_turn", None)
            out.append(dict(step=t, view=int(self.step_view[t]), slot=int(k),
                            to=None if staged else np.asarray(rec.step_place[t]).copy(),
                            where=None if staged else ("table" if on_table else "board"),
                            turn=0.0 if turn is None else float(turn[t]),
                            q=np.asarray(rec.step_place_q[t]).copy(),
                            **{"from": None if pos0 is None else pos0[k].copy()}))
        return out

    @property
    def placement_failures(self) -> int:
        """Place searches that found no place (on the board or the side table, as the relocation
        mode allows): the object stayed, and the policy took the next one."""
        return 0 if self.record is None else int(self.record.place_failed)

    def with_robot_time(self, breakdown: dict) -> "EpisodeResult":
        """This result with the robot time ``breakdown`` (``episode_robot_seconds``'s dict,
        e.g. from a ``RobotTimePool``) of an episode run with ``robot_time=False``."""
        return dataclasses.replace(self, robot_seconds=float(breakdown["total"]),
                                   robot_breakdown=breakdown)

    @property
    def total_seconds(self) -> float:
        """Prompt parsing + planning (wall) + robot time (planned arm motions)."""
        return self.parse_seconds + self.planning_seconds + self.robot_seconds


def never_removed(rec) -> np.ndarray:
    """(K,) bool of ONE scene's record: slots that no step of the episode removed."""
    removed = np.asarray(rec.step_removed)[:int(rec.n_steps)]
    out = np.ones(np.asarray(rec.grasp_skipped).shape[-1], bool)
    out[removed[removed >= 0]] = False
    return out


def refusal_counts(rec, standing: bool = False) -> dict:
    """{reason: objects refused for it} of ONE scene's record, every REFUSAL_REASONS key (all
    0 for a record made before reasons were kept); standing: only objects never removed in the
    episode (``never_removed``)."""
    refused = getattr(rec, "refused", None)
    if refused is None:
        return {r: 0 for r in REFUSAL_REASONS}
    refused = np.asarray(refused)
    if standing:
        refused = refused & never_removed(rec)[:, None]
    n = refused.sum(0)
    return {r: int(n[i]) for i, r in enumerate(REFUSAL_REASONS)}


def result_from_record(rec: EpisodeRecord, v0, method: str, prompt: str = "",
                       robot: RobotTimeModel = ROBOT, *, scene: Scene,
                       robot_breakdown: dict | None = None, gripper=None,
                       **extra) -> EpisodeResult:
    """EpisodeResult (without images) from ONE scene's record (arrays or NumPy); ``scene``
    is the episode's scene (its arm motions are planned for the robot time with ``gripper``,
    None: the default preset, unless ``robot_breakdown`` gives ``episode_robot_seconds``'s
    result already)."""
    rec = jax.tree_util.tree_map(np.asarray, rec)
    nv, ns = int(rec.n_views), int(rec.n_steps)
    views = rec.views[:nv]
    step_view, removed = rec.step_view[:ns], rec.step_removed[:ns]
    per_view = [[int(s) for s in removed[(step_view == i) & (removed >= 0)]] for i in range(nv)]
    rt = (episode_robot_seconds(scene, rec, v0, robot, gripper) if robot_breakdown is None
          else robot_breakdown)
    return EpisodeResult(
        method=method, prompt=prompt, success=bool(rec.success),
        objects_moved=int(rec.objects_moved),
        distinct_objects_moved=int(np.unique(removed[removed >= 0]).size), unique_viewpoints=nv,
        coverage0=float(rec.coverage0), final_coverage=float(rec.coverage),
        coverage=rec.step_coverage[:ns].copy(), views=views.copy(), v0=np.asarray(v0),
        step_view=step_view.copy(), removed=removed.copy(), removed_per_view=per_view,
        planning_seconds=float(extra.pop("planning_seconds", 0.0)),
        compile_seconds=float(extra.pop("compile_seconds", 0.0)),
        parse_seconds=float(extra.pop("parse_seconds", 0.0)), robot_seconds=rt["total"],
        robot_breakdown=rt, grasp_skipped=int(np.asarray(rec.grasp_skipped).sum()),
        refusals=refusal_counts(rec),
        grasp_skipped_standing=int((np.asarray(rec.grasp_skipped) & never_removed(rec)).sum()),
        refusals_standing=refusal_counts(rec, standing=True), record=rec,
        no_reachable_view=int(np.sum(~np.isfinite(rec.plan_score[:nv]))), scene=scene, **extra)


def episode_shots(scene: Scene, result: EpisodeResult) -> list:
    """What the camera saw at I^0, I^1, ..., I^n, from the record: (the scene with the objects
    present, view (6,), viewpoint index (-1 = v0), slot removed just before (-1 = none))."""
    rec = result.record
    if result.scene is None:
        result = dataclasses.replace(result, scene=scene)
    shots = [(scene, np.asarray(result.v0), -1, -1)]
    for s in range(int(rec.n_steps)):
        vi = int(rec.step_view[s])
        shots.append((result.scene_at(s), np.asarray(rec.views[vi]), vi,
                      int(rec.step_removed[s])))
    return shots


def episode_images(scene: Scene, result: EpisodeResult, cfg: SensingConfig) -> list:
    """[I^0, I^1, ..., I^n]: re-render what the camera saw at every step (``episode_shots``),
    at ``cfg.cam``."""
    return [np.asarray(render_lib.render(sc, view, cfg.cam).rgb)
            for sc, view, _, _ in episode_shots(scene, result)]


def episode_belief(scene: Scene, result: EpisodeResult, cfg: SensingConfig, depths=None):
    """The belief S^n after the episode (a VoxelState on cfg.grid): every image of
    ``episode_shots`` integrated as the episode did (I^0 only with cfg.integrate_overview),
    from ``depths`` (1 + n_steps (H, W) z-depths the caller rendered already), else the
    frames the episode kept (cfg.keep_frames), else re-rendered at cfg.cam without sensor
    noise (for a noisy episode that is the belief a perfect sensor would have built)."""
    from lgas_jax._src.sensing.voxels import init_grid, integrate

    rec = result.record
    kept = depths is not None or getattr(rec, "frame_depth", None) is not None
    depths = rec.frame_depth if depths is None and kept else depths
    step = jax.jit(integrate, static_argnums=(3, 4))
    state = init_grid(scene, cfg.grid)
    zero_free = cfg.sensor_noise is None or not kept
    for i, (sc, view, _, _) in enumerate(episode_shots(scene, result)):
        if i == 0 and not cfg.integrate_overview:
            continue
        depth = depths[i] if kept else render_lib.render_jit(sc, view, cfg.cam).depth
        state = step(state, depth, view, cfg.cam, zero_free)
    return state
