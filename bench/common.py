"""Shared benchmark plumbing: warm-up apart, median of repeats, JSON with the machine."""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import jax


def device_info() -> dict:
    d = jax.devices()[0]
    return dict(platform=d.platform, device=getattr(d, "device_kind", str(d)),
                device_count=jax.device_count(), jax=jax.__version__,
                cpu_count=os.cpu_count(), host=platform.processor() or platform.machine())


def block(x):
    return jax.block_until_ready(x)


def timeit(fn, repeats: int = 7, warmup: int = 1, min_time: float = 0.0) -> dict:
    """Call ``fn()`` (which must block on its result) ``warmup`` times, time the first apart as
    compile, then ``repeats`` timed calls. Returns seconds: compile, median, min, max."""
    t0 = time.perf_counter()
    fn()
    compile_s = time.perf_counter() - t0
    for _ in range(warmup - 1):
        fn()
    times = []
    t_start = time.perf_counter()
    while len(times) < repeats or time.perf_counter() - t_start < min_time:
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return dict(first_call_s=compile_s, median_s=statistics.median(times), min_s=min(times),
                max_s=max(times), repeats=len(times))


def pipelined(fn, calls: int = 16, repeats: int = 5) -> dict:
    """Seconds a call when ``calls`` calls of ``fn()`` (which must NOT block) are queued back to
    back and only the last is waited for: device time without the per-call dispatch and
    host synchronisation that ``timeit`` includes (which a sub-millisecond kernel can be
    dominated by). Median/min over ``repeats``; one warm-up queue first."""
    def run():
        t = time.perf_counter()
        for _ in range(calls):
            out = fn()
        block(out)
        return (time.perf_counter() - t) / calls

    run()
    times = [run() for _ in range(repeats)]
    return dict(median_s=statistics.median(times), min_s=min(times), calls=calls,
                repeats=repeats)


def sync_latency(repeats: int = 21) -> float:
    """Median seconds of one dispatch + wait of a trivial jitted op (the per-call overhead in
    every ``timeit`` number)."""
    import jax.numpy as jnp

    x = jnp.zeros(8, jnp.float32)
    inc = jax.jit(lambda a: a + 1)
    return timeit(lambda: block(inc(x)), repeats)["median_s"]


def copy_bandwidth(nbytes: int = 1 << 29, repeats: int = 7) -> dict:
    """The device's measured memory ceiling: ``x + 1`` over ``nbytes`` of float32 (each byte
    read once and written once), in GB/s -- the floor the bandwidth-bound kernels are held to.
    GBps from one blocking call at a time (as ``timeit``), pipelined_GBps from calls queued
    back to back (``pipelined``)."""
    import jax.numpy as jnp

    x = jnp.zeros(nbytes // 4, jnp.float32)
    add = jax.jit(lambda a: a + 1)
    t = timeit(lambda: block(add(x)), repeats)
    q = pipelined(lambda: add(x), calls=8, repeats=3)
    return dict(bytes=nbytes, median_s=t["median_s"], GBps=2 * nbytes / t["median_s"] / 1e9,
                pipelined_s=q["median_s"], pipelined_GBps=2 * nbytes / q["median_s"] / 1e9)


def parser(name: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=f"benchmark: {name}")
    plat = jax.devices()[0].platform
    p.add_argument("--out", default=f"bench/results/{name}_{plat}.json", help="JSON output path")
    p.add_argument("--repeats", type=int, default=7)
    return p


def write(path: str, result: dict, echo: bool = True) -> None:
    result = dict(device=device_info(), time=time.strftime("%Y-%m-%d %H:%M:%S"), **result)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(result, f, indent=1)
    os.replace(tmp, path)
    if echo:
        print(json.dumps(result, indent=1))
