"""``lgas demo``: one language-guided sensing episode on the embedded scene, told as it goes.

Order of work (each line is printed as soon as it is true, so a person watches it happen):
the prompt is parsed and grounded first (a bad prompt stops here, in seconds, before anything is
written or compiled); then the scene and I^0, the parsed anchor, direction and ROI, the planned
episode (ONE jitted call: Alg. 2 runs inside it, so its steps become known together when it
returns, after well under a second of planning), then every step, printed as its image is
rendered and written, then the plots, the 3D scene ``scene.glb`` and ``summary.json``.
"""

from __future__ import annotations

import contextlib
import glob
import os
import sys
import time

import numpy as np

from lgas_jax._src.interface.cli import options
from lgas_jax._src.interface.cli.errors import UsageError
from lgas_jax._src.interface.cli.text import vec_text

DEFAULT_PROMPT = "show me behind the purple cylinder"  # the paper's Fig. 3 prompt
HELP = "one sensing episode on the embedded scene, with images, plots and summary.json"
DESCRIPTION = ("Run the whole pipeline (paper Alg. 2) once: overview I0, prompt -> anchor + "
               "direction -> ROI, GMM-MPC viewpoints scored by the shipped ROI-ScoreNet, "
               "blocking-object removal, restoration. Prints every step and writes overview.png, "
               "images/I01.png..., images.png (all images, ROI drawn), coverage.png, scene3d.png, "
               "scene.glb (shelf, objects, ROI, camera frusta and observed voxels for any glTF "
               "viewer) and summary.json.")


def add_args(p) -> None:
    p.add_argument("prompt", nargs="?", default=None, metavar="PROMPT",
                   help=f'what to look at, e.g. "{DEFAULT_PROMPT}" (the default on the default '
                        "scene; with --scene-seed a prompt is generated for that scene)")
    p.add_argument("--scene-seed", type=int, default=None,
                   help="a random scene from this seed instead of the embedded default scene")
    p.add_argument("--out", default="out/demo", help="output folder (default: out/demo)")
    p.add_argument("--seed", type=int, default=0, help="planner random seed (default: 0)")
    from lgas_jax._src.planning.methods import help_lines

    p.add_argument("--method", default="ours",
                   help=f"sensing method (default: ours): {help_lines()}")
    p.add_argument("--width", type=int, default=320, help="camera width in pixels (320)")
    p.add_argument("--height", type=int, default=180, help="camera height in pixels (180)")
    options.add_robot_time(p)
    options.add_gripper(p)
    options.add_manipulation(p)
    p.add_argument("--no-progress", action="store_true", help="no elapsed-time bar on stderr")


@contextlib.contextmanager
def _ticker(desc: str, enabled: bool):
    """An elapsed-time bar while one long call (compile + episode) runs: it has no steps to
    count, but a person should see that it is working and for how long."""
    from lgas_jax._src.runtime.progress import progress_bar, ticking

    bar = progress_bar(desc=desc, enabled=enabled)
    try:
        with ticking(bar):
            yield
    finally:
        bar.close()


DEMO_FILES = ("overview.png", "images.png", "coverage.png", "scene3d.png", "scene.glb",
              "summary.json")


def _previous_run(out: str) -> str:
    """The files of an earlier demo in ``out``, in words ("" if none): this run replaces them."""
    old = [n for n in DEMO_FILES if os.path.exists(os.path.join(out, n))]
    images = len(glob.glob(os.path.join(out, "images", "I[0-9][0-9].png")))
    if images:
        old.append(f"{images} step image(s) in images/")
    return ", ".join(old)


def _say(text: str) -> None:
    print(text, flush=True)  # flushed: the demo is watched live, also through a pipe


def _setup(args):
    """(scene, scene description, prompt, prompt origin, SensingConfig, Method)."""
    import jax

    from lgas_jax._src.geometry.camera import CameraConfig
    from lgas_jax._src.language import make_prompt
    from lgas_jax._src.planning.config import SensingConfig
    from lgas_jax._src.planning.methods import get_method
    from lgas_jax._src.scene.scene import default_scene, sample_scene

    try:
        cfg = SensingConfig(cam=CameraConfig(width=args.width, height=args.height),
                            manipulation=getattr(args, "manipulation", "arm"))
        cfg = options.with_gripper(cfg, args)
        method = get_method(args.method)
    except ValueError as e:
        raise UsageError(f"lgas demo: {e}") from None
    if args.scene_seed is None:
        scene, where = default_scene(), "the default scene"
    else:
        scene, where = sample_scene(jax.random.PRNGKey(args.scene_seed)), \
            f"random scene {args.scene_seed}"
    if args.prompt is not None:
        return scene, where, args.prompt, "given", cfg, method
    if args.scene_seed is None:
        return scene, where, DEFAULT_PROMPT, "default", cfg, method
    text, _, _ = make_prompt(jax.random.PRNGKey(args.scene_seed), scene, grid=cfg.grid)
    return scene, where, text, "generated for this scene", cfg, method


def run(args) -> int:
    with contextlib.ExitStack() as stack:  # closes the robot-time worker however the run ends
        return _run(args, stack)


def _run(args, stack) -> int:
    import jax

    from lgas_jax._src.interface.plots import episode as plots
    from lgas_jax._src.evaluation.result import episode_belief
    from lgas_jax._src.arm.robot_pool import RobotTimePool
    from lgas_jax._src.interface.glb import export_glb
    from lgas_jax._src.runtime.fileio import atomic_write_json
    from lgas_jax._src.evaluation.runner import run_episode
    from lgas_jax._src.language.roi import ground_prompt
    from lgas_jax._src.sensing.render import render
    from lgas_jax._src.sensing.views import initial_viewpoint
    from lgas_jax._src.sensing.voxels import interior_mask

    t_start = time.perf_counter()
    scene, where, prompt, origin, cfg, method = _setup(args)
    t0 = time.perf_counter()
    # parsed before anything renders or compiles: a bad prompt costs seconds (exit 2, one line)
    roi, cmd = ground_prompt(prompt, scene, cfg.grid)
    parse_s = time.perf_counter() - t0
    robot = options.robot_from_args(args)
    # one worker plans the arm's motions while this process renders and plots; it starts once
    # the prompt is good, so its imports overlap the episode's compile
    pool = stack.enter_context(RobotTimePool(robot, 1 if robot.plan_motions else 0))
    out = args.out
    previous = _previous_run(out)
    os.makedirs(os.path.join(out, "images"), exist_ok=True)
    for old in glob.glob(os.path.join(out, "images", "I[0-9][0-9].png")):
        os.unlink(old)  # a previous, longer run's images must not pass for this run's
    if previous:
        _say(f"overwriting the earlier demo in {out} ({previous}); --out DIR writes elsewhere")
    lo, hi = np.asarray(scene.shelf_lo), np.asarray(scene.shelf_hi)
    active = np.flatnonzero(np.asarray(scene.active))
    labels = plots.object_labels(scene)
    _say(f"scene: {where}, {active.size} objects, shelf interior {hi[0] - lo[0]:.2f} m deep x "
         f"{hi[1] - lo[1]:.2f} m wide x {hi[2] - lo[2]:.2f} m high")

    v0 = np.asarray(initial_viewpoint(scene, cfg.views))
    files = {"overview": "overview.png"}
    r0 = render(scene, v0, cfg.cam)
    overview, depths = np.asarray(r0.rgb), [r0.depth]  # the depths: scene.glb's belief
    plots.save_image(os.path.join(out, files["overview"]), overview)
    _say(f"I0: overview from v0 {vec_text(v0[:3])} looking at {vec_text(v0[3:])} -> "
         f"{os.path.join(out, files['overview'])}")

    box = np.asarray(roi.box)
    interior = int(np.asarray(interior_mask(scene, cfg.grid)).sum())
    _say(f'prompt ({origin}): "{prompt}"')
    anchors = " and ".join(f"obj_{a}, the {labels[a]}" for a in roi.anchors) or \
        "none (a part of the shelf)"
    _say(f'  anchor: "{cmd.anchor_text}" -> {anchors}  |  '
         f"direction: {roi.direction}  (parser: {cmd.backend}, {parse_s:.2f} s)")
    _say(f"  ROI box x {box[0, 0]:.2f}..{box[1, 0]:.2f}, y {box[0, 1]:.2f}..{box[1, 1]:.2f}, "
         f"z {box[0, 2]:.2f}..{box[1, 2]:.2f} m: {roi.num_voxels} voxels "
         f"({100 * roi.num_voxels / max(interior, 1):.0f}% of the interior)")
    m = method.default_config.mpc or cfg.mpc
    _say(f"planning: {method.name} ({method.description}); GMM-MPC {m.num_components} "
         f"components, {m.budget} candidates per viewpoint; c_max {cfg.c_max:.0%}, at most "
         f"{cfg.max_views} viewpoints")

    # on a terminal only: through a pipe or into a log, redrawn bars are noise
    with _ticker("compiling and running the episode",
                 not args.no_progress and sys.stderr.isatty()):
        res = run_episode(jax.random.PRNGKey(args.seed), scene, roi, method.name, cfg=cfg,
                          images=False, robot=robot, robot_time=False)
    robot_time = pool.submit(scene, res.record, v0, cfg.arm.gripper)
    _say(f"episode planned in {res.planning_seconds:.2f} s (+ {res.compile_seconds:.1f} s "
         f"compile, once per process)")

    steps, images, views = [], [overview], [v0]
    _say(f"  I0  overview        coverage {100 * res.coverage0:5.1f}%")
    rec = res.record
    for s in range(int(rec.n_steps)):
        vi, removed = int(res.step_view[s]), int(res.removed[s])
        view = np.asarray(res.views[vi])
        r = render(res.scene_at(s), view, cfg.cam)
        img = np.asarray(r.rgb)
        depths.append(r.depth)
        name = f"images/I{s + 1:02d}.png"
        plots.save_image(os.path.join(out, name), img)
        images.append(img), views.append(view)
        what = (f"viewpoint v{vi + 1} at {vec_text(view[:3])} looking at {vec_text(view[3:])}"
                if removed < 0 else f"v{vi + 1} again after removing obj_{removed} "
                f"({labels.get(removed, '?')})")
        before = res.coverage0 if s == 0 else float(res.coverage[s - 1])
        gain = 100 * (float(res.coverage[s]) - before)
        _say(f"  I{s + 1:<2d} {what}: coverage {100 * float(res.coverage[s]):5.1f}% "
             f"(+{gain:.1f})  -> {name}")
        steps.append(dict(image=name, viewpoint=vi + 1, view=view.tolist(),
                          removed=None if removed < 0 else removed,
                          removed_label=None if removed < 0 else labels.get(removed),
                          coverage=float(res.coverage[s])))
    files.update(images_sheet="images.png", coverage_plot="coverage.png",
                 scene_figure="scene3d.png", scene_glb="scene.glb", summary="summary.json")
    res.prompt = prompt  # the episode got a ready Roi, so it does not know the words
    figs = plots.episode_figures(scene, res, cfg.cam, images, cfg.c_max)
    for key, name in (("images", "images_sheet"), ("coverage", "coverage_plot"),
                      ("scene", "scene_figure")):
        plots.save_figure(figs[key], os.path.join(out, files[name]))
    t0 = time.perf_counter()
    export_glb(scene, os.path.join(out, files["scene_glb"]), res,
               state=episode_belief(scene, res, cfg, depths), cfg=cfg)
    glb_s = time.perf_counter() - t0
    res = res.with_robot_time(robot_time.get())
    verdict = "SUCCESS" if res.success else "FAILED"
    _say(f"{verdict}: {100 * res.final_coverage:.1f}% of the ROI observed (c_max "
         f"{100 * cfg.c_max:.0f}%) with {res.unique_viewpoints} viewpoint(s) and "
         f"{res.objects_moved} removal(s) of {res.distinct_objects_moved} distinct object(s), "
         f"each put back; robot time ({args.robot_time} motions) {res.robot_seconds:.1f} s"
         + (f"; {res.robot_breakdown['failed']} motion(s) could not be planned"
            if res.robot_breakdown.get("failed") else "")
         + (f"; {res.grasp_skipped} object(s) skipped: the arm could not grasp them"
            if res.grasp_skipped else ""))
    if res.note:
        _say(f"  note: {res.note}")

    wall = time.perf_counter() - t_start
    summary = dict(
        prompt=prompt, prompt_origin=origin, scene=where, scene_seed=args.scene_seed,
        method=method.name, seed=args.seed,
        parsed=dict(anchor_text=cmd.anchor_text, anchor_words=list(cmd.anchor_words),
                    direction=cmd.direction, backend=cmd.backend),
        anchor=dict(slot=int(roi.anchor), label=labels[roi.anchor] if roi.anchor >= 0 else None),
        anchors=[dict(slot=int(a), label=labels[a]) for a in roi.anchors], region=roi.kind,
        roi=dict(box=box.tolist(), voxels=roi.num_voxels, interior_voxels=interior),
        success=bool(res.success), coverage0=float(res.coverage0),
        final_coverage=float(res.final_coverage), c_max=cfg.c_max,
        unique_viewpoints=int(res.unique_viewpoints), objects_moved=int(res.objects_moved),
        distinct_objects_moved=int(res.distinct_objects_moved),
        removed_per_viewpoint=[[dict(slot=k, label=labels.get(k)) for k in v]
                               for v in res.removed_per_view],
        v0=v0.tolist(), steps=steps,
        seconds=dict(parse=parse_s, compile=res.compile_seconds,
                     planning=res.planning_seconds, robot_modelled=res.robot_seconds,
                     robot_breakdown=res.robot_breakdown, scene_glb=glb_s, demo_wall=wall),
        images=[files["overview"]] + [s["image"] for s in steps], files=files,
        config=cfg.to_dict())
    atomic_write_json(os.path.join(out, files["summary"]), summary)
    _say(f"wrote {', '.join(os.path.join(out, f) for f in files.values())} and "
         f"{len(steps)} image(s) in {os.path.join(out, 'images')} ({wall:.0f} s)")
    return 0
