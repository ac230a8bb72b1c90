"""Static settings of the sensing pipeline (paper Alg. 2, §V): the episode's rules
(``SensingConfig``) and a method's own planner settings (``MethodConfig``).

Everything here is static (``pytree_node=False``): both are jit static arguments of the episode,
and changing any field recompiles it.
"""

from __future__ import annotations

from flax import struct

from lgas_jax._src.arm.config import ArmConfig
from lgas_jax._src.geometry.camera import CameraConfig
from lgas_jax._src.runtime.checks import check_choice, check_int, check_number, check_type
from lgas_jax._src.planning.gmm import MPCConfig
from lgas_jax._src.models.predict import check_trunk_dtype
from lgas_jax._src.sensing.noise import SensorNoise
from lgas_jax._src.sensing.views import ViewConfig
from lgas_jax._src.sensing.voxels import GridConfig

# IG and Oracle score each candidate by casting rays / rendering it, hundreds of times more work
# per candidate than the ScoreNet head: they get a smaller GMM-MPC budget (S + M*B = 96 + 2*48 =
# 192 candidates per decision instead of 3500) and low-resolution cameras (same field of view).
CHEAP_MPC = MPCConfig(num_uniform=96, num_components=7, iterations=2, num_samples=48,
                      num_elites=16)
IG_CAMERA = CameraConfig(width=32, height=18)
ORACLE_CAMERA = CameraConfig(width=64, height=36)


@struct.dataclass
class MethodConfig:
    """A sensing method's own settings (planning/methods.py: each entry's ``default_config``).

    mpc: its GMM-MPC budget (None: the episode's ``SensingConfig.mpc``); score_cam: the camera
    its scorer casts rays (IG) or renders (Oracle) with; ig_step: IG's ray-march step, in
    voxels; trunk_dtype: "float32" or "bfloat16": the learned scorers' 3D-CNN trunk computes in
    this dtype (weights cast at each decision; features and head stay float32).
    """

    mpc: MPCConfig | None = struct.field(pytree_node=False, default=None)
    score_cam: CameraConfig | None = struct.field(pytree_node=False, default=None)
    ig_step: float = struct.field(pytree_node=False, default=0.5)
    trunk_dtype: str = struct.field(pytree_node=False, default="float32")

    def __post_init__(self):
        own = "MethodConfig"
        check_type(own, "mpc", self.mpc, MPCConfig, optional=True)
        check_type(own, "score_cam", self.score_cam, CameraConfig, optional=True)
        check_number(own, "ig_step", self.ig_step, 0.05, 1.0, unit="voxels")
        check_trunk_dtype(self.trunk_dtype, "MethodConfig.trunk_dtype")


# How removed objects leave the scene: by the arm, or idealized (paper §V as written).
MANIPULATIONS = ("arm", "ideal")


@struct.dataclass
class SensingConfig:
    """The rules of one episode (Alg. 2); a method's own settings are its ``MethodConfig``.

    c_max: ROI coverage that ends the episode with success (paper: 0.8);
    max_views: most planned viewpoints (paper: 8; the overview v0 is not counted, the robot
    already stands there); max_removals_per_view: most objects removed in one viewpoint's
    removal phase, i.e. the staging area's capacity: removed objects wait there until the
    scene is restored after the phase (Alg. 2 line 17). The paper gives no number; we assume
    a staging area that holds 3 objects, the same bound as the training data's 0-3 removals.
    None = every object slot (unlimited: then one viewpoint plus removals of everything in
    view nearly always reaches c_max, and no method can fail);
    min_block_score: the max-heap's minimum threshold, in metres (eq. 4 sums segment lengths
    over an object's voxel points; on 2 cm voxels a score below ~1 m freed < 0.2% of the ROI
    in a calibration on random scenes; the sum scales with 1/voxel^2 if the grid changes);
    min_visible_points: voxelized points an object needs in
    the current frame to count as visible (ignores one-pixel slivers);
    revisit_radius (m), revisit_angle_deg: a candidate viewpoint whose camera lies within
    revisit_radius of the overview's or of a viewpoint already taken, looking within
    revisit_angle_deg of its direction, is not a new viewpoint -- the scene is restored after
    each removal phase, so it would see again what was seen -- and GMM-MPC may not pick it
    (the paper counts unique viewpoints; a scorer's error must not make the robot return to
    the same spot). revisit_radius 0 turns this off;
    min_removal_gain, near_view_radius (m), near_view_angle_deg: an object whose latest removal
    gained less than min_removal_gain ROI coverage (a fraction: 0.005 = 0.5 coverage points) is
    not removed at a later viewpoint whose camera lies within near_view_radius of that removal's
    and looks within near_view_angle_deg of its direction: the blocking score (eq. 4) does not
    know what is already observed, so without this rule VB picks the same blockers from every
    nearby viewpoint again, for nothing. 0.35 m and 45 deg: the viewpoints of one shelf side
    (its interior is about 1.1 m wide) whose sight lines mostly cross the same ROI part.
    min_removal_gain 0 turns this off (the literal Alg. 2);
    integrate_overview: True (default): observe(v^0) of Alg. 2 line 3 also updates the belief,
    so S^0 holds the overview's depth -- as in the training data (datagen: every situation
    starts from the belief after v0), so the nets see what they were trained on. False: S^0 =
    empty set and c = 0 (line 1 read literally; I^0 only goes to the user; at least one
    viewpoint is planned).
    grid, cam, views: voxel grid, the robot's camera, viewpoint limits;
    mpc: GMM-MPC budget of a method whose ``MethodConfig.mpc`` is None (the ScoreNet methods);
    sensor_noise: None (default): perfect depth and masks; a ``SensorNoise``: every frame the
    episode integrates passes through that sensor model (sensing/noise.py; the Oracle's scoring
    renders stay perfect, it is an upper bound);
    keep_frames: False (default); True: the episode also returns the depth and segmentation of
    every image it took (EpisodeRecord.frame_depth / frame_seg, (1 + S, H, W)), which
    ``record_episode`` stores as they were. A re-render outside the episode's compiled program
    can differ from them by a float ulp (XLA fuses the renderer with its neighbours there), enough
    to flip a voxel now and then; a recording to replay step by step keeps the frames. Costs
    (1 + S) x H x W x 8 bytes per episode.
    arm: the ``ArmConfig`` (arm/config.py): the gripper on the flange (``arm.gripper``, its
    TCP, capsules and camera mount reach every arm test); grasp: a ``GraspConfig`` (default):
    an object can be removed only when the arm can grasp it now (arm.grasp); None: any visible
    object can be taken out (no arm; for comparison); relocation: where a removed object goes
    (Alg. 2 lines 12-13, "a feasible region outside the ROI"). "shelf_or_staging" (default): to
    a spot on the shelf board outside the ROI (arm/placement.py, searched with ``placement``),
    where it stands and occludes until the restoration puts it back, or, when the board has
    none, out of the shelf to the side table beside it. "shelf": the board only; an object
    with no spot stays, and the policy takes the next one. "staging": always out of the shelf
    to the side table, where it neither occludes nor is seen (without an arm, grasp None:
    out of the scene, no place search). ``max_removals_per_view``
    bounds the removals of one phase.
    manipulation: "arm" (default): removals are the arm's, as ``arm`` says; "ideal": the
    paper's §V evaluation as written -- any selected visible object is taken out of the scene,
    with no grasp test and no placement search; ``arm.grasp`` and ``arm.relocation`` are then
    ignored, ``max_removals_per_view`` still bounds a phase, and the viewpoints are still the
    arm's.
    """

    c_max: float = struct.field(pytree_node=False, default=0.8)
    max_views: int = struct.field(pytree_node=False, default=8)
    max_removals_per_view: int | None = struct.field(pytree_node=False, default=3)
    min_block_score: float = struct.field(pytree_node=False, default=1.0)
    min_visible_points: int = struct.field(pytree_node=False, default=3)
    revisit_radius: float = struct.field(pytree_node=False, default=0.10)
    revisit_angle_deg: float = struct.field(pytree_node=False, default=15.0)
    min_removal_gain: float = struct.field(pytree_node=False, default=0.005)
    near_view_radius: float = struct.field(pytree_node=False, default=0.35)
    near_view_angle_deg: float = struct.field(pytree_node=False, default=45.0)
    integrate_overview: bool = struct.field(pytree_node=False, default=True)
    grid: GridConfig = struct.field(pytree_node=False, default_factory=GridConfig)
    cam: CameraConfig = struct.field(pytree_node=False, default_factory=CameraConfig)
    views: ViewConfig = struct.field(pytree_node=False, default_factory=ViewConfig)
    mpc: MPCConfig = struct.field(pytree_node=False, default_factory=MPCConfig)
    sensor_noise: SensorNoise | None = struct.field(pytree_node=False, default=None)
    keep_frames: bool = struct.field(pytree_node=False, default=False)
    arm: ArmConfig = struct.field(pytree_node=False, default_factory=ArmConfig)
    manipulation: str = struct.field(pytree_node=False, default="arm")

    def __post_init__(self):
        own = "SensingConfig"
        check_number(own, "c_max", self.c_max, 0.0, 1.0, lo_open=True)
        check_int(own, "max_views", self.max_views, 1, 64)
        if self.max_removals_per_view is not None:
            check_int(own, "max_removals_per_view", self.max_removals_per_view, 0, 256)
        for name, hi in (("revisit_radius", 1.0), ("revisit_angle_deg", 180.0),
                         ("min_removal_gain", 1.0), ("near_view_radius", 2.0),
                         ("near_view_angle_deg", 180.0)):
            check_number(own, name, getattr(self, name), 0, hi)
        check_number(own, "min_block_score", self.min_block_score, 0)
        check_int(own, "min_visible_points", self.min_visible_points, 1)
        for name in ("integrate_overview", "keep_frames"):
            check_type(own, name, getattr(self, name), bool)
        for name, typ in (("grid", GridConfig), ("cam", CameraConfig), ("views", ViewConfig),
                          ("mpc", MPCConfig)):
            check_type(own, name, getattr(self, name), typ)
        check_type(own, "sensor_noise", self.sensor_noise, SensorNoise, optional=True)
        check_type(own, "arm", self.arm, ArmConfig)
        check_choice(own, "manipulation", self.manipulation, MANIPULATIONS)

    def removals_per_view(self, num_slots: int) -> int:
        """The removal-phase bound for a scene with ``num_slots`` object slots."""
        r = self.max_removals_per_view
        return num_slots if r is None else min(int(r), num_slots)

    def to_dict(self) -> dict:
        """A JSON-ready summary (for result files)."""
        m = lambda c: dict(num_uniform=c.num_uniform, num_components=c.num_components,  # noqa
                           iterations=c.iterations, num_samples=c.num_samples,
                           num_elites=c.num_elites, init_sigma=c.init_sigma,
                           min_sigma=c.min_sigma)
        cam = lambda c: dict(width=c.width, height=c.height, hfov_deg=c.hfov_deg)  # noqa
        return dict(c_max=self.c_max, max_views=self.max_views,
                    max_removals_per_view=self.max_removals_per_view,
                    min_block_score=self.min_block_score,
                    min_visible_points=self.min_visible_points,
                    revisit_radius=self.revisit_radius, revisit_angle_deg=self.revisit_angle_deg,
                    min_removal_gain=self.min_removal_gain,
                    near_view_radius=self.near_view_radius,
                    near_view_angle_deg=self.near_view_angle_deg,
                    integrate_overview=self.integrate_overview,
                    voxel=self.grid.voxel, grid_extent=list(self.grid.extent),
                    cam=cam(self.cam), mpc=m(self.mpc), reach=self.views.reach,
                    sensor_noise=None if self.sensor_noise is None
                    else self.sensor_noise.to_dict(),
                    **self.arm.to_dict(),
                    # arm runs record as before, so their journals resume
                    **({} if self.manipulation == "arm" else
                       dict(manipulation=self.manipulation)))
