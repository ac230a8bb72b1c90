"""Robot execution time of an episode from planned arm motions (paper §III-F, Table I).

The paper's Table I times a Franka arm that moves with RRT-Connect. Here every motion of the
episode is planned with ``arm.motion`` (RRT-Connect, MuJoCo collision checks on the exported
scene with the objects present at that moment) and timed under the joint limits; only the
gripper actions and the image captures are constants (``RobotTimeModel``). The motions:

* camera moves: from v0's configuration to each planned viewpoint's, in order (``view_ik``);
* each removal (pick and place): viewpoint -> pre-grasp -> grasp, close the gripper, the
  pull-out (``arm.grasp``), back to the pre-grasp, then to the place the episode chose on the
  board or the side table (its pre-place and place configurations,
  ``EpisodeRecord.step_place_q``), open, back to the pre-place -- or, for a record without a
  place (made before the side table, or without the arm), to the staging configuration beside
  the robot (``stage_q``, outside any shelf), open -- and back to the viewpoint to capture
  again (Alg. 2 line 14); a relocated object stands at its new place in the checks from then
  on (turned with the hand on the table);
* each restore after a removal phase (line 17), last removed first: -> pre-place -> place (or
  -> staging), close -> pre-place -> pre-grasp -> grasp (the object's old place), open ->
  pre-grasp.

The grasp of a removed object is the one the episode chose (``EpisodeRecord.step_grasp``). The
object in the hand -- carried, or between the fingers while they approach, close, open and
leave -- is left out of the collision checks (its own sweep is not checked). A motion
that cannot be planned -- no IK for a viewpoint, a start or goal in collision, RRT-Connect out
of time -- is counted in ``failed`` and listed in ``plans``; it adds the straight joint-space
duration (a lower bound) so the total stays a number, and the episode row says how many failed.
``RobotTimeModel(plan_motions=False)`` times every motion as that straight segment without
planning or collision checks: a lower bound for quick runs (no OMPL, no MuJoCo model).
Host-side (NumPy, OMPL, MuJoCo) on one episode's record.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from lgas_jax._src.arm.motion import MotionConfig
from lgas_jax._src.runtime.checks import check_number, check_type

# Staging configuration: the arm turned to its left (+y), hand low beside the base, where the
# shelf (front face 0.30 m or more ahead, +x) never is.
STAGE_Q = (1.5708, 0.35, 0.0, -2.2, 0.0, 2.55, 0.785)


@dataclasses.dataclass(frozen=True)
class RobotTimeModel:
    """What robot time is made of: planned motions (``motion``) and constants (seconds).

    capture_s: one image (each new viewpoint and each re-observation after a removal);
    grasp_s: close the gripper on an object; release_s: open it; stage_q: the staging
    configuration (7,) where removed objects wait; seed: RRT-Connect's seed (per motion it is
    seed + the motion's index, so an episode's time is reproducible); plan_motions: False
    times each motion as the straight joint-space segment, unplanned (a lower bound, fast).
    """

    capture_s: float = 0.5
    grasp_s: float = 1.0
    release_s: float = 0.7
    stage_q: tuple = STAGE_Q
    motion: MotionConfig = MotionConfig()
    seed: int = 0
    plan_motions: bool = True

    def __post_init__(self):
        for name in ("capture_s", "grasp_s", "release_s"):
            check_number("RobotTimeModel", name, getattr(self, name), 0, unit="s")
        if len(self.stage_q) != 7 or not all(math.isfinite(v) for v in self.stage_q):
            raise ValueError(f"RobotTimeModel.stage_q must be 7 finite joint angles, got "
                             f"{self.stage_q!r}")
        check_type("RobotTimeModel", "motion", self.motion, MotionConfig, error=TypeError)
        check_type("RobotTimeModel", "plan_motions", self.plan_motions, bool, error=TypeError)

    def to_dict(self) -> dict:
        out = dict(capture_s=self.capture_s, grasp_s=self.grasp_s, release_s=self.release_s,
                   stage_q=list(self.stage_q), seed=self.seed,
                   motion=dataclasses.asdict(self.motion))
        if not self.plan_motions:  # planned runs record as before, so their journals resume
            out["plan_motions"] = False
        return out


ROBOT = RobotTimeModel()


class _Timer:
    """Plans and times an episode's motions one after the other in one ArmScene."""

    def __init__(self, arm, model: RobotTimeModel):
        from lgas_jax._src.arm.motion import straight_duration

        self.arm, self.model = arm, model
        self.straight = straight_duration
        self.parts = dict(move=0.0, pick_place=0.0, restore=0.0, capture=0.0, gripper=0.0)
        self.plans, self.failed = [], 0

    def move(self, part, label, q_from, q_to, away=()):
        m = self.model
        q_from = None if q_from is None else np.asarray(q_from, np.float64)
        q_to = None if q_to is None else np.asarray(q_to, np.float64)
        if q_from is None or q_to is None:
            self.failed += 1
            self.plans.append(dict(label=label, status="no configuration", seconds=0.0,
                                   ok=False))
            return
        if self.arm is None:  # plan_motions False: the straight segment, unplanned
            secs = self.straight(q_from, q_to, m.motion)
            self.parts[part] += secs
            self.plans.append(dict(label=label, status="straight, not planned",
                                   seconds=float(secs), ok=True, waypoints=2))
            return
        plan = self.arm.plan(q_from, q_to, m.motion, m.seed + len(self.plans), tuple(away))
        secs = plan.duration if plan.ok else self.straight(q_from, q_to, m.motion)
        self.failed += 0 if plan.ok else 1
        self.parts[part] += secs
        self.plans.append(dict(label=label, status=plan.status, seconds=float(secs),
                               ok=bool(plan.ok), waypoints=int(len(plan.path))))

    def const(self, part, seconds):
        self.parts[part] += seconds


def robot_seconds(scene, q_v0, q_views, phases, model: RobotTimeModel = ROBOT, arm=None,
                  gripper=None) -> dict:
    """Robot time of one episode from planned motions (see the module doc).

    q_v0 (7,): the overview's configuration; q_views: one (7,) per planned viewpoint in
    visiting order (None where no IK was found); phases: per viewpoint, the removals made there
    in order, each (slot, q_pre (7,), q_grasp (7,), place), the q None where no grasp was
    found, place None (staged) or (pos (3,) the object's new centre, q_pre_place (7,),
    q_place (7,)[, quat (4,) its orientation there]); a removal may carry a fifth item, q_pull (7,): the grasp's pull-out, the
    first move with the object held. arm: an ``ArmScene`` of ``scene`` to reuse (unused without
    planning); gripper: the tool on the flange (None: the default preset).
    Returns {"move", "pick_place", "restore", "capture", "gripper", "total" (s), "failed"
    (motions not planned), "plans" (each motion: label, status, seconds, ok)}.
    """
    from lgas_jax._src.arm.motion import ArmScene

    if len(phases) != len(q_views):
        raise ValueError(f"phases ({len(phases)}) must give one list of removals per view "
                         f"({len(q_views)})")
    m = model
    if not m.plan_motions:
        arm = None
    elif arm is None:
        arm = ArmScene(scene, gripper=gripper)
    t = _Timer(arm, m)
    stage = np.asarray(m.stage_q, np.float64)
    origin = np.asarray(scene.obj_pos, np.float64)
    origin_quat = np.asarray(scene.obj_quat, np.float64)
    q = None if q_v0 is None else np.asarray(q_v0, np.float64)
    for i, (qv, removals) in enumerate(zip(q_views, phases)):
        qv = None if qv is None else np.asarray(qv, np.float64)
        t.move("move", f"view {i}", q, qv)
        q = qv if qv is not None else q
        t.const("capture", m.capture_s)
        away = []  # staged objects: out of the shelf, out of the checks
        for slot, pre, grasp, place, *pull in removals:
            held = away + [slot]
            pull = pull[0] if pull and pull[0] is not None else None
            t.move("pick_place", f"view {i}: to object {slot}", q, pre, away)
            t.move("pick_place", f"view {i}: approach {slot}", pre, grasp, held)
            t.const("gripper", m.grasp_s)
            if pull is not None:  # slide it out of its neighbours' way first
                t.move("pick_place", f"view {i}: pull out {slot}", grasp, pull, held)
                t.move("pick_place", f"view {i}: retreat {slot}", pull, pre, held)
            else:
                t.move("pick_place", f"view {i}: retreat {slot}", grasp, pre, held)
            if place is None:
                t.move("pick_place", f"view {i}: carry {slot}", pre, stage, held)
                t.const("gripper", m.release_s)
                away.append(slot)
                last = stage
            else:
                pos, pre_place, at_place = place[:3]
                t.move("pick_place", f"view {i}: carry {slot}", pre, pre_place, held)
                t.move("pick_place", f"view {i}: set down {slot}", pre_place, at_place, held)
                t.const("gripper", m.release_s)
                if arm is not None:
                    arm.move_object(slot, pos, place[3] if len(place) > 3 else None)
                t.move("pick_place", f"view {i}: leave {slot}", at_place, pre_place, held)
                last = pre_place
            t.move("pick_place", f"view {i}: back to view", last, q, away)
            t.const("capture", m.capture_s)
        cur = q
        for slot, pre, grasp, place, *_ in reversed(removals):  # line 17: put every object back
            if place is None:
                away.remove(slot)
                held = away + [slot]
                t.move("restore", f"view {i}: fetch {slot}", cur, stage, held)
                t.const("gripper", m.grasp_s)
                t.move("restore", f"view {i}: carry back {slot}", stage, pre, held)
            else:
                pos, pre_place, at_place = place[:3]
                held = away + [slot]
                t.move("restore", f"view {i}: fetch {slot}", cur, pre_place, away)
                t.move("restore", f"view {i}: pick up {slot}", pre_place, at_place, held)
                t.const("gripper", m.grasp_s)
                t.move("restore", f"view {i}: lift {slot}", at_place, pre_place, held)
                t.move("restore", f"view {i}: carry back {slot}", pre_place, pre, held)
            t.move("restore", f"view {i}: place {slot}", pre, grasp, held)
            t.const("gripper", m.release_s)
            if arm is not None:
                arm.move_object(slot, origin[slot], origin_quat[slot])
            t.move("restore", f"view {i}: leave {slot}", grasp, pre, held)
            cur = pre if pre is not None else cur
        q = cur
    out = dict(t.parts)
    out["total"] = float(sum(out.values()))
    out.update(failed=t.failed, plans=t.plans)
    return out


@functools.cache
def _grasp_fn():
    import jax

    from lgas_jax._src.arm.grasp import grasp_candidates

    return jax.jit(grasp_candidates, static_argnums=(2, 3))


def _grasp_jit(key, scene, gripper=None):
    return _grasp_fn()(key, scene, None, gripper)


def episode_motions(scene, rec, v0, key=None, gripper=None):
    """The configurations an episode's motions join: (q_v0, q_views, phases) for
    ``robot_seconds``, from ONE scene's record (NumPy or arrays).

    Viewpoints get ``view_ik`` on the true scene (one batched solve; None where it finds no
    collision-free posture). A removal's grasp is the record's ``step_grasp``; a record made
    without the arm in the loop (SensingConfig.arm.grasp None) has none, and the grasp is then
    solved here with the objects present at that step (None where the arm cannot grasp it).
    A relocated object's place is the record's ``step_place`` with ``step_place_q``; a record
    without place configurations (staged objects, or no arm in the loop) times the staging
    move instead.
    """
    import jax
    import jax.numpy as jnp

    from lgas_jax._src.arm.grasp import graspable
    from lgas_jax._src.arm.ik import view_ik
    from lgas_jax._src.arm.placement import turn_quat

    key = jax.random.PRNGKey(0) if key is None else key
    nv, ns = int(rec.n_views), int(rec.n_steps)
    # all max_views rows (unused ones repeat v0): one view_ik compile for every episode
    views = np.asarray(rec.views, np.float32).copy()
    views[nv:] = np.asarray(v0, np.float32)
    views = np.concatenate([np.asarray(v0, np.float32)[None], views])
    q, ok = (np.asarray(a) for a in view_ik(key, jnp.asarray(views), scene, gripper=gripper))
    qs = [q[i].astype(np.float64) if ok[i] else None for i in range(nv + 1)]
    phases = [[] for _ in range(nv)]
    grasps = None
    for s in range(ns):
        slot = int(rec.step_removed[s])
        if slot < 0:
            continue
        sg = np.asarray(rec.step_grasp[s], np.float64)
        pre, grasp = sg[0], sg[1]
        pull = sg[2] if len(sg) > 2 and np.any(sg[2]) else None  # older records: no pull-out
        if not np.any(grasp):  # no grasp in the record: solve it with what was present
            if grasps is None:
                grasps = _grasp_jit(jax.random.fold_in(key, 1), scene, gripper)
            active = np.asarray(rec.step_active[s - 1]) if s > 0 else np.asarray(scene.active)
            can, gq = graspable(grasps, scene, jnp.asarray(active))
            pre, grasp, pull = ((np.asarray(gq[slot, 0], np.float64),
                                 np.asarray(gq[slot, 1], np.float64),
                                 np.asarray(gq[slot, 2], np.float64))
                                if bool(can[slot]) else (None, None, None))
        place_q = np.asarray(rec.step_place_q[s], np.float64)
        turns = getattr(rec, "step_place_turn", None)
        quat = np.asarray(scene.obj_quat[slot], np.float64)
        if turns is not None and float(turns[s]) != 0.0:  # turned with the hand on the table
            quat = np.asarray(turn_quat(jnp.asarray(quat, jnp.float32), float(turns[s])),
                              np.float64)
        place = ((np.asarray(rec.step_place[s], np.float64), place_q[0], place_q[1], quat)
                 if bool(np.asarray(rec.step_active[s])[slot]) and np.any(place_q) else None)
        phases[int(rec.step_view[s])].append((slot, pre, grasp, place, pull))
    return qs[0], qs[1:], phases


def episode_robot_seconds(scene, rec, v0, model: RobotTimeModel = ROBOT, gripper=None) -> dict:
    """``robot_seconds`` of ONE scene's EpisodeRecord (see ``episode_motions``), with
    ``gripper`` on the flange (None: the default preset)."""
    q_v0, q_views, phases = episode_motions(scene, rec, v0, gripper=gripper)
    return robot_seconds(scene, q_v0, q_views, phases, model, gripper=gripper)
