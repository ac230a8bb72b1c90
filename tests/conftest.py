"""Shared fixtures. Tests run on the CPU; GPU-only tests are marked ``gpu`` and skipped here."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import pytest  # noqa: E402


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
