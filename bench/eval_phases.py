"""Wall time of one ``lgas evaluate`` process by phase: imports, startup (setup -- scenes,
prompts, weights; the backend starts here -- and compile, which overlap; both are recorded
too), episodes, writing the results, and the rest
(interpreter start and exit are outside: compare with the process's own wall time), and each
program's tracing + lowering seconds (lowering_s: inside compile, one after the other).
Run: python bench/eval_phases.py --out FILE.json -- [lgas evaluate arguments]
"""

from __future__ import annotations

import json
import os
import sys
import time

T0 = time.perf_counter()


def main():
    argv = sys.argv[1:]
    out = None
    if "--out" in argv[:2]:
        out = argv[argv.index("--out") + 1]
        argv = argv[argv.index("--out") + 2:]
    argv = argv[1:] if argv[:1] == ["--"] else argv
    from lgas_jax._src.interface.cli import main as cli
    from lgas_jax._src.evaluation import report
    from lgas_jax._src.evaluation import runner

    t_import = time.perf_counter() - T0
    seen, lowering = {}, []
    lower = runner._lower

    def timed_lower(*a, **k):  # tracing + lowering, Python under the GIL
        t = time.perf_counter()
        out = lower(*a, **k)
        lowering.append(time.perf_counter() - t)
        return out

    runner._lower = timed_lower
    write = report.write_results

    def timed_write(res, *a, **k):
        t = time.perf_counter()
        paths = write(res, *a, **k)
        seen.update(res.settings, write_s=time.perf_counter() - t)
        return paths

    report.write_results = timed_write
    rc = cli.main(["evaluate"] + argv)
    total = time.perf_counter() - T0
    # setup and compile overlap (the programs compile while the scenes are made): their
    # wall together is the startup
    phases = dict(imports=t_import, startup=seen.get("startup_wall_seconds"),
                  episodes=seen.get("episodes_wall_seconds"), write=seen.get("write_s"))
    known = sum(v for v in phases.values() if v is not None)
    phases.update(setup=seen.get("setup_wall_seconds"),
                  compile=seen.get("compile_wall_seconds"))
    result = dict(benchmark="eval_phases", argv=argv, returncode=rc, in_process_s=total,
                  phases_s=phases, other_s=total - known,
                  lowering_s=lowering, xla_options=seen.get("xla_options"),
                  device=seen.get("device"), jax=seen.get("jax"))
    print(json.dumps(result, indent=1))
    if out:
        os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
        with open(out, "w") as f:
            json.dump(result, f, indent=1)
    return rc


if __name__ == "__main__":
    sys.exit(main())
