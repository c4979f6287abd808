"""Format detection and the single entry point :func:`open_recording`.

Detection order: a folder is a ROS2 bag (``metadata.yaml``) or an Event Camera Dataset folder
(``events.txt``); a file is recognised by its magic bytes (HDF5, ROS1 bag, AEDAT 2.0 / 3.1 / 4, NumPy, zip,
SQLite / MCAP of a ROS2 bag, Prophesee ``%`` header), else by its suffix. A file whose suffix
promises a binary format but whose signature does not match is reported as corrupt.
"""

from __future__ import annotations

import importlib
import zipfile
from pathlib import Path

from ...errors import ConfigError, InputError
from ..container import EventArray
from ..recording import Recording

#: Leading bytes of each binary format.
_MAGIC = {
    b"\x89HDF\r\n\x1a\n": "h5",
    b"#ROSBAG V2.0": "rosbag1",
    b"#!AER-DAT4.0": "aedat4",
    b"#!AER-DAT2.0": "aedat2",
    b"#!AER-DAT3.": "aedat3",
    b"\x93NUMPY": "npy",
    b"PK\x03\x04": "npz",
    b"SQLite format 3\x00": "rosbag2",
    b"\x89MCAP": "rosbag2",
}

#: Suffix → format, and what a file of that suffix must start with (None: text, no signature).
_SUFFIX = {
    ".txt": ("txt", None),
    ".csv": ("txt", None),
    ".h5": ("h5", "an HDF5 signature"),
    ".hdf5": ("h5", "an HDF5 signature"),
    ".hdf": ("h5", "an HDF5 signature"),
    ".npy": ("npy", "a NumPy .npy signature"),
    ".npz": ("npz", "a zip (.npz) signature"),
    ".bag": ("rosbag1", "#ROSBAG V2.0"),
    ".db3": ("rosbag2", "an SQLite signature"),
    ".mcap": ("rosbag2", "an MCAP signature"),
    ".aedat4": ("aedat4", "#!AER-DAT4.0"),
    ".aedat": ("aedat2", "an #!AER-DAT2.0 or #!AER-DAT3.1 header"),
    ".raw": ("raw", "a '% ' Prophesee header"),
    ".dat": ("dat", "a '% ' Prophesee header"),
}

#: Format name → (module, reader, options it takes besides ``sort`` and ``resolution``).
#: Modules are imported on first use, so that ``import eventvo`` does not load rosbags, aedat, evt3.
_READERS: dict[str, tuple[str, str, tuple[str, ...]]] = {
    "ecd": ("text", "read_ecd", ("time_unit",)),
    "txt": ("text", "read_text", ("columns", "time_unit")),
    "h5": ("hdf5", "read_h5", ("topic",)),
    "npy": ("numpy_io", "read_numpy", ("columns", "time_unit")),
    "npz": ("numpy_io", "read_numpy", ("columns", "time_unit")),
    "rosbag1": ("rosbag", "read_bag", ("topic",)),
    "rosbag2": ("rosbag", "read_bag", ("topic",)),
    "aedat4": ("aedat", "read_aedat4", ("topic",)),
    "aedat2": ("aedat_legacy", "read_aedat2", ()),
    "aedat3": ("aedat_legacy", "read_aedat3", ()),
    "raw": ("prophesee", "read_raw", ()),
    "dat": ("prophesee", "read_dat", ()),
}

FORMATS = tuple(_READERS)

#: HDF5 files may carry a user block of 512 * 2**k bytes before the signature.
_HDF5_OFFSETS = (0, 512, 1024, 2048, 4096)


def _magic(path: Path) -> str | None:
    try:
        with open(path, "rb") as f:
            head = f.read(4096 + 8)
    except OSError as exc:
        raise InputError(path, f"cannot open ({exc.strerror})") from None
    if not head:
        raise InputError(path, "is empty")
    for sig, fmt in _MAGIC.items():
        if head.startswith(sig):
            return fmt
    if any(head[o : o + 8] == b"\x89HDF\r\n\x1a\n" for o in _HDF5_OFFSETS[1:]):
        return "h5"
    if head.startswith(b"%"):
        return "prophesee"
    if head.startswith(b"#!AER-DAT"):
        version = head[9:13].decode("latin-1", "replace").strip()
        raise InputError(path, f"AEDAT {version} is not supported (AEDAT 2.0, 3.1 and 4.0 are)")
    return None


def _is_npz(path: Path) -> bool:
    """Whether a zip archive holds only ``.npy`` members (what ``numpy.savez`` writes)."""
    try:
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
    except (zipfile.BadZipFile, OSError):
        return True  # let the .npz reader report the damage
    return bool(names) and all(n.endswith(".npy") for n in names)


def detect_format(path: str | Path) -> str:
    """The format name of ``path`` (one of :data:`FORMATS`), or :class:`InputError`."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "does not exist")
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return "rosbag2"
        if (path / "events.txt").is_file():
            return "ecd"
        raise InputError(
            path, "folder is neither a ROS2 bag (metadata.yaml) nor an Event Camera Dataset folder (events.txt)"
        )
    magic = _magic(path)
    suffix = path.suffix.lower()
    by_suffix, signature = _SUFFIX.get(suffix, (None, None))
    if magic == "prophesee":
        if by_suffix in ("raw", "dat"):
            return by_suffix
        if by_suffix is None:
            return "raw"
        magic = None
    if magic == "npz" and not _is_npz(path):
        raise InputError(path, "is a zip archive, not a NumPy .npz: unpack it and pass the folder or event file")
    if magic is not None:
        return magic
    if by_suffix is None:
        known = ", ".join(sorted(_SUFFIX))
        raise InputError(path, f"unknown event file format (suffix {suffix or 'none'!r}); known suffixes: {known}")
    if signature is not None:
        raise InputError(path, f"a {suffix} file must start with {signature}: corrupt or not a {suffix} file")
    return by_suffix


def _check_resolution(resolution) -> tuple[int, int] | None:
    if resolution is None:
        return None
    try:
        w, h = (int(v) for v in resolution)
    except (TypeError, ValueError):
        raise ConfigError(f"resolution must be (width, height), got {resolution!r}") from None
    if w <= 0 or h <= 0:
        raise ConfigError(f"resolution must be positive, got {w}x{h}")
    return w, h


def open_recording(
    path: str | Path,
    *,
    sort: bool = False,
    topic: str | None = None,
    columns: str | None = None,
    time_unit: str | None = None,
    resolution: tuple[int, int] | None = None,
    format: str | None = None,
) -> Recording:
    """Open any supported event input: the format is detected from ``path`` unless ``format`` names it.

    Args:
        path: event file or folder (ECD folder, ROS2 bag folder).
        sort: sort events by time (stable) instead of rejecting timestamps that go backwards.
        topic: ROS bag topic, HDF5 group (``davis/right``) or AEDAT 4 stream id.
        columns: column order of a text or plain .npy file, e.g. ``txyp`` or ``xytp``.
        time_unit: ``s``, ``ms``, ``us`` or ``ns`` for text and NumPy files (default: detected).
        resolution: (width, height), px, overriding or supplying the sensor size.
        format: one of :data:`FORMATS` to skip detection.

    Raises:
        InputError: the path is missing, unreadable, corrupt, empty or inconsistent.
        ConfigError: an option is invalid or does not apply to the format.
    """
    path = Path(path)
    if format is None:
        fmt = detect_format(path)
    elif format in _READERS:
        if not path.exists():
            raise InputError(path, "does not exist")
        fmt = format
    else:
        raise ConfigError(f"unknown format {format!r}; use one of {', '.join(FORMATS)}")
    module, name, takes = _READERS[fmt]
    reader = getattr(importlib.import_module(f"{__package__}.{module}"), name)
    given = {"topic": topic, "columns": columns, "time_unit": time_unit}
    wrong = [k for k, v in given.items() if v is not None and k not in takes]
    if wrong:
        raise ConfigError(f"option {', '.join(wrong)} does not apply to {fmt} input {path}")
    opts = {k: v for k, v in given.items() if k in takes}
    return reader(path, sort=sort, resolution=_check_resolution(resolution), **opts)


def read_events(path: str | Path, **opts) -> EventArray:
    """The events of :func:`open_recording` ``(path, **opts)``."""
    return open_recording(path, **opts).events
