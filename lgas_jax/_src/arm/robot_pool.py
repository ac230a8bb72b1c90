"""Robot time of many episodes in worker processes, beside the episodes on the device.

An episode's robot time (``robot_time.robot_seconds``) plans every arm motion with RRT-Connect
and MuJoCo collision checks: host work in Python that holds the GIL, about 3 s an episode on one
CPU core, longer than the episode's planning on the device. ``RobotTimePool`` solves an
episode's configurations here (``episode_motions``: one batched ``view_ik``) and plans the
motions in spawned worker processes (one per CPU core by default), so that the evaluation's
episodes and the robot time of the episodes before them run at once. Every motion is seeded
(``RobotTimeModel.seed``), so a worker times an episode as this process would.

The workers are spawned, never forked (the parent runs JAX's threads), with JAX on the CPU (they
use none of it; no accelerator memory is taken) and without the caller's ``__main__``: they need
only this library, and re-running the caller's script in each, as spawning does, would repeat
its work (or fail in a script without a main guard).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import sys
import types

import jax
import numpy as np

from lgas_jax._src.arm.robot_time import (ROBOT, RobotTimeModel, episode_motions,
                                                 episode_robot_seconds, robot_seconds)


def default_workers(model: RobotTimeModel = ROBOT) -> int:
    """Worker processes when none are asked for: one per usable CPU core, none (this process)
    for unplanned robot time (``plan_motions=False``: straight segments, microseconds)."""
    if not model.plan_motions:
        return 0
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@contextlib.contextmanager
def _spawn_environment():
    """While workers start: JAX on the CPU in them, and no ``__main__`` to re-import."""
    main = sys.modules.get("__main__")
    platforms = os.environ.get("JAX_PLATFORMS")
    sys.modules["__main__"] = types.ModuleType("__main__")
    os.environ["JAX_PLATFORMS"] = "cpu"
    try:
        yield
    finally:
        if main is not None:
            sys.modules["__main__"] = main
        if platforms is None:
            os.environ.pop("JAX_PLATFORMS", None)
        else:
            os.environ["JAX_PLATFORMS"] = platforms


class _Done:
    """A result computed in this process, with the interface of ``AsyncResult``."""

    def __init__(self, value):
        self._value = value

    def ready(self) -> bool:
        return True

    def get(self):
        return self._value


class RobotTimePool:
    """``submit(scene, rec, v0)`` -> a handle whose ``get()`` is ``episode_robot_seconds``'s
    dict; ``ready()`` says whether it is done. workers: processes (0: every episode is timed
    in ``submit``, in this process). Use as a context manager (the workers end on exit)."""

    def __init__(self, model: RobotTimeModel = ROBOT, workers: int | None = None):
        if workers is None:
            workers = default_workers(model)
        if not isinstance(workers, (int, np.integer)) or workers < 0:
            raise ValueError(f"robot-time workers must be a non-negative integer, got "
                             f"{workers!r}")
        self.model, self.workers = model, int(workers)
        self._pool = None
        if self.workers:
            with _spawn_environment():  # multiprocessing.Pool starts every worker here
                self._pool = multiprocessing.get_context("spawn").Pool(self.workers)

    def submit(self, scene, rec, v0, gripper=None):
        """Time ONE scene's episode record (NumPy or arrays; ``v0`` its overview (6,)), with
        ``gripper`` on the flange (None: the default preset)."""
        if self._pool is None:
            return _Done(episode_robot_seconds(scene, rec, v0, self.model, gripper))
        q_v0, q_views, phases = episode_motions(scene, rec, v0, gripper=gripper)  # JAX here
        scene = jax.tree_util.tree_map(np.asarray, scene)  # pickled to the worker
        return self._pool.apply_async(robot_seconds, (scene, q_v0, q_views, phases, self.model,
                                                      None, gripper))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
