"""Household object catalog and colour palette for the simulated shelves (paper §IV).

Sizes follow MuJoCo's ``geom size`` convention (metres):
box = half extents (hx, hy, hz); cylinder = (radius, half length, 0);
sphere = (radius, 0, 0); capsule = (radius, half length of the segment, 0).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from lgas_jax._src.geometry.primitives import BOX, CAPSULE, CYLINDER, SPHERE

GEOM_TYPE_NAMES = {BOX: "box", CYLINDER: "cylinder", SPHERE: "sphere", CAPSULE: "capsule"}

# Named colours: the words a user says, with the RGB used to draw them.
PALETTE: tuple[tuple[str, tuple[float, float, float]], ...] = (
    ("red", (0.85, 0.12, 0.10)),
    ("green", (0.15, 0.65, 0.20)),
    ("blue", (0.12, 0.30, 0.85)),
    ("yellow", (0.95, 0.85, 0.15)),
    ("purple", (0.50, 0.18, 0.70)),
    ("pink", (0.98, 0.55, 0.75)),
    ("orange", (0.98, 0.50, 0.08)),
    ("white", (0.93, 0.93, 0.90)),
    ("black", (0.10, 0.10, 0.11)),
    ("brown", (0.50, 0.32, 0.16)),
    ("grey", (0.55, 0.55, 0.57)),
    ("cyan", (0.10, 0.75, 0.85)),
)
COLOR_NAMES: tuple[str, ...] = tuple(name for name, _ in PALETTE)
COLOR_RGB = np.array([rgb for _, rgb in PALETTE], np.float32)


@dataclasses.dataclass(frozen=True)
class Item:
    """One kind of household object.

    name: what people call it ("soda can"); shape: the shape word ("cylinder");
    geom: primitive type; size_lo/size_hi: MuJoCo size ranges; large: paper's category;
    colors: allowed colour names; can_lie: may be placed lying on its side.
    """

    name: str
    shape: str
    geom: int
    size_lo: tuple[float, float, float]
    size_hi: tuple[float, float, float]
    large: bool
    colors: tuple[str, ...]
    can_lie: bool = True


CATALOG: tuple[Item, ...] = (
    # large objects (placed toward the front, paper §IV)
    Item("cereal box", "box", BOX, (0.030, 0.090, 0.110), (0.045, 0.140, 0.150), True,
         ("red", "yellow", "blue", "green", "white")),
    Item("storage box", "box", BOX, (0.060, 0.080, 0.070), (0.100, 0.130, 0.110), True,
         ("brown", "grey", "white", "blue", "black")),
    Item("bottle", "cylinder", CYLINDER, (0.038, 0.090, 0.0), (0.050, 0.130, 0.0), True,
         ("green", "blue", "white", "purple", "cyan")),
    Item("pringles can", "cylinder", CYLINDER, (0.037, 0.110, 0.0), (0.042, 0.125, 0.0), True,
         ("red", "green", "purple", "yellow")),
    Item("jar", "cylinder", CYLINDER, (0.055, 0.070, 0.0), (0.070, 0.100, 0.0), True,
         ("white", "yellow", "pink", "orange", "purple")),
    Item("ball", "ball", SPHERE, (0.060, 0.0, 0.0), (0.080, 0.0, 0.0), True,
         ("red", "blue", "yellow", "green", "pink", "orange")),
    Item("thermos", "capsule", CAPSULE, (0.035, 0.070, 0.0), (0.045, 0.100, 0.0), True,
         ("black", "grey", "red", "blue", "green")),
    # small objects
    Item("soda can", "cylinder", CYLINDER, (0.031, 0.058, 0.0), (0.034, 0.064, 0.0), False,
         ("red", "blue", "grey", "green", "purple", "pink")),
    Item("mug", "cylinder", CYLINDER, (0.035, 0.042, 0.0), (0.043, 0.052, 0.0), False,
         ("white", "black", "pink", "blue", "yellow"), can_lie=False),
    Item("spice jar", "cylinder", CYLINDER, (0.018, 0.035, 0.0), (0.024, 0.050, 0.0), False,
         ("red", "brown", "green", "orange")),
    Item("tea box", "box", BOX, (0.025, 0.035, 0.025), (0.035, 0.055, 0.040), False,
         ("green", "yellow", "red", "orange", "cyan")),
    Item("soap bar", "box", BOX, (0.020, 0.032, 0.012), (0.026, 0.042, 0.018), False,
         ("white", "pink", "cyan", "yellow"), can_lie=False),
    Item("tennis ball", "ball", SPHERE, (0.032, 0.0, 0.0), (0.034, 0.0, 0.0), False,
         ("yellow", "green")),
    Item("orange", "ball", SPHERE, (0.034, 0.0, 0.0), (0.040, 0.0, 0.0), False, ("orange",)),
    Item("glue stick", "capsule", CAPSULE, (0.012, 0.030, 0.0), (0.016, 0.042, 0.0), False,
         ("purple", "white", "red", "blue")),
    Item("marker", "capsule", CAPSULE, (0.009, 0.045, 0.0), (0.011, 0.060, 0.0), False,
         ("black", "red", "blue", "green")),
)

# Default slot layout: MJX keeps geom types static across a batch, so each object slot has a
# fixed primitive type and the scene sampler picks which slots are active.
DEFAULT_SLOT_TYPES: tuple[int, ...] = (
    (CYLINDER,) * 9 + (BOX,) * 8 + (SPHERE,) * 3 + (CAPSULE,) * 4
)


def items_of_type(geom: int) -> tuple[int, ...]:
    """Indices into CATALOG of the items whose primitive is ``geom``."""
    return tuple(i for i, it in enumerate(CATALOG) if it.geom == geom)


def catalog_tables() -> dict[str, np.ndarray]:
    """The catalog as arrays for the jitted sampler.

    size_lo, size_hi (I, 3); large (I,) bool; can_lie (I,) bool; geom (I,) int32;
    color_mask (I, P) bool: which palette colours each item may take.
    """
    color_mask = np.zeros((len(CATALOG), len(PALETTE)), bool)
    for i, it in enumerate(CATALOG):
        for c in it.colors:
            color_mask[i, COLOR_NAMES.index(c)] = True
    return dict(
        size_lo=np.array([it.size_lo for it in CATALOG], np.float32),
        size_hi=np.array([it.size_hi for it in CATALOG], np.float32),
        large=np.array([it.large for it in CATALOG]),
        can_lie=np.array([it.can_lie for it in CATALOG]),
        geom=np.array([it.geom for it in CATALOG], np.int32),
        color_mask=color_mask,
    )


def upright_height(geom: int, size) -> float:
    """Full height of an upright primitive with MuJoCo ``size``."""
    if geom == BOX:
        return 2 * size[2]
    if geom == CYLINDER:
        return 2 * size[1]
    if geom == SPHERE:
        return 2 * size[0]
    return 2 * (size[0] + size[1])
