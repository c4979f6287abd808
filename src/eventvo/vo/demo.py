"""The built-in demo sequence: simulated once, then cached.

The cache is ``$EVENTVO_CACHE`` or ``~/.cache/eventvo``; the file name carries every setting of
the sequence and the eventvo version, so a change of either makes a new file instead of reusing a
stale one.
"""

from __future__ import annotations

import os
import zlib
from collections.abc import Callable
from pathlib import Path

from ..config import to_dict
from ..errors import InputError
from ..sim.sequence import SimConfig, simulate, write_sequence

#: The demo: 6 s of slow hand-held motion (0.77 m of path) in a simulated scene at the DAVIS240's
#: resolution; it simulates in ~10 s on one core. Its seed is held out from training (seeds 0-7)
#: and validation (1000-1001); of seeds 2000-2003 it is the one whose camera starts moving soonest
#: (23 of 120 grids wait for the motion probe, against 44-84 for the others).
DEMO_SEQUENCE = SimConfig(preset="slow_handheld", duration_s=6.0, resolution=(240, 180), seed=2002)


def cache_dir() -> Path:
    """``$EVENTVO_CACHE``, else ``~/.cache/eventvo``."""
    return Path(os.environ.get("EVENTVO_CACHE") or Path.home() / ".cache" / "eventvo")


def demo_path(config: SimConfig = DEMO_SEQUENCE) -> Path:
    """Where the demo sequence of ``config`` is cached."""
    from .. import __version__

    key = zlib.crc32(repr((to_dict(config), __version__)).encode()) & 0xFFFFFFFF
    return cache_dir() / f"demo-{config.name}-{key:08x}.h5"


def demo_sequence(config: SimConfig = DEMO_SEQUENCE, refresh: bool = False,
                  progress: Callable[[int], None] | None = None) -> tuple[Path, bool]:
    """The cached demo sequence file, simulated first if absent (or if ``refresh``).

    Args:
        progress: called with the simulated time reached, µs, while simulating.

    Returns:
        ``(path, simulated)``: the file and whether it was simulated now.
    """
    path = demo_path(config)
    if path.is_file() and not refresh:
        return path, False
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(path.parent, f"cannot create the cache folder ({exc.strerror}); set EVENTVO_CACHE") from None
    write_sequence(simulate(config, progress), path)
    return path, True


__all__ = ["DEMO_SEQUENCE", "cache_dir", "demo_path", "demo_sequence"]
