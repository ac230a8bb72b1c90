"""The paper's simulation experiment (§V): N seeded scenes, every method, Table I and Fig. 5.

``evaluate`` samples the scenes (``sample_scenes``), one prompt per scene (``make_prompt`` with
the grid, so the ROI is never empty), parses and grounds it like a user's prompt, and runs every
method on every scene -- batched: the jitted episode is vmapped over chunks of ``batch_size``
scenes (timing="batched", planning time per episode = chunk wall time / scenes in the chunk), or
one scene per call (timing="episode", the per-episode latency). Compilation is done ahead of
time and reported apart. All methods share the scenes, prompts and episode keys.

A prompt whose parse grounds to a different object or direction than the one it was generated
for is counted (``prompt_mismatch``) and the generated ROI is used, so the planners are compared
on the same task. Objects moved and viewpoints are averaged over all episodes (failures count
what they did, up to the limits); ``episodes.csv`` has every episode.
"""

from __future__ import annotations

import collections
import json
import time
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from lgas_jax._src.runtime import distributed, fileio, program_cache
from lgas_jax._src.sensing import voxels
from lgas_jax._src.planning import methods as methods_lib
from lgas_jax._src.evaluation import journal as journal_lib, report
from lgas_jax._src.planning.config import SensingConfig
from lgas_jax._src.evaluation.result import result_from_record
from lgas_jax._src.arm.robot_pool import RobotTimePool
from lgas_jax._src.arm.robot_time import ROBOT, RobotTimeModel
from lgas_jax._src.evaluation.runner import (EPISODE_AXES, check_compiler_options,
                                           compiled_episode, episode_args,
                                           precompile_count, start_precompile)
from lgas_jax._src.evaluation.scene_set import evaluation_scenes
from lgas_jax._src.evaluation.tasks import Task, make_task, make_tasks, region_density  # noqa: F401
from lgas_jax._src.scene.scene import SceneConfig, sample_scenes
from lgas_jax._src.sensing.views import initial_viewpoint

TIMINGS = ("batched", "episode")
# Scenes per vmapped call when none is given. A vmapped episode runs until its slowest scene
# ends (the finished ones still compute, masked), which only pays where the batch runs in
# parallel: on 2 CPU cores 20 scenes x 3 methods took 106 s in batches of 10 and 75 s one by
# one (same episodes), on an H100 batches of 100 ran the 800 episodes in 4.5 s of wall
# (results/gpu_eval_2/).
DEFAULT_BATCH = {"cpu": 1}
ACCELERATOR_BATCH = 100


def default_batch_size() -> int:
    """Scenes per vmapped call for the default backend: 1 on a CPU, 100 on an accelerator."""
    return DEFAULT_BATCH.get(jax.default_backend(), ACCELERATOR_BATCH)


@dataclass
class EvalResult:
    """rows: one Table I row per method (report.summarize); episodes: one dict per episode;
    settings: what was run; compile_seconds: per method."""

    rows: list
    episodes: list
    settings: dict
    compile_seconds: dict = field(default_factory=dict)


def _host_device():
    """The CPU device when the default backend is an accelerator, else None (the default
    device): where ``evaluate`` prepares the prompts and ROIs."""
    if jax.default_backend() == "cpu":
        return None
    try:
        return jax.devices("cpu")[0]
    except RuntimeError:  # JAX_PLATFORMS without cpu
        return None


def _take(tree, idx):
    return jax.tree_util.tree_map(lambda x: x[idx], tree)


def _chunk_step(batch_size, timing, mesh) -> int:
    step = batch_size if timing == "batched" else 1
    return step * mesh.size if mesh is not None else step  # batch_size scenes per device


def _vmapped(step, mesh) -> bool:
    """Whether chunks go through the vmapped program; a chunk of one scene on one device runs
    the single-scene program (the same episodes as timing="episode", to the last bit)."""
    return step > 1 or mesh is not None


def _chunk_args(a, step, n, keys, scenes, boxes, masks, variables, method, mesh):
    """The core's arguments for the chunk of ``step`` scenes starting at ``a`` (variables:
    the run's table's; method: the MethodIndex)."""
    if _vmapped(step, mesh):  # pad the last chunk with its last scene: one compile
        idx = jnp.asarray(np.minimum(np.arange(a, a + step), n - 1))
        args = episode_args(keys[idx], _take(scenes, idx), boxes[idx], masks[idx], variables,
                            method)
    else:
        args = episode_args(keys[a], _take(scenes, a), boxes[a], masks[a], variables, method)
    return distributed.place(args, mesh, EPISODE_AXES) if mesh is not None else args


def _start_precompile(chosen, table, scenes, keys, boxes, masks, cfg, step, mesh, workers,
                      longest_first: bool = True, options: dict | None = None,
                      progress: bool = False):
    """Start compiling the episode program of the methods (runner.start_precompile; one for
    all of them: they differ in data only) -> ``wait()``, which returns {method name: seconds}
    (the program's seconds on the first method, 0.0 on the others). table: the run's
    methods.MethodTable; scenes,
    boxes and masks may be abstract (ShapeDtypeStruct leaves) when mesh is None. progress: a
    bar counts the programs until ``wait()`` returns, with the elapsed time and what is being
    traced and compiled."""
    import contextlib

    from lgas_jax._src.runtime.progress import progress_bar, ticking

    n, jobs = len(keys), []
    for m in chosen:
        def chunk(keys, scenes, boxes, masks, method=table.index[m.name]):
            return _chunk_args(0, step, n, keys, scenes, boxes, masks, table.variables, method,
                               mesh)

        args = chunk(keys, scenes, boxes, masks) if mesh is not None else jax.eval_shape(
            chunk, keys, scenes, boxes, masks)
        jobs.append((_vmapped(step, mesh), table.scorers, cfg, args, mesh))
    count = precompile_count(jobs, options)
    bar = progress_bar(total=count, desc=f"compiling {count} episode program"
                       f"{'s' if count != 1 else ''} of {len(chosen)} methods", unit="program", enabled=progress and count > 0,
                       bar_format="{desc}: {n_fmt}/{total_fmt} ready [{elapsed}{postfix}]")
    tick = contextlib.ExitStack()
    tick.enter_context(ticking(bar))
    tick.callback(bar.close)
    try:
        wait = start_precompile(jobs, workers, longest_first, options,
                                labels=[m.name for m in chosen], bar=bar)
    except BaseException:
        tick.close()
        raise

    def done():
        with tick:
            return {m.name: s for m, s in zip(chosen, wait())}

    return done


def _abstract_inputs(k_scene, scene_cfg, n: int, grid):
    """Shapes of the scenes and of the stacked ROI boxes (n, 2, 3) and masks (n, X, Y, Z) that
    ``evaluate`` prepares: enough to compile the episode programs meanwhile."""
    scenes = jax.eval_shape(lambda k: sample_scenes(k, scene_cfg, n), k_scene)
    return (scenes, jax.ShapeDtypeStruct((n, 2, 3), jnp.float32),
            jax.ShapeDtypeStruct((n, *grid.shape), jnp.bool_))


class _Pending:
    """Chunks of episodes whose robot time is being planned (``RobotTimePool``), in the
    order they ran: a chunk's rows are made, journaled and counted once all of its episodes
    are timed, and always in that order."""

    def __init__(self):
        self._chunks = collections.deque()

    def add(self, handles, finish) -> None:
        """handles: the chunk's ``RobotTimePool.submit`` results; finish(breakdowns) makes
        its rows from their values."""
        self._chunks.append((handles, finish))

    def flush(self, block: bool) -> None:
        """Finish the leading chunks that are timed (block: every chunk, waiting for them)."""
        while self._chunks and (block or all(h.ready() for h in self._chunks[0][0])):
            handles, finish = self._chunks.popleft()
            finish([h.get() for h in handles])


def _run_method(method, table, scenes, tasks, keys, boxes, masks, cfg, step, pool, pending,
                bar, mesh=None, options=None, done=None, record=None):
    """Every episode of ``method``: one list of rows per chunk, in order. Chunks in ``done``
    ({start: rows}, from the journal) are not run again; a newly run chunk's list fills once
    ``pending`` has its robot time from ``pool``, and then goes to ``record(start, rows)``."""
    n, chunks, compile_s = len(tasks), [], 0.0
    done = done or {}
    vmapped = _vmapped(step, mesh)
    v0s = None
    for a in range(0, n, step):
        real = min(step, n - a)
        if a in done:
            chunks.append(done[a])
            continue
        if v0s is None:
            v0s = np.asarray(jax.vmap(lambda s: initial_viewpoint(s, cfg.views))(scenes))
        args = _chunk_args(a, step, n, keys, scenes, boxes, masks, table.variables,
                           table.index[method.name], mesh)
        exe, cs = compiled_episode(vmapped, table.scorers, cfg, args, mesh, options)
        compile_s += cs
        t0 = time.perf_counter()
        rec = distributed.to_host(jax.block_until_ready(exe(*args)))
        per = (time.perf_counter() - t0) / real
        ones = [_take(rec, j) if vmapped else rec for j in range(real)]
        picked = [_take(scenes, a + j) for j in range(real)]
        handles = [pool.submit(sc, one, v0s[a + j], cfg.arm.gripper)
                   for j, (sc, one) in enumerate(zip(picked, ones))]
        rows = []
        chunks.append(rows)

        def finish(breakdowns, a=a, ones=ones, picked=picked, rows=rows, per=per):
            for j, (one, sc, rt) in enumerate(zip(ones, picked, breakdowns)):
                i, t = a + j, tasks[a + j]
                res = result_from_record(one, v0s[i], method.name, t.prompt, scene=sc,
                                         robot_breakdown=rt, planning_seconds=per,
                                         parse_seconds=t.parse_seconds)
                rows.append(report.episode_row(res, t))
            if record is not None:
                record(a, rows)
            if bar is not None:
                bar.update(len(rows))

        pending.add(handles, finish)
        pending.flush(block=False)
    return chunks, compile_s


def evaluate(key, n_scenes: int = 100, methods=None, *, cfg: SensingConfig | None = None,
             scene_cfg: SceneConfig | None = None, nets: dict | None = None,
             allow_untrained: bool = False, batch_size: int | None = None,
             timing: str = "batched",
             robot: RobotTimeModel = ROBOT, progress: bool = True,
             backend: str = "auto", devices: int | None = None, mesh=None,
             compile_workers: int | None = None, xla_options: dict | None = None,
             robot_workers: int | None = None, journal=None, log=None,
             scene_rule: bool = True) -> EvalResult:
    """Paper §V: every method on ``n_scenes`` seeded scenes -> Table I rows and episodes.

    key: PRNG key (same key, same table up to timings); methods: registry names or Method
    entries (``methods.load``; default all registered), run by one compiled episode program;
    cfg: SensingConfig; nets / allow_untrained: as in ``run_episode`` (default: the shipped
    weights via ``load_scorenet``); batch_size: scenes per vmapped call (default
    ``default_batch_size()``: 1 on a CPU, 100 on an accelerator); timing: "batched" or
    "episode" (see the module doc); progress: tqdm bars; devices / mesh: split each batched
    call's scenes over a device mesh (batch_size scenes per device; "batched" timing only);
    compile_workers: threads that compile the methods' programs before the first episode
    (default: one per program up to the CPU count; 1 = one after the other); xla_options:
    XLA compiler options of the episode programs ({name: value} as XLA_FLAGS names them
    without the dashes, e.g. {"xla_gpu_autotune_level": "0"}; an unknown name raises).
    robot_workers: processes that plan the episodes' arm motions for the robot time
    (``RobotTimePool``; default one per CPU core), beside the next episodes: on a machine with
    few cores the planning seconds then include sharing them (0 = in this process, after each
    chunk, as a quiet latency measurement needs).
    The table equals the 1-device table with the same batch_size, timings aside.
    journal: a file that every finished chunk of episodes is appended to (fsynced); a rerun
    with the same arguments and journal skips what it holds (told to ``log``, callable(str))
    and gives the same table, the journaled episodes keeping their planning times. Whoever
    passes it keeps other processes from writing it (``fileio.folder_lock``).
    scene_rule: True (default): the scene set is the paper's, scenes whose ROI views alone
    cannot cover (``scene_set.evaluation_scenes``: a scene the acceptance rule
    ``needs_manipulation`` rejects gives its place to the next accepted one); False: every
    sampled scene.
    """
    mesh = distributed.resolve_mesh(devices, mesh)
    if mesh is not None and timing == "episode":
        raise ValueError("timing='episode' runs one scene at a time; use timing='batched' "
                         "with devices/mesh")
    names = list(methods_lib.METHODS) if methods is None else list(methods)
    chosen = [methods_lib.get_method(m) for m in names]
    if len({m.name for m in chosen}) != len(chosen):
        raise ValueError(f"methods lists a method twice: {names}")
    if not isinstance(n_scenes, (int, np.integer)) or n_scenes < 1:
        raise ValueError(f"n_scenes must be a positive integer, got {n_scenes!r}")
    if batch_size is None:
        batch_size = default_batch_size()
    if not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
        raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
    if timing not in TIMINGS:
        raise ValueError(f"timing must be one of {TIMINGS}, got {timing!r}")
    if compile_workers is not None and (not isinstance(compile_workers, (int, np.integer))
                                        or compile_workers < 1):
        raise ValueError(f"compile_workers must be a positive integer, got {compile_workers!r}")
    xla_options = check_compiler_options(xla_options)
    cfg = SensingConfig() if cfg is None else cfg
    scene_cfg = SceneConfig() if scene_cfg is None else scene_cfg
    batch_size = min(int(batch_size), int(n_scenes))
    n = int(n_scenes)
    t_start = time.perf_counter()
    cache_before = program_cache.counts()
    k_scene, k_prompt, k_ep = jax.random.split(key, 3)
    keys = jax.random.split(k_ep, n)
    table = methods_lib.method_table(chosen, nets, cfg.grid, allow_untrained)  # the weights
    step = _chunk_step(batch_size, timing, mesh)
    done = {}
    if journal is not None:
        run = dict(key=np.asarray(jax.random.key_data(key)).tolist(), n_scenes=n,
                   methods=[m.name for m in chosen], batch_size=batch_size, timing=timing,
                   sensing=cfg.to_dict(), scene=repr(scene_cfg), scene_rule=scene_rule,
                   robot=robot.to_dict(),
                   devices=1 if mesh is None else mesh.size,
                   method_settings=_method_settings(chosen),
                   nets={m.name: journal_lib.fingerprint(table.variables_of(m.name))
                         for m in chosen})
        done = journal_lib.open_journal(journal, json.loads(json.dumps(run, default=str)),
                                        log or (lambda m: None))
    starts = range(0, n, step)
    left = [m for m in chosen if any((m.name, a) not in done for a in starts)]
    # the workers start (their imports) while the programs compile
    pool = RobotTimePool(robot, robot_workers if left else 0)
    try:
        # The programs need only the inputs' shapes: without a mesh (whose arrays must be placed
        # first) they compile in threads while the scenes, prompts and ROIs are made below.
        t_compile = time.perf_counter()
        wait = None
        if mesh is None:
            a_scenes, a_boxes, a_masks = _abstract_inputs(k_scene, scene_cfg, n, cfg.grid)
            wait = _start_precompile(left, table, a_scenes, keys, a_boxes, a_masks, cfg, step,
                                     mesh, compile_workers, options=xla_options, progress=progress)
        t_data = time.perf_counter()
        host = _host_device()  # None: the default device
        with jax.default_device(host):  # per-scene small programs, each a sync on an accelerator
            scenes, tasks, scene_stats = evaluation_scenes(
                jax.device_put(k_scene, host), jax.device_put(k_prompt, host), scene_cfg, n,
                cfg, backend, rule=scene_rule, log=log)
        # the episodes' device: arrays made on the host device are committed there, and a
        # plain device_put would leave them on it
        scenes = jax.device_put(scenes, jax.devices()[0])
        boxes = jnp.asarray(np.stack([np.asarray(t.roi.box) for t in tasks]), jnp.float32)
        masks = jnp.asarray(np.stack([np.asarray(t.roi.mask) for t in tasks]), jnp.bool_)
        # scenes, prompts and ROIs, weights (lowering the programs excluded)
        setup_wall = (t_compile - t_start) + (time.perf_counter() - t_data)
        if wait is None:
            wait = _start_precompile(left, table, scenes, keys, boxes, masks, cfg, step, mesh,
                                     compile_workers, options=xla_options, progress=progress)
        compile_s = dict.fromkeys((m.name for m in chosen), 0.0) | wait()
        t0 = time.perf_counter()
        compile_wall = t0 - t_compile  # first lowering to last executable, overlapping the setup
        startup_wall = t0 - t_start
        chunks, late_compile = [], 0.0
        bar = None
        if progress:
            from lgas_jax._src.runtime.progress import progress_bar

            bar = progress_bar(total=len(chosen) * int(n_scenes), unit="episode", desc="evaluate",
                               initial=sum(len(r) for r in done.values()))
        pending = _Pending()
        for m in chosen:
            if bar is not None:
                bar.set_postfix(method=m.name)

            def record(a, rows, name=m.name):
                journal_lib.append_chunk(journal, name, a, rows)

            rows, late = _run_method(m, table, scenes, tasks, keys, boxes, masks,
                                     cfg, step, pool, pending, bar, mesh, xla_options,
                                     done={a: r for (k, a), r in done.items() if k == m.name},
                                     record=record if journal is not None else None)
            compile_s[m.name] += late  # only a chunk shape the precompile did not see
            late_compile += late
            chunks += rows
        pending.flush(block=True)
    finally:
        pool.close()
    episodes = [row for rows in chunks for row in rows]
    if bar is not None:
        bar.close()
    episodes_wall = time.perf_counter() - t0
    untrained = _untrained(chosen, nets, allow_untrained)
    settings = dict(n_scenes=int(n_scenes), methods=[m.name for m in chosen],
                    batch_size=batch_size, timing=timing, sensing=cfg.to_dict(),
                    method_settings=_method_settings(chosen),
                    robot=robot.to_dict(), untrained_nets=untrained,
                    prompt_mismatch=int(sum(not t.prompt_ok for t in tasks)),
                    scene_set={k: v for k, v in scene_stats.items()
                               if k in ("rule", "candidates", "rejected_views",
                                        "rejected_prompt")},
                    device=jax.devices()[0].platform, jax=jax.__version__,
                    setup_wall_seconds=setup_wall, compile_wall_seconds=compile_wall,
                    startup_wall_seconds=startup_wall, episodes_wall_seconds=episodes_wall,
                    late_compile_seconds=late_compile, xla_options=xla_options or {},
                    robot_workers=pool.workers,
                    resumed_episodes=sum(len(r) for r in done.values()),
                    integrate_kernel=voxels.integrate_kernel(),
                    compile_cache=program_cache.counts(since=cache_before))
    rows = [report.summarize(m.name, [e for e in episodes if e["method"] == m.name])
            for m in chosen]
    return EvalResult(rows=rows, episodes=episodes, settings=settings, compile_seconds=compile_s)


def evaluate_into(out_dir, key, n_scenes: int = 100, methods=None, *, restart: bool = False,
                  command: str | None = None, settings: dict | None = None, log=None, **kw):
    """``evaluate`` writing into ``out_dir`` -> (EvalResult, written paths): one process at a
    time (``fileio.folder_lock``; a second raises FolderBusyError), every finished chunk of
    episodes journaled in ``out_dir/episodes.partial.jsonl``, so a killed run rerun with the same
    arguments continues to the same table; the journal goes once the results
    (``report.write_results``) are written. restart: drop a journal left by a stopped run first.
    settings: extra entries for run.json; kw: as ``evaluate``."""
    import os

    log = log or (lambda m: None)
    journal = os.path.join(os.fspath(out_dir), journal_lib.JOURNAL)
    with fileio.folder_lock(out_dir, "evaluate"):
        if restart and os.path.exists(journal):
            os.unlink(journal)
            log(f"restart: deleted the episodes of the unfinished run in {journal}")
        res = evaluate(key, n_scenes, methods, journal=journal, log=log, **kw)
        res.settings.update(settings or {})
        paths = report.write_results(res, out_dir, command=command)
        os.unlink(journal)  # the results hold every episode now
    return res, paths


def _method_settings(chosen) -> dict:
    """{method name: its MethodConfig as plain data} (run.json; a journal resumes only a run
    with the same settings)."""
    return {m.name: _plain(m.default_config) for m in chosen}


def _plain(x):
    """A config dataclass as JSON-ready data, field by field (nested configs too)."""
    import dataclasses

    if dataclasses.is_dataclass(x):
        return {f.name: _plain(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, (tuple, list)):
        return [_plain(v) for v in x]
    return x


def _untrained(chosen, nets, allow_untrained) -> list:
    """Net kinds that ran without trained weights (flagged in the table)."""
    from lgas_jax._src.models.checkpoint import WeightsNotFoundError, load_scorenet

    out = []
    for kind in sorted({m.net_kind for m in chosen if m.net_kind}):
        if nets is not None and kind in nets:
            continue
        try:
            load_scorenet(kind)
        except WeightsNotFoundError:
            out.append(kind)
    return out

