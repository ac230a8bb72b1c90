"""Shared fixtures. Tests run on the CPU; GPU-only tests are marked ``gpu`` and skipped here."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture(autouse=True, scope="session")
def no_persistent_cache_in_this_process():
    """CLI commands called in this process (``main([...])``) leave JAX's persistent compile
    cache off: turned on, every later compile of the session would be serialized into the
    user's cache folder (the tests that check the cache run ``lgas`` in a subprocess with their
    own folder)."""
    from lgas_jax._src.interface.cli import main as cli_main

    saved = cli_main._enable_compile_cache
    cli_main._enable_compile_cache = lambda: None
    yield
    cli_main._enable_compile_cache = saved


@pytest.fixture(autouse=True, scope="module")
def compiled_programs_freed_after_each_module():
    """Drop every compiled program when a test module ends. The suite compiles hundreds of
    programs (episodes with the arm among them); kept for the whole session, the test process
    segfaulted inside a later XLA compile on the 2-core CI machine (twice, at different
    tests); with this fixture the whole suite ran through. A later module that needs a
    program again compiles it again."""
    yield
    import gc

    from lgas_jax._src.evaluation.runner import clear_compiled

    clear_compiled()
    jax.clear_caches()
    gc.collect()


def pytest_collection_modifyitems(config, items):
    has_gpu = any(d.platform == "gpu" for d in jax.devices()) if os.environ.get(
        "JAX_PLATFORMS") != "cpu" else False
    skip = pytest.mark.skip(reason="needs a CUDA device")
    for item in items:
        if "gpu" in item.keywords and not has_gpu:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def scenes():
    """Twenty random scenes with the paper's ranges (one compile, shared)."""
    from lgas_jax._src.scene.scene import sample_scenes

    return sample_scenes(jax.random.PRNGKey(20261213), n=20)


@pytest.fixture(scope="session")
def small_episode():
    """(scene, key, cfg, EpisodeResult) of one small noisy episode on the embedded scene: 4 cm
    voxels, an 80x45 camera, the realsense sensor model, frames kept, random viewpoints with
    blocking-score removal (no net). Compiling it takes minutes on 2 CPU cores: slow tests."""
    import lgas_jax as lg
    from lgas_jax._src.evaluation.runner import run_episode
    from lgas_jax._src.planning.config import SensingConfig
    from lgas_jax._src.sensing.noise import SENSOR_PRESETS

    cfg = SensingConfig(c_max=0.95, max_views=3, max_removals_per_view=2, min_block_score=0.25,
                        grid=lg.GridConfig(voxel=0.04), cam=lg.CameraConfig(width=80, height=45),
                        sensor_noise=SENSOR_PRESETS["realsense"], keep_frames=True)
    scene, key = lg.default_scene(), jax.random.PRNGKey(11)
    res = run_episode(key, scene, "show me behind the purple cylinder", method="Random",
                      cfg=cfg, images=False)
    return scene, key, cfg, res
