"""Prompts parsed per second on CPU, trained spaCy pipeline vs the rule-based fallback (paper
§III-B), this tree against a reference tree ("before") in the same run. Target: >= 200
prompts/s with the trained pipeline, one prompt per call.

Side by side in one run (docs/DESIGN.md, "Benchmarks"): the reference is another commit of
this repository (``--before``, default: where this branch left main), checked out into a
temporary folder. Each tree runs the same worker in its own process, the two alternating
``--rounds`` times in turned order (before-after, after-before: a shared CPU's load drifts),
on the same corpus of the paper's prompts
(``make_prompt`` without forms, which both trees understand) over the same random scenes.
This tree also runs the corpus of every form (``make_request``: look-alikes, relations,
compounds, between, shelf parts). Per backend, pipeline load and a warm-up apart, the median
of all ``--repeats`` passes of all rounds:
  single:       ``parse_prompt(text)`` one call per prompt (an interactive user);
  batch:        ``parse_prompts(texts)`` (spaCy ``nlp.pipe``; data generation);
  parse+ground: ``parse_prompt`` + ``ground`` one prompt at a time (what ``roi_from_prompt``
                does before its jitted box/mask; ``ground_request`` for the forms corpus).

    python bench/parse.py [--out bench/results/parse_cpu.json] [--prompts 400] [--repeats 5]
                          [--rounds 2] [--before REF]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
TARGET_PER_S = 200.0


def _rates(fn, n_items: int, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(n_items / (time.perf_counter() - t0))
    return out


def worker(args) -> dict:
    """Runs inside the tree under test (PYTHONPATH): only names both trees have."""
    import jax
    import numpy as np

    import lgas_jax as lg
    from lgas_jax._src.language import backends, parse_prompt, parse_prompts

    with open(args.corpus) as f:
        spec = json.load(f)
    scenes = jax.tree_util.tree_map(np.asarray, lg.sample_scenes(
        jax.random.key(spec["seed"]), n=spec["scenes"]))
    t0 = time.perf_counter()
    backends.trained_pipeline()
    backends.blank_tokenizer()
    t_load = time.perf_counter() - t0
    out = {"lgas_jax": os.path.dirname(lg.__file__), "load_pipelines_s": t_load, "corpora": {}}
    for name, items in spec["corpora"].items():
        texts = [t for _, t in items]
        pairs = [(scenes[i], t) for i, t in items]
        full = name != "paper"
        if full:
            from lgas_jax._src.language.ground import ground_request, scene_objects

            def grounded(scene, text, backend):
                ground_request(scene_objects(scene), parse_prompt(text, backend=backend))
        else:
            def grounded(scene, text, backend):
                lg.ground(scene, parse_prompt(text, backend=backend))
        res = {}
        for backend in ("spacy", "rules"):
            parse_prompts(texts[:50], backend=backend)  # warm-up: caches, first allocations
            r_single = _rates(lambda: [parse_prompt(t, backend=backend) for t in texts],
                              len(texts), args.repeats)
            r_batch = _rates(lambda: parse_prompts(texts, backend=backend), len(texts),
                             args.repeats)
            r_ground = _rates(lambda: [grounded(s, t, backend) for s, t in pairs], len(texts),
                              args.repeats)
            res[backend] = {
                "single_per_s": statistics.median(r_single), "single_per_s_all": r_single,
                "batch_per_s": statistics.median(r_batch), "batch_per_s_all": r_batch,
                "parse_ground_per_s": statistics.median(r_ground),
                "parse_ground_per_s_all": r_ground}
        out["corpora"][name] = res
    return out


def _corpus(args) -> dict:
    import jax
    import numpy as np

    from lgas_jax._src.language import make_prompt, make_request
    from lgas_jax._src.scene.scene import sample_scenes

    scenes = jax.tree_util.tree_map(np.asarray, sample_scenes(jax.random.key(args.seed),
                                                              n=args.scenes))
    keys = jax.random.split(jax.random.key(args.seed + 1), args.prompts)
    paper = [(k % args.scenes, make_prompt(keys[k], scenes[k % args.scenes])[0])
             for k in range(args.prompts)]
    forms = [(k % args.scenes, make_request(keys[k], scenes[k % args.scenes]).text)
             for k in range(args.prompts)]
    return {"seed": args.seed, "scenes": args.scenes, "corpora": {"paper": paper},
            "forms": forms}


def _run_tree(tree: str, corpus_path: str, out_path: str, repeats: int) -> dict:
    env = dict(os.environ, PYTHONPATH=tree, JAX_PLATFORMS="cpu")
    subprocess.run([sys.executable, os.path.abspath(__file__), "--worker", "--corpus",
                    corpus_path, "--worker-out", out_path, "--repeats", str(repeats)],
                   check=True, env=env, cwd=tree)
    with open(out_path) as f:
        return json.load(f)


def _merge(runs: list) -> dict:
    """One tree's rounds as one result: every pass's rate, and their medians."""
    out = dict(runs[0], rounds=len(runs), load_pipelines_s=[r["load_pipelines_s"] for r in runs])
    for name, res in out["corpora"].items():
        for backend, r in res.items():
            for k in ("single_per_s", "batch_per_s", "parse_ground_per_s"):
                rates = [x for run in runs for x in run["corpora"][name][backend][k + "_all"]]
                r[k], r[k + "_all"] = statistics.median(rates), rates
    return out


def _checkout(ref: str, dest: str) -> str:
    """The tree of ``ref`` (a commit of this repository) under ``dest``; its commit hash."""
    commit = subprocess.run(["git", "-C", ROOT, "rev-parse", ref], check=True,
                            capture_output=True, text=True).stdout.strip()
    archive = subprocess.run(["git", "-C", ROOT, "archive", commit, "lgas_jax"], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", dest], input=archive, check=True)
    return commit


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="bench/results/parse_cpu.json")
    ap.add_argument("--prompts", type=int, default=400)
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--before", default=None,
                    help="reference commit (default: merge-base of HEAD and main)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--corpus", help=argparse.SUPPRESS)
    ap.add_argument("--worker-out", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        data = worker(args)
        with open(args.worker_out, "w") as f:
            json.dump(data, f)
        return data
    if min(args.prompts, args.scenes, args.repeats, args.rounds) < 1:
        ap.error("--prompts, --scenes, --repeats and --rounds must be positive")
    sys.path.insert(0, ROOT)
    from lgas_jax._src.language import backends
    from lgas_jax._src.runtime.fileio import atomic_write_json

    git = lambda *a: subprocess.run(["git", "-C", ROOT, *a], capture_output=True, text=True)
    ref = args.before or git("merge-base", "HEAD", "main").stdout.strip()
    if ref == "none" or not ref or git("rev-parse", "--verify", ref + "^{commit}").returncode:
        print(f"no reference tree ({ref or 'no merge-base with main'}): measuring this tree "
              "only")
        ref = None
    head = git("rev-parse", "HEAD").stdout.strip() or "unknown"
    load_before = os.getloadavg()  # the CPU may be shared: say how busy it was
    tmp = tempfile.mkdtemp(prefix="parse_bench_")
    try:
        spec = _corpus(args)
        paper_only = dict(spec, corpora={"paper": spec["corpora"]["paper"]})
        both = dict(spec, corpora={"paper": spec["corpora"]["paper"], "forms": spec["forms"]})
        for name, s in (("paper.json", paper_only), ("both.json", both)):
            with open(os.path.join(tmp, name), "w") as f:
                json.dump(s, f)
        before_commit, befores, afters = None, [], []
        if ref is not None:
            before_tree = os.path.join(tmp, "before")
            os.makedirs(before_tree)
            before_commit = _checkout(ref, before_tree)
        for r in range(args.rounds):  # before-after, after-before, ...: drift hits both
            runs = [("after", ROOT, "both.json", afters)]
            if ref is not None:
                runs.insert(0, ("before", before_tree, "paper.json", befores))
            for name, tree, corpus, into in (runs if r % 2 == 0 else runs[::-1]):
                into.append(_run_tree(tree, os.path.join(tmp, corpus),
                                      os.path.join(tmp, name + "_out.json"), args.repeats))
        before, after = (_merge(befores) if befores else None), _merge(afters)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    import jax

    a = after["corpora"]["paper"]
    b = before["corpora"]["paper"] if before else None
    data = {
        "benchmark": "prompt parsing throughput, before/after in one run", "device": "cpu",
        "cpu_count": os.cpu_count(), "platform": platform.platform(),
        "python": sys.version.split()[0], "jax": jax.__version__,
        "pipelines": backends.pipeline_info(), "prompts": args.prompts, "scenes": args.scenes,
        "repeats": args.repeats, "rounds": args.rounds,
        "statistic": "median prompts/s over all repeats of all rounds",
        "loadavg_before": load_before, "loadavg_after": os.getloadavg(),
        "before": {"commit": before_commit, **(before or {})},
        "after": {"commit": head, **after},
        "after_over_before": {bk: {k: a[bk][k] / b[bk][k] for k in
                                   ("single_per_s", "batch_per_s", "parse_ground_per_s")}
                              for bk in a} if b else None,
        "results": a, "results_forms": after["corpora"]["forms"],  # this tree (bench_table)
        "target_trained_single_per_s": TARGET_PER_S,
        "meets_target": a["spacy"]["single_per_s"] >= TARGET_PER_S,
    }
    atomic_write_json(args.out, data)
    print(f"prompts: {args.prompts} over {args.scenes} scenes, median of {args.repeats} x "
          f"{args.rounds} rounds (pipeline load apart); before = {(before_commit or '-')[:10]}, "
          f"after = {head[:10]}")
    print(f"{'corpus':14s} {'backend':8s} {'single/s':>10s} {'batch/s':>10s} "
          f"{'parse+ground/s':>15s}")
    rows = [("paper, before", b or {}), ("paper, after", a),
            ("forms, after", after["corpora"]["forms"])]
    for label, res in rows:
        for backend, r in res.items():
            print(f"{label:14s} {backend:8s} {r['single_per_s']:10.0f} {r['batch_per_s']:10.0f} "
                  f"{r['parse_ground_per_s']:15.0f}")
    print(f"trained single >= {TARGET_PER_S:.0f}/s: {data['meets_target']}  -> {args.out}")
    return data


if __name__ == "__main__":
    main()
