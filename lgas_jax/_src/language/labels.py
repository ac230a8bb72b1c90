"""Grounding against a robot's detections instead of a simulated scene (paper §V-B).

On a real robot the objects are what an open-vocabulary segmenter reported: an id and a label
text ("pink cylinder", "purple pringles can", "silver toaster"), maybe a colour and a size
estimate. ``label_object`` reads a label with the same lexicon as the prompts (colour words and
their synonyms, shape words, the catalog's item names), so that ``ground_labels`` can run the
very same grounding rules (``ground.ground_objects``) over the detections:

* colour: the ``color`` given, else the first colour word of the label (else none);
* item: the catalog item whose full name the label contains (longest name first: "tennis
  ball" before "ball"; "can" alone names no item, it is a cylinder shape word). Its large/small class then
  serves the size words. Otherwise an ad-hoc item whose name is the label's other words, with
  the shape of its shape word if any ("pink cylinder": a cylinder; "silver toaster": a
  "toaster", which a prompt can name) and the size class of a plain size word in the label
  ("small cylinder"), else none (size words then compare the estimated volume / height,
  when given).
"""

from __future__ import annotations

import math

import numpy as np

from lgas_jax._src.scene import catalog
from lgas_jax._src.language import lexicon as lx
from lgas_jax._src.language.errors import PromptError
from lgas_jax._src.language.ground import Obj, ground_objects

_GEOM_OF_SHAPE = {"box": catalog.BOX, "cylinder": catalog.CYLINDER, "ball": catalog.SPHERE,
                  "capsule": catalog.CAPSULE}
# catalog items by name length, longest first ("tennis ball" must win over "ball")
_ITEMS = sorted(catalog.CATALOG, key=lambda it: -len(it.name.split()))


def label_words(label: str) -> tuple[str, ...]:
    """Lower-case singular words of a label, determiners and punctuation dropped."""
    if not isinstance(label, str):
        raise ValueError(f"a detection label must be text (str), got {type(label).__name__}")
    text = "".join(ch if ch.isalnum() or ch in "'-" else " " for ch in label.lower())
    words = [lx.singular(w, lx.OBJECT_VOCABULARY) for w in text.replace("-", " ").split()]
    return tuple(w for w in words if w not in lx.DETERMINERS)


def label_object(obj_id: int, label: str, color: str | None = None,
                 volume: float = math.nan, height: float = math.nan, pos=None) -> Obj:
    """An ``Obj`` (ground.py) for one detection: id, label text, optional colour word,
    optional size measures (m^3, m; NaN = unknown) and optional centre (3,) in metres (for
    "the left one", "the can next to the mug"). Raises ValueError for a label without a
    word or an unknown colour."""
    words = label_words(label)
    if not words:
        raise ValueError(f"detection {obj_id}: the label {label!r} has no word")
    if color is not None:
        if not isinstance(color, str) or color.lower() not in lx.COLORS:
            raise ValueError(f"detection {obj_id}: colour {color!r} is not a colour word; use "
                             f"one of {', '.join(catalog.COLOR_NAMES)}")
        color = lx.COLORS[color.lower()]
    else:
        color = next((lx.COLORS[w] for w in words if w in lx.COLORS), "")
    canon = [lx.NAME_SYNONYMS.get(w, w) for w in words]
    item = next((it for it in _ITEMS if set(it.name.split()) <= set(canon)), None)
    if item is None:
        rest = [w for w in words if w not in lx.COLORS and w not in lx.SIZE_WORDS
                and w not in lx.MODIFIERS]
        shape = next((lx.SHAPES[w] for w in rest if w in lx.SHAPES), "")
        # shape words name the shape, not the item: "pink cylinder" is an item of no name
        name = " ".join(w for w in rest if w not in lx.SHAPES) or shape or " ".join(words)
        # a plain size word in the label ("small cylinder") gives the size class
        sizes = [lx.SIZE_WORDS[w][0] > 0 for w in words if w in lx.SIZE_WORDS
                 and lx.SIZE_WORDS[w][1:] == ("volume", False)]
        item = catalog.Item(name=name, shape=shape, geom=_GEOM_OF_SHAPE.get(shape, -1),
                            size_lo=(0.0, 0.0, 0.0), size_hi=(0.0, 0.0, 0.0),
                            large=sizes[0] if sizes else None,
                            colors=(color,) if color else ())
    if pos is not None:
        pos = tuple(float(v) for v in np.asarray(pos, np.float64).reshape(3))
    return Obj(int(obj_id), color, item, float(volume), float(height), pos)


def labels_vocabulary(objs) -> tuple[str, ...]:
    """Words that name the detections (for ``parse_prompt(vocabulary=...)``)."""
    words = set()
    for o in objs:
        words |= {w for w in (o.color, o.item.shape) if w} | o.name_words
    return tuple(sorted(words))


def ground_labels(anchor, objs, *, last: int | None = None) -> int:
    """Id of the detection an anchor (a Command, a phrase or its words) names, by the rules of
    ``ground`` over ``objs`` (a list of ``label_object`` results); last: the previous anchor's
    id ("it", "the other one"). Raises PromptError."""
    if not objs:
        raise PromptError("No objects were detected to look from.", "empty_scene")
    return ground_objects(list(objs), anchor, last=last)
