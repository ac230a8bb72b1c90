"""The multi-device half of test_scaleout.py, run in a subprocess with forced CPU host devices.

    XLA_FLAGS=--xla_force_host_platform_device_count=4 JAX_PLATFORMS=cpu \
        python tests/scaleout_worker.py OUT_DIR [DEVICES]

The main test process already started JAX with one device, so the mesh runs here. The same
jobs (``generate_job``, ``train_job``) run in the 1-device test process; this script writes
its results to OUT_DIR/result.json for the test to compare, and checks in-process that
``map_sharded`` equals ``jax.vmap`` and that bad device counts are refused.
"""

from __future__ import annotations

import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from lgas_jax._src.runtime import distributed  # noqa: E402
from lgas_jax._src.geometry.camera import CameraConfig  # noqa: E402
from lgas_jax._src.data.datagen import SampleConfig, generate  # noqa: E402
from lgas_jax._src.sensing.voxels import GridConfig  # noqa: E402

# small images, coarse voxels, one situation of two views per scene: a cheap compile
SAMPLE_CFG = SampleConfig(cam=CameraConfig(width=32, height=18), grid=GridConfig(voxel=0.05),
                          situations=1, views_per_situation=2, max_history=1, max_removed=1)


def generate_job(out_dir, devices=None) -> dict:
    """22 samples = 11 scenes in one shard, 2 scenes per device at a time: on 4 devices one
    full sharded call (8 scenes), one padded with whole chunks (2 real scenes) and a short
    chunk (1 scene) on a device of its own. Returns the manifest."""
    return generate(out_dir, 22, seed=3, cfg=SAMPLE_CFG, shard_size=22, batch_scenes=2,
                    progress=False, devices=devices)


def train_data():
    from lgas_jax._src.data import samples as S
    from synthetic_data import make_synthetic

    data = make_synthetic(jax.random.PRNGKey(5), 120)
    sp = S.split_scenes(data.scene_id, 0)
    return [data.take(np.isin(data.scene_id, sp[k])) for k in S.SPLITS]


def train_job(out_dir, devices=None) -> dict:
    """One epoch of the tiny net (batch 32: two or three steps); returns the best meta."""
    from lgas_jax._src.models.nets import NetConfig
    from lgas_jax._src.models.training import TrainConfig, fit
    from synthetic_data import TINY_NET

    train, val, test = train_data()
    cfg = TrainConfig(lr=3e-3, batch=32, epochs=1, patience=1, seed=1)
    return fit(train, val, out_dir, "roi", NetConfig(**TINY_NET), cfg, test=test,
               progress=False, devices=devices)


def _overview_rays(scene, cam):
    """Per-scene function for the map_sharded check (cheap to compile, with a batched dot):
    the overview camera's ray directions (H, W, 3)."""
    from lgas_jax._src.geometry.camera import camera_rays
    from lgas_jax._src.sensing.views import initial_viewpoint

    return camera_rays(initial_viewpoint(scene), cam)[1]


def check_map_sharded(devices: int) -> None:
    """map_sharded equals vmap: bitwise per device chunk (the 1-device program on the same
    instances), to float rounding against one vmap over the whole batch."""
    from lgas_jax._src.scene.scene import sample_scenes

    mesh = distributed.make_mesh(devices)
    n, per = 2 * devices - 1, 2  # not a multiple of the devices: padded to 2 per device
    scenes = sample_scenes(jax.random.PRNGKey(11), n=n)
    cam = SAMPLE_CFG.cam
    got = distributed.map_sharded(_overview_rays, scenes, mesh, cam=cam)
    assert got.shape == (n, cam.height, cam.width, 3), got.shape
    plain = jax.jit(jax.vmap(lambda s: _overview_rays(s, cam)))
    padded, _ = distributed.pad_batch(scenes, devices * per)
    chunks = np.concatenate([np.asarray(plain(jax.tree_util.tree_map(
        lambda x: x[a:a + per], padded))) for a in range(0, devices * per, per)])[:n]
    assert np.array_equal(np.asarray(got), chunks), "map_sharded differs from per-chunk vmap"
    whole = np.asarray(plain(scenes))
    np.testing.assert_allclose(np.asarray(got), whole, rtol=0, atol=1e-5)
    again = distributed.map_sharded(_overview_rays, scenes, None, cam=cam)  # no mesh: vmap
    np.testing.assert_array_equal(np.asarray(again), whole)
    full = distributed.map_sharded(_overview_rays, jax.tree_util.tree_map(
        lambda x: x[:devices], scenes), mesh, cam=cam)
    assert full.sharding.spec == distributed.batch_sharding(mesh).spec


def check_refusals(devices: int) -> None:
    for bad in (devices + 1, 0, 2.0):
        try:
            distributed.make_mesh(bad)
        except ValueError:
            continue
        raise AssertionError(f"make_mesh({bad!r}) did not raise")
    from lgas_jax._src.models.nets import NetConfig
    from lgas_jax._src.models.training import TrainConfig, fit
    from synthetic_data import TINY_NET

    train, val, _ = train_data()
    try:
        fit(train, val, "/nonexistent", "roi", NetConfig(**TINY_NET),
            TrainConfig(batch=devices * 8 + 1), progress=False, devices=devices)
    except ValueError as e:
        assert "multiple" in str(e), e
    else:
        raise AssertionError("a batch that does not split over the devices was accepted")


def main(argv) -> None:
    out = argv[0]
    devices = int(argv[1]) if len(argv) > 1 else jax.device_count()
    assert jax.device_count() >= devices, jax.devices()
    check_refusals(devices)
    check_map_sharded(devices)
    manifest = generate_job(os.path.join(out, "gen"), devices)
    meta = train_job(os.path.join(out, "train"), devices)
    with open(os.path.join(out, "result.json"), "w") as f:
        json.dump({"devices": devices, "manifest": manifest, "train_meta": meta}, f)


if __name__ == "__main__":
    main(sys.argv[1:])
