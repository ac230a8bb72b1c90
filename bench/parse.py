"""Prompts parsed per second on CPU, trained spaCy pipeline vs the rule-based fallback
(paper §III-B). Target: >= 200 prompts/s with the trained pipeline, one prompt per call.

Measured per backend, side by side in one run (docs/DESIGN.md, "Benchmarks"): pipeline load time apart, a warm-up
apart, then the median of ``--repeats`` passes over the same corpus of synthetic prompts
(``make_prompt`` over random scenes), for
  single:       ``parse_prompt(text)`` one call per prompt (an interactive user);
  batch:        ``parse_prompts(texts)`` (spaCy ``nlp.pipe``; data generation);
  parse+ground: ``parse_prompt`` + ``ground`` one prompt at a time (what ``roi_from_prompt``
                does before its jitted box/mask).

    python bench/parse.py [--out bench/results/parse_cpu.json] [--prompts 400] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time

import jax
import numpy as np

from lgas_jax._src.language import backends, ground, make_prompt, parse_prompt, parse_prompts
from lgas_jax._src.scene.scene import sample_scenes

TARGET_PER_S = 200.0


def _rates(fn, n_items: int, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(n_items / (time.perf_counter() - t0))
    return out


def _write_atomic(path: str, data: dict) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(path)), suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(data, f, indent=2)
        f.write("\n")
    os.replace(tmp, path)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="bench/results/parse_cpu.json")
    ap.add_argument("--prompts", type=int, default=400)
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.prompts < 1 or args.scenes < 1 or args.repeats < 1:
        ap.error("--prompts, --scenes and --repeats must be positive")

    load_before = os.getloadavg()  # the CPU may be shared: say how busy it was
    t0 = time.perf_counter()
    scenes = jax.tree_util.tree_map(np.asarray, sample_scenes(jax.random.key(args.seed),
                                                              n=args.scenes))
    t_scenes = time.perf_counter() - t0
    keys = jax.random.split(jax.random.key(args.seed + 1), args.prompts)
    corpus = []
    for k in range(args.prompts):
        scene = scenes[k % args.scenes]
        corpus.append((scene, make_prompt(keys[k], scene)[0]))
    texts = [t for _, t in corpus]

    t0 = time.perf_counter()
    backends.trained_pipeline()
    backends.blank_tokenizer()
    t_load = time.perf_counter() - t0

    results = {}
    for backend in ("spacy", "rules"):
        parse_prompts(texts[:50], backend=backend)  # warm-up: caches, first-call allocations

        def single():
            for t in texts:
                parse_prompt(t, backend=backend)

        def batch():
            parse_prompts(texts, backend=backend)

        def parse_ground():
            for scene, t in corpus:
                ground(scene, parse_prompt(t, backend=backend))

        r_single = _rates(single, len(texts), args.repeats)
        r_batch = _rates(batch, len(texts), args.repeats)
        r_ground = _rates(parse_ground, len(texts), args.repeats)
        results[backend] = {
            "single_per_s": statistics.median(r_single), "single_per_s_all": r_single,
            "batch_per_s": statistics.median(r_batch), "batch_per_s_all": r_batch,
            "parse_ground_per_s": statistics.median(r_ground), "parse_ground_per_s_all": r_ground,
        }

    data = {
        "benchmark": "prompt parsing throughput", "device": "cpu",
        "cpu_count": os.cpu_count(), "platform": platform.platform(),
        "python": sys.version.split()[0], "jax": jax.__version__,
        "pipelines": backends.pipeline_info(), "prompts": len(texts), "scenes": args.scenes,
        "repeats": args.repeats, "statistic": "median prompts/s over repeats",
        "loadavg_before": load_before, "loadavg_after": os.getloadavg(),
        "load_pipelines_s": t_load, "sample_scenes_s": t_scenes,
        "target_trained_single_per_s": TARGET_PER_S,
        "meets_target": results["spacy"]["single_per_s"] >= TARGET_PER_S,
        "results": results,
    }
    _write_atomic(args.out, data)
    print(f"prompts: {len(texts)} over {args.scenes} scenes, median of {args.repeats} "
          f"(pipeline load {t_load:.2f} s apart)")
    print(f"{'backend':8s} {'single/s':>10s} {'batch/s':>10s} {'parse+ground/s':>15s}")
    for backend, r in results.items():
        print(f"{backend:8s} {r['single_per_s']:10.0f} {r['batch_per_s']:10.0f} "
              f"{r['parse_ground_per_s']:15.0f}")
    print(f"trained single >= {TARGET_PER_S:.0f}/s: {data['meets_target']}  -> {args.out}")
    return data


if __name__ == "__main__":
    main()
