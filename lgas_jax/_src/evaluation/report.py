"""Table I (Markdown + CSV, beside the paper's numbers) and the region-density figure (§V).

Host-side only: rows are plain dicts made from EpisodeResults by ``episode_row``.
"""

from __future__ import annotations

import csv
import io
import json
import os

import numpy as np

from lgas_jax._src.runtime import fileio
from lgas_jax._src.planning.methods import PAPER_TABLE
from lgas_jax._src.scene.gripper import REFUSAL_REASONS

EPISODE_FIELDS = ("method", "scene", "prompt", "anchor", "direction", "prompt_ok", "density",
                  "success", "objects_moved", "distinct_objects_moved", "viewpoints",
                  "coverage0", "final_coverage", "planning_s", "robot_s", "total_s",
                  "robot_move_s", "robot_pick_place_s", "robot_restore_s", "robot_capture_s",
                  "robot_gripper_s", "robot_failed_plans", "grasp_skipped",
                  "grasp_skipped_standing", "relocated",
                  "staged", "tabled", "place_tries", "place_failed", "removed",
                  *(f"refused_{r}" for r in REFUSAL_REASONS),
                  *(f"standing_{r}" for r in REFUSAL_REASONS))
TABLE_FIELDS = ("method", "episodes", "sr_percent", "objects_moved_mean", "objects_moved_std",
                "distinct_objects_moved_mean", "distinct_objects_moved_std",
                "viewpoints_mean", "viewpoints_std", "planning_s_mean", "planning_s_std",
                "robot_s_mean", "robot_s_std", "total_s_mean", "total_s_std",
                "final_coverage_mean", "robot_failed_plans", "grasp_skipped_mean",
                "grasp_skipped_standing_mean",
                "relocated_mean", "staged_mean", "place_tries_mean", "place_failed_mean",
                "paper_sr_percent", "paper_objects_moved",
                "paper_viewpoints", "paper_time_s")


def episode_row(res, task) -> dict:
    """One episode as a flat dict (EPISODE_FIELDS). Planning time = prompt parsing + core."""
    plan = res.planning_seconds + res.parse_seconds
    rb = res.robot_breakdown
    places = res.placements
    rec = res.record
    return dict(method=res.method, scene=task.index, prompt=task.prompt, anchor=task.anchor,
                direction=task.direction, prompt_ok=bool(task.prompt_ok),
                density=float(task.density), success=bool(res.success),
                objects_moved=int(res.objects_moved),
                distinct_objects_moved=int(res.distinct_objects_moved),
                viewpoints=int(res.unique_viewpoints),
                coverage0=float(res.coverage0), final_coverage=float(res.final_coverage),
                planning_s=float(plan), robot_s=float(res.robot_seconds),
                total_s=float(plan + res.robot_seconds), robot_move_s=rb["move"],
                robot_pick_place_s=rb["pick_place"], robot_restore_s=rb["restore"],
                robot_capture_s=rb["capture"], robot_gripper_s=rb["gripper"],
                robot_failed_plans=int(rb["failed"]), grasp_skipped=int(res.grasp_skipped),
                grasp_skipped_standing=int(res.grasp_skipped_standing),
                relocated=sum(p["where"] == "board" for p in places),
                staged=sum(p["where"] != "board" for p in places),
                tabled=sum(p["where"] == "table" for p in places),
                place_tries=0 if rec is None else int(rec.place_tries),
                place_failed=int(res.placement_failures),
                removed=" | ".join(" ".join(str(s) for s in v) for v in res.removed_per_view),
                **{f"refused_{r}": int(res.refusals.get(r, 0)) for r in REFUSAL_REASONS},
                **{f"standing_{r}": int(res.refusals_standing.get(r, 0))
                   for r in REFUSAL_REASONS})


def _ms(x):
    x = np.asarray(x, np.float64)
    return (float(x.mean()), float(x.std())) if x.size else (float("nan"), float("nan"))


def summarize(method: str, episodes: list) -> dict:
    """Table I row of one method from its episode rows (means and population stds)."""
    row = dict(method=method, episodes=len(episodes),
               sr_percent=100.0 * float(np.mean([e["success"] for e in episodes]))
               if episodes else float("nan"))
    for name, col in (("objects_moved", "objects_moved"),
                      ("distinct_objects_moved", "distinct_objects_moved"),
                      ("viewpoints", "viewpoints"),
                      ("planning_s", "planning_s"), ("robot_s", "robot_s"),
                      ("total_s", "total_s")):
        row[name + "_mean"], row[name + "_std"] = _ms([e[col] for e in episodes])
    row["final_coverage_mean"] = _ms([e["final_coverage"] for e in episodes])[0]
    row["robot_failed_plans"] = int(sum(e.get("robot_failed_plans", 0) for e in episodes))
    row["grasp_skipped_mean"] = _ms([e.get("grasp_skipped", 0) for e in episodes])[0]
    standing = [e.get("grasp_skipped_standing") for e in episodes]  # None: journalled before
    row["grasp_skipped_standing_mean"] = (None if any(v is None for v in standing)
                                          else _ms(standing)[0])
    for name in ("relocated", "staged", "place_tries", "place_failed"):
        vals = [e.get(name) for e in episodes]  # None: rows of a run journalled without them
        row[name + "_mean"] = None if any(v is None for v in vals) else _ms(vals)[0]
    paper = PAPER_TABLE.get(method)
    row.update(paper_sr_percent=paper[0] if paper else None,
               paper_objects_moved=f"{paper[1][0]}±{paper[1][1]}" if paper else None,
               paper_viewpoints=f"{paper[2][0]}±{paper[2][1]}" if paper else None,
               paper_time_s=f"{paper[3][0]}±{paper[3][1]}" if paper else None)
    return row


def _num(x, digits=2):
    return "--" if x is None else f"{x:.{digits}f}"


def _pm(row, name, digits=2):
    return f"{row[name + '_mean']:.{digits}f} ± {row[name + '_std']:.{digits}f}"


def markdown_table(res) -> str:
    """Table I as Markdown, ours beside the paper's (§V, Table I), with the run's settings."""
    s = res.settings
    planned = (s.get("robot") or {}).get("plan_motions", True)
    lines = [f"Table I -- {s['n_scenes']} scenes, timing: {s['timing']}, device: {s['device']}"
             + (f"; UNTRAINED nets: {', '.join(s['untrained_nets'])} (learned rows are not "
                "meaningful)" if s.get("untrained_nets") else ""), "",
             "| Method | SR (%) | # Obj-moved | # Distinct obj. | # Viewpoints | Planning (s) "
             f"| Robot, {'planned' if planned else 'straight'} (s) | Total (s) | Failed motions | Ungraspable skipped "
             "| Relocated / staged | No place "
             "| Paper SR (%) | Paper # Obj-moved | Paper # Viewpoints | Paper time (s) |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in res.rows:
        paper = [str(r[k]) if r[k] is not None else "--" for k in
                 ("paper_sr_percent", "paper_objects_moved", "paper_viewpoints", "paper_time_s")]
        lines.append(f"| {r['method']} | {r['sr_percent']:.0f} | {_pm(r, 'objects_moved')} | "
                     f"{_pm(r, 'distinct_objects_moved')} | {_pm(r, 'viewpoints')} | "
                     f"{_pm(r, 'planning_s')} | "
                     f"{_pm(r, 'robot_s', 1)} | {_pm(r, 'total_s', 1)} | "
                     f"{r['robot_failed_plans']} | {r['grasp_skipped_mean']:.2f} "
                     f"({_num(r.get('grasp_skipped_standing_mean'))}) | "
                     f"{_num(r['relocated_mean'])} / {_num(r['staged_mean'])} | "
                     f"{_num(r['place_failed_mean'])} of {_num(r['place_tries_mean'])} | "
                     + " | ".join(paper)
                     + " |")
    lines += ["", f"Prompts whose parse grounded elsewhere (generated ROI used): "
              f"{s['prompt_mismatch']} of {s['n_scenes']}.",
              "Means ± population std over all episodes (failures included). # Obj-moved counts "
              "removals (an object removed at two viewpoints twice), # Distinct obj. the "
              "different objects removed. Planning = prompt "
              "parsing + the jitted episode, compile excluded"
              + (" (batched: chunk wall time / scenes in the chunk)" if s["timing"] == "batched"
                 else "") + ("; robot time: every arm motion planned with RRT-Connect and "
                             "timed under the joint limits" if planned else
                             "; robot time: every arm motion timed as its straight joint "
                             "segment, unplanned (a lower bound)")
              + ", constants for the gripper and the captures "
              "(robot_time.py). Failed motions: motions that could not be planned (all episodes;"
              " each adds its straight joint-space time). Ungraspable skipped: objects per "
              "episode the removal policy would have taken but the arm could not grasp "
              "(in brackets: those of them never removed later in the episode). "
              "Relocated / staged: removals per episode put on the board / carried out of the "
              "shelf (to the side table); no place: place searches per episode that found "
              "no place at all, of those run (--: some episodes were recorded before these "
              "counts were kept)."]
    lines += [""] + density_sr_table(res)
    return "\n".join(lines) + "\n"


def density_sr_table(res, n_bins: int = 4) -> list:
    """Markdown lines: SR (%) of every method per region-density bin (``density_bins``,
    quartiles of the scenes' densities)."""
    scenes = {e["scene"]: e["density"] for e in res.episodes}
    if not scenes:
        return []
    ids = sorted(scenes)
    edges, idx = density_bins([scenes[i] for i in ids], n_bins)
    bin_of = dict(zip(ids, idx))
    n_b = edges.size - 1
    head = " | ".join(f"{edges[b]:.0f}-{edges[b + 1]:.0f} ({int(np.sum(idx == b))})"
                      for b in range(n_b))
    lines = ["SR (%) per region-density bin (objects / m³; scenes per bin):", "",
             f"| Method | {head} |", "|---|" + "---:|" * n_b]
    for r in res.rows:
        eps = [e for e in res.episodes if e["method"] == r["method"]]
        cells = []
        for b in range(n_b):
            hit = [e["success"] for e in eps if bin_of[e["scene"]] == b]
            cells.append(f"{100 * np.mean(hit):.0f}" if hit else "--")
        lines.append(f"| {r['method']} | " + " | ".join(cells) + " |")
    return lines


def _csv(rows, fields) -> bytes:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(fields), extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow(r)
    return buf.getvalue().encode()


def density_bins(densities, n_bins: int = 4):
    """Bin edges of the densities and each value's bin index: one bin per distinct value when
    there are at most ``n_bins`` of them, else ``n_bins`` quantile bins (fewer where quantiles
    coincide). Every bin holds at least one value."""
    d = np.asarray(densities, np.float64)
    if not d.size:
        return np.array([0.0, 1.0]), np.zeros(0, np.int64)
    values = np.unique(d)
    if values.size <= n_bins:  # the data's own values: no empty or split bins
        mid = 0.5 * (values[:-1] + values[1:])
        pad = 0.5 * (np.min(np.diff(values)) if values.size > 1 else 1.0)
        edges = np.concatenate([[values[0] - pad], mid, [values[-1] + pad]])
    else:
        edges = np.unique(np.quantile(d, np.linspace(0, 1, n_bins + 1)))
    idx = np.clip(np.searchsorted(edges, d, side="right") - 1, 0, edges.size - 2)
    used = np.unique(idx)  # quantile ties can leave a bin empty: merge it away
    if used.size < edges.size - 1:
        edges = np.concatenate([edges[used], edges[-1:]])
        idx = np.searchsorted(used, idx)
    return edges, idx


# Methods on one density figure: a colour, marker and dash each, and a slot of their own in
# every bin (SR as grouped bars: equal rates, e.g. 100% everywhere, stay side by side).
_MARKERS = ("o", "s", "^", "v", "D", "P", "X", "*", "h", "<", ">", "p")
_DASHES = ("-", "--", "-.", ":")


def density_figure_png(res, n_bins: int = 4) -> bytes:
    """PNG bytes of ``density_figure``."""
    import matplotlib.pyplot as plt

    fig = density_figure(res, n_bins)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def density_figure(res, n_bins: int = 4):
    """The region-density figure (matplotlib): SR, objects moved, viewpoints per density bin
    (``density_bins``: as many as the data has, each labelled with its mean density and scene
    count); legend outside the data."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    eps = res.episodes
    methods = res.settings["methods"]
    scenes = [e for e in eps if e["method"] == methods[0]]
    dens = [e["density"] for e in scenes]
    edges, idx_scene = density_bins(dens, n_bins)
    n_b = edges.size - 1
    centres = [np.mean([d for d, b in zip(dens, idx_scene) if b == k]) for k in range(n_b)]
    per_bin = np.bincount(idx_scene, minlength=n_b)
    width = 0.8 / len(methods)  # each method's slot in a bin
    handles = []
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2), layout="constrained")
    for j, name in enumerate(methods):
        rows = [e for e in eps if e["method"] == name]
        idx = np.clip(np.searchsorted(edges, [e["density"] for e in rows], side="right") - 1,
                      0, n_b - 1)
        x = np.arange(n_b) + (j - (len(methods) - 1) / 2) * width
        mean = lambda col, scale=1.0: [  # noqa: E731
            scale * np.mean([r[col] for r, b in zip(rows, idx) if b == k])
            if np.any(idx == k) else np.nan for k in range(n_b)]
        color = f"C{j % 10}"
        style = dict(marker=_MARKERS[j % len(_MARKERS)], ls=_DASHES[j % len(_DASHES)],
                     color=color, ms=6, lw=1.4)
        sr = mean("success", 100.0)
        axes[0].bar(x, sr, width * 0.9, color=color)
        for xk, v in zip(x, sr):  # a 0% bar has no height: say so, it is not missing
            if v == 0:
                axes[0].text(xk, 1.0, "0", ha="center", va="bottom", fontsize=7, color=color)
        for ax, col in zip(axes[1:], ("objects_moved", "viewpoints")):
            ax.plot(x, mean(col), alpha=0.9, **style)
        handles.append(Line2D([], [], label=name, **style))  # one key for bars and lines
    ticks = [f"{c:.0f}\n({n} scene{'s' if n != 1 else ''})" for c, n in zip(centres, per_bin)]
    for ax, title in zip(axes, ("SR (%)", "# objects moved (removals)", "# viewpoints")):
        ax.set_xlabel("region density (objects / m³), mean of the bin")
        ax.set_title(title)
        ax.grid(alpha=0.3, axis="y")
        ax.set_xticks(np.arange(n_b), ticks)
        ax.set_xlim(-0.5, n_b - 0.5)
    axes[0].set_ylim(0, 105)
    fig.legend(handles=handles, loc="outside right center", fontsize=8, frameon=False)
    what = "bins, one per distinct density" if n_b == np.unique(dens).size and n_b <= n_bins \
        else "quantile bins of region density"
    fig.suptitle(f"{res.settings['n_scenes']} scenes in {n_b} {what}"
                 + (" -- UNTRAINED nets" if res.settings.get("untrained_nets") else ""))
    return fig


def write_results(res, out_dir, command: str | None = None) -> list:
    """Write table.md, table.csv, episodes.csv, density.png and run.json (settings, command)
    atomically into ``out_dir``; returns the paths."""
    out_dir = os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    md = markdown_table(res)
    if command:
        md = f"Command: `{command}`\n\n" + md
    files = {"table.md": md.encode(), "table.csv": _csv(res.rows, TABLE_FIELDS),
             "episodes.csv": _csv(res.episodes, EPISODE_FIELDS),
             "density.png": density_figure_png(res),
             "run.json": (json.dumps(dict(command=command, settings=res.settings,
                                          compile_seconds=res.compile_seconds), indent=1,
                                     default=str) + "\n").encode()}
    paths = []
    for name, data in files.items():
        path = os.path.join(out_dir, name)
        fileio.atomic_write_bytes(path, data)
        paths.append(path)
    return paths
