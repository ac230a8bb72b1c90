"""What every figure shares: colours, box edges, the lazy pyplot import and atomic PNG writes."""

from __future__ import annotations

import os

import numpy as np

from lgas_jax._src.runtime import fileio

ROI_COLOR = "#d62728"
VIEW_COLOR = "#1f77b4"


def pyplot():
    """matplotlib.pyplot, imported on first use (Agg unless a backend was chosen)."""
    import sys

    import matplotlib

    # Agg unless someone chose already: a notebook's inline backend (MPLBACKEND) or a user's
    # pyplot session must keep theirs, a headless CLI run must not look for a display
    if "matplotlib.pyplot" not in sys.modules and not os.environ.get("MPLBACKEND"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _atomic_target(path: str):
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = fileio.public_tempfile(d, suffix=os.path.splitext(path)[1])
    os.close(fd)
    return tmp


def save_image(path: str, rgb) -> str:
    """Write an (H, W, 3) uint8 image as PNG, atomically."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[-1] != 3:
        raise ValueError(f"expected an (H, W, 3) image, got shape {rgb.shape}")
    tmp = _atomic_target(path)
    pyplot().imsave(tmp, rgb, format="png")
    os.replace(tmp, path)
    return path


def save_figure(fig, path: str, dpi: int = 110) -> str:
    """Write a matplotlib figure as PNG, atomically, and close it (no figure leaks in loops)."""
    tmp = _atomic_target(path)
    try:
        fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight")
    finally:
        pyplot().close(fig)
    os.replace(tmp, path)
    return path


def box_edges(box) -> np.ndarray:
    """The 12 edges (12, 2, 3) of an axis-aligned box (2, 3) = [lo; hi]."""
    lo, hi = np.asarray(box, np.float64)
    corners = np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]]
                        for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    pairs = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    return np.stack([corners[[a, b]] for a, b in pairs])
