"""An episode as the user sees it: ``EpisodeResult`` from the jitted core's ``EpisodeRecord``,
and the images of every step re-rendered from it. Host-side (NumPy), one scene at a time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import jax
import numpy as np

from lgas_jax._src.sensing import render as render_lib
from lgas_jax._src.planning.config import SensingConfig
from lgas_jax._src.evaluation.robot_time import ROBOT, RobotTimeModel, episode_robot_seconds
from lgas_jax._src.scene.scene import Scene

if TYPE_CHECKING:  # episode.py builds results from its records: it imports this module
    from lgas_jax._src.planning.episode import EpisodeRecord


@dataclass
class EpisodeResult:
    """One episode as the user sees it (docs/DESIGN.md, "Data flow"). Steps as in EpisodeRecord, n = n_steps.

    success: coverage >= c_max within max_views viewpoints; objects_moved: removals (each also
    restored); unique_viewpoints: planned viewpoints (v0 excluded); coverage0: after v0;
    coverage (n,): ROI coverage after each step; views (n_views, 6); step_view (n,): viewpoint
    index of each step; removed (n,): slot removed just before the step's image (-1: the step
    is a new viewpoint); removed_per_view: slots removed at each viewpoint, in order;
    images: [I^0, I^1, ..., I^n] rgb (H, W, 3) uint8, or [] when not rendered;
    planning_seconds: wall time of the jitted core (compile excluded, in compile_seconds, 0 when
    cached); parse_seconds: prompt parsing and grounding; robot_seconds: the episode's arm
    motions planned with RRT-Connect and timed under the joint limits, plus constants for the
    gripper and the captures (robot_time.py); robot_breakdown: its parts, "failed" (motions that
    could not be planned, each in "plans" with why); grasp_skipped: objects the removal policy
    would have taken but the arm could not grasp then; roi: the Roi; command: the parsed
    Command (None if an Roi was given); record: the raw EpisodeRecord (NumPy);
    no_reachable_view: planned viewpoints for which the search found no view the arm can take
    (the camera went back to v0; ``note`` then says so).
    """

    method: str
    prompt: str
    success: bool
    objects_moved: int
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

    @property
    def total_seconds(self) -> float:
        """Prompt parsing + planning (wall) + robot time (planned arm motions)."""
        return self.parse_seconds + self.planning_seconds + self.robot_seconds


def result_from_record(rec: EpisodeRecord, v0, method: str, prompt: str = "",
                       robot: RobotTimeModel = ROBOT, *, scene: Scene, **extra) -> EpisodeResult:
    """EpisodeResult (without images) from ONE scene's record (arrays or NumPy); ``scene``
    is the episode's scene (its arm motions are planned for the robot time)."""
    rec = jax.tree_util.tree_map(np.asarray, rec)
    nv, ns = int(rec.n_views), int(rec.n_steps)
    views = rec.views[:nv]
    step_view, removed = rec.step_view[:ns], rec.step_removed[:ns]
    per_view = [[int(s) for s in removed[(step_view == i) & (removed >= 0)]] for i in range(nv)]
    rt = episode_robot_seconds(scene, rec, v0, robot)
    return EpisodeResult(
        method=method, prompt=prompt, success=bool(rec.success),
        objects_moved=int(rec.objects_moved), unique_viewpoints=nv,
        coverage0=float(rec.coverage0), final_coverage=float(rec.coverage),
        coverage=rec.step_coverage[:ns].copy(), views=views.copy(), v0=np.asarray(v0),
        step_view=step_view.copy(), removed=removed.copy(), removed_per_view=per_view,
        planning_seconds=float(extra.pop("planning_seconds", 0.0)),
        compile_seconds=float(extra.pop("compile_seconds", 0.0)),
        parse_seconds=float(extra.pop("parse_seconds", 0.0)), robot_seconds=rt["total"],
        robot_breakdown=rt, grasp_skipped=int(np.asarray(rec.grasp_skipped).sum()), record=rec,
        no_reachable_view=int(np.sum(~np.isfinite(rec.plan_score[:nv]))), **extra)


def episode_shots(scene: Scene, result: EpisodeResult) -> list:
    """What the camera saw at I^0, I^1, ..., I^n, from the record: (the scene with the objects
    present, view (6,), viewpoint index (-1 = v0), slot removed just before (-1 = none))."""
    rec = result.record
    shots = [(scene, np.asarray(result.v0), -1, -1)]
    for s in range(int(rec.n_steps)):
        vi = int(rec.step_view[s])
        shots.append((scene.with_active(rec.step_active[s]), np.asarray(rec.views[vi]), vi,
                      int(rec.step_removed[s])))
    return shots


def episode_images(scene: Scene, result: EpisodeResult, cfg: SensingConfig) -> list:
    """[I^0, I^1, ..., I^n]: re-render what the camera saw at every step (``episode_shots``),
    at ``cfg.cam``."""
    return [np.asarray(render_lib.render(sc, view, cfg.cam).rgb)
            for sc, view, _, _ in episode_shots(scene, result)]
