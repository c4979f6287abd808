"""Event file readers and writers.

:func:`open_recording` detects the format of a path and returns a
:class:`~eventvo.events.recording.Recording`; :func:`read_events` returns only its events.
Writers: :func:`write_h5` (our self-describing HDF5 sequence file), :func:`write_txt` (ECD
``events.txt``) and :func:`write_ecd` (a whole Event Camera Dataset folder).

The readers and writers are loaded on first use (PEP 562), as :func:`open_recording` loads the
reader of the detected format only: opening an HDF5 file does not compile the text parser.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ...lazy import lazy_exports
from .detect import FORMATS, detect_format, open_recording, read_events

#: Public name -> the module that defines it (relative to this package).
_LAZY = {
    "read_h5": ".hdf5",
    "write_h5": ".hdf5",
    "write_ecd": ".text",
    "write_txt": ".text",
}

__all__ = sorted(["FORMATS", "detect_format", "open_recording", "read_events", *_LAZY])

__getattr__, __dir__ = lazy_exports(__name__, _LAZY, globals())

if TYPE_CHECKING:  # for type checkers and IDEs, which do not run __getattr__
    from .hdf5 import read_h5, write_h5
    from .text import write_ecd, write_txt
