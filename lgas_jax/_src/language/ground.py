"""Grounding an anchor phrase to an object slot, and the inverse, ``describe`` (paper §III-B).

The anchor's words are read against the scene's ACTIVE objects: colour words must equal the
object's colour, nouns must be a word of its catalog name ("pringles", "can") or a synonym of
its shape ("cylinder", "tube"), size words pick the catalog's large/small class and, when that
does not decide, the largest/smallest (tallest/shortest) of the objects that fit. Among the
objects that fit, a name match beats a shape match and a fully named item beats a partly named
one ("the ball" is the ball, not the tennis ball); a unique best match wins.
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple

import numpy as np

from lgas_jax._src.scene import catalog
from lgas_jax._src.language import lexicon as lx
from lgas_jax._src.language.errors import PromptError
from lgas_jax._src.scene.scene import rest_extents


class Obj(NamedTuple):
    """An active object as words see it: slot, colour word, catalog item, size measures."""

    slot: int
    color: str
    item: catalog.Item
    volume: float
    height: float

    @property
    def name_words(self) -> frozenset:
        return frozenset(self.item.name.split())


def _volume(geom: int, s) -> float:
    if geom == catalog.BOX:
        return 8.0 * s[0] * s[1] * s[2]
    if geom == catalog.CYLINDER:
        return 2.0 * math.pi * s[0] ** 2 * s[1]
    if geom == catalog.SPHERE:
        return 4.0 / 3.0 * math.pi * s[0] ** 3
    return 2.0 * math.pi * s[0] ** 2 * s[1] + 4.0 / 3.0 * math.pi * s[0] ** 3


def scene_objects(scene) -> list[Obj]:
    """The active objects of ONE scene (not a batch), in slot order."""
    if np.ndim(scene.shelf_lo) != 1:
        raise ValueError(f"expected one scene, got a batch of shape {np.shape(scene.shelf_lo)[:-1]}"
                         "; index it first (scenes[i])")
    active = np.asarray(scene.active, bool)
    item = np.asarray(scene.obj_item)
    color = np.asarray(scene.obj_color)
    size = np.asarray(scene.obj_size, np.float64)
    types = np.asarray(scene.slot_types, np.int32)
    _, _, zc = rest_extents(types, size, np.asarray(scene.obj_lying, bool))
    zc = np.asarray(zc)
    out = []
    for k in np.flatnonzero(active):
        if not (0 <= item[k] < len(catalog.CATALOG) and 0 <= color[k] < len(catalog.COLOR_NAMES)):
            raise ValueError(f"slot {k}: item {item[k]} / colour {color[k]} out of the catalog")
        out.append(Obj(int(k), catalog.COLOR_NAMES[color[k]], catalog.CATALOG[item[k]],
                       _volume(int(types[k]), size[k]), float(2 * zc[k])))
    return out


def scene_vocabulary(scene) -> tuple[str, ...]:
    """Words that name the scene's active objects (colours, name words, shape words)."""
    words = set()
    for o in scene_objects(scene):
        words |= {o.color, o.item.shape} | o.name_words
    return tuple(sorted(words))


# ---- reading the words ------------------------------------------------------------------------
def _readings(word: str, is_head: bool) -> list[tuple]:
    """Readings of a word, preferred first: ('color', c), ('noun', w), ('size', spec),
    ('generic',), ('ignore',), ('unknown',). "orange" as the head is the fruit, else a colour."""
    r = []
    if word in lx.COLORS:
        r.append(("color", lx.COLORS[word]))
    if word in lx.NAME_SYNONYMS or word in lx.SHAPES:
        r.insert(0 if is_head else len(r), ("noun", word))
    if word in lx.SIZE_WORDS:
        r.append(("size", lx.SIZE_WORDS[word]))
    if word in lx.GENERIC_HEADS:
        r.append(("generic",))
    if not r:
        # any other word may still be a word of an object's own name (a detector's label such
        # as "toaster", see labels.py); catalog objects never fit it, so for a simulated scene
        # it stays an unknown word
        r.append(("ignore",) if word in lx.MODIFIERS else ("noun", word))
    return r


def _noun_level(word: str, o: Obj) -> int:
    """2: a word of the item's name (or a synonym of one); 1: a synonym of its shape; 0: no."""
    if lx.NAME_SYNONYMS.get(word, word) in o.name_words:
        return 2
    return 1 if lx.SHAPES.get(word) == o.item.shape else 0


def _fits(reading, o: Obj) -> bool:
    kind = reading[0]
    if kind == "color":
        return o.color == reading[1]
    if kind == "noun":
        return _noun_level(reading[1], o) > 0
    return kind in ("size", "generic", "ignore")


def _apply_size(cands: list[Obj], spec, strict: bool) -> list[Obj]:
    polarity, measure, relative = spec
    if not relative and measure == "volume":
        want = polarity > 0
        split = [o for o in cands if o.item.large == want]
        if strict or 0 < len(split) < len(cands):
            return split
    elif not relative and strict:
        return cands  # "tall"/"short" have no class: describe() never relies on them
    if len(cands) <= 1:
        return cands
    value = [polarity * (o.volume if measure == "volume" else o.height) for o in cands]
    best = max(value)
    return [o for o, v in zip(cands, value) if v >= best - 1e-9 * abs(best)]


def _interpretations(words):
    """All readings of the phrase, preferred first; the head is its last non-ignorable word."""
    content = [k for k, w in enumerate(words) if _readings(w, False)[0][0] != "ignore"]
    head = content[-1] if content else -1
    return list(itertools.product(*[_readings(w, k == head) for k, w in enumerate(words)]))


def _match(objs, interp, strict):
    cands = [o for o in objs if all(_fits(r, o) for r in interp)]
    for r in interp:
        if r[0] == "size" and cands:
            cands = _apply_size(cands, r[1], strict)
    if strict or len(cands) <= 1:
        return cands
    nouns = [r[1] for r in interp if r[0] == "noun"]
    named = {lx.NAME_SYNONYMS.get(w, w) for w in nouns}
    score = [sum(_noun_level(w, o) for w in nouns) + (o.name_words <= named) for o in cands]
    return [o for o, s in zip(cands, score) if s == max(score)]


def _words_of(anchor) -> tuple[str, ...]:
    from lgas_jax._src.language.parse import Command  # no cycle at import time

    if isinstance(anchor, Command):
        return anchor.anchor_words
    if isinstance(anchor, str):
        anchor = anchor.lower().split()
    vocab = lx.OBJECT_VOCABULARY
    return tuple(lx.singular(w.lower(), vocab) for w in anchor
                 if w.lower() not in lx.DETERMINERS)


def ground(scene, anchor, *, strict: bool = False) -> int:
    """Slot of the object an anchor phrase names (paper §III-B: the anchor object o_i).

    anchor: a Command, a phrase ("small red box") or its words. strict: every word must fit and
    exactly one object may remain (no best-match tie-break, no relative sizes); ``describe``
    uses it, so that its descriptions are unambiguous to a person too.
    Raises PromptError: unknown words (with what the scene holds), no object fits them all,
    several fit (listing their descriptions), empty scene.
    """
    return ground_objects(scene_objects(scene), anchor, strict=strict)


def ground_objects(objs, anchor, *, strict: bool = False) -> int:
    """``ground`` over a list of ``Obj`` instead of a scene (e.g. a robot's detections,
    labels.py); returns the ``slot`` of the object named. Same rules and errors."""
    words = _words_of(anchor)
    phrase = " ".join(words)
    if not objs:
        raise PromptError("The scene has no objects to look from.", "empty_scene")
    if not words:
        raise PromptError("No object named. Say which object to look from, e.g. "
                          f"\"behind the {_example(objs)}\".", "no_anchor")
    unknown = [w for w in words if not any(
        _fits(r, o) for r in _readings(w, True) for o in objs)]
    if unknown:
        listed = ", ".join(f'"{w}"' for w in unknown)
        if len(unknown) < len(words):
            listed += f' (in "{phrase}")'
        raise PromptError(
            f"Nothing in the scene matches {listed}. The scene has "
            f"{summary(objs)}. Name one of these, e.g. \"behind the {_example(objs)}\".",
            "unknown_object", words=tuple(unknown))
    for interp in _interpretations(words):
        cands = _match(objs, interp, strict)
        if cands:
            break
    if len(cands) == 1:
        return cands[0].slot
    if not cands:
        fitting = lambda w: [o for o in objs if any(_fits(r, o) for r in _readings(w, True))]
        fits = [f'"{w}" fits {summary(fitting(w))}' for w in words
                if _readings(w, True)[0][0] not in ("ignore", "size")]
        raise PromptError(
            f"No single object is \"{phrase}\": {'; '.join(fits) or 'the size words fit none'}. "
            f"Describe one object of the scene, e.g. \"behind the {_example(objs)}\".",
            "no_match", words=words)
    names = [_describe_or_slot(objs, o.slot) for o in cands]
    raise PromptError(
        f"\"{phrase}\" is ambiguous: it could be {', '.join(names[:-1])} or {names[-1]}. Say "
        f"which one (colour, size or name).", "ambiguous", candidates=[o.slot for o in cands])


# ---- describing -------------------------------------------------------------------------------
def _descriptions(o: Obj) -> list[tuple[str, ...]]:
    """Candidate phrases, shortest first; at equal length the shape word before the name."""
    c, s = o.color, lx.SIZE_WORD_OF[bool(o.item.large)]
    name = tuple(o.item.name.split())
    cn = name if c in name else (c,) + name  # "the orange", never "the orange orange"
    forms = [(o.item.shape,), name, (c, o.item.shape), cn, (s, o.item.shape), (s,) + name,
             (s, c, o.item.shape), (s,) + cn]
    order = sorted(range(len(forms)), key=lambda k: (len(forms[k]), k % 2))
    return list(dict.fromkeys(forms[k] for k in order))


def _describe(objs, slot: int) -> str | None:
    o = next(o for o in objs if o.slot == slot)
    for words in _descriptions(o):
        for interp in _interpretations(words):
            cands = _match(objs, interp, strict=True)
            if cands:
                break
        if len(cands) == 1 and cands[0].slot == slot:
            return "the " + " ".join(words)
    return None


def _describe_or_slot(objs, slot) -> str:
    d = _describe(objs, slot)
    o = next(o for o in objs if o.slot == slot)
    return d or f"the {o.color} {o.item.name} in slot {slot}"


def describe(scene, slot: int) -> str:
    """Shortest unambiguous description of an active object ("the purple cylinder",
    "the small purple cylinder", "the purple pringles can"): exactly one object fits it.

    Raises ValueError for an inactive/out-of-range slot, PromptError('indescribable') when
    identical objects cannot be told apart by colour, size, shape or name.
    """
    objs = scene_objects(scene)
    if not any(o.slot == int(slot) for o in objs):
        raise ValueError(f"slot {slot} holds no active object (active: {[o.slot for o in objs]})")
    d = _describe(objs, int(slot))
    if d is None:
        o = next(o for o in objs if o.slot == int(slot))
        twins = [p.slot for p in objs if p.color == o.color and p.item == o.item]
        raise PromptError(f"Slot {slot} (a {o.color} {o.item.name}) cannot be told apart by "
                          f"words from the identical objects in slots {twins}; pick another "
                          "anchor.", "indescribable", candidates=twins)
    return d


def describable_slots(scene) -> dict[int, str]:
    """Active slots that have an unambiguous description, with it."""
    objs = scene_objects(scene)
    out = {o.slot: _describe(objs, o.slot) for o in objs}
    return {k: v for k, v in out.items() if v is not None}


def _plural(name: str) -> str:
    return name + ("es" if name.endswith(("x", "s", "sh", "ch")) else "s")


def summary(objs) -> str:
    """'a red soda can, 2 blue cereal boxes and a white mug' (colour + catalog name)."""
    counts: dict[str, int] = {}
    for o in objs:
        key = (o.item.name if o.color in o.item.name.split()
               else f"{o.color} {o.item.name}".strip())  # a detection may have no colour
        counts[key] = counts.get(key, 0) + 1
    parts = [f"{n} {_plural(k)}" if n > 1 else f"{'an' if k[0] in 'aeiou' else 'a'} {k}"
             for k, n in counts.items()]
    if not parts:
        return "nothing"
    return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]


def _example(objs) -> str:
    for o in objs:
        d = _describe(objs, o.slot)
        if d:
            return d[len("the "):]
    return f"{objs[0].color} {objs[0].item.name}"
