"""Hold two evaluations' episodes.csv against each other in every column that is not a wall time
(planning_s and total_s measure this machine; everything else, the simulated robot's seconds
included, is the episode's outcome): how many episodes differ, and in which columns. A change
that must not move plans (a faster kernel with the same labels) shows 0 differing episodes.
Run: python bench/compare_episodes.py REFERENCE.csv NEW.csv [--out FILE.json]
"""

from __future__ import annotations

import argparse
import csv
import json
import sys

WALL_TIME = {"planning_s", "total_s"}


def compare(ref_path: str, new_path: str) -> dict:
    """{episodes, differing_episodes, differing_by_column, first_differences}."""
    with open(ref_path, newline="") as f:
        ref = list(csv.DictReader(f))
    with open(new_path, newline="") as f:
        new = list(csv.DictReader(f))
    key = lambda r: (r["method"], r["scene"])  # noqa: E731
    ref_by, new_by = {key(r): r for r in ref}, {key(r): r for r in new}
    if set(ref_by) != set(new_by):
        raise SystemExit(f"the files hold different episodes: {len(set(ref_by) ^ set(new_by))} "
                         f"(method, scene) pairs in one only")
    cols = [c for c in ref[0] if c not in WALL_TIME]
    by_col, differing, first = {}, 0, []
    for k in sorted(ref_by):
        diff = [c for c in cols if ref_by[k][c] != new_by[k].get(c)]
        differing += bool(diff)
        for c in diff:
            by_col[c] = by_col.get(c, 0) + 1
        if diff and len(first) < 5:
            first.append(dict(method=k[0], scene=k[1],
                              columns={c: [ref_by[k][c], new_by[k].get(c)] for c in diff}))
    return dict(reference=ref_path, new=new_path, episodes=len(ref), compared_columns=cols,
                differing_episodes=differing, differing_by_column=by_col,
                first_differences=first)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("reference")
    p.add_argument("new")
    p.add_argument("--out", default=None, help="also write the result as JSON here")
    args = p.parse_args(argv)
    res = compare(args.reference, args.new)
    text = json.dumps(res, indent=1)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
