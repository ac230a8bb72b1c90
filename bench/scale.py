"""Throughput against device count: data-parallel generation, training and evaluation.

    python bench/scale.py [--devices 1 2 4 8] [--only generate train evaluate] [--small]
        [--gen-batch-scenes 16] [--gen-rounds 2] [--train-batch 32] [--train-steps 5]
        [--eval-batch 4] [--eval-method ours] [--preset paper|smoke] [--repeats 3]
        [--out bench/results/scale_<platform>.json]

Weak scaling: the work per device is fixed (batch_scenes scenes, a training batch of
--train-batch samples, --eval-batch episodes per device), so ideal throughput grows N-fold;
efficiency = throughput(N) / (N x throughput(N0)) with N0 the smallest count run (1 by
default). Compile time is reported apart (first call); rates are medians over --repeats.
Generation is end to end (``make_samples``: scene sampling on one device, the sample batches
sharded, copy to the host); training times optimizer steps on a device-resident replicated
dataset (the gather included); evaluation times the vmapped episode of ``--eval-method``
(``sensing_episode``) on distinct seeded scenes, so uneven episode lengths count.

On a CPU, ``XLA_FLAGS=--xla_force_host_platform_device_count=4`` makes 4 host devices that
share the cores: a functional check only (use --small --preset smoke). Meant for multi-GPU hosts.
"""

from __future__ import annotations

import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from common import block, parser, timeit, write  # noqa: E402

from lgas_jax._src.runtime import distributed  # noqa: E402

# --small: a coarse grid, small images and a small net, for CPU functional checks
SMALL_GRID = dict(voxel=0.04)
SMALL_CAM = dict(width=64, height=36)
SMALL_NET = dict(channels=(8, 16), latent_channels=8, latent=64, pose_hidden=(32, 64),
                 head_hidden=(64, 16))


def bench_generate(n_dev: int, args) -> dict:
    from lgas_jax._src.geometry.camera import CameraConfig
    from lgas_jax._src.data.datagen import SampleConfig, make_samples
    from lgas_jax._src.sensing.voxels import GridConfig

    cfg = SampleConfig()
    if args.small:
        cfg = SampleConfig(cam=CameraConfig(**SMALL_CAM), grid=GridConfig(**SMALL_GRID),
                           situations=1, views_per_situation=2, max_history=1)
    mesh = distributed.make_mesh(n_dev)
    c = args.gen_batch_scenes
    n = n_dev * c * args.gen_rounds * cfg.per_scene  # whole groups: every device always busy
    seeds = iter(range(100_000))

    def run():
        s = make_samples(jax.random.PRNGKey(next(seeds)), n, cfg, batch_scenes=c, mesh=mesh)
        return float(s.coverage.sum())  # host NumPy already: the work is done

    t = timeit(run, args.repeats)
    return dict(devices=n_dev, samples=n, batch_scenes_per_device=c, config=cfg.to_dict(),
                timing=t, samples_per_s=n / t["median_s"])


def bench_train(n_dev: int, args) -> dict:
    from lgas_jax._src.models.nets import NetConfig, init_variables, make_net
    from lgas_jax._src.models.training import make_step_fns, sharded_gather

    net_cfg = NetConfig(**(SMALL_NET if args.small else {}))
    net = make_net("roi", net_cfg)
    mesh = distributed.make_mesh(n_dev)
    batch = args.train_batch * n_dev
    tx, step, _ = make_step_fns(net, 1e-3, mesh)
    take = sharded_gather(mesh)
    variables = init_variables(net, jax.random.PRNGKey(0))
    params, stats = variables["params"], variables["batch_stats"]
    params, stats, opt = distributed.replicate((params, stats, tx.init(params)), mesh)
    rng = np.random.default_rng(0)
    n = 2 * batch  # random labels: the cost does not depend on the values
    shape = (n,) + net_cfg.grid_shape
    data = distributed.replicate({
        "grid": rng.integers(-1, 3, shape).astype(np.int8), "roi": rng.random(shape) < 0.2,
        "view": rng.normal(size=(n, 6)).astype(np.float32),
        "origin": rng.normal(size=(n, 3)).astype(np.float32),
        "target": rng.random(n).astype(np.float32)}, mesh)
    idx = [jnp.asarray(rng.permutation(n)[:batch].astype(np.int32))
           for _ in range(args.train_steps)]
    t0 = time.perf_counter()
    params, stats, opt, loss = step(params, stats, opt, take(data, idx[0]))
    block(loss)
    compile_s = time.perf_counter() - t0
    rates = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        for i in range(args.train_steps):
            params, stats, opt, loss = step(params, stats, opt, take(data, idx[i]))
        block((params, loss))
        rates.append(batch * args.train_steps / (time.perf_counter() - t0))
    return dict(devices=n_dev, batch=batch, batch_per_device=args.train_batch,
                steps=args.train_steps, grid_shape=list(net_cfg.grid_shape),
                compile_plus_first_step_s=compile_s, samples_per_s=statistics.median(rates),
                samples_per_s_repeats=rates)


def _eval_inputs(n: int, cfg, key):
    from lgas_jax._src.language import make_prompt, roi_for
    from lgas_jax._src.scene.scene import sample_scenes

    k_scene, k_prompt, k_ep = jax.random.split(key, 3)
    scenes = sample_scenes(k_scene, n=n)
    boxes, masks = [], []
    for i in range(n):
        sc = jax.tree_util.tree_map(lambda x: x[i], scenes)
        _, slot, direction = make_prompt(jax.random.fold_in(k_prompt, i), sc, grid=cfg.grid)
        roi = roi_for(sc, slot, direction, cfg.grid)
        boxes.append(np.asarray(roi.box))
        masks.append(np.asarray(roi.mask))
    return jax.random.split(k_ep, n), scenes, np.stack(boxes), np.stack(masks)


def bench_evaluate(n_dev: int, args, pool) -> dict:
    from lgas_jax._src.planning import methods as methods_lib
    from lgas_jax._src.planning.episode import sensing_episode
    from lgas_jax._src.evaluation.runner import episode_args

    cfg, (keys, scenes, boxes, masks) = pool
    method = methods_lib.get_method(args.eval_method)
    table = methods_lib.method_table([method], None, cfg.grid, allow_untrained=True)
    mesh = distributed.make_mesh(n_dev)
    n = args.eval_batch * n_dev
    sub = jax.tree_util.tree_map(lambda x: x[:n], (keys, scenes, boxes, masks))
    args_ = episode_args(*sub, table.variables, table.index[method.name])
    axes = (0, 0, 0, 0, None, None)  # keys, scenes, ROI boxes, ROI masks | weights, method
    placed = distributed.place(args_, mesh, axes)
    fn = distributed.sharded_vmap(sensing_episode, mesh, axes, scorers=table.scorers, cfg=cfg)
    t0 = time.perf_counter()
    exe = fn.lower(*placed).compile()
    compile_s = time.perf_counter() - t0
    rec = None

    def run():
        nonlocal rec
        rec = block(exe(*placed))

    t = timeit(run, args.repeats)
    host = distributed.to_host(rec)
    return dict(devices=n_dev, episodes=n, episodes_per_device=args.eval_batch,
                method=method.name, compile_s=compile_s, timing=t,
                episodes_per_s=n / t["median_s"], success_rate=float(np.mean(host.success)),
                mean_steps=float(np.mean(host.n_steps)))


def _eval_pool(args, n_max: int):
    """(SensingConfig, inputs of n_max episodes), or None when the pipeline is not there."""
    try:
        import argparse

        from lgas_jax._src.planning import episode  # noqa: F401
        from lgas_jax._src.interface.cli.evaluate import add_args, config_from_args
    except ImportError as e:
        print(f"evaluation skipped: the pipeline is not importable ({e})", file=sys.stderr)
        return None
    ep = argparse.ArgumentParser()
    add_args(ep)  # the SensingConfig `lgas evaluate --preset P` would use
    cfg = config_from_args(ep.parse_args(["--preset", args.preset]))
    return cfg, _eval_inputs(n_max, cfg, jax.random.PRNGKey(args.seed))


def add_efficiency(rows: list, key: str) -> None:
    """efficiency = rate(N) / (N / N0 x rate(N0)), N0 the smallest device count."""
    if rows:
        base = min(rows, key=lambda r: r["devices"])
        for r in rows:
            r["speedup"] = r[key] / base[key]
            r["efficiency"] = r["speedup"] * base["devices"] / r["devices"]


def main(argv=None):
    p = parser("scale")
    p.set_defaults(repeats=3)
    p.add_argument("--devices", type=int, nargs="+", default=None,
                   help="device counts (default: 1, 2, 4, ... up to jax.device_count())")
    p.add_argument("--only", nargs="+", choices=("generate", "train", "evaluate"),
                   default=["generate", "train", "evaluate"])
    p.add_argument("--small", action="store_true", help="small grid, camera and net (CPU)")
    p.add_argument("--gen-batch-scenes", type=int, default=16, help="scenes per device per call")
    p.add_argument("--gen-rounds", type=int, default=2, help="calls per timed make_samples")
    p.add_argument("--train-batch", type=int, default=32, help="samples per device per step")
    p.add_argument("--train-steps", type=int, default=5, help="timed steps per repeat")
    p.add_argument("--eval-batch", type=int, default=4, help="episodes per device per call")
    p.add_argument("--eval-method", default="ours")
    p.add_argument("--preset", choices=("paper", "smoke"), default="paper",
                   help="sensing config of the evaluation (as lgas evaluate --preset)")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    total = jax.device_count()
    counts = a.devices or [2 ** i for i in range(total.bit_length()) if 2 ** i <= total]
    for n in counts:
        distributed.make_mesh(n)  # clear error for a count that is not there, before any work
    if min(a.repeats, a.gen_batch_scenes, a.gen_rounds, a.train_batch, a.train_steps,
           a.eval_batch) < 1:
        p.error("--repeats and the batch / round / step counts must be positive")
    result = dict(benchmark="scale", device_counts=counts, small=a.small,
                  repeats=a.repeats, generate=[], train=[], evaluate=[])
    if "generate" in a.only:
        result["generate"] = [bench_generate(n, a) for n in counts]
        add_efficiency(result["generate"], "samples_per_s")
    if "train" in a.only:
        result["train"] = [bench_train(n, a) for n in counts]
        add_efficiency(result["train"], "samples_per_s")
    if "evaluate" in a.only:
        pool = _eval_pool(a, a.eval_batch * max(counts))
        if pool is not None:
            result["evaluate"] = [bench_evaluate(n, a, pool) for n in counts]
            add_efficiency(result["evaluate"], "episodes_per_s")
            result["evaluate_preset"] = a.preset
    write(a.out, result)
    return result


if __name__ == "__main__":
    main()
