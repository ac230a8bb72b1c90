"""Synthetic prompts for data generation and evaluation (paper §III-B, §IV: a random anchor object
and a random direction from {left, right, front, behind}).

``make_prompt`` draws an anchor among the objects ``describe`` can name unambiguously, a
direction, one of ``TEMPLATES`` and one of the direction's phrasings, all from one jax key.
``make_request`` (and ``make_prompt(forms=...)``) also speaks the other forms a person uses
(``FORMS``): direction synonyms, compound directions, look-alikes singled out by position or
by a relation to another object, "between A and B" and parts of the shelf. Its expected
answer is computed from the objects' positions here, apart from the grounding code, with
clear margins (``GEN_MARGIN``), so that a person would agree with it.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import numpy as np

from lgas_jax._src.language import lexicon as lx
from lgas_jax._src.language.errors import PromptError
from lgas_jax._src.language.ground import describable_slots, scene_objects
from lgas_jax._src.language.parse import region_name
from lgas_jax._src.language.roi import roi_nonempty, roi_region
from lgas_jax._src.sensing.voxels import GridConfig

# Phrasings that take the anchor right after them ("... {where} the red box").
DIRECTION_FORMS: dict[str, tuple[str, ...]] = {
    "left": ("to the left of", "left of", "on the left side of", "on the left-hand side of",
             "to the left-hand side of"),
    "right": ("to the right of", "right of", "on the right side of",
              "on the right-hand side of", "to the right-hand side of"),
    "behind": ("behind", "in back of", "at the rear of", "at the back of", "right behind",
               "on the far side of"),
    "front": ("in front of", "at the front of", "right in front of", "just in front of",
              "on the near side of"),
}
assert set(DIRECTION_FORMS) == set(lx.DIRECTIONS), "every direction needs phrasings"

# {where}: a direction phrasing; {obj}: the anchor's description ("the purple cylinder").
TEMPLATES: tuple[str, ...] = (
    "Show me {where} {obj}.",
    "show me {where} {obj}",
    "What is {where} {obj}?",
    "What's {where} {obj}?",
    "Look {where} {obj}.",
    "Can you show me the area {where} {obj}?",
    "I want to see {where} {obj}.",
    "Please check the space {where} {obj}.",
    "Is there anything {where} {obj}?",
    "Explore the region {where} {obj}.",
    "{Where} {obj}, please.",
    "I can't see {where} {obj}; can you take a look?",
    "Could you find out what is hidden {where} {obj}?",
    "Do you see {obj}? Show me {where} it.",
    "Move the camera so I can see {where} {obj}.",
    "Let me see what lies {where} {obj}.",
    "What can you see {where} {obj}?",
    "I'd like a better view of the area {where} {obj}.",
    "{Obj} is blocking my view. What is {where} it?",
    "SHOW ME {WHERE} {OBJ}",
)


def _fill(template: str, where: str, obj: str) -> str:
    cap = lambda s: s[:1].upper() + s[1:]
    return template.format(where=where, obj=obj, Where=cap(where), Obj=cap(obj),
                           WHERE=where.upper(), OBJ=obj.upper())


def make_prompt(key, scene, *, template: int | None = None, slots=None,
                grid: GridConfig | None = None, forms=None, min_extent: float = 0.0):
    """A random prompt for ONE scene: (text, anchor slot, direction name). Same key, same output.

    Only objects with an unambiguous ``describe`` are anchors. template: force one index of
    TEMPLATES (corpus tests); slots: restrict the anchor to these slots; grid: draw only
    (anchor, direction) pairs whose ROI on this grid is not empty (data generation).
    min_extent (m, with grid): draw only pairs whose ROI runs at least this far from the
    anchor's centre to the wall on its side (``roi_extents``), where the scene has such a pair:
    "left of" an object that stands at the left wall asks about a sliver that holds nothing
    (the evaluation's prompts, ``MIN_ROI_EXTENT``); 0 (default) keeps every non-empty ROI.
    forms: None (the paper's prompts, above) or names of ``FORMS`` (``make_request``): then
    the anchor and direction are what ``roi_from_prompt`` gives as ``Roi.anchor`` and
    ``Roi.direction`` (-1 for a part of the shelf; "behind+left", "between", "whole").
    Raises PromptError('indescribable') when no allowed object can be described.
    """
    if forms is not None:
        req = make_request(key, scene, forms=forms, grid=grid, slots=slots)
        return req.text, (req.anchors[-1] if req.anchors else -1), region_name(
            req.kind, req.directions)
    named = describable_slots(scene)
    if slots is not None:
        allowed = {int(s) for s in np.asarray(slots).ravel()}
        named = {k: v for k, v in named.items() if k in allowed}
    if template is not None and not (isinstance(template, (int, np.integer))
                                     and 0 <= template < len(TEMPLATES)):
        raise ValueError(f"template must be an index in [0, {len(TEMPLATES)}), got {template!r}")
    if grid is None:
        pairs = [(k, d) for k in sorted(named) for d in lx.DIRECTIONS]
    else:
        ok = np.asarray(roi_nonempty(scene, grid))
        if min_extent > 0:
            wide = ok & (roi_extents(scene) >= min_extent)
            if any(wide[k].any() for k in named):
                ok = wide
        pairs = [(k, d) for k in sorted(named) for i, d in enumerate(lx.DIRECTIONS) if ok[k, i]]
    if not pairs:
        raise PromptError("No object of the scene can be described unambiguously with a "
                          f"non-empty ROI (allowed slots: "
                          f"{slots if slots is not None else 'all active'}).", "indescribable")
    rng = _rng(key)
    # slot first, then direction: every describable anchor is equally likely (paper §IV)
    anchors = sorted({k for k, _ in pairs})
    slot = anchors[int(rng.integers(len(anchors)))]
    dirs = [d for k, d in pairs if k == slot]
    direction = dirs[int(rng.integers(len(dirs)))]
    tpl = int(rng.integers(len(TEMPLATES))) if template is None else int(template)
    forms = DIRECTION_FORMS[direction]
    where = forms[int(rng.integers(len(forms)))]
    return _fill(TEMPLATES[tpl], where, named[slot]), slot, direction


# The evaluation's prompts ask about regions that can hold an object: an ROI runs at least
# this far from its anchor's centre to the wall (5 voxels of 2 cm; a soup can is 6.6 cm
# across). Of 200 evaluation prompts, 35 ran less far; views alone covered half of them.
MIN_ROI_EXTENT = 0.10


def roi_extents(scene) -> np.ndarray:
    """(K, D) metres from each slot's centre to the interior's wall along each direction
    (DIRECTIONS order), the length of ``roi_box`` on its axis. ONE scene."""
    pos = np.asarray(scene.obj_pos, np.float64)
    lo, hi = np.asarray(scene.shelf_lo, np.float64), np.asarray(scene.shelf_hi, np.float64)
    out = np.zeros((pos.shape[0], len(lx.DIRECTIONS)))
    for i, (a, sgn) in enumerate(zip(lx.DIRECTION_AXIS, lx.DIRECTION_SIGN)):
        out[:, i] = hi[a] - pos[:, a] if sgn > 0 else pos[:, a] - lo[a]
    return np.maximum(out, 0.0)


def _rng(key) -> np.random.Generator:
    # One host-side generator seeded by the key's bits: the same key gives the same prompt, and
    # a corpus of thousands of prompts does not pay a device dispatch per random draw.
    key = jax.numpy.asarray(key)
    if jax.numpy.issubdtype(key.dtype, jax.dtypes.prng_key):
        key = jax.random.key_data(key)
    bits = np.asarray(key)
    if bits.dtype != np.uint32 or bits.size < 1:
        raise ValueError(f"key must be a jax.random key, got dtype {bits.dtype} shape {bits.shape}")
    return np.random.default_rng(bits.ravel().tolist())


# ---- the other forms (make_request) ----------------------------------------------------------
FORMS = ("plain", "synonym", "compound", "twin", "relation", "between", "shelf")
GEN_MARGIN = 0.03  # metres: a generated "the left one" is at least this much further left

# Other words for the four directions ("... {where} the mug").
SYNONYM_FORMS: dict[str, tuple[str, ...]] = {
    "left": ("on the left of", "leftward of", "on the left-hand side of"),
    "right": ("on the right of", "rightward of", "to the right side of"),
    "behind": ("beyond", "at the rear of", "in back of", "on the back side of"),
    "front": ("ahead of", "before", "in the front of", "on the front side of"),
}
# Two directions at once, x = behind/front, y = left/right: "behind and to the left of".
COMPOUND_FORMS: tuple[str, ...] = (
    "{xp} and to the {y} of", "{xw} {y} of", "to the {xw} {y} of", "to the {y} of and {xp}",
    "{xw}-{y} of")
# Singling out one of several look-alikes ({p}: what they all are, "blue bottle").
REFER_FORMS: dict[str, tuple[str, ...]] = {
    "left": ("the left {p}", "the {p} on the left", "the leftmost {p}",
             "the {p} furthest to the left", "the {p} on the far left", "the left-most {p}"),
    "right": ("the right {p}", "the {p} on the right", "the rightmost {p}",
              "the {p} farthest to the right", "the {p} on the far right"),
    "front": ("the {p} closest to me", "the {p} nearest the camera", "the {p} at the front",
              "the frontmost {p}", "the nearest {p}", "the {p} near me"),
    "behind": ("the {p} at the back", "the {p} farthest from me", "the rearmost {p}",
               "the {p} furthest back", "the farthest {p}", "the {p} at the very back"),
    "middle": ("the middle {p}", "the {p} in the middle"),
}
ORDINAL_FORMS: tuple[str, ...] = ("the {n} {p} from the {d}", "the {n} {p} counting from the {d}")
_NTH = ("first", "second", "third", "fourth")
# ... by a relation to another object ({r}: its description).
RELATION_FORMS: dict[str, tuple[str, ...]] = {
    "near": ("the {p} next to {r}", "the {p} beside {r}", "the {p} near {r}",
             "the {p} closest to {r}"),
    "left": ("the {p} left of {r}", "the {p} to the left of {r}"),
    "right": ("the {p} right of {r}", "the {p} on the right of {r}"),
    "behind": ("the {p} behind {r}",),
    "front": ("the {p} in front of {r}",),
}
BETWEEN_TEMPLATES: tuple[str, ...] = (
    "What is between {a} and {b}?", "Show me the gap between {a} and {b}.",
    "Look in between {a} and {b}.", "Can you show me the space between {a} and {b}?",
    "Between {a} and {b}, please.", "I want to see what lies between {a} and {b}.")
SHELF_TEMPLATES: tuple[str, ...] = (
    "Show me {part}.", "Scan {part}.", "What is in {part}?", "Look at {part}, please.",
    "I want to see {part}.", "Can you explore {part}?")
# (phrase, directions): halves, corners, the whole interior
SHELF_PARTS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("the whole shelf", ()), ("the entire shelf", ()), ("everything on the shelf", ()),
    ("the back of the shelf", ("behind",)), ("the back half of the shelf", ("behind",)),
    ("the front of the shelf", ("front",)), ("the left end of the shelf", ("left",)),
    ("the right side of the shelf", ("right",)), ("the left half of the shelf", ("left",)),
    ("the back left corner of the shelf", ("behind", "left")),
    ("the front right corner of the shelf", ("front", "right")),
    ("the rear right corner of the shelf", ("behind", "right")))


class Request(NamedTuple):
    """A generated prompt and what it asks for: kind 'object' | 'between' | 'shelf', the
    anchor slots, the directions, the form and the ids of the templates it was built from."""

    text: str
    kind: str
    anchors: tuple
    directions: tuple
    form: str
    templates: tuple


def _pick(rng, seq):
    return seq[int(rng.integers(len(seq)))]


def _frame(rng, where, obj, form, where_id, obj_id, template=None):
    tpl = int(rng.integers(len(TEMPLATES))) if template is None else int(template)
    return _fill(TEMPLATES[tpl], where, obj), (f"frame{tpl}", where_id, obj_id)


def _where(rng, direction, forms, name):
    k = int(rng.integers(len(forms[direction])))
    return forms[direction][k], f"{name}:{direction}:{k}"


def _positions(scene):
    return np.asarray(scene.obj_pos, np.float64)


def _key(pos, direction):
    k = lx.DIRECTIONS.index(direction)
    return lx.DIRECTION_SIGN[k] * pos[..., lx.DIRECTION_AXIS[k]]


def _groups(scene, objs):
    """Look-alike groups (same colour and item, >= 2) with the phrase that names them all
    and nothing else: [(phrase, slots)]."""
    from lgas_jax._src.language.ground import _fitting

    out = {}
    for o in objs:
        out.setdefault((o.color, o.item.name), []).append(o.slot)
    groups = []
    for (color, name), slots in out.items():
        if len(slots) < 2:
            continue
        phrase = name if color in name.split() else f"{color} {name}"
        try:
            fit = {o.slot for o in _fitting(objs, tuple(phrase.split()), False, "")}
        except PromptError:
            continue
        if fit == set(slots):
            groups.append((phrase, slots))
    return groups


def _gen_plain(rng, scene, objs, named, template, synonyms=False):
    if not named:
        return None
    slot = _pick(rng, sorted(named))
    direction = _pick(rng, lx.DIRECTIONS)
    where, wid = _where(rng, direction, SYNONYM_FORMS if synonyms else DIRECTION_FORMS,
                        "syn" if synonyms else "dir")
    text, ids = _frame(rng, where, named[slot], "plain", wid, "describe", template)
    return Request(text, "object", (slot,), (direction,), "synonym" if synonyms else "plain",
                   ids)


def _gen_compound(rng, scene, objs, named, template):
    if not named:
        return None
    slot = _pick(rng, sorted(named))
    x, y = _pick(rng, ("behind", "front")), _pick(rng, ("left", "right"))
    k = int(rng.integers(len(COMPOUND_FORMS)))
    where = COMPOUND_FORMS[k].format(xp="behind" if x == "behind" else "in front of",
                                     xw="back" if x == "behind" else "front", y=y)
    text, ids = _frame(rng, where, named[slot], "compound", f"compound:{k}", "describe",
                       template)
    return Request(text, "object", (slot,), (x, y), "compound", ids)


def _twin_options(pos, slots):
    """(target, direction, rank) that single one slot out clearly, from positions alone."""
    opts = []
    if len(slots) % 2:  # the middle one of an odd number, along left-right
        v = np.sort(_key(pos[slots], "left"))
        m = len(slots) // 2
        if min(v[m] - v[m - 1], v[m + 1] - v[m]) >= GEN_MARGIN:
            opts.append((slots[int(np.argsort(_key(pos[slots], "left"))[m])], "middle", 0))
    for d in lx.DIRECTIONS:
        v = _key(pos[slots], d)
        order = np.argsort(-v)
        for rank in range(min(len(slots), 3 if d in ("left", "right") else 1)):
            gaps = [abs(v[order[rank]] - v[order[j]]) for j in (rank - 1, rank + 1)
                    if 0 <= j < len(slots)]
            if min(gaps) >= GEN_MARGIN:
                opts.append((slots[order[rank]], d, rank))
    return opts


def _gen_twin(rng, scene, objs, named, template):
    pos = _positions(scene)
    opts = [(p, o) for p, slots in _groups(scene, objs) for o in _twin_options(pos, slots)]
    if not opts:
        return None
    phrase, (slot, d, rank) = _pick(rng, opts)
    if rank == 0:
        k = int(rng.integers(len(REFER_FORMS[d])))
        obj, oid = REFER_FORMS[d][k].format(p=phrase), f"refer:{d}:{k}"
    else:
        k = int(rng.integers(len(ORDINAL_FORMS)))
        obj, oid = ORDINAL_FORMS[k].format(n=_NTH[rank], p=phrase, d=d), f"ordinal:{k}"
    direction = _pick(rng, lx.DIRECTIONS)
    where, wid = _where(rng, direction, DIRECTION_FORMS, "dir")
    text, ids = _frame(rng, where, obj, "twin", wid, oid, template)
    return Request(text, "object", (slot,), (direction,), "twin", ids)


def _relation_options(pos, slots, refs):
    """(target, relation, reference) that single one slot out clearly, from positions."""
    opts = []
    for r in refs:
        dist = np.linalg.norm(pos[slots, :2] - pos[r, :2], axis=1)
        order = np.argsort(dist)
        if dist[order[0]] <= 0.75 * dist[order[1]]:
            opts.append((slots[order[0]], "near", r))
        for d in lx.DIRECTIONS:
            side = _key(pos[slots], d) - _key(pos[r], d)
            if (side > GEN_MARGIN).sum() == 1 and ((side > GEN_MARGIN) | (side < -0.01)).all():
                opts.append((slots[int(np.argmax(side))], d, r))
    return opts


def _gen_relation(rng, scene, objs, named, template):
    pos = _positions(scene)
    opts = [(p, o) for p, slots in _groups(scene, objs)
            for o in _relation_options(pos, slots, [r for r in sorted(named) if r not in slots])]
    if not opts:
        return None
    phrase, (slot, rel, r) = _pick(rng, opts)
    k = int(rng.integers(len(RELATION_FORMS[rel])))
    obj = RELATION_FORMS[rel][k].format(p=phrase, r=named[r])
    direction = _pick(rng, lx.DIRECTIONS)
    where, wid = _where(rng, direction, DIRECTION_FORMS, "dir")
    text, ids = _frame(rng, where, obj, "relation", wid, f"relation:{rel}:{k}", template)
    return Request(text, "object", (slot,), (direction,), "relation", ids)


def _gen_between(rng, scene, objs, named, template):
    if len(named) < 2:
        return None
    a, b = rng.choice(sorted(named), size=2, replace=False)
    k = int(rng.integers(len(BETWEEN_TEMPLATES)))
    text = BETWEEN_TEMPLATES[k].format(a=named[int(a)], b=named[int(b)])
    return Request(text, "between", (int(a), int(b)), (), "between", (f"between{k}",))


def _gen_shelf(rng, scene, objs, named, template):
    part, dirs = _pick(rng, SHELF_PARTS)
    k = int(rng.integers(len(SHELF_TEMPLATES)))
    text = SHELF_TEMPLATES[k].format(part=part)
    return Request(text[:1].upper() + text[1:], "shelf", (), dirs, "shelf",
                   (f"shelf{k}", f"part:{part}"))


_GENERATORS = {"plain": _gen_plain,
               "synonym": lambda *a: _gen_plain(*a, synonyms=True),
               "compound": _gen_compound, "twin": _gen_twin, "relation": _gen_relation,
               "between": _gen_between, "shelf": _gen_shelf}


def make_request(key, scene, *, forms=FORMS, grid: GridConfig | None = None, slots=None,
                 template: int | None = None) -> Request:
    """A random prompt of one of ``forms`` for ONE scene, with its expected answer
    (``Request``). Same key, same output. A form the scene cannot give (no look-alikes for
    'twin') yields to another of ``forms``. grid: only regions whose ROI on this grid is
    not empty; slots: restrict the anchors ('object' forms) to these; template: force a
    TEMPLATES frame for the object forms. Raises PromptError('indescribable') when none fits.
    """
    forms = tuple(forms)
    bad = [f for f in forms if f not in FORMS]
    if bad or not forms:
        raise ValueError(f"forms must be among {FORMS}, got {forms!r}")
    rng = _rng(key)
    objs = scene_objects(scene)
    named = describable_slots(scene)
    allowed = None if slots is None else {int(s) for s in np.asarray(slots).ravel()}
    if allowed is not None:
        named = {k: v for k, v in named.items() if k in allowed}
    first = int(rng.integers(len(forms)))
    for form in forms[first:] + forms[:first]:
        for _ in range(8 if grid is not None else 1):
            req = _GENERATORS[form](rng, scene, objs, named, template)
            if req is None:
                break
            if allowed is not None and req.kind == "object" and req.anchors[0] not in allowed:
                continue
            if grid is None or _nonempty(scene, req, grid):
                return req
    raise PromptError(f"No prompt of the forms {forms} fits this scene (allowed slots: "
                      f"{slots if slots is not None else 'all active'}).", "indescribable")


def _nonempty(scene, req: Request, grid) -> bool:
    try:
        roi_region(scene, req.kind, req.anchors, req.directions, grid)
    except PromptError:
        return False
    return True
