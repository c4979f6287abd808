"""HKU stereo event dataset (ESVIO; stereo DAVIS346, 346 x 260), as downloaded: ROS bags only.

Layout under ``root``::

    HKU_aggressive_translation.bag   /davis_left/events (dvs_msgs/EventArray), /davis_left/image_raw,
                                     Vicon /cpy_uav/viconros/odometry (Odometry or PoseStamped)
    ...-camchain-imucam.yaml         Kalibr, pinhole-radtan (optional, see below)

Bag names vary in case and prefix (``HKU_HDR_circle.bag``, ``hku_hdr_agg.bag``): the canonical
name is the file stem in lower case without the ``hku_`` prefix. Topics are chosen by name, never
by their order in the bag. The Vicon body is taken as the IMU frame, so the left event camera's
pose is ``T_world_imu · inv(T_cam_imu)``. Without a camchain under the root, the left camera's
published calibration is used (intrinsics, radtan distortion and T_cam_imu as released with the
paper's preprocessing), which the metadata records. Windows: [t_img, t_img + dT) at every image,
dT the mean image interval (~33 ms).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...events.calibration import Calibration, read_kalibr, read_kalibr_extrinsics
from ...rigid import invert_matrix
from .. import paper_results
from . import _bag
from ._base import (
    SequenceSpec,
    TrackerSettings,
    after_rule,
    check_root,
    find_optional,
    mean_interval_us,
    nearest_rigid,
    scan,
    transform_trajectory,
    lookup,
)

NAME = "hku"
TITLE = "HKU (ESVIO stereo events)"
SETTINGS = TrackerSettings(keyframe_threshold=15.0)
PAPER_SEQUENCES = paper_results.sequences(NAME)

_EVENT_TOPICS = ("/davis_left/events", "/davis/left/events")
_IMAGE_TOPICS = ("/davis_left/image_raw", "/davis/left/image_raw")
_GT_TOPICS = ("/cpy_uav/viconros/odometry", "/cpy_uav/viconros/pose", "/vicon/odometry", "/vicon/pose")

#: Published calibration of the left DAVIS346 (cam0), used when no camchain is found.
PUBLISHED_LEFT = Calibration(
    346, 260, 249.69341447817564, 248.41625664694038, 176.74240257052816, 129.47631010746218,
    distortion_model="radtan",
    distortion=(-0.3794794654640921, 0.15393049046270296, 0.0011400586965363895, -0.0019042695753031854),
)
PUBLISHED_T_CAM_IMU = nearest_rigid(np.array([
    [0.9999552277012158, -0.00603191153357543, 0.007290996931816412, 0.00011018857347815285],
    [0.005994670026470383, 0.9999689294906282, 0.005118982773930891, -0.0007730487905611042],
    [-0.007321647648062164, -0.005075046464534421, 0.9999603179022153, -0.060160984076249716],
    [0.0, 0.0, 0.0, 1.0],
]))


def _canonical(stem: str) -> str:
    s = stem.lower()
    return s[4:] if s.startswith("hku_") else s


def _entries(root: Path) -> dict[str, Path]:
    return dict(sorted((_canonical(p.stem), p) for p in scan(root) if p.suffix == ".bag" and p.is_file()))


def find(root: str | Path) -> list[str]:
    """Sequences (bags) present under ``root``."""
    return list(_entries(check_root(root)))


def _gt_topic(available: dict[str, str]) -> str | None:
    for t in _GT_TOPICS:
        if available.get(t) in _bag.POSE_TYPES:
            return t
    vicon = [t for t, m in sorted(available.items()) if "vicon" in t.lower() and m in _bag.POSE_TYPES]
    return vicon[0] if vicon else None


def load(root: str | Path, sequence: str) -> SequenceSpec:
    """The spec of one sequence (canonical name, e.g. ``aggressive_translation``)."""
    root, bag = lookup(root, NAME, sequence, _entries)
    available = _bag.topics(bag)
    topic = _bag.pick_topic(bag, available, _EVENT_TOPICS, "left event")
    stamps = _bag.header_stamps(bag, _bag.pick_topic(bag, available, _IMAGE_TOPICS, "left image"))
    chain = find_optional(root, ["*camchain-imucam*.yaml"])
    meta: dict = {"source": str(bag), "groundtruth_frame": "left event camera (T_world_vicon @ inv(T_cam_imu))"}
    if chain is not None:
        calib, t_cam_imu = read_kalibr(chain, 0), nearest_rigid(read_kalibr_extrinsics(chain, 0))
        meta["calibration_file"] = str(chain)
    else:
        calib, t_cam_imu = PUBLISHED_LEFT, PUBLISHED_T_CAM_IMU
        meta["calibration_file"] = "none found: published left-camera calibration (PUBLISHED_LEFT, PUBLISHED_T_CAM_IMU)"
    gt_topic = _gt_topic(available)
    meta["groundtruth_topic"] = gt_topic
    gt = None
    if gt_topic is not None:
        gt = transform_trajectory(_bag.poses(bag, gt_topic), right=invert_matrix(t_cam_imu))
    dt = mean_interval_us(stamps, bag)
    rule = after_rule(stamps, dt, gt, f"[t_img, t_img + {dt / 1e3:.2f} ms) at every image (mean image interval)")
    return SequenceSpec(NAME, sequence, bag, topic, calib, gt, stamps, rule, SETTINGS, meta)
