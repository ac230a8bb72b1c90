"""The command line: real output files; bad input exits 2 with one line."""

import json
import os
import subprocess
import sys

import numpy as np


def _lgas(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "lgas_jax._src.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


def test_render_writes_the_overview(tmp_path):
    out = tmp_path / "r"
    p = _lgas("render", "--out", str(out))
    assert p.returncode == 0, p.stderr
    import matplotlib.image as mpimg

    img = mpimg.imread(out / "overview.png")
    assert img.shape[:2] == (180, 320)
    info = json.loads((out / "overview.json").read_text())
    assert "purple pringles can" in p.stdout
    assert len(info["visible"]) >= 5
    assert img.std() > 0.05  # not a blank image


def test_bad_arguments_exit_2_with_one_line(tmp_path):
    for args in (["render", "--width", "-3"], ["render", "--width", "abc"], ["nonsense"]):
        p = _lgas(*args)
        assert p.returncode == 2, (args, p.stderr)
        lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
