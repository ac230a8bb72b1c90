"""Language-guided ROI generation (paper §III-B): prompt -> anchor object + direction -> ROI.

``parse_prompt`` (spaCy's trained English pipeline, or a rule-based fallback), ``ground`` (anchor
phrase -> object slot), ``roi_from_prompt`` (-> ``Roi``: box and voxel mask), ``describe`` and
``make_prompt`` (synthetic prompts for data generation). ``roi_box``/``roi_mask`` are the pure-JAX
core for batched data generation. spaCy is imported only when a prompt is parsed.
"""

from lgas_jax._src.language.errors import PromptError
from lgas_jax._src.language.ground import describable_slots, describe, ground, scene_vocabulary
from lgas_jax._src.language.lexicon import DIRECTION_AXIS, DIRECTION_SIGN, DIRECTIONS
from lgas_jax._src.language.parse import MAX_PROMPT_CHARS, Command, parse_prompt, parse_prompts
from lgas_jax._src.language.prompts import DIRECTION_FORMS, TEMPLATES, make_prompt
from lgas_jax._src.language.roi import (
    Roi, roi_box, roi_for, roi_from_prompt, roi_mask, roi_nonempty)

__all__ = [
    "Command", "DIRECTIONS", "DIRECTION_AXIS", "DIRECTION_FORMS", "DIRECTION_SIGN",
    "MAX_PROMPT_CHARS", "PromptError", "Roi", "TEMPLATES", "describable_slots", "describe",
    "ground", "make_prompt", "parse_prompt", "parse_prompts", "roi_box", "roi_for",
    "roi_from_prompt", "roi_mask", "roi_nonempty", "scene_vocabulary",
]
