"""Figures and images (matplotlib, Agg backend: works without a display)."""

from __future__ import annotations

import os
import tempfile

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _atomic_target(path: str):
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=d, suffix=os.path.splitext(path)[1])
    os.close(fd)
    return tmp


def save_image(path: str, rgb) -> str:
    """Write an (H, W, 3) uint8 image as PNG, atomically."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[-1] != 3:
        raise ValueError(f"expected an (H, W, 3) image, got shape {rgb.shape}")
    tmp = _atomic_target(path)
    _plt().imsave(tmp, rgb, format="png")
    os.replace(tmp, path)
    return path
