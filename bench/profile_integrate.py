"""Run the shipped integration and the Pallas kernels a few times at one batch size, for a
kernel profiler to read where the time goes. The calls after the first (compile, warm-up) run
inside cudaProfilerStart/Stop where cuda-bindings is importable, so Nsight Compute with
``--profile-from-start off`` sees only the integration kernels:
``ncu --profile-from-start off --section SpeedOfLight python bench/profile_integrate.py``.
Prints nothing of its own beyond the kernels' shapes.
Run: python bench/profile_integrate.py [--batch 1024] [--calls 3] [--forms shipped,pallas]
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import os
import sys

import jax

sys.path.insert(0, os.path.dirname(__file__))
from integrate_forms import BATCH_FORMS, FORMS, YZX_STORAGE, batch_inputs  # noqa: E402
from integrate_pallas import to_storage  # noqa: E402

import lgas_jax as lg  # noqa: E402


@contextlib.contextmanager
def profiled():
    """cudaProfilerStart/Stop around the block (no-op without cuda-bindings)."""
    try:
        from cuda.bindings import runtime
    except ImportError:
        runtime = None
    if runtime is not None:
        runtime.cudaProfilerStart()
    try:
        yield
    finally:
        if runtime is not None:
            runtime.cudaProfilerStop()


def main():
    p = argparse.ArgumentParser(description="integration kernels for a profiler")
    p.add_argument("--batch", type=int, default=1024)
    p.add_argument("--calls", type=int, default=3)
    p.add_argument("--forms", default="shipped,pallas")
    args = p.parse_args()
    cam = lg.CameraConfig()
    states, depths, views = batch_inputs(args.batch, cam)
    fns = {}
    for name in args.forms.split(","):
        if name in FORMS:
            fns[name] = jax.jit(jax.vmap(FORMS[name], in_axes=(0, 0, 0, None)),
                                static_argnums=3)
        elif name in BATCH_FORMS and jax.default_backend() == "gpu":
            from integrate_pallas import integrate_batch
            fns[name] = jax.jit(functools.partial(integrate_batch, **BATCH_FORMS[name]),
                                static_argnums=3)
        elif name not in BATCH_FORMS:
            p.error(f"--forms: unknown {name!r}; known: {sorted(FORMS) + sorted(BATCH_FORMS)}")
    for name, f in fns.items():
        st = (states.replace(labels=to_storage(states.labels, "yzx")) if name in YZX_STORAGE
              else states)
        jax.block_until_ready(f(st, depths, views, cam).labels)
        with profiled():
            for _ in range(args.calls):
                jax.block_until_ready(f(st, depths, views, cam).labels)
        print(name, st.labels.shape, flush=True)


if __name__ == "__main__":
    main()
