"""SensingConfig.manipulation: removals by the arm, or idealized (paper §V as written).

"ideal" takes any selected visible object out of the scene, with no grasp test and no placement
search, whatever ``arm.grasp`` and ``arm.relocation`` say; max_removals_per_view still bounds a phase.
"""

import jax
import numpy as np
import pytest

import lgas_jax as lg
from lgas_jax._src.arm.robot_time import RobotTimeModel
from lgas_jax._src.evaluation.runner import run_episode
from lgas_jax._src.interface.cli import main as cli_main
from lgas_jax._src.interface.cli.errors import UsageError
from lgas_jax._src.interface.cli.evaluate import config_from_args
from lgas_jax._src.planning.config import SensingConfig

FAST_ROBOT = RobotTimeModel(plan_motions=False)
GRID = lg.GridConfig(voxel=0.04)
CFG = SensingConfig(
    c_max=0.95, max_views=2, max_removals_per_view=2, min_block_score=0.25, grid=GRID,
    cam=lg.CameraConfig(width=40, height=24))
RANDOM = lg.load_method("Random", dict(mpc=lg.MPCConfig(num_uniform=32, iterations=1,
                                                         num_samples=16, num_elites=8)))


def test_manipulation_is_validated_and_recorded():
    assert SensingConfig().manipulation == "arm"
    with pytest.raises(ValueError, match="manipulation must be one of"):
        SensingConfig(manipulation="hand")
    # an arm run's summary stays as it was (journals of earlier runs resume); ideal says so
    assert "manipulation" not in SensingConfig().to_dict()
    assert SensingConfig(manipulation="ideal").to_dict()["manipulation"] == "ideal"


@pytest.mark.parametrize("command", ["evaluate", "demo"])
def test_manipulation_flag(command):
    p = cli_main.build_parser()
    assert p.parse_args([command]).manipulation == "arm"
    args = p.parse_args([command, "--manipulation", "ideal"])
    assert args.manipulation == "ideal"
    if command == "evaluate":
        assert config_from_args(args).manipulation == "ideal"
        assert config_from_args(p.parse_args([command])).manipulation == "arm"
    with pytest.raises(UsageError, match="--manipulation"):
        p.parse_args([command, "--manipulation", "magic"])


@pytest.mark.slow  # two episode compiles: minutes on 2 shared cores
def test_ideal_takes_every_selected_object():
    """With the Franka Hand and relocation on the board only, the arm could take few objects;
    "ideal" takes each one the policy selects out of the scene: the same episode, bit for bit,
    as no grasp test with every object taken out."""
    cfg = CFG.replace(arm=lg.ArmConfig(gripper=lg.gripper("franka_hand"), relocation="shelf"),
                      manipulation="ideal")
    scene = lg.sample_scenes(jax.random.PRNGKey(3), n=1)[0]
    text, _, _ = lg.make_prompt(jax.random.PRNGKey(4), scene, grid=GRID)
    key = jax.random.PRNGKey(9)
    ideal = run_episode(key, scene, text, RANDOM, cfg=cfg, images=False, robot=FAST_ROBOT)
    ref = run_episode(key, scene, text, RANDOM, cfg=CFG.replace(arm=lg.ArmConfig(grasp=None, relocation="staging")),
                      images=False, robot=FAST_ROBOT)
    for a, b in zip(jax.tree_util.tree_leaves(ideal.record), jax.tree_util.tree_leaves(ref.record)):
        np.testing.assert_array_equal(a, b)
    rec = ideal.record
    assert ideal.objects_moved > 0
    assert not np.asarray(rec.grasp_skipped).any() and int(rec.place_tries) == 0
    removed = np.asarray(rec.step_removed)[: int(rec.n_steps)]
    active = np.asarray(rec.step_active)[: int(rec.n_steps)]
    views = np.asarray(rec.step_view)[: int(rec.n_steps)]
    for s, k in enumerate(removed):
        if k >= 0:  # out of the scene from its removal to the end of the phase
            phase = (views == views[s]) & (np.arange(len(views)) >= s)
            assert not active[phase, k].any()
    # the staging area's bound still holds
    assert np.all(np.asarray(rec.removals) <= cfg.max_removals_per_view)
