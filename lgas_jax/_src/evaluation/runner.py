"""The Python edge of the episode (episode.py): its compiled programs and ``run_episode``.

``compiled_episode`` compiles the (vmapped) core ahead of time and caches the executable per
argument shapes and table of planners (one program serves every method of a run: the method
is an argument, ``MethodIndex``); ``start_precompile`` compiles programs in the background
(evaluate.py: the run's, while it prepares the scenes and prompts).
``run_episode`` runs ONE scene from a prompt: prompt -> ROI (§III-B), the jitted core, timing,
robot time from planned arm motions, and the images the user sees, re-rendered from the record.
"""

from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp

from lgas_jax._src.language.roi import ground_prompt
from lgas_jax._src.planning import methods as methods_lib
from lgas_jax._src.planning.config import SensingConfig
from lgas_jax._src.planning.episode import MethodIndex, sensing_episode
from lgas_jax._src.evaluation.result import EpisodeResult, episode_images, result_from_record
from lgas_jax._src.arm.robot_time import ROBOT, RobotTimeModel
from lgas_jax._src.runtime import program_cache
from lgas_jax._src.scene.scene import Scene
from lgas_jax._src.sensing.views import initial_viewpoint


def _batched_episodes(keys, scenes, roi_boxes, roi_masks, variables, method, *, scorers, cfg):
    """``sensing_episode`` vmapped over a leading scene axis (net weights and method shared)."""
    one = functools.partial(sensing_episode, scorers=scorers, cfg=cfg)
    return jax.vmap(one, in_axes=EPISODE_AXES)(keys, scenes, roi_boxes, roi_masks, variables,
                                               method)


_JITS = {False: jax.jit(sensing_episode, static_argnames=("scorers", "cfg")),
         True: jax.jit(_batched_episodes, static_argnames=("scorers", "cfg"))}
_COMPILED: dict = {}


# vmap axes of episode_args: keys, scenes, ROI boxes, ROI masks batched; weights, method shared
EPISODE_AXES = (0, 0, 0, 0, None, None)


def _signature(batched, scorers, cfg, args, mesh, options=None):
    leaves, tree = jax.tree_util.tree_flatten(args)
    return (batched, scorers, cfg, tree, mesh, tuple(sorted((options or {}).items())),
            tuple((x.shape, str(x.dtype), bool(getattr(x, "weak_type", False))) for x in leaves))


def _lower(batched, scorers, cfg, args, mesh):
    if mesh is None:  # from the disk cache when the persistent compilation cache is on
        return program_cache.lower(_JITS[batched], args, dict(scorers=scorers, cfg=cfg),
                                   "batched_episodes" if batched else "sensing_episode")
    from lgas_jax._src.runtime import distributed

    return distributed.sharded_vmap(sensing_episode, mesh, EPISODE_AXES, scorers=scorers,
                                    cfg=cfg).lower(*args)


def compiled_episode(batched: bool, scorers: tuple, cfg: SensingConfig, args, mesh=None,
                     options: dict | None = None):
    """(executable, compile seconds) of the (batched) core for these argument shapes.

    scorers: the run's table of planners (methods.method_table), the same for every method of
    the run, whose MethodIndex is an argument: one program serves them all.
    Compiled ahead of time and cached, so timed calls never include compilation; the compile
    seconds are 0.0 on a cache hit. mesh: a device mesh (distributed.make_mesh) splits a
    batched call's scenes over its devices (args placed with distributed.place). options: XLA
    compiler options of this program (e.g. {"xla_gpu_autotune_level": "0"}; as XLA_FLAGS
    names them, without the dashes).
    """
    sig = _signature(batched, scorers, cfg, args, mesh, options)
    if sig in _COMPILED:
        return _COMPILED[sig], 0.0
    t0 = time.perf_counter()
    exe = _lower(batched, scorers, cfg, args, mesh).compile(compiler_options=options)
    program_cache.note_episode_program()
    _COMPILED[sig] = exe
    return exe, time.perf_counter() - t0


def clear_compiled() -> None:
    """Forget every compiled episode program (frees its memory; the next call compiles again)."""
    _COMPILED.clear()


def check_compiler_options(options: dict | None) -> dict | None:
    """options (XLA compiler options, {name: value}) or None; ValueError naming a bad one.

    Compiles a one-operation program with them, so a typo fails before minutes of compiling.
    """
    if not options:
        return None
    if not isinstance(options, dict) or not all(isinstance(k, str) for k in options):
        raise ValueError(f"XLA options must be a dict of option names, got {options!r}")
    try:
        jax.jit(jnp.negative).lower(jnp.float32(0)).compile(compiler_options=dict(options))
    except Exception as e:  # XLA's INVALID_ARGUMENT names the option it rejects
        raise ValueError(f"bad XLA compiler option in {options}: {e}") from None
    return dict(options)


def start_precompile(jobs, workers: int | None = None, longest_first: bool = True,
                     options: dict | None = None, labels=None, bar=None):
    """Start compiling several episode programs: jobs = [(batched, scorers, cfg, args, mesh)];
    returns ``wait()``, which blocks until all are compiled and returns each job's seconds.

    args may be abstract (jax.ShapeDtypeStruct leaves): only shapes and dtypes are needed, so
    a caller can start compiling before its data exist and prepare them meanwhile. Tracing and
    lowering run here, one after the other (Python), the program expected to compile longest
    first (the one with the most planners; longest_first=False: in the jobs' order); each XLA
    compilation,
    which releases the GIL, runs in a worker thread as soon as its program is lowered
    (workers: default one per program, at most os.cpu_count()). The executables land in the
    cache that ``compiled_episode`` reads (options: as there, for every job). A job's seconds
    are its lowering + its own compile (0.0 for a program already compiled or repeated in
    ``jobs``); their sum exceeds the wall. labels: a name per job (e.g. its method); bar: a
    tqdm bar (total = programs to compile, ``precompile_count``) that counts the compiled
    programs and names, in its postfix, the one being traced and those compiling.
    """
    import os
    import threading
    from concurrent.futures import ThreadPoolExecutor

    seconds, first, names = [0.0] * len(jobs), {}, {}
    for i, job in enumerate(jobs):  # the first job of each program not compiled yet
        sig = _signature(*job, options)
        if sig not in _COMPILED:
            first.setdefault(sig, i)
            names.setdefault(sig, []).append(str(labels[i]) if labels else f"program {i}")
    if not first:
        return lambda: seconds
    name = {sig: "/".join(n) for sig, n in names.items()}  # methods sharing one program

    shown = threading.Lock()  # workers' callbacks show too: the last one shows the end

    def show(tracing=None):
        if bar is not None:
            with shown:
                busy = [name[sig] for _, sig, _, fut in futures if not fut.done()]
                bar.set_postfix_str("; ".join(([f"tracing {tracing}"] if tracing else [])
                                              + ([f"compiling {', '.join(busy)}"] if busy
                                                 else [])))

    def build(lowered):
        t0 = time.perf_counter()
        exe = lowered.compile(compiler_options=options)
        program_cache.note_episode_program()
        return exe, time.perf_counter() - t0

    lock, counted = threading.Lock(), set()

    def count(i):  # once per program, when it is ready (a worker's callback or wait())
        with lock:
            if i in counted:
                return
            counted.add(i)
        if bar is not None:
            bar.update(1)
            show()

    pool = ThreadPoolExecutor(max_workers=workers or min(len(first), os.cpu_count() or 1))
    futures = []
    try:
        order = sorted(first.items(), key=lambda kv: -len(jobs[kv[1]][1])
                       ) if longest_first else first.items()
        for sig, i in order:
            show(tracing=name[sig])
            t0 = time.perf_counter()
            lowered = _lower(*jobs[i])
            fut = pool.submit(build, lowered)
            futures.append((i, sig, time.perf_counter() - t0, fut))
            fut.add_done_callback(lambda _, i=i: count(i))
        show()
    finally:
        pool.shutdown(wait=False)  # the submitted compiles run on; wait() collects them

    def wait() -> list[float]:
        for i, sig, lower_s, fut in futures:
            _COMPILED[sig], compile_s = fut.result()
            seconds[i] = lower_s + compile_s
            count(i)
        return seconds

    return wait


def precompile_count(jobs, options: dict | None = None) -> int:
    """How many distinct programs not compiled yet ``start_precompile(jobs)`` would compile."""
    return len({_signature(*job, options) for job in jobs} - set(_COMPILED))


def episode_args(key, scene, roi_box, roi_mask, variables, method: MethodIndex):
    """Canonical dtypes of the core's arguments (one cache entry per shape). variables: one
    tree per planner of the run's table; method: the MethodIndex of the method to run."""
    key = jnp.asarray(key)
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        key = jax.random.key_data(key)
    f = jax.tree_util.tree_map(jnp.asarray, scene)
    return (jnp.asarray(key, jnp.uint32), f, jnp.asarray(roi_box, jnp.float32),
            jnp.asarray(roi_mask, bool),
            tuple(jax.tree_util.tree_map(jnp.asarray, v) for v in variables),
            MethodIndex(scorer=jnp.int32(method.scorer), policy=jnp.int32(method.policy)))


def check_one_scene(scene) -> None:
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a Scene, got {type(scene).__name__}")
    if scene.batch_shape:
        raise ValueError(f"expected ONE scene, got a batch of shape {scene.batch_shape}; index "
                         "it (scenes[i]) or use evaluate() for batches")


def run_episode(key, scene: Scene, prompt, method: str = "ours", *,
                cfg: SensingConfig | None = None, nets: dict | None = None,
                allow_untrained: bool = False, images: bool = True, backend: str = "auto",
                robot: RobotTimeModel = ROBOT, after=None,
                robot_time: bool = True) -> EpisodeResult:
    """Language-guided active sensing of ONE scene (paper Alg. 2) with a registry ``method``.

    key: PRNG key (same key, same episode); prompt: e.g. "show me behind the purple cylinder"
    (or a ready ``Roi``); method: a key of ``METHODS`` or a Method (``methods.load``); cfg: SensingConfig; nets: optional
    {"roi"|"scene": (net, variables)} instead of the weights shipped in lgas_jax/weights/
    (``load_scorenet``); allow_untrained: run a learned method with a random net when no
    weights are shipped (warns); images: re-render I^0..I^n; backend: prompt parser backend;
    after: the previous episode's EpisodeResult (or its Roi) for a follow-up prompt that
    refers back ("now to its left", "the other one", "and behind the mug too"); robot_time
    False: no motions planned here (robot_seconds NaN), for a caller that times the record
    elsewhere (``RobotTimePool.submit``, then ``EpisodeResult.with_robot_time``).
    Raises ValueError (unknown method: lists the registry; bad config), PromptError (prompt).
    """
    m = methods_lib.get_method(method)
    k = jnp.asarray(key)
    if not ((jnp.issubdtype(k.dtype, jax.dtypes.prng_key) and k.shape == ())
            or (k.dtype == jnp.uint32 and k.shape == (2,))):
        raise ValueError(f"key must be one jax.random key (PRNGKey or key), got dtype {k.dtype} "
                         f"shape {k.shape}")
    cfg = SensingConfig() if cfg is None else cfg
    if not isinstance(cfg, SensingConfig):
        raise TypeError(f"cfg must be a SensingConfig, got {type(cfg).__name__}")
    check_one_scene(scene)
    t0 = time.perf_counter()
    roi, cmd = ground_prompt(prompt, scene, cfg.grid, backend, after)
    parse_s = time.perf_counter() - t0
    table = methods_lib.method_table([m], nets, cfg.grid, allow_untrained)
    args = episode_args(key, scene, roi.box, roi.mask, table.variables, table.index[m.name])
    exe, compile_s = compiled_episode(False, table.scorers, cfg, args)
    t0 = time.perf_counter()
    rec = jax.block_until_ready(exe(*args))
    plan_s = time.perf_counter() - t0
    res = result_from_record(rec, initial_viewpoint(scene, cfg.views), m.name,
                             prompt if isinstance(prompt, str) else "", robot, scene=scene,
                             planning_seconds=plan_s, compile_seconds=compile_s,
                             parse_seconds=parse_s, roi=roi, command=cmd,
                             robot_breakdown=None if robot_time else {"total": float("nan")},
                             gripper=cfg.arm.gripper)
    if images:
        res.images = episode_images(scene, res, cfg)
    return res
