"""``python bench/run.py``: run the benchmark scripts of bench/ and print one table.

Each script measures ours against the reference a user would otherwise pick, in the same run,
compile apart (docs/DESIGN.md, "Benchmarks"), and writes its own JSON; this module only runs them (each in its own
process, so one compile cache or crash never touches the next) and reads the JSON back into
rows (bench_table.py): what was measured, ours, the reference, their ratio, and the first call
(compile) time.
``--from DIR`` prints the table of JSON files already there (e.g. the committed bench/results).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_table import json_files, speedup_figure, table  # noqa: E402

class BenchError(Exception):
    """A bad argument: printed as one line, exit code 2."""


# name: (script, quick arguments for a 2-core CPU, what it measures). --full drops the quick
# arguments (the scripts' own defaults, sized for a GPU or a patient CPU).
SCRIPTS = {
    "render": ("render.py", ["--sizes", "320x180", "--batch", "8", "--repeats", "5"],
               "ray casting vs MuJoCo mj_multiRay"),
    "observe": ("observe.py", ["--batch", "8", "--repeats", "5"],
                "voxel integration vs NumPy"),
    "integrate_forms": ("integrate_forms.py", ["--batch", "8", "--repeats", "5"],
                        "voxel integration in other layouts (a GPU study)"),
    "generate": ("generate.py", ["--samples", "20", "--batch-scenes", "2", "--repeats", "4"],
                 "training samples per second"),
    "train": ("train.py", ["--batches", "16", "--steps", "2", "--repeats", "2"],
              "ROI-ScoreNet training samples per second"),
    "gmm": ("gmm.py", ["--repeats", "50", "--scenes", "16"],
            "GMM refit vs scikit-learn; GMM-MPC latency"),
    "blocking": ("blocking.py", ["--repeats", "20"], "blocking scores (eq. 4) vs NumPy"),
    "parse": ("parse.py", ["--prompts", "200", "--scenes", "4", "--repeats", "3"],
              "prompts parsed per second"),
    "plan": ("plan.py", ["--batch", "4", "--ref-candidates", "8", "--repeats", "3"],
             "one planning decision vs one-candidate-per-call scoring; batched decisions"),
    "scale": ("scale.py", ["--devices", "1", "--small", "--preset", "smoke", "--repeats", "2"],
              "throughput against device count (multi-GPU hosts; a functional check here)"),
}


def add_bench_args(p) -> None:
    p.add_argument("--out", default="out/bench",
                   help="folder for NAME.json, NAME.log and table.md (default: out/bench; "
                        "bench/results holds the committed numbers)")
    p.add_argument("--only", default=None, metavar="NAMES",
                   help=f"comma-separated subset of: {', '.join(SCRIPTS)} (default: all that "
                        "exist but scale, which is for multi-GPU hosts)")
    p.add_argument("--full", action="store_true",
                   help="the scripts' own (larger) default sizes instead of quick CPU sizes")
    p.add_argument("--from", dest="from_dir", default=None, metavar="DIR",
                   help="run nothing: print the table of the JSON files in DIR")
    p.add_argument("--plot", default=None, metavar="PNG",
                   help="also draw every measurement's speed-up over its reference (log bars)")
    p.add_argument("--timeout", type=int, default=1200,
                   help="seconds one script may run before it is stopped (1200)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _bench_dir(args) -> str:

    return os.path.dirname(os.path.abspath(__file__))


def _selected(args, bench_dir=None) -> list:

    names = [n for n in SCRIPTS if n != "scale"] if args.only is None else [
        s.strip() for s in args.only.split(",") if s.strip()]
    bad = [n for n in names if n not in SCRIPTS]
    if bad or not names:
        raise BenchError(f"bench/run.py: unknown benchmark(s) {bad or names}; choose from "
                         f"{', '.join(SCRIPTS)}")
    if bench_dir is not None:
        missing = [n for n in names if not os.path.isfile(os.path.join(bench_dir,
                                                                       SCRIPTS[n][0]))]
        if args.only is not None and missing:
            raise BenchError(f"bench/run.py: {', '.join(missing)} not in {bench_dir} (yet)")
        names = [n for n in names if n not in missing]
    return names


def run_scripts(names, bench_dir, out, full=False, timeout=1200, progress=True) -> dict:
    """Run each script in its own process -> {name: (returncode, seconds)}; logs beside."""
    from tqdm.auto import tqdm

    os.makedirs(out, exist_ok=True)
    root = os.path.dirname(os.path.abspath(bench_dir))
    status = {}
    bar = tqdm(names, unit="script", desc="bench", disable=not progress, file=sys.stderr)
    for name in bar:
        bar.set_postfix_str(name)
        script, quick, _ = SCRIPTS[name]
        cmd = [sys.executable, os.path.join(bench_dir, script)] + ([] if full else quick) + [
            "--out", os.path.join(out, f"{name}.json")]
        t0 = time.perf_counter()
        with open(os.path.join(out, f"{name}.log"), "w") as log:
            log.write("$ " + " ".join(cmd) + "\n")
            log.flush()
            try:
                rc = subprocess.run(cmd, cwd=root, stdout=log, stderr=subprocess.STDOUT,
                                    timeout=timeout).returncode
            except subprocess.TimeoutExpired:
                rc = "timeout"
        status[name] = (rc, time.perf_counter() - t0)
        tqdm.write(f"  {name:9s} {'ok' if rc == 0 else f'FAILED ({rc})':12s} "
                   f"{status[name][1]:6.0f} s", file=sys.stderr)
    return status


def _plot(args, files) -> None:
    from lgas_jax._src.interface.plots.style import save_figure

    if args.plot is None:
        return
    try:
        fig = speedup_figure(files)
    except ValueError as e:
        raise BenchError(f"bench/run.py --plot: {e}") from None
    print(f"wrote {save_figure(fig, args.plot)}")


def cmd_bench(args) -> int:
    from lgas_jax._src.runtime.fileio import atomic_write_bytes

    if args.from_dir is not None:
        files = json_files(args.from_dir, SCRIPTS)
        if not files:
            raise BenchError(f"bench/run.py: no benchmark JSON files in {args.from_dir}")
        print(table(files))
        _plot(args, files)
        return 0
    bench_dir = _bench_dir(args)
    names = _selected(args, bench_dir)
    status = run_scripts(names, bench_dir, args.out, args.full, args.timeout,
                         not args.no_progress)
    done = {n: os.path.join(args.out, f"{n}.json") for n, (rc, _) in status.items() if rc == 0}
    text = table(done)
    failed = [n for n, (rc, _) in status.items() if rc != 0]
    if failed:
        text += (f"\nFailed: {', '.join(failed)} (see "
                 f"{', '.join(os.path.join(args.out, n + '.log') for n in failed)})\n")
    atomic_write_bytes(os.path.join(args.out, "table.md"), text.encode())
    print(text)
    print(f"wrote {os.path.join(args.out, 'table.md')}")
    if done:
        _plot(args, done)
    return 1 if failed else 0



def main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python bench/run.py", description=(
        "Run bench/*.py, each writing OUT/NAME.json, and print one table: ours against the "
        "reference a user would otherwise pick, measured in the same run, compile apart."))
    add_bench_args(p)
    try:
        return cmd_bench(p.parse_args(argv))
    except BenchError as e:
        print(str(e), file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
