"""TUM-VIE (Prophesee Gen4, 1280 x 720), as downloaded.

Layout under ``root``::

    mocap-desk-events_left.h5                 events/{x,y,t,p} [µs], ms_to_idx
    mocap-desk-vi_gt_data/                    extracted; or the .tar.gz itself (read in place)
        mocap_data.txt                        header, t[µs] px py pz qx qy qz qw (T_world_marker)
        left_images/image_timestamps_left.txt header, µs
    camera-calibrationA.json, mocap-imu-calibrationA.json   (Basalt; B likewise)

The folder of a sequence may also hold everything extracted side by side (the paper's layout).
Cameras 0/1 of the Basalt file are the frame cameras, 2/3 the left/right event cameras.
Calibration A belongs to loop-floor*, mocap-desk, mocap-desk2 and skate-easy, B to the others.
The event camera's pose is ``T_world_marker · inv(T_imu_marker) · T_imu_cam2``; the mocap file's
key for T_imu_marker is UNCONFIRMED (``T_imu_marker`` and ``T_i_mark`` are tried) and its time
offsets are recorded in the metadata but not applied. Windows: [t_img, t_img + 25 ms) at every
image (20 Hz, so every 50 ms); hot-pixel filter at 6 sigma.
"""

from __future__ import annotations

import json
import tarfile
import tempfile
from pathlib import Path

import numpy as np

from ...errors import InputError
from ...events.calibration import read_basalt, read_basalt_extrinsics
from ...trajectory import read_tum
from ...rigid import invert_matrix
from .. import paper_results
from ._base import (
    SequenceSpec,
    TrackerSettings,
    after_rule,
    check_root,
    find_optional,
    pose7_transform,
    read_stamps,
    scan,
    transform_trajectory,
    lookup,
)

NAME = "tum_vie"
TITLE = "TUM-VIE"
SETTINGS = TrackerSettings(keyframe_threshold=15.0, hot_pixel_sigma=6.0)
PAPER_SEQUENCES = paper_results.sequences(NAME)

WINDOW_US = 25_000
_EVENT_CAM = 2
_SUFFIX = "-events_left.h5"
_CALIB_A = ("loop-floor", "mocap-desk", "mocap-desk2", "skate-easy")
_MARKER_KEYS = ("T_imu_marker", "T_i_mark")


def calibration_set(sequence: str) -> str:
    """``A`` or ``B``: which calibration of the dataset belongs to ``sequence``."""
    return "A" if sequence in _CALIB_A or sequence.startswith("loop-floor") else "B"


def _entries(root: Path) -> dict[str, Path]:
    return dict(sorted((p.name[: -len(_SUFFIX)], p) for p in scan(root) if p.name.endswith(_SUFFIX) and p.is_file()))


def find(root: str | Path) -> list[str]:
    """Sequences (left event files) present under ``root``."""
    return list(_entries(check_root(root)))


def _gt_files(ev_file: Path, sequence: str, scratch: Path) -> tuple[Path, Path, str]:
    """mocap_data.txt and image_timestamps_left.txt of a sequence, and where they were found.

    From an extracted folder they are used in place; from the ``.tar.gz`` the two files are
    extracted into ``scratch``.
    """
    base = ev_file.parent
    for folder in (base / f"{sequence}-vi_gt_data", base / sequence, base):
        mocap = folder / "mocap_data.txt"
        stamps = folder / "left_images" / "image_timestamps_left.txt"
        if mocap.is_file() and stamps.is_file():
            return mocap, stamps, str(folder)
    archive = base / f"{sequence}-vi_gt_data.tar.gz"
    if archive.is_file():
        mocap, stamps = _from_archive(archive, scratch)
        return mocap, stamps, str(archive)
    raise InputError(
        base, f"no ground truth for {sequence}: expected {sequence}-vi_gt_data/ (mocap_data.txt, "
        f"left_images/image_timestamps_left.txt) or {archive.name} next to {ev_file.name}"
    )


def _from_archive(archive: Path, scratch: Path) -> tuple[Path, Path]:
    """Extract mocap_data.txt and image_timestamps_left.txt from the archive into ``scratch``."""
    wanted: dict[str, Path | None] = {"mocap_data.txt": None, "image_timestamps_left.txt": None}
    try:
        with tarfile.open(archive, "r:gz") as tar:
            for member in tar:
                name = member.name.rsplit("/", 1)[-1]
                if name in wanted and wanted[name] is None and member.isfile():
                    out = scratch / name
                    out.write_bytes(tar.extractfile(member).read())
                    wanted[name] = out
                    if all(v is not None for v in wanted.values()):
                        break
    except (tarfile.TarError, OSError, EOFError) as exc:
        raise InputError(archive, f"cannot read archive ({exc})") from None
    missing = [k for k, v in wanted.items() if v is None]
    if missing:
        raise InputError(archive, f"archive lacks {', '.join(missing)}")
    return wanted["mocap_data.txt"], wanted["image_timestamps_left.txt"]


def _marker(path: Path) -> tuple[np.ndarray, dict]:
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise InputError(path, f"invalid JSON ({exc.msg}, line {exc.lineno})") from None
    root = data.get("value0", data) if isinstance(data, dict) else None
    if not isinstance(root, dict):
        raise InputError(path, "expected a JSON object")
    key = next((k for k in _MARKER_KEYS if k in root), None)
    if key is None:
        raise InputError(path, f"no {' or '.join(_MARKER_KEYS)} in the mocap-IMU calibration")
    offsets = {k: v for k, v in root.items() if "offset" in k}
    return pose7_transform(root[key], path, key), offsets


def load(root: str | Path, sequence: str) -> SequenceSpec:
    """The spec of one sequence (canonical name, e.g. ``mocap-desk``)."""
    root, ev_file = lookup(root, NAME, sequence, _entries)
    which = calibration_set(sequence)
    cam_file = find_optional(root, [f"camera-calibration{which}.json"])
    mocap_file = find_optional(root, [f"mocap-imu-calibration{which}.json"])
    if cam_file is None or mocap_file is None:
        raise InputError(
            root, f"{sequence} needs calibration {which}: camera-calibration{which}.json and "
            f"mocap-imu-calibration{which}.json (not found under the root)"
        )
    calib = read_basalt(cam_file, _EVENT_CAM)
    t_imu_cam = read_basalt_extrinsics(cam_file, _EVENT_CAM)
    t_imu_marker, offsets = _marker(mocap_file)
    with tempfile.TemporaryDirectory() as scratch:
        mocap_path, stamps_path, gt_src = _gt_files(ev_file, sequence, Path(scratch))
        try:
            gt_marker = read_tum(mocap_path, time_unit="us")
            stamps = read_stamps(stamps_path, 1.0)
        except InputError as exc:
            if gt_src.endswith(".tar.gz"):
                raise InputError(f"{gt_src}: {Path(exc.path).name}", exc.problem) from None
            raise
    gt = transform_trajectory(gt_marker, right=invert_matrix(t_imu_marker) @ t_imu_cam)
    meta = {
        "source": str(ev_file),
        "groundtruth_source": gt_src,
        "calibration_files": [str(cam_file), str(mocap_file)],
        "calibration_set": which,
        "mocap_time_offsets_not_applied": offsets,
        "groundtruth_frame": "left event camera (T_world_marker @ inv(T_imu_marker) @ T_imu_cam2)",
    }
    rule = after_rule(stamps, WINDOW_US, gt, "[t_img, t_img + 25 ms) at every image (20 Hz)")
    return SequenceSpec(NAME, sequence, ev_file, None, calib, gt, stamps, rule, SETTINGS, meta)

