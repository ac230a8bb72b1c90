"""The paper's evaluation (§V): batched episodes, Table I files, density figure, CLI pair.

Small settings as in test_pipeline (4 cm voxels, 40x24 camera, tiny random nets).
"""

import argparse
import csv
import json
import os

import jax
import numpy as np
import pytest

import lgas_jax as lg
from lgas_jax._src.scene.catalog import BOX
from lgas_jax._src.evaluation import report
from lgas_jax._src.evaluation.evaluate import default_batch_size, evaluate, region_density
from lgas_jax._src.interface.cli.evaluate import add_args, cmd_evaluate, config_from_args
from lgas_jax._src.planning.methods import PAPER_TABLE

from test_pipeline import CFG, TINY, small  # noqa: E402  (tests/ is on sys.path under pytest)

RANDOM = small("Random")

from lgas_jax._src.arm.robot_time import RobotTimeModel  # noqa: E402

# robot time from straight joint segments: these tests check the episodes, not the planner
FAST_ROBOT = RobotTimeModel(plan_motions=False)


@pytest.fixture(scope="module")
def nets():
    from lgas_jax._src.models.nets import init_variables, make_net

    net = make_net("roi", TINY)
    return {"roi": (net, init_variables(net, jax.random.PRNGKey(0)))}


# The Python evaluate calls here run on the sampled scenes as they come (scene_rule=False): the
# scene set's acceptance rule compiles programs of its own, tested in test_scene_set.py and
# through the CLI test below.
@pytest.fixture(scope="module")
def result(nets):
    # 3 scenes in chunks of 2: the last chunk is padded (one compile per method)
    return evaluate(jax.random.PRNGKey(11), 3, ["ours", RANDOM], cfg=CFG, scene_rule=False,
                    nets=nets,
                    batch_size=2, progress=False, robot=FAST_ROBOT)


def test_rows_and_episodes(result):
    assert [r["method"] for r in result.rows] == ["ours", "Random"]
    assert len(result.episodes) == 6
    for row in result.rows:
        eps = [e for e in result.episodes if e["method"] == row["method"]]
        assert sorted(e["scene"] for e in eps) == [0, 1, 2]
        assert row["episodes"] == 3
        assert row["sr_percent"] == pytest.approx(100 * np.mean([e["success"] for e in eps]))
        assert row["objects_moved_mean"] == pytest.approx(np.mean([e["objects_moved"]
                                                                   for e in eps]))
        assert row["viewpoints_std"] == pytest.approx(np.std([e["viewpoints"] for e in eps]))
        assert row["distinct_objects_moved_mean"] == pytest.approx(
            np.mean([e["distinct_objects_moved"] for e in eps]))
        for e in eps:  # removals per viewpoint, "|"-separated: distinct = the set of slots
            slots = [int(k) for k in e["removed"].replace("|", " ").split()]
            assert e["objects_moved"] == len(slots)
            assert e["distinct_objects_moved"] == len(set(slots))
        for e in eps:
            assert e["relocated"] + e["staged"] == e["objects_moved"]
            assert 0 <= e["place_failed"] <= e["place_tries"]
            assert e["total_s"] == pytest.approx(e["planning_s"] + e["robot_s"])
            assert e["planning_s"] > 0 and e["viewpoints"] <= CFG.max_views
            assert e["success"] == (e["final_coverage"] >= CFG.c_max)
    assert result.rows[0]["paper_sr_percent"] == PAPER_TABLE["ours"][0]
    assert result.rows[1]["paper_sr_percent"] is None
    # every method saw the same scenes and prompts
    by = {m: [(e["scene"], e["prompt"], e["density"]) for e in result.episodes
              if e["method"] == m] for m in ("ours", "Random")}
    assert by["ours"] == by["Random"]
    assert result.settings["prompt_mismatch"] == sum(
        not e["prompt_ok"] for e in result.episodes if e["method"] == "ours")
    assert set(result.compile_seconds) == {"ours", "Random"}
    # the programs were compiled from the inputs' shapes while the inputs were made: the real
    # chunks hit those executables (no compile after the first episode)
    assert result.settings["late_compile_seconds"] == 0.0
    assert result.settings["integrate_kernel"] == "xla"  # unset: "auto", the XLA form on a CPU
    # both methods run in one episode program: its seconds go to the method compiled first,
    # the repeat costs nothing
    assert sorted(result.compile_seconds.values())[0] == 0.0 < max(result.compile_seconds.values())
    st = result.settings
    assert st["startup_wall_seconds"] >= max(st["setup_wall_seconds"], st["compile_wall_seconds"])
    # the SR per density bin: a row per method, bins from the scenes' densities
    text = report.markdown_table(result)
    per_bin = text[text.index("SR (%) per region-density bin"):].splitlines()
    assert [ln.split(" | ")[0] for ln in per_bin[4:6]] == ["| ours", "| Random"]
    for r in result.rows:
        eps = [e for e in result.episodes if e["method"] == r["method"]]
        line = next(ln for ln in per_bin if ln.startswith(f"| {r['method']} |"))
        cells = [float(c) for c in line.strip("| ").split(" | ")[1:] if c != "--"]
        assert min(cells) <= r["sr_percent"] + 1e-9 and max(cells) >= r["sr_percent"] - 1e-9
        assert len(eps) == 3


@pytest.mark.slow  # compiles the one-episode program too
def test_same_key_same_table_and_episode_timing_agrees(result, nets):
    again = evaluate(jax.random.PRNGKey(11), 3, [RANDOM], cfg=CFG, scene_rule=False,
                     nets=nets, batch_size=2,
                     progress=False, timing="episode", robot=FAST_ROBOT)
    strip = lambda e: {k: v for k, v in e.items() if not k.endswith("_s")}  # noqa: E731
    first = [strip(e) for e in result.episodes if e["method"] == "Random"]
    assert [strip(e) for e in again.episodes] == first
    assert again.settings["timing"] == "episode"


def test_default_batch_and_threaded_compile_agree(result, nets):
    # the backend's default chunk (1 scene on a CPU: padded chunks of 2 before) and programs
    # compiled in two threads give the same episodes as the fixture's chunks of 2
    again = evaluate(jax.random.PRNGKey(11), 3, [RANDOM], cfg=CFG, scene_rule=False,
                     nets=nets, progress=False,
                     compile_workers=2, robot=FAST_ROBOT)
    strip = lambda e: {k: v for k, v in e.items() if not k.endswith("_s")}  # noqa: E731
    assert [strip(e) for e in again.episodes] == [strip(e) for e in result.episodes
                                                  if e["method"] == "Random"]
    assert again.settings["batch_size"] == min(3, default_batch_size())
    assert all(again.settings[f"{k}_wall_seconds"] > 0 for k in ("setup", "compile", "episodes"))
    with pytest.raises(ValueError, match="compile_workers"):
        evaluate(jax.random.PRNGKey(0), 1, [RANDOM], cfg=CFG, scene_rule=False, compile_workers=0,
                 progress=False)


def test_tasks_prepared_on_a_host_device(result, nets, monkeypatch):
    # on an accelerator the prompts and ROIs are made on the CPU device (committed arrays
    # there); the episodes must not change and the stacked ROIs must reach the episode program
    from lgas_jax._src.evaluation import evaluate as ev

    monkeypatch.setattr(ev, "_host_device", lambda: jax.devices("cpu")[0])
    again = evaluate(jax.random.PRNGKey(11), 3, [RANDOM], cfg=CFG, scene_rule=False,
                     nets=nets, batch_size=2,
                     progress=False, robot=FAST_ROBOT)
    strip = lambda e: {k: v for k, v in e.items() if not k.endswith("_s")}  # noqa: E731
    assert [strip(e) for e in again.episodes] == [strip(e) for e in result.episodes
                                                  if e["method"] == "Random"]


def test_robot_time_in_worker_processes_as_in_this_process(result, nets):
    # planned motions (RRT-Connect, seeded per motion) give the same robot time in a spawned
    # worker as here, and the rows keep their order
    runs = [evaluate(jax.random.PRNGKey(11), 2, [RANDOM], cfg=CFG, scene_rule=False,
                     nets=nets, batch_size=2,
                     progress=False, robot_workers=w) for w in (0, 1)]  # the fixture's program
    timed = ("planning_s", "total_s")
    strip = lambda e: {k: v for k, v in e.items() if k not in timed}  # noqa: E731
    assert [strip(e) for e in runs[1].episodes] == [strip(e) for e in runs[0].episodes]
    assert [e["scene"] for e in runs[1].episodes] == [0, 1]
    assert all(e["robot_s"] > 0 for e in runs[1].episodes)
    assert [r.settings["robot_workers"] for r in runs] == [0, 1]
    with pytest.raises(ValueError, match="robot-time workers"):
        evaluate(jax.random.PRNGKey(0), 1, [RANDOM], cfg=CFG, scene_rule=False, robot_workers=-1,
                 progress=False)


def test_robot_time_workers_start_from_a_script_without_a_main_guard(tmp_path):
    # spawned workers must not run the caller's script again (it would spawn workers itself)
    import subprocess
    import sys

    script = tmp_path / "no_guard.py"
    script.write_text("import os\n"
                      "from lgas_jax._src.arm.robot_pool import RobotTimePool\n"
                      "with RobotTimePool(workers=1) as pool:\n"
                      "    child = pool._pool.apply(os.getpid)\n"
                      "print('child', child != os.getpid(), os.environ.get('JAX_PLATFORMS'))\n")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=120, env={k: v for k, v in os.environ.items()
                                           if k != "JAX_PLATFORMS"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == ["child True None"]


@pytest.mark.slow  # a second compile of the episode program
def test_xla_options_compile_their_own_program(result, nets):
    # an option that does not apply on this backend (GPU autotuning) gives the same episodes;
    # the program is compiled anew (options are part of the executable cache key) and recorded
    opts = {"xla_gpu_autotune_level": "0"}
    again = evaluate(jax.random.PRNGKey(11), 3, [RANDOM], cfg=CFG, scene_rule=False,
                     nets=nets, batch_size=2,
                     progress=False, xla_options=opts, robot=FAST_ROBOT)
    strip = lambda e: {k: v for k, v in e.items() if not k.endswith("_s")}  # noqa: E731
    assert [strip(e) for e in again.episodes] == [strip(e) for e in result.episodes
                                                  if e["method"] == "Random"]
    assert again.compile_seconds["Random"] > 0 and again.settings["xla_options"] == opts
    assert result.settings["xla_options"] == {}


def test_unknown_xla_option_fails_before_the_episodes(result):
    assert result.settings["xla_options"] == {}
    with pytest.raises(ValueError, match="xla_no_such_option"):
        evaluate(jax.random.PRNGKey(0), 1, [RANDOM], cfg=CFG, scene_rule=False, progress=False,
                 xla_options={"xla_no_such_option": "1"})


def test_xla_option_arguments():
    from lgas_jax._src.interface.cli.evaluate import xla_options_from_args

    assert xla_options_from_args(["xla_gpu_autotune_level=0", "--xla_a = b"]) == {
        "xla_gpu_autotune_level": "0", "xla_a": "b"}
    for bad in ("xla_gpu_autotune_level", "=0", "xla_x="):
        with pytest.raises(ValueError, match="NAME=VALUE"):
            xla_options_from_args([bad])


def test_write_results(result, tmp_path):
    paths = report.write_results(result, tmp_path, command="lgas evaluate --n-scenes 3")
    names = sorted(os.path.basename(p) for p in paths)
    assert names == ["density.png", "episodes.csv", "run.json", "table.csv", "table.md"]
    md = (tmp_path / "table.md").read_text()
    assert md.startswith("Command: `lgas evaluate --n-scenes 3`")
    assert "| ours |" in md and "2.69±1.72" in md and "| Random |" in md
    header = next(ln for ln in md.splitlines() if ln.startswith("| Method"))
    assert "| # Obj-moved | # Distinct obj. | # Viewpoints |" in header
    ours = next(ln for ln in md.splitlines() if ln.startswith("| ours |"))
    assert ours.count("|") == header.count("|")
    rows = list(csv.DictReader(open(tmp_path / "table.csv")))
    assert [r["method"] for r in rows] == ["ours", "Random"]
    assert len(list(csv.DictReader(open(tmp_path / "episodes.csv")))) == 6
    assert (tmp_path / "density.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    meta = json.loads((tmp_path / "run.json").read_text())
    assert meta["command"].startswith("lgas evaluate") and meta["settings"]["n_scenes"] == 3


def test_region_density_and_bins():
    z0 = 0.4
    sc = lg.make_scene((0.5, -0.4, z0), (1.1, 0.4, z0 + 0.3), [
        dict(type=BOX, size=(0.02, 0.02, 0.02), pos=(0.6, 0.0, z0 + 0.02)),   # anchor
        dict(type=BOX, size=(0.02, 0.02, 0.02), pos=(0.9, 0.1, z0 + 0.02)),   # behind it
        dict(type=BOX, size=(0.02, 0.02, 0.02), pos=(1.0, -0.3, z0 + 0.02)),  # behind it
        dict(type=BOX, size=(0.02, 0.02, 0.02), pos=(0.55, 0.3, z0 + 0.02)),  # in front
    ])
    roi = lg.roi_for(sc, 0, "behind", lg.GridConfig(voxel=0.04))
    assert region_density(sc, roi) == pytest.approx(2 / (0.5 * 0.8 * 0.3), rel=1e-5)
    assert region_density(sc.with_active(np.array([1, 0, 1, 1], bool)), roi) == pytest.approx(
        1 / (0.5 * 0.8 * 0.3), rel=1e-5)
    edges, idx = report.density_bins([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0], 4)
    assert len(edges) == 5 and idx.tolist() == [0, 0, 1, 1, 2, 2, 3, 3]
    edges, idx = report.density_bins([2.0, 2.0, 2.0], 4)  # one distinct value: one bin
    assert len(edges) == 2 and idx.tolist() == [0, 0, 0]


def test_bad_arguments(nets):
    with pytest.raises(ValueError, match="unknown method 'S-XX'.*ours"):
        evaluate(jax.random.PRNGKey(0), 1, ["S-XX"], cfg=CFG, scene_rule=False,
                 nets=nets, progress=False)
    with pytest.raises(ValueError, match="n_scenes"):
        evaluate(jax.random.PRNGKey(0), 0, cfg=CFG, scene_rule=False, progress=False)
    with pytest.raises(ValueError, match="timing"):
        evaluate(jax.random.PRNGKey(0), 1, [RANDOM], cfg=CFG, scene_rule=False,
                 timing="fast", progress=False)
    with pytest.raises(ValueError, match="twice"):
        evaluate(jax.random.PRNGKey(0), 1, ["ours", "RS-VB"], cfg=CFG, scene_rule=False,
                 progress=False)


def _args(argv):
    p = argparse.ArgumentParser()
    add_args(p)
    return p.parse_args(argv)


def test_cli_arguments():
    a = _args([])
    assert (a.n_scenes, a.methods, a.out, a.preset, a.timing) == (100, "all", "results",
                                                                  "paper", "batched")
    paper = config_from_args(a)
    assert (paper.cam.width, paper.cam.height, paper.mpc.budget) == (320, 180, 3500)
    s = config_from_args(_args(["--preset", "smoke", "--width", "64"]))
    assert (s.cam.width, s.cam.height) == (64, 90) and s.mpc.budget < 3500
    # the methods' own settings: the smoke preset shrinks the budgets IG, Oracle and Random
    # bring, --trunk-dtype reaches the learned ones only
    from lgas_jax._src.interface.cli.evaluate import SMOKE_OWN_MPC, methods_from_args
    from lgas_jax._src.planning.config import CHEAP_MPC

    got = {m.name: m.default_config for m in methods_from_args(
        _args(["--preset", "smoke", "--methods", "ours,IG", "--trunk-dtype", "bfloat16"]))}
    assert got["IG"].mpc == SMOKE_OWN_MPC and got["IG"].trunk_dtype == "float32"
    assert got["ours"].mpc is None and got["ours"].trunk_dtype == "bfloat16"
    paper = {m.name: m.default_config for m in methods_from_args(_args(["--methods", "paper"]))}
    assert set(paper) == {"ours", "RS-RB", "RS-NB", "S-VB", "S-NB"}
    assert methods_from_args(_args(["--methods", "Oracle"]))[0].default_config.mpc == CHEAP_MPC


@pytest.mark.slow
def test_cmd_evaluate_writes_results(tmp_path):
    out = tmp_path / "res"
    rc = cmd_evaluate(_args(["--n-scenes", "1", "--methods", "Random", "--preset", "smoke",
                             "--width", "40", "--height", "24", "--out", str(out),
                             "--robot-time", "straight", "--no-progress"]),
                      command="lgas evaluate (test)")
    assert rc == 0 and (out / "table.md").exists() and (out / "density.png").exists()


def test_precompile_lowers_longest_compile_first(monkeypatch):
    """start_precompile lowers the program expected to compile longest first (so its XLA
    compile starts first), compiles a repeated program once, and reports seconds per job in
    the jobs' own order."""
    import collections

    from lgas_jax._src.evaluation import runner

    fake = collections.namedtuple("fake", "kind")
    lowered = []

    class Lowered:
        def __init__(self, kind):
            self.kind = kind

        def compile(self, compiler_options=None):
            return f"exe-{self.kind}"

    def lower(batched, scorers, cfg, args, mesh):
        name = "/".join(s.kind for s in scorers)
        lowered.append(name)
        return Lowered(name)

    monkeypatch.setattr(runner, "_lower", lower)
    monkeypatch.setattr(runner, "_COMPILED", {})
    # tables of planners: the one with the most branches compiles longest
    tables = [("random",), ("roi", "scene", "ig"), ("scene",), ("roi", "scene", "ig"),
              ("ig", "oracle")]
    jobs = [(True, tuple(fake(k) for k in t), None, (np.zeros(2),), None) for t in tables]
    seconds = runner.start_precompile(jobs, workers=2)()
    assert lowered == ["roi/scene/ig", "ig/oracle", "random", "scene"]
    assert seconds[3] == 0.0 and all(s > 0 for i, s in enumerate(seconds) if i != 3)
    assert sorted(runner._COMPILED.values()) == sorted(f"exe-{'/'.join(t)}" for t in set(tables))


def test_precompile_progress_names_programs(monkeypatch):
    """The compile bar counts each distinct program once, as it finishes, and its postfix names
    the program being traced and those compiling, by the methods that share them."""
    import collections
    import threading
    import time

    from lgas_jax._src.evaluation import runner

    fake = collections.namedtuple("fake", "kind")
    gate = threading.Event()

    class Lowered:
        def __init__(self, kind):
            self.kind = kind

        def compile(self, compiler_options=None):
            gate.wait(5)  # every compile still runs while the bar is read below
            return f"exe-{self.kind}"

    class Bar:
        def __init__(self):
            self.n, self.postfixes = 0, []

        def update(self, k):
            self.n += k

        def set_postfix_str(self, text):
            self.postfixes.append(text)

    monkeypatch.setattr(runner, "_lower", lambda b, scorers, c, a, m: Lowered(scorers[0].kind))
    monkeypatch.setattr(runner, "_COMPILED", {})
    kinds = ["roi", "scene", "roi", "ig"]
    jobs = [(True, (fake(k),), None, (np.zeros(2),), None) for k in kinds]
    assert runner.precompile_count(jobs) == 3
    bar = Bar()
    wait = runner.start_precompile(jobs, workers=3, labels=["ours", "S-VB", "RS-RB", "IG"],
                                   bar=bar)
    assert bar.postfixes[0] == "tracing ours/RS-RB"  # the first program, shared by two
    assert bar.postfixes[-1] == "compiling ours/RS-RB, S-VB, IG" and bar.n == 0
    gate.set()
    for _ in range(100):  # counted as each compile ends, before anyone waits for it
        if bar.n == 3:
            break
        time.sleep(0.05)
    assert bar.n == 3
    wait()
    assert bar.n == 3 and bar.postfixes[-1] == ""
    assert runner.precompile_count(jobs) == 0


def test_ticking_redraws_on_a_terminal_only():
    import time

    from lgas_jax._src.runtime.progress import ticking

    class Stream:
        def __init__(self, tty):
            self.tty = tty

        def isatty(self):
            return self.tty

    class Bar:
        disable = False

        def __init__(self, tty):
            self.fp, self.redraws = Stream(tty), 0

        def refresh(self):
            self.redraws += 1

    tty, log = Bar(True), Bar(False)
    for bar in (tty, log):
        with ticking(bar, interval=0.05):
            time.sleep(0.3)
    assert tty.redraws >= 3 and log.redraws == 0
    n = tty.redraws
    time.sleep(0.15)
    assert tty.redraws == n  # the thread stopped with the block
