"""bench/compare_episodes.py: wall times ignored, every outcome column compared."""

import csv
import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "bench"))
from compare_episodes import compare  # noqa: E402

COLS = ["method", "scene", "final_coverage", "robot_s", "planning_s", "total_s"]


def _write(path, rows):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, COLS)
        w.writeheader()
        w.writerows(dict(zip(COLS, r)) for r in rows)
    return str(path)


def test_wall_times_ignored_outcomes_compared(tmp_path):
    a0, a1 = ("ours", 0, 0.5, 3.0, 0.1, 3.1), ("ours", 1, 0.7, 2.0, 0.2, 2.2)
    ref = _write(tmp_path / "a.csv", [a0, a1])
    # same outcomes, other wall times, other row order
    same = _write(tmp_path / "b.csv", [("ours", 1, 0.7, 2.0, 9.0, 11.0), a0[:4] + (5.0, 8.0)])
    moved = _write(tmp_path / "c.csv", [a0, ("ours", 1, 0.71, 2.5, 0.2, 2.7)])
    assert compare(ref, same)["differing_episodes"] == 0
    res = compare(ref, moved)
    assert res["differing_episodes"] == 1
    assert res["differing_by_column"] == {"final_coverage": 1, "robot_s": 1}
    other = _write(tmp_path / "d.csv", [a0, ("ours", 2) + a1[2:]])
    with pytest.raises(SystemExit, match="different episodes"):
        compare(ref, other)
