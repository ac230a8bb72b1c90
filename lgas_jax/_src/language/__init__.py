"""Language-guided ROI generation (paper §III-B): prompt -> anchor object + direction -> ROI.

``parse_prompt`` (spaCy's trained English pipeline, or a rule-based fallback), ``ground`` (anchor
phrase -> object slot), ``roi_from_prompt`` (-> ``Roi``: box and voxel mask), ``describe`` and
``make_prompt`` (synthetic prompts for data generation). ``roi_box``/``roi_mask`` are the pure-JAX
core for batched data generation. spaCy is imported only when a prompt is parsed.

Beyond the paper's "<direction> the <object>": referring expressions that single out
look-alikes ("the left blue bottle", "the blue bottle next to the mug"), compound directions
("behind and to the left of"), "between A and B", parts of the shelf ("the back left corner of
the shelf") and follow-ups ("now to its left", ``roi_from_prompt(..., after=roi)``), all read
by ``structure.Grammar`` and grounded by ``ground_request``; ``make_request`` generates them.
"""

from lgas_jax._src.language.errors import PromptError
from lgas_jax._src.language.ground import (
    describable_slots, describe, example_prompt, ground, ground_request, scene_vocabulary)
from lgas_jax._src.language.lexicon import DIRECTION_AXIS, DIRECTION_SIGN, DIRECTIONS
from lgas_jax._src.language.parse import MAX_PROMPT_CHARS, Command, parse_prompt, parse_prompts
from lgas_jax._src.language.prompts import (
    DIRECTION_FORMS, FORMS, TEMPLATES, Request, make_prompt, make_request)
from lgas_jax._src.language.roi import (
    Roi, combine, region_box, roi_box, roi_for, roi_from_prompt, roi_mask, roi_nonempty,
    roi_region)
from lgas_jax._src.language.structure import Ref

__all__ = [
    "Command", "DIRECTIONS", "DIRECTION_AXIS", "DIRECTION_FORMS", "DIRECTION_SIGN", "FORMS",
    "MAX_PROMPT_CHARS", "PromptError", "Ref", "Request", "Roi", "TEMPLATES", "combine",
    "describable_slots", "describe", "example_prompt", "ground", "ground_request",
    "make_prompt", "make_request", "parse_prompt", "parse_prompts", "region_box", "roi_box",
    "roi_for", "roi_from_prompt", "roi_mask", "roi_nonempty", "roi_region", "scene_vocabulary",
]
