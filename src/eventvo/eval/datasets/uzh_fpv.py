"""UZH-FPV drone racing (DAVIS346, 346 x 260), as downloaded.

Layout under ``root`` (either form of a sequence, the extracted zip preferred)::

    indoor_forward_3_davis_with_gt/      events.txt (t[s] x y p), images.txt (id t[s] img/...),
                                         groundtruth.txt (# t tx ty tz qx qy qz qw, IMU frame), img/
    indoor_forward_3_davis_with_gt.bag   /dvs/events, /dvs/image_raw, /groundtruth/{odometry,pose}
    indoor_forward_calib_davis/camchain-imucam-..indoor_forward_calib_davis_imu.yaml   (Kalibr)

Ground truth is the IMU (body) pose; the event camera's is ``T_world_imu · inv(T_cam_imu)``, with
Kalibr's ``timeshift_cam_imu`` (t_imu = t_cam + shift) moving the stamps onto the camera clock.
Windows: [t_img, t_img + dT) with dT the mean image interval, kept inside the ground-truth span.
"""

from __future__ import annotations

import re
from pathlib import Path

from ...errors import InputError
from ...events.calibration import read_kalibr, read_kalibr_extrinsics
from ...events.formats.text import read_image_list
from ...trajectory import read_tum
from ...rigid import invert_matrix
from .. import paper_results
from . import _bag
from ._base import (
    SequenceSpec,
    TrackerSettings,
    after_rule,
    check_root,
    mean_interval_us,
    nearest_rigid,
    read_yaml,
    scan,
    transform_trajectory,
    lookup,
)

NAME = "uzh_fpv"
TITLE = "UZH-FPV drone racing"
SETTINGS = TrackerSettings(keyframe_threshold=5.0)
PAPER_SEQUENCES = paper_results.sequences(NAME)

_FOLDER = re.compile(r"^((?:indoor|outdoor)_(?:forward|45)_\d+)_davis(_with_gt)?$")
_EVENT_TOPICS = ("/dvs/events",)
_IMAGE_TOPICS = ("/dvs/image_raw",)
# Which ground-truth topic a bag carries varies between releases (datasets.md: UNCONFIRMED).
_GT_TOPICS = ("/groundtruth/pose", "/groundtruth/odometry", "/groundtruth/colmap")


def _entries(root: Path) -> dict[str, Path]:
    """Canonical name -> folder or bag; a folder wins over a bag, a ``_with_gt`` one over a bare one."""
    found: dict[str, tuple[int, Path]] = {}
    for path in scan(root):
        stem = path.name[:-4] if path.suffix == ".bag" else path.name
        m = _FOLDER.match(stem)
        if not m or not (path.suffix == ".bag" and path.is_file() or (path / "events.txt").is_file()):
            continue
        rank = (0 if path.is_dir() else 2) + (0 if m.group(2) else 1)
        if m.group(1) not in found or rank < found[m.group(1)][0]:
            found[m.group(1)] = (rank, path)
    return {k: v for k, (_, v) in sorted(found.items())}


def find(root: str | Path) -> list[str]:
    """Sequences present under ``root``."""
    return list(_entries(check_root(root)))


def _rig(sequence: str) -> str:
    return sequence.rsplit("_", 1)[0]


def _camchain(root: Path, sequence: str) -> Path:
    rig = _rig(sequence)
    hits = [p for p in scan(root) if p.name.startswith("camchain-imucam") and p.suffix == ".yaml"
            and f"{rig}_calib" in f"{p.parent.name}/{p.name}"]
    if not hits:
        raise InputError(
            root, f"no Kalibr camchain for the {rig} rig (download {rig}_calib_davis.zip and extract it under the root)"
        )
    return hits[0]


def load(root: str | Path, sequence: str) -> SequenceSpec:
    """The spec of one sequence (canonical name, e.g. ``indoor_forward_3``)."""
    root, src = lookup(root, NAME, sequence, _entries)
    chain = _camchain(root, sequence)
    calib = read_kalibr(chain, 0)
    t_cam_imu = nearest_rigid(read_kalibr_extrinsics(chain, 0))
    shift_s = float(read_yaml(chain)["cam0"].get("timeshift_cam_imu", 0.0))
    meta = {"source": str(src), "calibration_file": str(chain), "timeshift_cam_imu_s": shift_s,
            "groundtruth_frame": "event camera (T_world_imu @ inv(T_cam_imu))"}
    if src.is_dir():
        stamps, _ = read_image_list(src / "images.txt")
        gt_file = src / "groundtruth.txt"
        gt_imu = read_tum(gt_file, time_unit="s") if gt_file.is_file() else None
        events_path, topic = src, None
    else:
        available = _bag.topics(src)
        topic = _bag.pick_topic(src, available, _EVENT_TOPICS, "event")
        stamps = _bag.header_stamps(src, _bag.pick_topic(src, available, _IMAGE_TOPICS, "image"))
        gt_topic = next((t for t in _GT_TOPICS if available.get(t) in _bag.POSE_TYPES), None)
        gt_imu = _bag.poses(src, gt_topic) if gt_topic else None
        meta["groundtruth_topic"] = gt_topic
        events_path = src
    gt = None
    if gt_imu is not None:
        gt = transform_trajectory(gt_imu, right=invert_matrix(t_cam_imu), shift_us=-int(round(shift_s * 1e6)))
    dt = mean_interval_us(stamps, src)
    rule = after_rule(stamps, dt, gt, f"[t_img, t_img + {dt / 1e3:.2f} ms) at every image (mean image interval)")
    return SequenceSpec(NAME, sequence, events_path, topic, calib, gt, stamps, rule, SETTINGS, meta)
