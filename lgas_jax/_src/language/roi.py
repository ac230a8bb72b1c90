"""Region of interest from an anchor and a direction (paper §III-B, last paragraph).

S_ROI is built by "expanding r(o_i) in all axes until the boundaries of the environment following
the user-specified spatial direction l": along the direction's axis the box runs from the anchor's
centre to the shelf interior's wall on that side; on the other two axes it spans the whole
interior. ``roi_box`` and ``roi_mask`` are pure JAX (jit/vmap over scenes, anchors and integer
direction ids, DIRECTIONS order: 0 left, 1 right, 2 behind, 3 front); ``roi_from_prompt`` is the
Python edge that parses, grounds, validates and raises PromptError.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from lgas_jax._src.language import lexicon as lx
from lgas_jax._src.language.errors import PromptError
from lgas_jax._src.language.ground import describe, ground, scene_vocabulary
from lgas_jax._src.language.parse import parse_prompt
from lgas_jax._src.sensing.voxels import GridConfig, interior_mask, voxel_centers

DIRECTIONS = lx.DIRECTIONS
_AXIS = np.asarray(lx.DIRECTION_AXIS, np.int32)
_SIGN = np.asarray(lx.DIRECTION_SIGN, np.float32)


@struct.dataclass
class Roi:
    """A region of interest (paper §III-B).

    anchor: slot of the anchor object o_i; direction: one of DIRECTIONS;
    box: (2, 3) float32 world AABB, rows lo and hi; mask: (X, Y, Z) bool, interior voxels whose
    centre lies in the box (``GridConfig.shape``).
    """

    box: jax.Array
    mask: jax.Array
    anchor: int = struct.field(pytree_node=False, default=-1)
    direction: str = struct.field(pytree_node=False, default="")

    @property
    def lo(self) -> jax.Array:
        return self.box[..., 0, :]

    @property
    def hi(self) -> jax.Array:
        return self.box[..., 1, :]

    @property
    def direction_index(self) -> int:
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
def _box_and_mask(scene, anchor, direction_index, offset, grid):
    box = roi_box(scene, anchor, direction_index, offset)
    return box, roi_mask(scene, box, grid)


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


def roi_for(scene, anchor: int, direction: str, grid: GridConfig | None = None,
            offset: float = 0.0) -> Roi:
    """The Roi of a known anchor slot and direction name; PromptError if it is empty."""
    grid = GridConfig() if grid is None else grid
    if not isinstance(grid, GridConfig):
        raise TypeError(f"grid must be a GridConfig, got {type(grid).__name__}")
    if direction not in DIRECTIONS:
        raise ValueError(f"direction must be one of {DIRECTIONS}, got {direction!r}")
    if np.ndim(scene.shelf_lo) != 1:
        raise ValueError("roi_for takes one scene; index a batch first (scenes[i])")
    if not (0 <= int(anchor) < scene.num_slots) or not bool(np.asarray(scene.active)[anchor]):
        raise ValueError(f"anchor slot {anchor} holds no active object")
    if not np.isfinite(offset):
        raise ValueError(f"offset must be finite, got {offset!r}")
    box, mask = _box_and_mask(scene, jnp.int32(anchor), jnp.int32(DIRECTIONS.index(direction)),
                              jnp.float32(offset), grid)
    if not bool(mask.any()):
        try:
            name = describe(scene, anchor)
        except PromptError:
            name = f"the object in slot {anchor}"
        axis = lx.DIRECTION_AXIS[DIRECTIONS.index(direction)]
        room = float(np.abs(np.asarray(box[1, axis] - box[0, axis])))
        raise PromptError(
            f"The ROI {lx.DIRECTION_PHRASE[direction]} {name} is empty: only {100 * room:.1f} cm "
            f"of shelf lie that way and no centre of a {100 * grid.voxel:g} cm voxel falls in it. "
            "Choose another direction or another object.", "empty_roi", candidates=[anchor])
    return Roi(box=box, mask=mask, anchor=int(anchor), direction=direction)


def roi_from_prompt(text, scene, grid: GridConfig | None = None, *, backend: str = "auto",
                    offset: float = 0.0) -> Roi:
    """Paper §III-B: prompt -> anchor object + direction -> ROI box and voxel mask.

    scene: ONE Scene; grid: GridConfig (default 2 cm); backend: see ``parse_prompt``.
    Raises PromptError with an actionable message for every bad prompt (including an empty ROI).
    """
    cmd = parse_prompt(text, backend=backend, vocabulary=scene_vocabulary(scene))
    slot = ground(scene, cmd)
    return roi_for(scene, slot, cmd.direction, grid, offset)
