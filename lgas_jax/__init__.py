"""lgas_jax: language-guided active sensing of confined, cluttered shelves, in JAX.

The public API; the implementation lives in ``lgas_jax._src``. spaCy is imported only by the
language functions, and MuJoCo only by the physics names (``to_mjx``, ``settle_*``,
``world_poses``) on first use, so the numeric core and the robot session import on a host
without them.
"""

from lgas_jax._src.arm.collision import arm_in_collision
from lgas_jax._src.arm.feasibility import sample_reachable_views, view_feasible
from lgas_jax._src.arm.grasp import GraspConfig, GraspSet, grasp_candidates, graspable
from lgas_jax._src.arm.gripper import (GRIPPER_NAMES, REFUSAL_REASONS, ArmConfig, Gripper,
                                       can_hold, gripper)
from lgas_jax._src.arm.ik import view_ik
from lgas_jax._src.arm.kinematics import arm_forward, link_poses
from lgas_jax._src.arm.motion import ArmScene, MotionConfig, MotionPlan, plan_motion
from lgas_jax._src.arm.placement import PlacementConfig, find_placement
from lgas_jax._src.data.datagen import SampleConfig, make_samples
from lgas_jax._src.data.samples import (DatasetError, Samples, check_dataset, generate_dataset,
                                        load_split)
from lgas_jax._src.evaluation.result import EpisodeResult
from lgas_jax._src.evaluation.runner import run_episode
from lgas_jax._src.geometry.camera import (CameraConfig, camera_pose, camera_rays,
                                           look_at_rotation, project)
from lgas_jax._src.interface.glb import export_glb
from lgas_jax._src.interface.plots.episode import coverage_figure, episode_figures, images_figure
from lgas_jax._src.interface.plots.scene import scene_figure
from lgas_jax._src.language import (DIRECTIONS, Command, PromptError, Ref, Request, Roi, describe,
                                    ground, make_prompt, make_request, parse_prompt, roi_box,
                                    roi_for, roi_from_prompt, roi_mask, roi_region)
from lgas_jax._src.models.checkpoint import load_checkpoint, load_scorenet
from lgas_jax._src.models.nets import NetConfig, ROIScoreNet, ScoreNet
from lgas_jax._src.models.predict import predict_coverage, viewpoint_scorer
from lgas_jax._src.models.training import TrainConfig, fit
from lgas_jax._src.planning.blocking import (blocking_order, blocking_order_padded,
                                             blocking_scores, object_points)
from lgas_jax._src.planning.config import MethodConfig, SensingConfig
from lgas_jax._src.planning.gmm import REGISTRY as OPTIMIZERS
from lgas_jax._src.planning.gmm import (GMMState, MPCConfig, cem_mpc, get_optimizer, gmm_mpc,
                                        random_search)
from lgas_jax._src.planning.methods import load as load_method
from lgas_jax._src.planning.methods import register as register_method
from lgas_jax._src.planning.methods import METHODS, Method
from lgas_jax._src.robot.bag import Bag, BagError, BagFrame, read_bag
from lgas_jax._src.robot.detections import Detection
from lgas_jax._src.robot.frames import FrameError, Intrinsics, SessionError
from lgas_jax._src.robot.recording import (Recording, RecordingError, Replay, load_recording,
                                           record_episode, replay, replay_mismatches,
                                           save_recording)
from lgas_jax._src.robot.session import SensingSession
from lgas_jax._src.runtime.distributed import make_mesh
from lgas_jax._src.runtime.fileio import DiskFullError, FolderBusyError
from lgas_jax._src.scene.arm_model import IKConfig
from lgas_jax._src.scene.catalog import CATALOG, COLOR_NAMES, Item
from lgas_jax._src.scene.mjcf import scene_to_mjcf
from lgas_jax._src.scene.scene import (Scene, SceneConfig, default_scene, make_scene, sample_scene,
                                       sample_scenes)
from lgas_jax._src.sensing.noise import SENSOR_PRESETS, SensorNoise, apply_sensor_noise
from lgas_jax._src.sensing.render import Render, render
from lgas_jax._src.sensing.views import (ViewConfig, feasible, initial_viewpoint,
                                         sample_feasible_views, search_bounds)
from lgas_jax._src.sensing.voxels import (GridConfig, VoxelState, coverage, init_grid, integrate,
                                          interior_mask, observe, voxel_centers)

__version__ = "0.1.0"

# the public names (README lists them; tests/test_api.py checks): the imports above, the
# lazily loaded evaluation and physics names below
__all__ = ["__version__", "apply_sensor_noise", "arm_forward", "arm_in_collision", "ArmConfig",
           "ArmScene", "Bag", "BagError", "BagFrame", "blocking_order", "blocking_order_padded",
           "blocking_scores", "camera_pose", "camera_rays", "CameraConfig", "can_hold", "CATALOG",
           "cem_mpc", "check_dataset", "COLOR_NAMES", "Command", "coverage", "coverage_figure",
           "DatasetError", "default_scene", "describe", "Detection", "DIRECTIONS", "DiskFullError",
           "episode_figures", "EpisodeResult", "EvalResult", "evaluate", "evaluate_into",
           "export_glb", "feasible", "find_placement", "fit", "FolderBusyError", "FrameError",
           "generate_dataset", "get_optimizer", "gmm_mpc", "GMMState", "grasp_candidates",
           "graspable", "GraspConfig", "GraspSet", "GridConfig", "gripper", "Gripper",
           "GRIPPER_NAMES", "ground", "IKConfig", "images_figure", "init_grid",
           "initial_viewpoint", "integrate", "interior_mask", "Intrinsics", "Item", "link_poses",
           "load_checkpoint", "load_method", "load_recording", "load_scorenet", "load_split",
           "look_at_rotation", "make_mesh", "make_prompt", "make_request", "make_samples",
           "make_scene", "Method", "MethodConfig", "METHODS", "MotionConfig", "MotionPlan",
           "MPCConfig", "NetConfig", "object_points", "observe", "OPTIMIZERS", "parse_prompt",
           "PlacementConfig", "plan_motion", "predict_coverage", "project", "PromptError",
           "random_search", "read_bag", "record_episode", "Recording", "RecordingError", "Ref",
           "REFUSAL_REASONS", "register_method", "render", "Render", "replay", "Replay",
           "replay_mismatches", "Request", "Roi", "roi_box", "roi_for", "roi_from_prompt",
           "roi_mask", "roi_region", "ROIScoreNet", "run_episode", "sample_feasible_views",
           "sample_reachable_views", "sample_scene", "sample_scenes", "SampleConfig", "Samples",
           "save_recording", "Scene", "scene_figure", "scene_to_mjcf", "SceneConfig", "ScoreNet",
           "search_bounds", "SensingConfig", "SensingSession", "SENSOR_PRESETS", "SensorNoise",
           "SessionError", "settle_mjx", "settle_mujoco", "SettleReport", "to_mjx", "TrainConfig",
           "view_feasible", "view_ik", "ViewConfig", "viewpoint_scorer", "voxel_centers",
           "VoxelState", "world_poses"]


_PHYSICS = ("SettleReport", "settle_mjx", "settle_mujoco", "to_mjx", "world_poses")


def __getattr__(name):
    # evaluate is loaded on first use, so ``python -m lgas_jax._src.evaluation.evaluate`` (which
    # imports this package first) runs its module cleanly as a script
    if name in ("evaluate", "evaluate_into", "EvalResult"):
        from lgas_jax._src.evaluation import evaluate as _evaluate

        return getattr(_evaluate, name)
    if name in _PHYSICS:  # MuJoCo is needed for the simulator only, not on a robot
        from lgas_jax._src.scene import physics as _physics

        return getattr(_physics, name)
    raise AttributeError(f"module 'lgas_jax' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + ["evaluate", "EvalResult", *_PHYSICS])
