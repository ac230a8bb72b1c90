"""Synthetic prompts for data generation and evaluation (paper §III-B, §IV: a random anchor object
and a random direction from {left, right, front, behind}).

``make_prompt`` draws an anchor among the objects ``describe`` can name unambiguously, a
direction, one of ``TEMPLATES`` and one of the direction's phrasings, all from one jax key.
"""

from __future__ import annotations

import jax
import numpy as np

from lgas_jax._src.language import lexicon as lx
from lgas_jax._src.language.errors import PromptError
from lgas_jax._src.language.ground import describable_slots
from lgas_jax._src.language.roi import roi_nonempty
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
                grid: GridConfig | None = None):
    """A random prompt for ONE scene: (text, anchor slot, direction name). Same key, same output.

    Only objects with an unambiguous ``describe`` are anchors. template: force one index of
    TEMPLATES (corpus tests); slots: restrict the anchor to these slots; grid: draw only
    (anchor, direction) pairs whose ROI on this grid is not empty (data generation).
    Raises PromptError('indescribable') when no allowed object can be described.
    """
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
