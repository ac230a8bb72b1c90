"""``lgas render``: the overview image I^0 of a scene and the objects it shows."""

from __future__ import annotations

import os

from lgas_jax._src.interface.cli import options
from lgas_jax._src.interface.cli.text import json_floats, view_text

HELP = "write the overview image I0 of a scene and list what it shows"
DESCRIPTION = ("Render the overview image I0 (Alg. 2, line 3) of the default scene, or of a "
               "random scene with --scene-seed, and print the objects it shows (the words a "
               "prompt can use).")


def add_args(p) -> None:
    options.add_out(p, "out/render")
    options.add_scene(p)
    options.add_camera(p)


def object_label(scene, k: int) -> str:
    """A short human label of slot k (colour and item name)."""
    from lgas_jax._src.scene import catalog

    item = catalog.CATALOG[int(scene.obj_item[k])]
    return f"{catalog.COLOR_NAMES[int(scene.obj_color[k])]} {item.name} ({item.shape})"


def run(args) -> int:
    import numpy as np

    from lgas_jax._src.interface.plots.episode import save_image
    from lgas_jax._src.sensing.render import render
    from lgas_jax._src.sensing.views import initial_viewpoint

    cam = options.camera_from_args(args)
    scene = options.scene_from_args(args)
    view = initial_viewpoint(scene)
    r = render(scene, view, cam)
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "overview.png")
    save_image(path, np.asarray(r.rgb))
    seg = np.asarray(r.seg)
    lo, hi = np.asarray(scene.shelf_lo), np.asarray(scene.shelf_hi)
    print(f"shelf interior {hi[0] - lo[0]:.2f} m deep x {hi[1] - lo[1]:.2f} m wide x "
          f"{hi[2] - lo[2]:.2f} m high, front face {lo[0]:.2f} m from the robot, "
          f"{int(np.asarray(scene.active).sum())} objects")
    ids, counts = np.unique(seg[seg >= 0], return_counts=True)
    print(f"I0 from v0, {view_text(view)}, shows {len(ids)} objects "
          f"({100 * (seg == -1).mean():.0f}% shelf, {100 * (seg == -2).mean():.0f}% nothing):")
    visible = []
    for k, c in sorted(zip(ids, counts), key=lambda kc: -kc[1]):
        label = object_label(scene, int(k))
        visible.append(dict(slot=int(k), label=label, pixels=int(c)))
        print(f"  obj_{k:<3d} {label:<32s} {100 * c / seg.size:5.1f}% of the image")
    from lgas_jax._src.runtime.fileio import atomic_write_json

    atomic_write_json(os.path.join(args.out, "overview.json"),
                      dict(view=json_floats(view), visible=visible))
    print(f"wrote {path}")
    return 0
