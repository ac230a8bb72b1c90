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
from lgas_jax._src.language.structure import Ref
from lgas_jax._src.scene.scene import rest_extents


class Obj(NamedTuple):
    """An active object as words see it: slot, colour word, catalog item, size measures and
    its centre (x, y, z) in metres (None when unknown: spatial words then cannot pick it)."""

    slot: int
    color: str
    item: catalog.Item
    volume: float
    height: float
    pos: tuple | None = None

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
    pos = np.asarray(scene.obj_pos, np.float64)
    out = []
    for k in np.flatnonzero(active):
        if not (0 <= item[k] < len(catalog.CATALOG) and 0 <= color[k] < len(catalog.COLOR_NAMES)):
            raise ValueError(f"slot {k}: item {item[k]} / colour {color[k]} out of the catalog")
        out.append(Obj(int(k), catalog.COLOR_NAMES[color[k]], catalog.CATALOG[item[k]],
                       _volume(int(types[k]), size[k]), float(2 * zc[k]),
                       tuple(float(v) for v in pos[k])))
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
    if isinstance(anchor, str):
        anchor = anchor.lower().split()
    vocab = lx.OBJECT_VOCABULARY
    return tuple(lx.singular(w.lower(), vocab) for w in anchor
                 if w.lower() not in lx.DETERMINERS)


def _ref_of(anchor) -> Ref:
    from lgas_jax._src.language.parse import Command  # no cycle at import time

    if isinstance(anchor, Ref):
        return anchor
    if isinstance(anchor, Command):
        return anchor.refs[0] if anchor.refs else Ref(anchor.anchor_words, anchor.anchor_text)
    words = _words_of(anchor)
    return Ref(words, " ".join(words))


def ground(scene, anchor, *, strict: bool = False, after=None) -> int:
    """Slot of the object an anchor phrase names (paper §III-B: the anchor object o_i).

    anchor: a Command (its first anchor), a ``Ref``, a phrase ("small red box", "the left
    blue bottle" is a Ref only when parsed) or its words. strict: every word must fit and
    exactly one object may remain (no best-match tie-break, no relative sizes); ``describe``
    uses it, so that its descriptions are unambiguous to a person too. after: the previous
    request's Roi, for "it" and "the other one".
    Raises PromptError: unknown words (with what the scene holds), no object fits them all,
    several fit (listing them, by position when they look alike), empty scene.
    """
    objs = scene_objects(scene)
    return ground_objects(objs, anchor, strict=strict, last=_last_anchor(after),
                          example=lazy_example(objs, scene.shelf_lo, scene.shelf_hi))


def _last_anchor(after):
    anchor = getattr(after, "anchor", -1) if after is not None else -1
    return None if anchor is None or int(anchor) < 0 else int(anchor)


def ground_objects(objs, anchor, *, strict: bool = False, last: int | None = None,
                   frame: str = "show me behind {}", example: str | None = None) -> int:
    """``ground`` over a list of ``Obj`` instead of a scene (e.g. a robot's detections,
    labels.py); returns the ``slot`` of the object named. Same rules and errors.

    last: the previous anchor's slot ("it", "the other one"); frame: how a suggestion is
    worded ("show me behind {}"); example: the prompt other messages suggest."""
    if not objs:
        raise PromptError("The scene has no objects to look from.", "empty_scene")
    example = example or lazy_example(objs)
    return _resolve(objs, _ref_of(anchor), strict, last, frame, example)


def _fitting(objs, words, strict, example) -> list[Obj]:
    """The objects that fit the words best (several when they do not decide)."""
    phrase = " ".join(words)
    if not words:
        raise PromptError(f"No object named. Say which object to look from, e.g. \"{example}\".",
                          "no_anchor")
    unknown = [w for w in words if not any(
        _fits(r, o) for r in _readings(w, True) for o in objs)]
    if unknown:
        listed = ", ".join(f'"{w}"' for w in unknown)
        if len(unknown) < len(words):
            listed += f' (in "{phrase}")'
        raise PromptError(
            f"Nothing in the scene matches {listed}. The scene has "
            f"{summary(objs)}. Name one of these, e.g. \"{example}\".",
            "unknown_object", words=tuple(unknown))
    for interp in _interpretations(words):
        cands = _match(objs, interp, strict)
        if cands:
            return cands
    fitting = lambda w: [o for o in objs if any(_fits(r, o) for r in _readings(w, True))]
    fits = [f'"{w}" fits {summary(fitting(w))}' for w in words
            if _readings(w, True)[0][0] not in ("ignore", "size")]
    raise PromptError(
        f"No single object is \"{phrase}\": {'; '.join(fits) or 'the size words fit none'}. "
        f"Describe one object of the scene, e.g. \"{example}\".", "no_match", words=words)


def _by_slot(objs, slot) -> Obj:
    for o in objs:
        if o.slot == slot:
            return o
    raise PromptError(f"The object of the previous prompt (slot {slot}) is not in the scene "
                      "any more; name the object to look from.", "no_anchor")


def look_alikes(objs, o: Obj) -> list[Obj]:
    """The objects of the same colour and item as ``o`` (``o`` included), in slot order."""
    return [p for p in objs if p.color == o.color and p.item.name == o.item.name]


def _resolve(objs, ref: Ref, strict, last, frame, example) -> int:
    """Paper §III-B, the anchor o_i of one referring expression (see ``Ref``)."""
    if ref.pronoun == "it":
        if last is None:
            raise PromptError(
                f'"{ref.text}" refers to an earlier object, but there is no earlier prompt. '
                f'Say which object to look from, e.g. "{example}".', "no_anchor")
        return _by_slot(objs, last).slot
    generic = all(w in lx.GENERIC_HEADS for w in ref.words)
    if ref.pronoun == "other" and last is None:
        raise PromptError(
            f'"{ref.text}" means another object than the last one, but there is no earlier '
            f'prompt. Say which object to look from, e.g. "{example}".', "no_anchor")
    if generic and last is not None and (ref.pronoun or ref.select):
        cands = look_alikes(objs, _by_slot(objs, last))  # "the other one", "the left one"
        base_words = ("one",)
    else:
        cands = _fitting(objs, ref.words, strict, example)
        base_words = ref.words
    base = list(cands)
    if ref.pronoun == "other":
        cands = [o for o in cands if o.slot != last]
        if not cands:
            o = _by_slot(objs, last)
            raise PromptError(
                f"There is no other {o.color} {o.item.name} in the scene. Say which object to "
                f'look from, e.g. "{example}".', "no_match")
    phrase = " ".join(w for w in base_words)
    if ref.relation:
        cands = _relate(objs, cands, ref, last, frame, example, phrase)
    if ref.select and len(cands) > 1:
        cands = _select(cands, ref.select, phrase)
    if len(cands) == 1:
        return cands[0].slot
    raise _ambiguous(objs, cands, base, phrase, frame)


# metres: how far apart along an axis objects must be for "the left one" to pick one, and
# how much nearer the nearest must be ("next to the mug") than the runner-up
SELECT_GAP = 0.01
NEAR_RATIO = 0.9
_ORDINAL_WORDS = ("first", "second", "third", "fourth", "fifth")


def _key(o: Obj, direction: str) -> float:
    k = lx.DIRECTIONS.index(direction)
    return lx.DIRECTION_SIGN[k] * o.pos[lx.DIRECTION_AXIS[k]]


def _need_positions(cands, phrase):
    unknown = [o.slot for o in cands if o.pos is None]
    if unknown:
        raise PromptError(f"Where the objects {unknown} are is not known, so \"{phrase}\" "
                          "cannot be told apart by position; name them by colour, size or "
                          "name.", "ambiguous", candidates=unknown)


def _select(cands, select, phrase) -> list[Obj]:
    """"the leftmost", "the second from the right": rank along a direction (ties: all)."""
    direction, rank = select
    _need_positions(cands, phrase)
    if direction == "middle":  # the median along left-right; an even count has two
        order = sorted(cands, key=lambda o: -_key(o, "left"))
        n = len(order)
        if n % 2 == 0:
            return order[n // 2 - 1: n // 2 + 1]
        direction, rank = "left", n // 2
    order = sorted(cands, key=lambda o: -_key(o, direction))
    if rank >= len(order):
        raise PromptError(
            f"There are only {len(order)} objects that fit \"{phrase}\", so none is the "
            f"{_ORDINAL_WORDS[min(rank, 4)]} from the "
            f"{'back' if direction == 'behind' else direction}.",
            "no_match", candidates=[o.slot for o in order])
    v = [_key(o, direction) for o in order]
    close = [o for o, x in zip(order, v) if abs(x - v[rank]) < SELECT_GAP]
    return close


def _relate(objs, cands, ref, last, frame, example, phrase) -> list[Obj]:
    """"the bottle next to / left of the mug": the candidates so placed, nearest first."""
    name, other = ref.relation
    r = _by_slot(objs, _resolve(objs, other, False, last, frame, example))
    cands = [o for o in cands if o.slot != r.slot]
    _need_positions(cands + [r], phrase)
    if name in lx.DIRECTIONS:
        side = [o for o in cands if _key(o, name) > _key(r, name)]
        if not side:
            raise PromptError(
                f"No object that fits \"{phrase}\" is {lx.DIRECTION_PHRASE[name]} "
                f"\"{other.text}\". Say which one, e.g. "
                f"\"{frame.format(_refer_any(objs, cands, phrase))}\".",
                "no_match", candidates=[o.slot for o in cands])
        cands = side
    if len(cands) <= 1:
        return cands
    d = [math.dist(o.pos[:2], r.pos[:2]) for o in cands]
    order = sorted(range(len(cands)), key=lambda k: d[k], reverse=(name == "far"))
    first, second = d[order[0]], d[order[1]]
    clear = first < NEAR_RATIO * second if name != "far" else second < NEAR_RATIO * first
    return [cands[order[0]]] if clear else [cands[order[0]], cands[order[1]]]


# ---- telling look-alikes apart in messages ---------------------------------------------------
POSITION_MARGIN = 0.02  # metres: a message calls an object "the left one" only this clearly


def position_phrase(base, o: Obj, phrase: str):
    """(how a list names it, what to say) for ``o`` among ``base`` (objects that fit
    ``phrase``), by position: ("the blue bottle on the left", "the left blue bottle"), or
    None when no position sets it apart clearly."""
    if o.pos is None or any(p.pos is None for p in base):
        return None
    others = [p for p in base if p.slot != o.slot]
    if not others:
        return None
    forms = {"left": ("the {p} on the left", "the left {p}"),
             "right": ("the {p} on the right", "the right {p}"),
             "front": ("the {p} at the front", "the {p} at the front"),
             "behind": ("the {p} at the back", "the {p} at the back")}
    for d, (listed, said) in forms.items():
        if all(_key(o, d) - _key(p, d) >= POSITION_MARGIN for p in others):
            return listed.format(p=phrase), said.format(p=phrase)
    for d in ("left", "right"):
        order = sorted(base, key=lambda p: -_key(p, d))
        k = order.index(o)
        v = [_key(p, d) for p in order]
        if 0 < k < len(_ORDINAL_WORDS) and all(
                abs(v[k] - v[j]) >= POSITION_MARGIN for j in (k - 1, k + 1) if j < len(v)):
            text = f"the {_ORDINAL_WORDS[k]} {phrase} from the {d}"
            return text, text
    return None


def _refer_any(objs, cands, phrase) -> str:
    """A phrase that names one of ``cands`` unambiguously (for a suggestion)."""
    for o in cands:
        d = _describe(objs, o.slot)
        if d:
            return d
        pp = position_phrase(cands, o, phrase)
        if pp:
            return pp[1]
    return f"the {phrase}"


def _ambiguous(objs, cands, base, phrase, frame) -> PromptError:
    names, say = [], None
    for o in cands:
        d = _describe(objs, o.slot)
        pp = None if d else position_phrase(base, o, phrase)
        if d:
            names.append(d)
            say = say or d
        elif pp:
            names.append(f"{pp[0]} (slot {o.slot})")
            say = say or pp[1]
        else:
            names.append(f"the {o.color} {o.item.name} in slot {o.slot}".replace(
                f"{o.color} {o.color} ", f"{o.color} "))
    hint = (f'Say which one, e.g. "{frame.format(say)}".' if say else
            "Say which one (colour, size, name, or where it stands: \"the left ...\", "
            "\"the ... at the back\", \"the ... next to the mug\").")
    return PromptError(
        f"\"{phrase}\" is ambiguous: it could be {', '.join(names[:-1])} or {names[-1]}. "
        f"{hint}", "ambiguous", candidates=[o.slot for o in cands])


# ---- whole requests -----------------------------------------------------------------------------
def direction_frame(directions) -> str:
    """A prompt with a hole for the anchor: ("behind", "left") -> "show me behind and to the
    left of {}"."""
    directions = tuple(directions) or ("behind",)
    return "show me " + " and ".join(lx.DIRECTION_PHRASE[d] for d in directions) + " {}"


def ground_request(objs, cmd, after=None, example: str | None = None):
    """(kind, anchor slots, directions) of a parsed prompt over ``objs`` (paper §III-B,
    extended): 'object' (one anchor), 'between' (two), 'shelf' (none). after: the previous
    request's Roi, which "it", "the other one" and a prompt without a region word refer to.
    """
    if not objs and cmd.kind != "shelf":
        raise PromptError("The scene has no objects to look from.", "empty_scene")
    example = example or lazy_example(objs)
    last = _last_anchor(after)
    kind, dirs = cmd.kind, tuple(cmd.directions)
    if kind == "same":
        prev = getattr(after, "kind", None)
        if after is None or prev not in ("object", "union") or not after.directions:
            raise PromptError(
                f"No direction found in \"{cmd.text}\" and the previous region has no anchor "
                f"to keep the direction of. Say where to look, e.g. \"{example}\".",
                "no_direction")
        kind, dirs = "object", tuple(after.directions)
    frame = direction_frame(dirs if kind == "object" else ())
    if kind == "shelf":
        return kind, (), dirs
    if kind == "between" and len(cmd.refs) == 1:  # "between the two red cans"
        pair = _fitting(objs, cmd.refs[0].words, False, example)
        if len(pair) != 2:
            raise PromptError(
                f"\"between the {cmd.refs[0].text}\" needs exactly two objects that fit, found "
                f"{len(pair)}; name both, e.g. \"{example_between(objs) or example}\".",
                "no_match", candidates=[o.slot for o in pair])
        return kind, (pair[0].slot, pair[1].slot), ()
    slots = tuple(_resolve(objs, r, False, last, frame, example) for r in cmd.refs)
    if kind == "between":
        if slots[0] == slots[1]:
            raise PromptError(
                f"\"{cmd.refs[0].text}\" and \"{cmd.refs[1].text}\" are the same object; name "
                f'two different objects, e.g. "{example_between(objs) or example}".', "no_match",
                candidates=slots[:1])
        return kind, slots, ()
    return kind, slots[:1], dirs


def example_prompt(objs, shelf_lo=None, shelf_hi=None) -> str:
    """A prompt that works on this scene: its first describable object, in the direction with
    the most room (so the ROI is not empty); "show me the whole shelf" when none is."""
    lo = None if shelf_lo is None else np.asarray(shelf_lo, np.float64)
    hi = None if shelf_hi is None else np.asarray(shelf_hi, np.float64)
    for o in objs:
        d = _describe(objs, o.slot)
        if not d:
            continue
        direction = "behind"
        if lo is not None and o.pos is not None:
            room = {name: (hi - np.asarray(o.pos))[lx.DIRECTION_AXIS[k]]
                    if lx.DIRECTION_SIGN[k] > 0 else (np.asarray(o.pos) - lo)[lx.DIRECTION_AXIS[k]]
                    for k, name in enumerate(lx.DIRECTIONS)}
            direction = max(lx.DIRECTIONS, key=lambda n: room[n])
        return direction_frame((direction,)).format(d)
    return "show me the whole shelf"


class _Lazy:
    """Text made only when a message is written: errors are rare, prompts are many."""

    def __init__(self, fn):
        self._fn, self._text = fn, None

    def __str__(self) -> str:
        if self._text is None:
            self._text = self._fn()
        return self._text

    def __format__(self, spec) -> str:
        return format(str(self), spec)


def lazy_example(objs, shelf_lo=None, shelf_hi=None):
    """``example_prompt``, computed on first use (in an f-string of a message)."""
    return _Lazy(lambda: example_prompt(objs, shelf_lo, shelf_hi))


def example_between(objs) -> str | None:
    """A "between" prompt over two describable objects of the scene, or None."""
    named = [d for d in (_describe(objs, o.slot) for o in objs) if d]
    return f"show me between {named[0]} and {named[1]}" if len(named) >= 2 else None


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
