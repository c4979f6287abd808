"""VECtor (Prophesee Gen3, 640 x 480), as downloaded.

Layout under ``root``::

    corner_slow/corner_slow1.synced.left_event.hdf5   events/{x,y,t,p}, ms_to_idx, t_offset (zstd)
    corner_slow/corner_slow1.synced.left_camera/timestamp.txt   (2 header lines, t_start t_end [s])
                                                      (or the same inside ...left_camera.zip)
    corner_slow/corner_slow1.synced.gt.txt            (2 header lines, t[s] px py pz qx qy qz qw = T_world_body)
    0_calib/left_event_camera_intrinsic_results.yaml  (OpenCV / ROS, plumb_bob)
    0_calib/camera_mocap_extrinsic_results1.yaml      (cam0.T_cam_body)
    0_calib/small_scale_joint_camera_extrinsic_results.yaml   (cam2.T_cam0_cam2; left events = cam2)

The event camera's ground truth is ``T_world_body · inv(T_cam0_body) · T_cam0_cam2``; the paper used
the small-scale joint extrinsics for every sequence, and so does this loader (the large-scale file
is the fallback when the small-scale one is missing, noted in the metadata). Image times are the
exposure midpoints. Windows: [t_img, t_img + 2 dT) at every image (dT the mean image interval,
~66.7 ms, overlapping), [t_img, t_img + dT / 2) for the ``*_fast`` sequences (~16.7 ms).
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np

from ...errors import InputError
from ...events.calibration import read_opencv_yaml
from ...trajectory import read_tum
from ...rigid import invert_matrix
from .. import paper_results
from ._base import (
    SequenceSpec,
    TrackerSettings,
    after_rule,
    check_root,
    find_optional,
    mean_interval_us,
    scan,
    transform_trajectory,
    lookup,
    yaml_transform,
)

NAME = "vector"
TITLE = "VECtor"
SETTINGS = TrackerSettings(keyframe_threshold=15.0)
PAPER_SEQUENCES = paper_results.sequences(NAME)

_SUFFIX = ".synced.left_event.hdf5"
#: Joint extrinsics files, preferred first.
_JOINT = ("small_scale_joint_camera_extrinsic_results.yaml", "large_scale_joint_camera_extrinsic_results.yaml")


def _prefix(event_file: Path) -> str:
    """``corner_slow1`` of ``corner_slow1.synced.left_event.hdf5``."""
    return event_file.name[: -len(_SUFFIX)]


def _entries(root: Path) -> dict[str, Path]:
    """Canonical name (``corner_slow``) -> left event file."""
    out = {}
    for p in scan(root):
        if p.name.endswith(_SUFFIX) and p.is_file():
            prefix = _prefix(p)
            out.setdefault(prefix[:-1] if prefix[-1:].isdigit() else prefix, p)
    return dict(sorted(out.items()))


def find(root: str | Path) -> list[str]:
    """Sequences present under ``root``."""
    return list(_entries(check_root(root)))


def _parse_camera_stamps(text: str, source: Path) -> np.ndarray:
    rows = []
    for n, line in enumerate(text.splitlines(), 1):
        words = line.replace(",", " ").split()
        if not words or not _is_number(words[0]):
            continue
        try:
            rows.append([float(w) for w in words[:2]])
        except ValueError:
            raise InputError(source, f"line {n}: expected 't_start t_end' seconds, got {line[:60]!r}") from None
    if not rows:
        raise InputError(source, "no image timestamps found")
    a = np.asarray(rows)
    mid = a.mean(axis=1) if a.shape[1] == 2 else a[:, 0]
    return np.rint(mid * 1e6).astype(np.int64)


def _is_number(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return True


def _image_stamps(seq_dir: Path, prefix: str) -> tuple[np.ndarray, Path]:
    folder = seq_dir / f"{prefix}.synced.left_camera"
    if (folder / "timestamp.txt").is_file():
        return _parse_camera_stamps((folder / "timestamp.txt").read_text(), folder / "timestamp.txt"), folder
    archive = seq_dir / f"{prefix}.synced.left_camera.zip"
    if archive.is_file():
        try:
            with zipfile.ZipFile(archive) as z:
                member = next((n for n in z.namelist() if n.endswith("timestamp.txt")), None)
                if member is None:
                    raise InputError(archive, "no timestamp.txt in the archive")
                text = io.TextIOWrapper(z.open(member)).read()
        except zipfile.BadZipFile:
            raise InputError(archive, "not a valid zip archive") from None
        return _parse_camera_stamps(text, archive), archive
    raise InputError(seq_dir, f"no {folder.name}/timestamp.txt (or {archive.name}) with the image timestamps")


def load(root: str | Path, sequence: str) -> SequenceSpec:
    """The spec of one sequence (canonical name, e.g. ``corner_slow``)."""
    root, ev_file = lookup(root, NAME, sequence, _entries)
    seq_dir, prefix = ev_file.parent, _prefix(ev_file)
    stamps, stamps_src = _image_stamps(seq_dir, prefix)
    gt_file = seq_dir / f"{prefix}.synced.gt.txt"
    intr = find_optional(root, ["left_event_camera_intrinsic_results.yaml"])
    mocap = find_optional(root, ["camera_mocap_extrinsic_results1.yaml", "camera_mocap_extrinsic_results*.yaml"])
    joint = find_optional(root, _JOINT[:1]) or find_optional(root, _JOINT[1:])
    missing = [n for n, p in (("left_event_camera_intrinsic_results.yaml", intr),
                              ("camera_mocap_extrinsic_results1.yaml", mocap), (_JOINT[0], joint)) if p is None]
    if missing:
        raise InputError(
            root, f"VECtor calibration missing: {', '.join(missing)} (extract the calibration into 0_calib/)"
        )
    calib = read_opencv_yaml(intr)
    meta = {
        "source": str(ev_file),
        "image_timestamps": f"{stamps_src} (exposure midpoints)",
        "calibration_file": str(intr),
        "extrinsics_files": [str(mocap), str(joint)],
        "groundtruth_frame": "left event camera (T_world_body @ inv(T_cam0_body) @ T_cam0_cam2)",
    }
    if joint.name != _JOINT[0]:
        meta["note"] = "small-scale joint extrinsics missing: used the large-scale file"
    gt = None
    if gt_file.is_file():
        t_cam0_body = yaml_transform(mocap, "cam0", "T_cam_body")
        t_cam0_cam2 = yaml_transform(joint, "cam2", "T_cam0_cam2")
        gt = transform_trajectory(read_tum(gt_file, time_unit="s"), right=invert_matrix(t_cam0_body) @ t_cam0_cam2)
    dt = mean_interval_us(stamps, stamps_src)
    if sequence.endswith("_fast"):
        rule = after_rule(stamps, dt / 2, gt,
                          f"[t_img, t_img + {dt / 2e3:.2f} ms) at every image (half the mean interval)")
    else:
        rule = after_rule(stamps, 2 * dt, gt,
                          f"[t_img, t_img + {2 * dt / 1e3:.2f} ms) at every image (two mean intervals)")
    return SequenceSpec(NAME, sequence, ev_file, None, calib, gt, stamps, rule, SETTINGS, meta)
