"""The episode journal of ``lgas evaluate``: every finished chunk of episodes appended durably
to ``episodes.partial.jsonl`` in the output folder, so that a killed run, rerun with the same
arguments, keeps what it had and continues (evaluate.py). Its first line names the run
(arguments, weights' fingerprints); a journal of another run is refused."""

from __future__ import annotations

import json

import jax

from lgas_jax._src.runtime import fileio

JOURNAL = "episodes.partial.jsonl"
FORMAT = "lgas-episodes"


def fingerprint(variables) -> str | None:
    """sha256 of a scorer's variables (None: no net): which weights a journal was made with."""
    if not variables:
        return None
    from flax import serialization

    return fileio.sha256_bytes(serialization.to_bytes(jax.device_get(variables)))


def open_journal(path, run: dict, log) -> dict:
    """{(method, chunk start): rows} that the journal ``path`` holds for the run ``run``; a new
    journal starts with ``run`` as its header. A journal of another run raises ValueError."""
    lines = fileio.read_journal(path)
    if not lines:
        fileio.append_durable(path, (json.dumps({"format": FORMAT, "run": run},
                                                sort_keys=True) + "\n").encode())
        return {}
    head = lines[0]
    if not isinstance(head, dict) or head.get("format") != FORMAT:
        raise ValueError(f"{path} is not an episode journal of lgas evaluate; move it away")
    old = head.get("run", {})
    diff = sorted(k for k in set(old) | set(run) if old.get(k) != run.get(k))
    if diff:
        raise ValueError(f"{path} holds the episodes of an unfinished evaluation with other "
                         f"{', '.join(diff)}; rerun with its arguments to finish it, or delete "
                         f"it and start over (lgas evaluate --restart), or use another --out")
    done = {(r["method"], r["start"]): r["rows"] for r in lines[1:]}
    if done:
        log(f"resuming from {path}: {sum(len(v) for v in done.values())} episodes already run "
            f"are kept")
    return done


def append_chunk(path, method: str, start: int, rows: list) -> None:
    """Append one finished chunk (the episodes of ``method`` from scene ``start``) durably."""
    fileio.append_durable(path, (json.dumps({"method": method, "start": start, "rows": rows})
                                 + "\n").encode())
