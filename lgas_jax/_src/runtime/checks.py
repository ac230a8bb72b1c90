"""Validation of config fields: one message shape for every frozen config's ``__post_init__``.

Each check raises ``error`` (ValueError unless the caller names its own type) with
"Owner.field must be ..., got <value>", so that a person knows which setting to change.
"""

from __future__ import annotations

import math

import numpy as np


def is_int(v) -> bool:
    """A Python or NumPy integer, not a bool."""
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def is_number(v) -> bool:
    """A finite Python or NumPy real number, not a bool."""
    return (isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
            and math.isfinite(v))


def _interval(lo, hi, lo_open, hi_open) -> str:
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


def check_int(owner: str, name: str, v, lo: int | None = None, hi: int | None = None,
              unit: str = "", error=ValueError) -> None:
    """An integer field in [lo, hi] (either end may be None: unbounded)."""
    ok = is_int(v) and (lo is None or v >= lo) and (hi is None or v <= hi)
    if ok:
        return
    if lo is not None and hi is not None:
        what = f"an integer in [{lo}, {hi}]"
    elif lo == 1:
        what = "a positive integer"
    elif lo == 0:
        what = "a non-negative integer"
    elif lo is not None:
        what = f"an integer >= {lo}"
    else:
        what = "an integer" if hi is None else f"an integer <= {hi}"
    raise error(f"{owner}.{name} must be {what}{' ' + unit if unit else ''}, got {v!r}")


def check_number(owner: str, name: str, v, lo: float | None = None, hi: float | None = None,
                 *, lo_open: bool = False, hi_open: bool = False, unit: str = "",
                 error=ValueError) -> None:
    """A finite number in the interval (lo, hi), each end closed unless ``*_open``."""
    ok = is_number(v) and (lo is None or (v > lo if lo_open else v >= lo)) and (
        hi is None or (v < hi if hi_open else v <= hi))
    if ok:
        return
    if lo is not None and hi is not None:
        what = f"a finite number in {_interval(lo, hi, lo_open, hi_open)}"
    elif lo == 0 and lo_open:
        what = "a positive finite number"
    elif lo is not None:
        what = f"a finite number {'>' if lo_open else '>='} {lo:g}"
    elif hi is not None:
        what = f"a finite number {'<' if hi_open else '<='} {hi:g}"
    else:
        what = "a finite number"
    raise error(f"{owner}.{name} must be {what}{' ' + unit if unit else ''}, got {v!r}")


def check_ints(owner: str, name: str, v, length: int | None = None, lo: int = 1,
               error=ValueError) -> None:
    """A non-empty tuple of integers >= lo (of ``length`` items when given)."""
    if (isinstance(v, tuple) and v and (length is None or len(v) == length)
            and all(is_int(x) and x >= lo for x in v)):
        return
    size = "" if length is None else f" of length {length}"
    raise error(f"{owner}.{name} must be a tuple{size} of integers >= {lo}, got {v!r}")


def check_choice(owner: str, name: str, v, choices, error=ValueError) -> None:
    """One of ``choices``."""
    if v not in choices:
        raise error(f"{owner}.{name} must be one of {', '.join(map(repr, choices))}, got {v!r}")


def check_type(owner: str, name: str, v, typ, optional: bool = False, error=ValueError) -> None:
    """An instance of ``typ`` (or None when ``optional``)."""
    if (optional and v is None) or isinstance(v, typ):
        return
    names = typ.__name__ if isinstance(typ, type) else " or ".join(t.__name__ for t in typ)
    raise error(f"{owner}.{name} must be {'None or ' if optional else ''}a {names}, got "
                f"{type(v).__name__}")
