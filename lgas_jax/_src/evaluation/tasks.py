"""The prompt and ROI of each evaluation scene: a generated prompt, parsed and grounded as a
user's would be (``Task``), and the region density of paper Fig. 5. Below ``scene_set`` (which
asks for a scene's prompt before it tests the scene) and ``evaluate``."""

from __future__ import annotations

import time
from dataclasses import dataclass

import jax
import numpy as np

from lgas_jax._src.language import PromptError, make_prompt, roi_for
from lgas_jax._src.language.prompts import MIN_ROI_EXTENT
from lgas_jax._src.language.roi import ground_prompt


@dataclass
class Task:
    """One scene's prompt and ROI. density: objects in the ROI / ROI volume (objects per m^3;
    objects = active slots other than the anchor whose centre lies in the ROI box)."""

    index: int
    prompt: str
    anchor: int
    direction: str
    roi: object
    density: float
    prompt_ok: bool
    parse_seconds: float


def region_density(scene, roi) -> float:
    """Objects in the ROI per m^3 of ROI box (paper Fig. 5's x axis), anchor excluded."""
    lo, hi = np.asarray(roi.box[0], np.float64), np.asarray(roi.box[1], np.float64)
    pos = np.asarray(scene.obj_pos, np.float64)
    inside = np.all((pos >= lo) & (pos <= hi), -1) & np.asarray(scene.active, bool)
    inside[roi.anchor] = False
    vol = float(np.prod(np.maximum(hi - lo, 0.0)))
    return float(inside.sum() / vol) if vol > 0 else 0.0


def load_parser(backend: str = "auto") -> None:
    """Load the prompt parser once, so that no task's parse time includes loading it."""
    from lgas_jax._src.language import parse_prompt

    parse_prompt("show me behind the box", backend=backend)


def make_tasks(key, scenes, n: int, grid, backend: str = "auto") -> list:
    """A prompt per scene, parsed and grounded like a user's (evaluate's module doc)."""
    load_parser(backend)
    return [make_task(jax.random.fold_in(key, i), scenes[i], grid, backend, i)
            for i in range(n)]


def make_task(key, scene, grid, backend: str = "auto", index: int = 0) -> Task:
    """ONE scene's prompt (``make_prompt`` with ``MIN_ROI_EXTENT``), parsed and grounded like
    a user's; PromptError when the scene has no object to ask about."""
    text, slot, direction = make_prompt(key, scene, grid=grid, min_extent=MIN_ROI_EXTENT)
    t0 = time.perf_counter()
    try:
        roi, cmd = ground_prompt(text, scene, grid, backend)
        ok = roi.anchor == slot and cmd.direction == direction
    except PromptError:
        ok = False
    dt = time.perf_counter() - t0
    if not ok:
        roi = roi_for(scene, slot, direction, grid)
    return Task(index, text, slot, direction, roi, region_density(scene, roi), ok, dt)
