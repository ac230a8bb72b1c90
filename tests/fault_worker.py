"""One small generate / train / evaluate run into a folder, as its own process, for
test_faults.py to kill -9 at random moments and rerun.

    python tests/fault_worker.py generate OUT
    python tests/fault_worker.py train OUT DATA
    python tests/fault_worker.py evaluate OUT

It prints ``WORK`` on stdout when the imports are done and the run starts (the test draws its
kill moments after that), and what the library tells a rerun (resumed, rebuilt, fell back) on
stderr as ``LOG ...`` lines. The library calls are the ones the CLI makes, with sizes that
take seconds on a CPU: the synthetic samples of synthetic_data.py, its tiny net, and the
small sensing config of test_pipeline.py with the Random method.
"""

import os
import sys

os.environ.setdefault("JAX_PLATFORMS", "cpu")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

GEN_SAMPLES, GEN_SHARD, GEN_PER_SCENE = 480, 40, 4
TRAIN = dict(batch=16, epochs=5, patience=10)
EVAL_SCENES = 4


def _log(message: str) -> None:
    print(f"LOG {message}", file=sys.stderr, flush=True)


def generate(out: str) -> None:
    from lgas_jax._src.data.samples import generate_dataset
    from synthetic_data import make_synthetic

    def make_fn(key, i):
        return make_synthetic(key, GEN_SHARD, samples_per_scene=GEN_PER_SCENE,
                              scene_id_offset=i * GEN_SHARD // GEN_PER_SCENE)

    print("WORK", flush=True)
    generate_dataset(out, make_fn, GEN_SAMPLES, GEN_SHARD, seed=3, config={"voxel": 0.05},
                     progress=False, log=_log)


def train(out: str, data: str) -> None:
    from lgas_jax._src.models.training import TrainConfig, train_from_dir
    from synthetic_data import TINY_NET

    over = {k: v for k, v in TINY_NET.items() if k not in ("grid_shape", "voxel")}
    print("WORK", flush=True)
    train_from_dir(data, out, "roi", TrainConfig(**TRAIN), net_overrides=over, progress=False,
                   log=_log)


def small_sensing_config():
    """test_pipeline.py's CFG: 4 cm voxels, a 40x24 camera, small GMM-MPC budgets."""
    import lgas_jax as lg
    from lgas_jax._src.planning.config import SensingConfig

    return SensingConfig(
        c_max=0.95, max_views=3, max_removals_per_view=3, min_block_score=0.25,
        grid=lg.GridConfig(voxel=0.04), cam=lg.CameraConfig(width=40, height=24),
        mpc=lg.MPCConfig(num_uniform=64, iterations=2, num_samples=32, num_elites=16))


def small_random():
    """test_pipeline.py's Random: its own small GMM-MPC budget."""
    import lgas_jax as lg

    return lg.load_method("Random", dict(mpc=lg.MPCConfig(num_uniform=32, iterations=1,
                                                           num_samples=16, num_elites=8)))


def evaluate(out: str) -> None:
    import jax

    from lgas_jax._src.evaluation.evaluate import evaluate_into
    from lgas_jax._src.arm.robot_time import RobotTimeModel

    cfg = small_sensing_config()
    print("WORK", flush=True)
    evaluate_into(out, jax.random.PRNGKey(5), EVAL_SCENES, [small_random()], cfg=cfg, batch_size=1,
                  progress=False, log=_log, command="fault_worker evaluate",
                  robot=RobotTimeModel(plan_motions=False))  # the episodes, not the planner


if __name__ == "__main__":
    import jax

    from lgas_jax._src.interface.cli.main import compile_cache_dir

    cache = compile_cache_dir()  # as the CLI: reruns load what the first run compiled
    if cache:
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    {"generate": generate, "train": train, "evaluate": evaluate}[sys.argv[1]](*sys.argv[2:])
