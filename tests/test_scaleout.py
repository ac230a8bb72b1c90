"""Data parallelism over a device mesh: the same dataset and the same training on 4 devices.

This process started JAX with one CPU device, so the 4-device half runs in a subprocess with
``XLA_FLAGS=--xla_force_host_platform_device_count=4`` (tests/scaleout_worker.py) while this
process runs the identical jobs on one device; the results are compared here.
"""

import json
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

from lgas_jax._src.models import checkpoint as ckpt
from lgas_jax._src.runtime import distributed as D

HERE = os.path.dirname(os.path.abspath(__file__))
DEVICES = 4


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """(1-device results, 4-device results): the subprocess runs while this process works."""
    import scaleout_worker as W

    out4 = tmp_path_factory.mktemp("dev4")
    out1 = tmp_path_factory.mktemp("dev1")
    env = dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS=(
        os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={DEVICES}"
    ).strip())
    proc = subprocess.Popen([sys.executable, os.path.join(HERE, "scaleout_worker.py"),
                             str(out4), str(DEVICES)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        one = {"manifest": W.generate_job(out1 / "gen"), "train_meta": W.train_job(out1 / "train")}
        log, _ = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, log[-4000:]
    four = json.loads((out4 / "result.json").read_text())
    assert four["devices"] == DEVICES
    return (one, out1), (four, out4)


@pytest.mark.slow  # generation and training in two processes: minutes on 2 cores
def test_dataset_bit_identical_on_4_devices(runs):
    (one, _), (four, _) = runs
    m1, m4 = one["manifest"], four["manifest"]
    assert m1["complete"] and m4["complete"] and m1["counts"]["train"] > 0
    assert [s["sha256"] for s in m1["shards"]] == [s["sha256"] for s in m4["shards"]]
    assert m1 == m4  # same scene ids, splits and counts too


@pytest.mark.slow  # shares the 4-device run of the test above
def test_training_on_4_devices_matches_1(runs):
    (one, out1), (four, out4) = runs
    _, raw1 = ckpt.read_checkpoint(out1 / "train" / "epoch_0001")
    _, raw4 = ckpt.read_checkpoint(out4 / "train" / "epoch_0001")
    l1, l4 = jax.tree_util.tree_leaves(raw1), jax.tree_util.tree_leaves(raw4)
    assert len(l1) == len(l4) > 10
    for a, b in zip(l1, l4):  # params, BatchNorm statistics and Adam moments after 2 steps
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-5)
    v1, v4 = one["train_meta"]["val"], four["train_meta"]["val"]
    assert v1["rmse_points"] == pytest.approx(v4["rmse_points"], rel=1e-4)
    assert one["train_meta"]["devices"] == 1 and four["train_meta"]["devices"] == DEVICES


def test_one_device_helpers():
    mesh = D.make_mesh(1)
    assert mesh.axis_names == (D.AXIS,) and mesh.size == 1
    assert D.resolve_mesh() is None and D.resolve_mesh(mesh=mesh) is mesh
    with pytest.raises(ValueError, match="only 1"):
        D.make_mesh(2)
    with pytest.raises(ValueError, match="disagrees"):
        D.resolve_mesh(2, mesh)
    tree = {"a": np.arange(3.0), "b": np.ones((3, 2), np.int32)}
    padded, n = D.pad_batch(tree, 4)
    assert n == 3 and padded["a"].tolist() == [0, 1, 2, 2] and padded["b"].shape == (4, 2)
    with pytest.raises(ValueError, match="leading"):
        D.pad_batch(tree, 2)
    f = lambda x, w: x["a"] * w + x["b"].sum()  # noqa: E731
    got = D.map_sharded(f, tree, mesh, 2.0)
    np.testing.assert_array_equal(np.asarray(got), np.asarray(jax.vmap(f, (0, None))(tree, 2.0)))
    with pytest.raises(ValueError, match="in_axes"):
        D.sharded_vmap(f, mesh, 0)


def test_environment_detection():
    slurm = {"SLURM_JOB_ID": "7", "SLURM_STEP_NODELIST": "n[1-2]", "SLURM_NTASKS": "2",
             "SLURM_PROCID": "1", "SLURM_LOCALID": "0"}
    assert D.detect_environment(slurm) == "slurm"
    assert D.detect_environment(dict(slurm, SLURM_NTASKS="1")) is None  # salloc shell
    assert D.detect_environment({"JAX_COORDINATOR_ADDRESS": "h:1234", "JAX_NUM_PROCESSES": "2",
                                 "JAX_PROCESS_ID": "0"}) == "jax"
    assert D.detect_environment({"OMPI_MCA_orte_hnp_uri": "x", "OMPI_COMM_WORLD_SIZE": "4",
                                 "OMPI_COMM_WORLD_RANK": "3"}) == "ompi"
    assert D.detect_environment({}) is None
    assert D.maybe_initialize_distributed({}) is False  # single process: a no-op
    jax.devices()  # the backend runs (as in every test process) before the refusal below
    with pytest.raises(RuntimeError, match="before any JAX"):  # JAX already runs here
        D.maybe_initialize_distributed(slurm)


def test_generation_plan_keeps_the_1_device_chunks():
    """Every call covers whole 1-device chunks of batch_scenes scenes (see datagen._plan)."""
    from types import SimpleNamespace

    from lgas_jax._src.data.datagen import _plan

    devs = [SimpleNamespace(process_index=jax.process_index(), id=i) for i in range(4)]
    mesh = SimpleNamespace(size=4, devices=np.array(devs, dtype=object))
    assert _plan(11, 2, None) == [(0, 2, None), (2, 4, None), (4, 6, None), (6, 8, None),
                                  (8, 10, None), (10, 11, None)]
    plan = _plan(11, 2, mesh)  # 8 scenes on 4 devices, 2 padded, 1 alone on an idle device
    assert plan[:2] == [(0, 8, "mesh"), (8, 10, "mesh")] and plan[2][:2] == (10, 11)
    assert plan[2][2] is devs[1]
    assert _plan(16, 2, mesh) == [(0, 8, "mesh"), (8, 16, "mesh")]
    assert _plan(3, 4, mesh)[0][:2] == (0, 3) and len(_plan(3, 4, mesh)) == 1
