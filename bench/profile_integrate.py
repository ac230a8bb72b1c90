"""Run the shipped integration and the Pallas kernel a few times at one batch size, for a
kernel profiler (Nsight Compute: ``ncu --section SpeedOfLight python bench/profile_integrate.py``)
to read where the time goes. Prints nothing of its own beyond the kernels' shapes.
Run: python bench/profile_integrate.py [--batch 1024] [--calls 3]
"""

from __future__ import annotations

import argparse
import os
import sys

import jax

sys.path.insert(0, os.path.dirname(__file__))
from integrate_forms import batch_inputs  # noqa: E402

import lgas_jax as lg  # noqa: E402


def main():
    p = argparse.ArgumentParser(description="integration kernels for a profiler")
    p.add_argument("--batch", type=int, default=1024)
    p.add_argument("--calls", type=int, default=3)
    args = p.parse_args()
    cam = lg.CameraConfig()
    states, depths, views = batch_inputs(args.batch, cam)
    fns = {"shipped": jax.jit(jax.vmap(lg.integrate, in_axes=(0, 0, 0, None)), static_argnums=3)}
    if jax.default_backend() == "gpu":
        from integrate_pallas import integrate_batch
        fns["pallas"] = jax.jit(integrate_batch, static_argnums=3)
    for name, f in fns.items():
        for _ in range(args.calls):
            jax.block_until_ready(f(states, depths, views, cam).labels)
        print(name, states.labels.shape, flush=True)


if __name__ == "__main__":
    main()
