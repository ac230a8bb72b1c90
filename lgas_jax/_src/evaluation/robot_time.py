"""Modelled robot execution time of an episode (camera moves, pick-and-place, restores).

The paper's Table I reports wall time on a real Franka arm with RRT-Connect; we have no robot,
so robot time is modelled with constants of a Franka-like arm carrying the camera in hand at a
cautious speed in a confined shelf (values below, in ``ROBOT``):

* camera move to a new viewpoint: ``move_fixed_s`` (motion planning with RRT-Connect, start and
  stop, settling before the shot) + straight-line camera travel / ``move_speed``;
* every image (each new viewpoint and each re-observation after a removal): ``capture_s``;
* each removal: ``pick_place_s`` -- from the viewpoint to the object, grasp, lift, carry it to
  the staging area outside the ROI, release, and return the camera to the same viewpoint
  (Alg. 2 line 14 observes again from v^{t-1});
* each restore at the end of a removal phase (Alg. 2 line 17): ``restore_s`` -- fetch the object
  from the staging area and put it back where it stood.

Failed episodes are charged for what they did. Host-side NumPy on one episode's record.
"""

from __future__ import annotations


import numpy as np
from flax import struct

from lgas_jax._src.runtime.checks import check_number


@struct.dataclass
class RobotTimeModel:
    """Constants of the modelled robot (seconds, metres per second)."""

    move_fixed_s: float = struct.field(pytree_node=False, default=3.0)
    move_speed: float = struct.field(pytree_node=False, default=0.25)
    capture_s: float = struct.field(pytree_node=False, default=0.5)
    pick_place_s: float = struct.field(pytree_node=False, default=12.0)
    restore_s: float = struct.field(pytree_node=False, default=10.0)

    def __post_init__(self):
        for name in ("move_fixed_s", "capture_s", "pick_place_s", "restore_s"):
            check_number("RobotTimeModel", name, getattr(self, name), 0, unit="s")
        check_number("RobotTimeModel", "move_speed", self.move_speed, 0, lo_open=True,
                     unit="m/s")

    def to_dict(self) -> dict:
        return dict(move_fixed_s=self.move_fixed_s, move_speed=self.move_speed,
                    capture_s=self.capture_s, pick_place_s=self.pick_place_s,
                    restore_s=self.restore_s)


ROBOT = RobotTimeModel()


def robot_seconds(v0, views, removals, model: RobotTimeModel = ROBOT) -> dict:
    """Modelled robot time of one episode.

    v0: (6,) overview viewpoint (where the camera starts); views: (n, 6) planned viewpoints in
    visiting order; removals: (n,) objects removed in each viewpoint's phase (each also
    restored). Returns seconds: {"move", "capture", "pick_place", "restore", "total"}.
    """
    v0 = np.asarray(v0, np.float64).reshape(6)
    views = np.asarray(views, np.float64).reshape(-1, 6)
    removals = np.asarray(removals, np.int64).reshape(-1)
    if removals.shape[0] != views.shape[0]:
        raise ValueError(f"removals ({removals.shape[0]}) must give one count per view "
                         f"({views.shape[0]})")
    if np.any(removals < 0):
        raise ValueError("removal counts must be >= 0")
    path = np.concatenate([v0[None, :3], views[:, :3]])
    dist = np.linalg.norm(np.diff(path, axis=0), axis=-1)
    n_rem = int(removals.sum())
    out = dict(move=float(len(views) * model.move_fixed_s + dist.sum() / model.move_speed),
               capture=float((len(views) + n_rem) * model.capture_s),
               pick_place=float(n_rem * model.pick_place_s),
               restore=float(n_rem * model.restore_s))
    out["total"] = float(sum(out.values()))
    return out
