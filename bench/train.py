"""Training throughput of ROI-ScoreNet / ScoreNet (samples per second, steady state).

    python bench/train.py [--kind roi] [--batches 32 64] [--steps 3] [--repeats 3]
                          [--out bench/results/train_cpu.json]

Compile time is reported apart (first step); each repeat times ``--steps`` optimizer steps on a
device-resident random batch (gather included), blocking on the result; the reported rate is the
median over repeats. Random labels suffice: the cost does not depend on the values.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from flax import serialization  # noqa: E402

from lgas_jax._src.runtime.fileio import atomic_write_json  # noqa: E402
from lgas_jax._src.models.nets import NetConfig, conv_impl, init_variables, make_net, num_params  # noqa
from lgas_jax._src.models.training import gather, make_step_fns  # noqa: E402


def bench_batch(kind: str, cfg: NetConfig, batch: int, steps: int, repeats: int, seed: int):
    net = make_net(kind, cfg)
    tx, step, _ = make_step_fns(net, 1e-3)
    variables = init_variables(net, jax.random.PRNGKey(seed))
    params, stats = variables["params"], variables["batch_stats"]
    opt = tx.init(params)
    rng = np.random.default_rng(seed)
    n = 2 * batch
    shape = (n,) + cfg.grid_shape
    data = {"grid": jnp.asarray(rng.integers(-1, 3, shape), jnp.int8),
            "roi": jnp.asarray(rng.random(shape) < 0.2) if net.use_roi else None,
            "view": jnp.asarray(rng.normal(size=(n, 6)), jnp.float32),
            "origin": jnp.asarray(rng.normal(size=(n, 3)), jnp.float32),
            "target": jnp.asarray(rng.random(n), jnp.float32)}
    idx = [jnp.asarray(rng.permutation(n)[:batch].astype(np.int32)) for _ in range(steps)]
    t0 = time.perf_counter()
    params, stats, opt, loss = step(params, stats, opt, gather(data, idx[0]))
    jax.block_until_ready(loss)
    compile_s = time.perf_counter() - t0
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(steps):
            params, stats, opt, loss = step(params, stats, opt, gather(data, idx[i]))
        jax.block_until_ready((params, loss))
        rates.append(batch * steps / (time.perf_counter() - t0))
    return {"batch": batch, "compile_plus_first_step_s": round(compile_s, 3),
            "samples_per_s": round(statistics.median(rates), 3),
            "samples_per_s_repeats": [round(r, 3) for r in rates],
            "step_s": round(batch / statistics.median(rates), 4)}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--kind", choices=("roi", "scene"), default="roi")
    p.add_argument("--batches", type=int, nargs="+", default=[32, 64])
    p.add_argument("--steps", type=int, default=3, help="timed steps per repeat")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=os.path.join("bench", "results", "train_cpu.json"))
    a = p.parse_args(argv)
    if a.steps < 1 or a.repeats < 1 or min(a.batches) < 1:
        p.error("--steps, --repeats and --batches must be positive")
    cfg = NetConfig()
    net = make_net(a.kind, cfg)
    variables = init_variables(net, jax.random.PRNGKey(a.seed))
    dev = jax.devices()[0]
    result = {
        "benchmark": "train_scorenet", "kind": a.kind, "device": f"{dev.platform}:"
        f"{dev.device_kind}", "num_devices": jax.device_count(), "cpu_count": os.cpu_count(),
        "jax": jax.__version__, "python": platform.python_version(), "conv_impl": conv_impl(),
        "grid_shape": list(cfg.grid_shape), "voxel": cfg.voxel, "params": num_params(variables),
        "weights_bytes": len(serialization.to_bytes(variables)), "steps": a.steps,
        "repeats": a.repeats,
        "results": [bench_batch(a.kind, cfg, b, a.steps, a.repeats, a.seed) for b in a.batches]}
    atomic_write_json(a.out, result)
    print(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    main()
