"""How numbers read in the commands' output: rounded, in the units a person checks."""

from __future__ import annotations

import numpy as np


def vec_text(v, digits: int = 2) -> str:
    """(0.15, -0.57, 0.83): a point or direction, rounded (float32 noise never shows)."""
    return "(" + ", ".join(f"{x:.{digits}f}" for x in np.asarray(v, np.float64)) + ")"


def view_text(view) -> str:
    """A viewpoint (6,) = camera position, look-at point, as a sentence part (metres)."""
    view = np.asarray(view, np.float64)
    return f"camera {vec_text(view[:3])} m looking at {vec_text(view[3:])} m"


def json_floats(v, digits: int = 4) -> list:
    """A float array as a JSON list of Python floats rounded to ``digits`` (0.15, not
    0.15000000596046448 from a float32)."""
    return np.round(np.asarray(v, np.float64), digits).tolist()
