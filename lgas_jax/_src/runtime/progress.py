"""Progress bars (tqdm, on stderr) whose elapsed time keeps moving while one long call blocks.

tqdm redraws only when something counts up; a compile or a jitted episode counts nothing for a
minute, so ``ticking`` redraws the bar from a thread meanwhile (on a terminal only: in a log
file every redraw would be one more line).
"""

from __future__ import annotations

import contextlib
import sys
import threading


def progress_bar(total=None, desc: str = "", unit: str = "it", enabled: bool = True, **kw):
    """A tqdm bar on stderr (a disabled one draws nothing). total None: no count, elapsed time
    and the postfix only."""
    from tqdm.auto import tqdm

    if total is None:
        kw.setdefault("bar_format", "{desc}: {elapsed}{postfix}")
    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled, file=sys.stderr, **kw)


def on_terminal(bar) -> bool:
    """Whether ``bar`` draws on a terminal (redrawing it there replaces the line)."""
    fp = getattr(bar, "fp", None)
    if getattr(bar, "disable", True) or fp is None:
        return False
    try:
        return bool(fp.isatty())
    except (AttributeError, ValueError):  # a wrapped or closed stream
        return False


@contextlib.contextmanager
def ticking(bar, interval: float = 0.5):
    """Redraw ``bar`` every ``interval`` s while the block runs, when it draws on a terminal."""
    if not on_terminal(bar):
        yield bar
        return
    stop = threading.Event()

    def tick():
        while not stop.wait(interval):
            bar.refresh()

    t = threading.Thread(target=tick, name="lgas-progress", daemon=True)
    t.start()
    try:
        yield bar
    finally:
        stop.set()
        t.join()
