"""Region of interest from an anchor and a direction (paper §III-B, last paragraph).

S_ROI is built by "expanding r(o_i) in all axes until the boundaries of the environment following
the user-specified spatial direction l": along the direction's axis the box runs from the anchor's
centre to the shelf interior's wall on that side; on the other two axes it spans the whole
interior. ``roi_box`` and ``roi_mask`` are pure JAX (jit/vmap over scenes, anchors and integer
direction ids, DIRECTIONS order: 0 left, 1 right, 2 behind, 3 front); ``roi_from_prompt`` is the
Python edge that parses, grounds, validates and raises PromptError.

Beyond the paper's single direction, ``region_box`` builds the other regions a person asks
for: two directions on different axes ("behind and to the left of") are the intersection of
their boxes; "between A and B" spans the two centres on the floor axes (at least
``BETWEEN_MIN_WIDTH`` wide) over the full height; a part of the shelf is the interior's half
on each named side ("the back of the shelf", "the back left corner"), or all of it.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from lgas_jax._src.language import lexicon as lx
from lgas_jax._src.language.errors import PromptError
from lgas_jax._src.language.ground import (
    describe, ground_request, lazy_example, scene_objects, scene_vocabulary)
from lgas_jax._src.language.parse import parse_prompt, region_name
from lgas_jax._src.sensing.voxels import GridConfig, interior_mask, voxel_centers

DIRECTIONS = lx.DIRECTIONS
_AXIS = np.asarray(lx.DIRECTION_AXIS, np.int32)
_SIGN = np.asarray(lx.DIRECTION_SIGN, np.float32)
KINDS = ("object", "between", "shelf", "union")
BETWEEN_MIN_WIDTH = 0.10  # metres: "between" two objects that stand in a line still has room


@struct.dataclass
class Roi:
    """A region of interest (paper §III-B).

    anchor: slot of the anchor object o_i (the last one named; -1 for a part of the shelf);
    direction: one of DIRECTIONS, or the region's name ("behind+left", "between", "whole");
    box: (2, 3) float32 world AABB, rows lo and hi; mask: (X, Y, Z) bool, interior voxels whose
    centre lies in the box (``GridConfig.shape``).
    kind: 'object' | 'between' | 'shelf' | 'union' (a follow-up's "... too": mask the union
    of both, box around both); anchors: every anchor slot (both of "between A and B");
    directions: the direction names of the (last) region.
    """

    box: jax.Array
    mask: jax.Array
    anchor: int = struct.field(pytree_node=False, default=-1)
    direction: str = struct.field(pytree_node=False, default="")
    anchors: tuple = struct.field(pytree_node=False, default=())
    directions: tuple = struct.field(pytree_node=False, default=())
    kind: str = struct.field(pytree_node=False, default="object")

    @property
    def lo(self) -> jax.Array:
        return self.box[..., 0, :]

    @property
    def hi(self) -> jax.Array:
        return self.box[..., 1, :]

    @property
    def direction_index(self) -> int:
        """Integer id of a single direction (ValueError for other regions)."""
        if self.direction not in DIRECTIONS:
            raise ValueError(f"the Roi's region {self.direction!r} is not one direction "
                             f"(kind {self.kind!r}); use .directions")
        return DIRECTIONS.index(self.direction)

    @property
    def num_voxels(self) -> int:
        return int(np.asarray(self.mask).sum())


def roi_box(scene, anchor, direction_index, offset=0.0) -> jax.Array:
    """World AABB (2, 3) [lo; hi] of the ROI of ``anchor`` (slot, int) along a direction id.

    Along the direction's axis the box starts at the anchor's centre (moved ``offset`` metres
    further along the direction, e.g. to start past its surface; default 0, the paper's rule)
    and ends at the interior wall; the other axes span the interior. The start is clipped into
    the interior so the box never leaves the shelf. Pure JAX: jit/vmap over every argument.
    """
    lo = jnp.asarray(scene.shelf_lo, jnp.float32)
    hi = jnp.asarray(scene.shelf_hi, jnp.float32)
    centre = jnp.asarray(scene.obj_pos, jnp.float32)[anchor]
    axis = jnp.asarray(_AXIS)[direction_index]
    sign = jnp.asarray(_SIGN)[direction_index]
    start = jnp.clip(centre + sign * offset * (jnp.arange(3) == axis), lo, hi)
    on_axis = jnp.arange(3) == axis
    box_lo = jnp.where(on_axis & (sign > 0), start, lo)
    box_hi = jnp.where(on_axis & (sign < 0), start, hi)
    return jnp.stack([box_lo, box_hi])


def roi_mask(scene, box, grid: GridConfig | None = None) -> jax.Array:
    """(X, Y, Z) bool: interior voxels whose centre lies in ``box`` (2, 3), bounds included.

    Pure JAX (``grid`` is static: it has no array leaves, so jit/vmap treat it as a constant).
    """
    grid = GridConfig() if grid is None else grid
    c = voxel_centers(scene, grid)
    inside = jnp.all((c >= box[0]) & (c <= box[1]), axis=-1)
    return inside & interior_mask(scene, grid)


@functools.partial(jax.jit, static_argnames=("grid",))
def roi_nonempty(scene, grid: GridConfig):
    """(K, D) bool: whether the ROI of slot k along direction d holds any interior voxel.

    For data generation and ``make_prompt(grid=...)``: draw only (anchor, direction) pairs
    whose ROI is not empty. Pure JAX; inactive slots come out False.
    """
    dirs = jnp.arange(len(DIRECTIONS))

    def one(k, d):
        return roi_mask(scene, roi_box(scene, k, d), grid).any()

    pairs = jax.vmap(jax.vmap(one, in_axes=(None, 0)), in_axes=(0, None))(
        jnp.arange(scene.obj_pos.shape[0]), dirs)
    return pairs & jnp.asarray(scene.active, bool)[:, None]


def region_box(shelf_lo, shelf_hi, centres, kind: str, directions=(), offset: float = 0.0):
    """World AABB (2, 3) of a region: kind 'object' (centres (1, 3), one or two directions:
    the intersection of their ``roi_box``), 'between' (centres (2, 3)) or 'shelf' (no
    centre; a half of the interior per direction, all of it without one)."""
    lo = jnp.asarray(shelf_lo, jnp.float32)
    hi = jnp.asarray(shelf_hi, jnp.float32)
    if kind == "object":
        shelf = _Shelf(lo, hi, jnp.asarray(centres, jnp.float32).reshape(-1, 3))
        boxes = [roi_box(shelf, 0, DIRECTIONS.index(d), offset) for d in directions]
        return jnp.stack([jnp.max(jnp.stack([b[0] for b in boxes]), 0),
                          jnp.min(jnp.stack([b[1] for b in boxes]), 0)])
    if kind == "between":
        c = jnp.asarray(centres, jnp.float32).reshape(2, 3)
        mid, half = (c[0] + c[1]) / 2, jnp.maximum(jnp.abs(c[0] - c[1]) / 2,
                                                   BETWEEN_MIN_WIDTH / 2)
        floor = jnp.arange(3) < 2
        return jnp.stack([jnp.where(floor, jnp.maximum(mid - half, lo), lo),
                          jnp.where(floor, jnp.minimum(mid + half, hi), hi)])
    if kind == "shelf":
        mid = (lo + hi) / 2
        box_lo, box_hi = lo, hi
        for d in directions:
            k = DIRECTIONS.index(d)
            on = jnp.arange(3) == lx.DIRECTION_AXIS[k]
            if lx.DIRECTION_SIGN[k] > 0:
                box_lo = jnp.where(on, mid, box_lo)
            else:
                box_hi = jnp.where(on, mid, box_hi)
        return jnp.stack([box_lo, box_hi])
    raise ValueError(f"kind must be 'object', 'between' or 'shelf', got {kind!r}")


@struct.dataclass
class _Shelf:
    """What ``roi_box`` reads of a Scene: the interior box and the anchors' centres."""

    shelf_lo: jax.Array
    shelf_hi: jax.Array
    obj_pos: jax.Array


_mask = jax.jit(roi_mask, static_argnames=("grid",))


def roi_region(scene, kind: str, anchors=(), directions=(), grid: GridConfig | None = None,
               offset: float = 0.0, centres=None) -> Roi:
    """The Roi of a region (see ``region_box``) of ONE scene; PromptError if it is empty.

    anchors: slots (one for 'object', two for 'between', none for 'shelf'); centres: (N, 3)
    anchor centres instead of the scene's (a robot's detections; ``scene`` then only needs
    shelf_lo/shelf_hi), with ``anchors`` as their ids.
    """
    grid = GridConfig() if grid is None else grid
    if not isinstance(grid, GridConfig):
        raise TypeError(f"grid must be a GridConfig, got {type(grid).__name__}")
    if kind not in ("object", "between", "shelf"):
        raise ValueError(f"kind must be 'object', 'between' or 'shelf', got {kind!r}")
    if np.ndim(scene.shelf_lo) != 1:
        raise ValueError("roi_region takes one scene; index a batch first (scenes[i])")
    anchors, directions = tuple(int(a) for a in anchors), tuple(directions)
    need = {"object": 1, "between": 2, "shelf": 0}[kind]
    if len(anchors) != need:
        raise ValueError(f"a {kind!r} region needs {need} anchors, got {anchors}")
    if any(d not in DIRECTIONS for d in directions):
        raise ValueError(f"directions must be among {DIRECTIONS}, got {directions!r}")
    if kind == "object" and not 1 <= len(directions) <= 2:
        raise ValueError(f"an 'object' region needs one or two directions, got {directions!r}")
    if not np.isfinite(offset):
        raise ValueError(f"offset must be finite, got {offset!r}")
    if centres is None:
        for a in anchors:
            if not (0 <= a < scene.num_slots) or not bool(np.asarray(scene.active)[a]):
                raise ValueError(f"anchor slot {a} holds no active object")
        centres = np.asarray(scene.obj_pos, np.float32)[list(anchors)] if anchors else \
            np.zeros((0, 3), np.float32)
    box = region_box(scene.shelf_lo, scene.shelf_hi, centres, kind, directions, offset)
    shelf = _Shelf(jnp.asarray(scene.shelf_lo, jnp.float32),
                   jnp.asarray(scene.shelf_hi, jnp.float32), jnp.zeros((1, 3), jnp.float32))
    mask = _mask(shelf, box, grid)
    name = region_name(kind, directions)
    if not bool(mask.any()):
        raise _empty(scene, kind, anchors, directions, box, grid, centres is not None)
    return Roi(box=box, mask=mask, anchor=anchors[-1] if anchors else -1, direction=name,
               anchors=anchors, directions=directions, kind=kind)


def _empty(scene, kind, anchors, directions, box, grid, detections) -> PromptError:
    def name(a):
        if detections:
            return f"detection {a}"
        try:
            return describe(scene, a)
        except PromptError:
            return f"the object in slot {a}"

    room = np.abs(np.asarray(box[1] - box[0], np.float64))
    if kind == "object":
        where = " and ".join(lx.DIRECTION_PHRASE[d] for d in directions) + " " + name(anchors[0])
        axes = [lx.DIRECTION_AXIS[DIRECTIONS.index(d)] for d in directions]
        size = " x ".join(f"{100 * room[a]:.1f}" for a in axes) + " cm"
    elif kind == "between":
        where = f"between {name(anchors[0])} and {name(anchors[1])}"
        size = f"{100 * room[0]:.1f} x {100 * room[1]:.1f} cm"
    else:
        where = "of the shelf part " + region_name(kind, directions)
        size = f"{100 * room[0]:.1f} x {100 * room[1]:.1f} cm"
    return PromptError(
        f"The ROI {where} is empty: only {size} of shelf lie there and no centre of a "
        f"{100 * grid.voxel:g} cm voxel falls in it. Choose another direction or another "
        "object.", "empty_roi", candidates=list(anchors))


def combine(after: Roi, roi: Roi) -> Roi:
    """A follow-up's "... too": the union of both regions (mask), box around both."""
    box = jnp.stack([jnp.minimum(after.box[0], roi.box[0]), jnp.maximum(after.box[1],
                                                                        roi.box[1])])
    anchors = tuple(dict.fromkeys(tuple(after.anchors) + tuple(roi.anchors)))
    return Roi(box=box, mask=jnp.asarray(after.mask) | jnp.asarray(roi.mask),
               anchor=roi.anchor, direction=roi.direction, anchors=anchors,
               directions=roi.directions, kind="union")


def roi_for(scene, anchor: int, direction: str, grid: GridConfig | None = None,
            offset: float = 0.0) -> Roi:
    """The Roi of a known anchor slot and direction name; PromptError if it is empty."""
    if direction not in DIRECTIONS:
        raise ValueError(f"direction must be one of {DIRECTIONS}, got {direction!r}")
    if np.ndim(scene.shelf_lo) != 1:
        raise ValueError("roi_for takes one scene; index a batch first (scenes[i])")
    if not (0 <= int(anchor) < scene.num_slots) or not bool(np.asarray(scene.active)[anchor]):
        raise ValueError(f"anchor slot {anchor} holds no active object")
    return roi_region(scene, "object", (int(anchor),), (direction,), grid, offset)


def roi_from_prompt(text, scene, grid: GridConfig | None = None, *, backend: str = "auto",
                    offset: float = 0.0, after: Roi | None = None) -> Roi:
    """Paper §III-B: prompt -> anchor object + direction -> ROI box and voxel mask.

    scene: ONE Scene; grid: GridConfig (default 2 cm); backend: see ``parse_prompt``;
    after: the Roi of the previous prompt, for follow-ups ("now to its left", "the other
    one", "and behind the mug too": the union of both). Raises PromptError with an
    actionable message for every bad prompt (including an empty ROI); its examples are
    prompts that work on this scene.
    """
    return prompt_roi(text, scene, grid, backend=backend, offset=offset, after=after)[0]


def prompt_roi(text, scene, grid: GridConfig | None = None, *, backend: str = "auto",
               offset: float = 0.0, after: Roi | None = None):
    """``roi_from_prompt`` that also returns the parsed Command: (Roi, Command)."""
    if after is not None and not isinstance(after, Roi):
        raise TypeError(f"after must be the Roi of the previous prompt, got "
                        f"{type(after).__name__}")
    objs = scene_objects(scene)
    example = lazy_example(objs, scene.shelf_lo, scene.shelf_hi)
    cmd = parse_prompt(text, backend=backend, vocabulary=scene_vocabulary(scene),
                       example=example, follow_up=after is not None)
    kind, anchors, directions = ground_request(objs, cmd, after, example)
    roi = roi_region(scene, kind, anchors, directions, grid, offset)
    return (combine(after, roi) if cmd.additive and after is not None else roi), cmd


def ground_prompt(prompt, scene, grid, backend: str = "auto", after=None):
    """(Roi, Command or None) of a prompt (str) or a ready Roi (paper §III-B); after: the
    previous prompt's Roi (or an EpisodeResult: its ``roi``), which a follow-up refers to."""
    if isinstance(prompt, Roi):
        if tuple(np.shape(prompt.mask)) != grid.shape:
            raise ValueError(f"the Roi mask has shape {np.shape(prompt.mask)}, the grid "
                             f"{grid.shape}")
        return prompt, None
    after = getattr(after, "roi", after)  # an EpisodeResult gives its Roi
    return prompt_roi(prompt, scene, grid, backend=backend, after=after)
