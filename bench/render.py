"""Renderer throughput: our JAX ray caster vs MuJoCo's C mj_multiRay on the same rays.

Counts rays/s and ray-primitive tests/s (rays x (5 boards + object slots); the tiled CPU path
runs far fewer tests, so there it is an equivalent rate), and times the other code path (tiled
on a CPU by default, untiled elsewhere) in the same run. Also the batched path: many viewpoints
of one scene in one call (vmap), the way the planner and data generation use it. Run: python bench/render.py [--sizes 320x180,1280x720] [--batch 64]
"""

from __future__ import annotations

import os
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import block, parser, timeit, write  # noqa: E402

import lgas_jax as lg  # noqa: E402
from lgas_jax._src.sensing.render import render_jit  # noqa: E402


def mj_setup(scene, view, cam):
    m = mujoco.MjModel.from_xml_string(lg.scene_to_mjcf(scene))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    _, dirs = lg.camera_rays(view, cam)
    dirs = np.ascontiguousarray(np.asarray(dirs, np.float64).reshape(-1))
    n = dirs.size // 3
    gid, dist = np.zeros(n, np.int32), np.zeros(n)
    pnt = np.asarray(view[:3], np.float64)

    def run():
        mujoco.mj_multiRay(m, d, pnt, dirs, None, 1, -1, gid, dist, None, n, cam.max_depth * 2)
        return dist

    return run, m.ngeom


def mjx_ray_setup(scene, view, cam):
    """The GPU reference a MuJoCo user would pick: jax.vmap(mjx.ray) over the pixel rays.

    mjx.ray skips cylinders, so they become capsules of the same radius and length (docs/DESIGN.md, "Dependencies").
    """
    from mujoco import mjx

    xml = lg.scene_to_mjcf(scene).replace('type="cylinder"', 'type="capsule"')
    m = mujoco.MjModel.from_xml_string(xml)
    mx = mjx.put_model(m)
    dx = mjx.kinematics(mx, mjx.make_data(mx))
    _, dirs = lg.camera_rays(view, cam)
    dirs = dirs.reshape(-1, 3)
    pnt = jnp.asarray(view[:3])
    ray = jax.jit(jax.vmap(lambda v: mjx.ray(mx, dx, pnt, v), in_axes=0))

    def run():
        return block(ray(dirs)[0])

    return run


def main():
    p = parser("render")
    p.add_argument("--sizes", default="320x180,1280x720")
    p.add_argument("--batch", type=int, default=16, help="viewpoints per batched call")
    p.add_argument("--mjx", choices=("auto", "yes", "no"), default="auto",
                   help="also time vmap(mjx.ray) (auto: on a GPU only)")
    args = p.parse_args()
    scene = lg.default_scene()
    view = lg.initial_viewpoint(scene)
    prims = 5 + scene.num_slots
    tiled = jax.default_backend() == "cpu"  # render_jit's default path (tiled=None)
    rows = []
    for size in args.sizes.split(","):
        w, h = (int(v) for v in size.split("x"))
        cam = lg.CameraConfig(width=w, height=h)
        rays = w * h
        ours = timeit(lambda: block(render_jit(scene, view, cam).depth), args.repeats)
        # the other code path in the same run: the untiled trace (every ray x every primitive)
        # where ours is the CPU's tiled one, and the reverse elsewhere
        other = timeit(lambda: block(render_jit(scene, view, cam, tiled=not tiled).depth),
                       args.repeats)
        mj_run, ngeom = mj_setup(scene, view, cam)
        ref = timeit(mj_run, args.repeats)
        views, _ = lg.sample_feasible_views(jax.random.PRNGKey(0), scene, lg.init_grid(scene),
                                            args.batch)
        batched = jax.jit(jax.vmap(render_jit, in_axes=(None, 0, None)), static_argnums=2)
        bt = timeit(lambda: block(batched(scene, views, cam).depth), max(3, args.repeats // 2))
        row = dict(
            image=f"{w}x{h}", rays=rays, primitives=prims, mj_geoms=ngeom,
            path="tiled" if tiled else "untiled",
            ours=ours, mj_multiRay=ref, ours_batched=dict(batch=args.batch, **bt),
            ours_other_path=dict(path="untiled" if tiled else "tiled", **other),
            ours_rays_per_s=rays / ours["median_s"],
            ours_other_path_rays_per_s=rays / other["median_s"],
            ours_tests_per_s=rays * prims / ours["median_s"],
            ours_batched_rays_per_s=rays * args.batch / bt["median_s"],
            ours_batched_tests_per_s=rays * prims * args.batch / bt["median_s"],
            mj_rays_per_s=rays / ref["median_s"],
            speedup_vs_mj=ref["median_s"] / ours["median_s"],
            batched_speedup_vs_mj=ref["median_s"] * args.batch / bt["median_s"],
        )
        if args.mjx == "yes" or (args.mjx == "auto" and jax.devices()[0].platform == "gpu"):
            mj = timeit(mjx_ray_setup(scene, view, cam), args.repeats)
            row.update(vmap_mjx_ray=mj, mjx_ray_rays_per_s=rays / mj["median_s"],
                       speedup_vs_mjx_ray=mj["median_s"] / ours["median_s"])
        rows.append(row)
        print(f"{w}x{h}: ours {row['ours_rays_per_s']:.3g} rays/s "
              f"(batched {row['ours_batched_rays_per_s']:.3g}, {row['ours_other_path']['path']} "
              f"{row['ours_other_path_rays_per_s']:.3g}), mj_multiRay "
              f"{row['mj_rays_per_s']:.3g} rays/s", flush=True)
    write(args.out, dict(benchmark="render", scene="default_scene", rows=rows))


if __name__ == "__main__":
    main()
