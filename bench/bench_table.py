"""The table ``lgas bench`` prints: one summarizer per benchmark's JSON (bench/*.py).

Each ``_rows_<benchmark>`` turns one result file into rows (what, ours, the reference measured
in the same run, the ratio, the first call's seconds); a file no summarizer knows, or whose
format changed, still shows every rate and median it holds (``_rows_generic``).
"""

from __future__ import annotations

import glob
import json
import os
import re


def _g(d, *path):
    for k in path:
        if isinstance(d, dict) and k in d:
            d = d[k]
        elif isinstance(d, list) and isinstance(k, int) and -len(d) <= k < len(d):
            d = d[k]
        else:
            return None
    return d


def _num(x, unit=""):
    if x is None:
        return "--"
    a = abs(x)
    s = (f"{x:.3g}" if 1e-2 <= a < 1e3 or a == 0 else f"{x:.2e}")
    return f"{s} {unit}".strip()


def _ms(d):
    return None if d is None else 1e3 * d


def _row(what, ours, ref=None, ratio=None, first=None, unit="", ref_name=""):
    return dict(what=what, ours=_num(ours, unit), ref=(f"{_num(ref, unit)} ({ref_name})" if ref
                                                      is not None else "--"),
                ratio=f"{ratio:.2f}x" if ratio is not None else "--",
                first=f"{first:.2f}" if first is not None else "--", ratio_value=ratio,
                ref_name=ref_name if ref is not None else "")


def _rows_render(d):
    for r in d.get("rows", []):
        im = r.get("image", "?")
        yield _row(f"render {im}, one view", r.get("ours_rays_per_s"), r.get("mj_rays_per_s"),
                   r.get("speedup_vs_mj"), _g(r, "ours", "first_call_s"), "rays/s",
                   "mj_multiRay")
        b = _g(r, "ours_batched", "batch")
        yield _row(f"render {im}, {b} views vmapped", r.get("ours_batched_rays_per_s"),
                   r.get("mj_rays_per_s"), r.get("batched_speedup_vs_mj"),
                   _g(r, "ours_batched", "first_call_s"), "rays/s", "mj_multiRay")
        if "ours_other_path" in r:
            other = _g(r, "ours_other_path", "path")
            yield _row(f"render {im}, one view, {other} path", r.get("ours_other_path_rays_per_s"),
                       r.get("mj_rays_per_s"), (r["ours_other_path_rays_per_s"] / r["mj_rays_per_s"]
                                                if r.get("mj_rays_per_s") else None),
                       _g(r, "ours_other_path", "first_call_s"), "rays/s", "mj_multiRay")
        if "mjx_ray_rays_per_s" in r:
            yield _row(f"render {im} vs vmap(mjx.ray)", r.get("ours_rays_per_s"),
                       r.get("mjx_ray_rays_per_s"), r.get("speedup_vs_mjx_ray"), None, "rays/s",
                       "mjx.ray")


def _rows_observe(d):
    yield _row(f"integrate one {d.get('image', '')} depth", d.get("ours_voxels_per_s"),
               d.get("numpy_voxels_per_s"), d.get("speedup_vs_numpy"),
               _g(d, "ours", "first_call_s"), "voxels/s", "NumPy")
    b = _g(d, "ours_batched", "batch")
    yield _row(f"integrate, {b} scenes vmapped", d.get("ours_batched_voxels_per_s"),
               d.get("previous_batched_voxels_per_s"), d.get("speedup_vs_previous_batched"),
               _g(d, "ours_batched", "first_call_s"), "voxels/s", "previous XLA form")
    if d.get("floor_s"):
        yield _row(f"integrate, {b} scenes: bytes-moved floor / time", _ms(d["floor_s"]),
                   _ms(_g(d, "ours_batched", "median_s")), d.get("batched_fraction_of_floor"),
                   unit="ms", ref_name=f"ours, at {_g(d, 'copy_bandwidth', 'GBps'):.0f} GB/s copy")
    yield _row("observe = render + integrate", _ms(_g(d, "observe_render_plus", "median_s")),
               first=_g(d, "observe_render_plus", "first_call_s"), unit="ms")


def _queued(f):
    """(seconds, voxels/s) of a form: from the calls queued back to back where the file has them
    (no dispatch and wait in each), else from the blocking calls."""
    t = f.get("pipelined_s") or f.get("median_s")
    vps = f.get("voxels_per_s")
    return t, (vps * f["median_s"] / t if vps and t and f.get("median_s") else vps)


def _rows_integrate_forms(d):
    forms, b = d.get("forms", {}), d.get("batch")
    shipped_s, shipped_vps = _queued(forms.get("shipped", {}))
    for name, f in forms.items():
        if "error" in f:
            yield _row(f"integrate {b} scenes, {name} form: FAILED ({f['error'][:80]})", None)
            continue
        t, vps = _queued(f)
        if "differing_voxels" in f:
            same = f", a diagnostic: {f['differing_voxels']} voxels differ"
        else:
            same = "" if f.get("equal_to_shipped") else ", LABELS DIFFER"
        if "fraction_of_floor_pipelined" in f:
            floor = f"calls queued, {f['fraction_of_floor_pipelined']:.0%} of the bytes floor"
        else:
            floor = f"{f.get('fraction_of_floor', 0):.0%} of the bytes floor"
        yield _row(f"integrate {b} scenes, {name} form ({floor}{same})", vps, shipped_vps,
                   shipped_s / t if shipped_s and t else None, f.get("first_call_s"),
                   "voxels/s", "shipped form")


def _rows_generate(d):
    yield _row(f"make_samples ({d.get('samples')} samples, {d.get('batch_scenes')} scenes at "
               "once)", d.get("samples_per_s"), first=_g(d, "timing", "first_call_s"),
               unit="samples/s")
    if "write_shard" in d:
        yield _row(f"write one shard ({d.get('samples')} samples: pack, deflate, sha256)",
                   _g(d, "write_shard", "samples_per_s"), unit="samples/s")
    for name, how in (("files_background", "writer threads"), ("files_inline", "inline writes")):
        if name in d:
            e = d[name]
            yield _row(f"lgas generate end to end, {e.get('samples')} samples to files, "
                       f"{e.get('writers')} {how}", e.get("samples_per_s"), d.get("samples_per_s"),
                       e.get("vs_in_memory"), _g(e, "timing", "first_call_s"), "samples/s",
                       "in memory")


def _rows_train(d):
    for r in d.get("results", []):
        yield _row(f"train {d.get('kind')} net, batch {r.get('batch')}", r.get("samples_per_s"),
                   first=r.get("compile_plus_first_step_s"), unit="samples/s")


def _rows_gmm(d):
    ours, sk = _g(d, "refit", "ours_jit"), _g(d, "refit", "sklearn_fit_max_iter1")
    if ours and sk:
        yield _row("GMM refit (one EM step, 7 comp.)", _ms(ours["median_s"]), _ms(sk["median_s"]),
                   sk["median_s"] / ours["median_s"], ours.get("first_call_s"), "ms",
                   "sklearn fit")
    for name in ("gmm", "cem", "random"):
        r = _g(d, "planner", name)
        if r:
            yield _row(f"{name} search, {_g(d, 'planner', 'budget_scores')} scores (synthetic)",
                       _ms(r["median_s"]), first=r.get("first_call_s"), unit="ms")
    r = _g(d, "planner", "gmm_vmapped")
    if r:
        yield _row(f"gmm_mpc vmapped over {r.get('scenes')} problems", r.get("decisions_per_s"),
                   first=r.get("first_call_s"), unit="decisions/s")


def _rows_blocking(d):
    res, pts = d.get("results", {}), _g(d, "sizes", "points")
    jit, npv = res.get("jit"), res.get("numpy_vectorized_f64")
    if jit and npv:
        yield _row(f"blocking scores, {pts} points", _ms(jit["median_s"]), _ms(npv["median_s"]),
                   npv["median_s"] / jit["median_s"], jit.get("first_call_s"), "ms", "NumPy")
    op = res.get("object_points")
    if op:
        yield _row("object_points (voxelize one RGB-D frame)", _ms(op["median_s"]),
                   first=op.get("first_call_s"), unit="ms")


def _rows_parse(d):
    for key, what in (("results", ""), ("results_forms", ", every form")):
        for backend in ("spacy", "rules"):
            r = _g(d, key, backend)
            if r:
                yield _row(f"parse prompts{what}, {backend}, one per call",
                           r.get("single_per_s"), unit="prompts/s")
                yield _row(f"parse prompts{what}, {backend}, batched", r.get("batch_per_s"),
                           unit="prompts/s")


def _rows_plan(d):
    dec, pre = d.get("decision"), d.get("predecessor")
    cands = _g(d, "mpc", "candidates")
    if dec:
        ref = _g(pre, "decision_s_extrapolated")
        yield _row(f"GMM-MPC decision, {cands} candidates (trunk once + heads)",
                   dec["median_s"], ref, d.get("speedup_vs_predecessor"),
                   dec.get("first_call_s"), "s", "one candidate per call")
    for part in ("trunk", "heads"):
        r = d.get(part)
        if r:
            yield _row(f"  its {part}" + (f" ({r['views']} views)" if "views" in r else ""),
                       _ms(r["median_s"]), first=r.get("first_call_s"), unit="ms")
    b = d.get("batched")
    if b:
        yield _row(f"decisions vmapped over {b.get('scenes')} scenes", b.get("decisions_per_s"),
                   first=b.get("first_call_s"), unit="decisions/s")
    for name in ("ig", "oracle"):
        r = d.get(name)
        if r:
            yield _row(f"{name} decision, {r.get('candidates')} candidates", _ms(r["median_s"]),
                       first=r.get("first_call_s"), unit="ms")
    h = d.get("bf16_trunk")
    if h and dec:
        yield _row(f"decision, bfloat16 trunk (scores within {h['max_abs_score_diff_points']:.2f}"
                   " points)", _ms(h["decision"]["median_s"]), _ms(dec["median_s"]),
                   h.get("speedup_decision"), h["decision"].get("first_call_s"), "ms",
                   "float32 trunk")
        reg = h.get("batched_regret_points") or [0.0]
        yield _row(f"decisions vmapped, bfloat16 trunk (float32 score of its view minus the "
                   f"float32 decision's: {-max(reg):+.2f} .. {-min(reg):+.2f} points)",
                   h["batched"]["decisions_per_s"],
                   _g(b, "decisions_per_s"), h.get("speedup_batched"),
                   h["batched"].get("first_call_s"), "decisions/s", "float32 trunk")


def _rows_scale(d):
    for part, rate in (("generate", "samples_per_s"), ("train", "samples_per_s"),
                       ("evaluate", "episodes_per_s")):
        for r in d.get(part, []):
            eff = r.get("efficiency")
            yield _row(f"{part} on {r.get('devices')} device(s)"
                       + (f", efficiency {eff:.2f}" if eff is not None else ""), r.get(rate),
                       first=_g(r, "timing", "first_call_s") or r.get(
                           "compile_plus_first_step_s"), unit=rate.split("_")[0] + "/s")


def _rows_cold_start(d):
    ref, ours = d.get("reference", {}), d.get("ours", {})
    if "demo" in ours:
        for phase in ("cold", "warm"):
            a, b = _g(ref, "demo", f"{phase}_s"), _g(ours, "demo", f"{phase}_s")
            yield _row(f"lgas demo, {phase}", b, a, a / b if a and b else None, unit="s",
                       ref_name=f"{d.get('ref', '')[:7]}")
    if "evaluate" in ours:
        for phase in ("cold", "warm"):
            a, b = (_g(x, "evaluate", phase, "wall_s") for x in (ref, ours))
            same = _g(ours, "evaluate", phase, "episodes_equal_reference")
            yield _row(f"lgas evaluate {d.get('n_scenes')} scenes x {d.get('methods')}, {phase}"
                       f" (episodes equal: {same})", b, a, a / b if a and b else None,
                       first=_g(ours, "evaluate", phase, "compile_wall_s"), unit="s",
                       ref_name=f"{d.get('ref', '')[:7]}")


def _rows_generic(d, prefix=""):
    """Any other JSON (plan.py, new scripts): every '*_per_s' and 'median_s' number in it."""
    if isinstance(d, dict):
        for k, v in d.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool) and (
                    k.endswith("_per_s") or k == "median_s"):
                yield _row(f"{prefix}{k}", v, unit="s" if k == "median_s" else "/s")
            elif isinstance(v, (dict, list)) and k != "device":
                yield from _rows_generic(v, f"{prefix}{k}.")
    elif isinstance(d, list):
        for i, v in enumerate(d[:8]):
            yield from _rows_generic(v, f"{prefix}{i}.")


_SUMMARIZERS = {"render": _rows_render, "observe": _rows_observe,
                "integrate_forms": _rows_integrate_forms, "generate": _rows_generate,
                "train": _rows_train, "gmm": _rows_gmm, "blocking": _rows_blocking,
                "parse": _rows_parse, "plan": _rows_plan, "scale": _rows_scale,
                "cold_start": _rows_cold_start}


def _device(d) -> str:
    dev = d.get("device")
    if isinstance(dev, dict):
        return f"{dev.get('device', dev.get('platform'))}, jax {dev.get('jax')}"
    return f"{dev}, jax {d.get('jax')}" if dev else "?"


def rows(files: dict):
    """(benchmark file stem, row dict, device) of every result in {name: json path}; an
    unreadable file gives one row saying so."""
    for name, path in files.items():
        try:
            with open(path) as f:
                d = json.load(f)
        except (OSError, json.JSONDecodeError) as e:
            yield name, dict(what=f"unreadable: {type(e).__name__}", ours="", ref="", ratio="",
                             first="", ratio_value=None, ref_name=""), ""
            continue
        try:
            kind = d.get("benchmark") if d.get("benchmark") in _SUMMARIZERS else _base(name)
            found = list(_SUMMARIZERS.get(kind, _rows_generic)(d)) or list(
                _rows_generic(d))
        except (TypeError, KeyError, ZeroDivisionError, AttributeError):
            found = list(_rows_generic(d))  # a changed format still shows its numbers
        for r in found:
            yield name, r, _device(d)


def table(files: dict) -> str:
    """Markdown table from {name: json path}."""
    lines = ["| benchmark | measurement | ours | reference (same run) | speed-up vs ref | "
             "first call, s | device |", "|---|---|---:|---:|---:|---:|---|"]
    for name, r, device in rows(files):
        lines.append(f"| {name} | {r['what']} | {r['ours']} | {r['ref']} | {r['ratio']} | "
                     f"{r['first']} | {device} |")
    return "\n".join(lines) + "\n"


def speedup_figure(files: dict):
    """Horizontal bars, log scale: every measurement's speed-up over the reference named
    beside it (measured in the same run), one colour per device; the line at 1x is parity.
    Rows without a reference are left out. Returns the matplotlib figure."""
    from lgas_jax._src.interface.plots.style import pyplot as _plt

    plt = _plt()
    got = [(f"{name}: {r['what']} (vs {r['ref_name']})", r["ratio_value"], dev)
           for name, r, dev in rows(files)
           if isinstance(r.get("ratio_value"), (int, float)) and r["ratio_value"] > 0]
    if not got:
        raise ValueError("no measurement with a reference in these files")
    devices = list(dict.fromkeys(dev for _, _, dev in got))
    colors = {dev: plt.cm.tab10(i % 10) for i, dev in enumerate(devices)}
    fig, ax = plt.subplots(figsize=(10, 0.28 * len(got) + 1.4))
    y = range(len(got))[::-1]
    ax.barh(list(y), [g[1] for g in got], color=[colors[g[2]] for g in got], log=True)
    ax.set_yticks(list(y), [g[0] for g in got], fontsize=7)
    ax.axvline(1.0, color="k", lw=0.8)
    for yi, (_, v, _) in zip(y, got):
        ax.text(v, yi, f" {v:.3g}x", va="center", fontsize=7)
    ax.set_xlabel("speed-up over the named reference, same run (log)")
    ax.legend(handles=[plt.Rectangle((0, 0), 1, 1, color=colors[d]) for d in devices],
              labels=devices, fontsize=7, loc="lower right")
    ax.set_title("lgas bench: ours against the references")
    return fig


def json_files(d: str, names) -> dict:
    """{stem: path} of the JSON files in a folder, in the order of the benchmark ``names``
    (render_cpu, render_gpu, observe_cpu, ...); others after them."""
    order = {n: i for i, n in enumerate(names)}
    stems = [os.path.splitext(os.path.basename(p))[0]
             for p in glob.glob(os.path.join(d, "*.json"))]
    return {s: os.path.join(d, s + ".json")
            for s in sorted(stems, key=lambda s: (order.get(_base(s), len(order)), s))}


def _base(stem: str) -> str:
    """'render_gpu' -> 'render', 'observe_gpu_1024' -> 'observe': the committed results carry
    the platform, and sometimes a size, after the name."""
    m = re.fullmatch(r"(.+?)_(?:cpu|gpu)(?:_.*)?", stem)
    return m.group(1) if m else stem
