"""Progress bars of long work (simulation, tracking, training), adapted to where they are shown.

On a terminal a bar redraws in place; written to a log file every redraw is a new line, so there
it redraws at most every :data:`LOG_INTERVAL_S` seconds (and once at the end).
"""

from __future__ import annotations

import sys
from typing import Any

from tqdm import tqdm

#: Seconds between redraws when stderr is not a terminal.
LOG_INTERVAL_S = 30.0


def progress_bar(total: float | None = None, *, desc: str, unit: str, disable: bool = False, **options: Any) -> tqdm:
    """A tqdm bar on stderr; ``options`` go to tqdm unchanged."""
    tty = sys.stderr.isatty()
    options.setdefault("mininterval", 0.1 if tty else LOG_INTERVAL_S)
    return tqdm(total=total, desc=desc, unit=unit, disable=disable, dynamic_ncols=tty, **options)


__all__ = ["LOG_INTERVAL_S", "progress_bar"]
