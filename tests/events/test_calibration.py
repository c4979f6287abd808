"""Calibration loaders on files written in each dataset's real layout."""

import json

import numpy as np
import pytest

from eventvo.errors import ConfigError, InputError
from eventvo.events.calibration import (
    Calibration,
    load_calibration,
    parse_intrinsics,
    read_basalt,
    read_basalt_extrinsics,
    read_kalibr,
    read_kalibr_extrinsics,
    read_opencv_yaml,
    read_plain_calibration,
    save_calibration,
)
from eventvo.transforms import quat_to_matrix

# UZH-FPV indoor_forward DAVIS camchain-imucam, as Kalibr writes it.
KALIBR_FPV = """\
cam0:
  T_cam_imu:
  - [0.9999711474430529, 0.0013817010649267755, -0.007469617365767657, 0.00018050225881571712]
  - [-0.0014085305353606873, 0.9999925720306121, -0.00358774655345255, -0.004316353415695194]
  - [0.007464604688444933, 0.0035981642219379494, 0.9999656658561218, -0.027547385763471585]
  - [0.0, 0.0, 0.0, 1.0]
  cam_overlaps: []
  camera_model: pinhole
  distortion_coeffs: [-0.027576733308582076, -0.006593578674675004, 0.0008566938165177085,
    -0.00030899587045247486]
  distortion_model: equidistant
  intrinsics: [172.98992850734132, 172.98303181090185, 163.33639726024606, 134.99537889030861]
  resolution: [346, 260]
  rostopic: /dvs/image_raw
  timeshift_cam_imu: 0.0028
"""

# A stereo camchain (HKU / RPG style): cam1 carries T_cn_cnm1, no T_cam_imu in this one.
KALIBR_STEREO = """\
cam0:
  cam_overlaps: [1]
  camera_model: pinhole
  distortion_coeffs: [-0.3367, 0.1123, 0.0004, -0.0011]
  distortion_model: radtan
  intrinsics: [226.38, 226.15, 173.64, 133.73]
  resolution: [346, 260]
  rostopic: /davis_left/image_raw
cam1:
  T_cn_cnm1:
  - [0.9999, -0.0082, 0.0105, -0.0598]
  - [0.0082, 0.9999, 0.0002, 0.0004]
  - [-0.0105, -0.0001, 0.9999, 0.0012]
  - [0.0, 0.0, 0.0, 1.0]
  cam_overlaps: [0]
  camera_model: pinhole
  distortion_coeffs: [-0.3390, 0.1150, 0.0003, 0.0002]
  distortion_model: radtan
  intrinsics: [226.02, 225.86, 174.39, 126.17]
  resolution: [346, 260]
  rostopic: /davis_right/image_raw
"""

# VECtor left_event_camera_intrinsic_results.yaml (ROS camera_info layout).
OPENCV_VECTOR = """\
image_width: 640
image_height: 480
camera_name: left_event_camera
camera_matrix:
  rows: 3
  cols: 3
  data: [327.32749, 0.0, 304.97749, 0.0, 327.46184, 235.37621, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.031982, 0.041966, -0.000507, -0.001031, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [327.32749, 0.0, 304.97749, 0.0, 0.0, 327.46184, 235.37621, 0.0, 0.0, 0.0, 1.0, 0.0]
"""

# The same as OpenCV's FileStorage writes it.
OPENCV_FILESTORAGE = """\
%YAML:1.0
---
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 327.32749, 0., 304.97749, 0., 327.46184, 235.37621, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.031982, 0.041966, -0.000507, -0.001031, 0. ]
"""


def _tumvie_basalt() -> dict:
    """TUM-VIE camera-calibrationA.json: cameras 0/1 frames, 2/3 events."""
    cams = [
        (747.39, 747.69, 490.80, 490.84, 1024, 1024),
        (742.58, 742.74, 500.64, 505.24, 1024, 1024),
        (1046.08, 1045.34, 640.62, 353.77, 1280, 720),
        (1049.37, 1048.84, 621.37, 368.21, 1280, 720),
    ]
    k = (-0.0196, 0.0053, -0.0082, 0.0017)
    return {
        "value0": {
            "T_imu_cam": [
                {"px": 0.01 * i, "py": -0.02, "pz": 0.03, "qx": 0.0, "qy": 0.0, "qz": 0.7071067811865476,
                 "qw": 0.7071067811865476}
                for i in range(4)
            ],
            "intrinsics": [
                {"camera_type": "kb4", "intrinsics": dict(zip(("fx", "fy", "cx", "cy"), c[:4]),
                                                          k1=k[0], k2=k[1], k3=k[2], k4=k[3])}
                for c in cams
            ],
            "resolution": [[c[4], c[5]] for c in cams],
            "vignette": [],
            "calib_accel_bias": [0.0] * 9,
            "calib_gyro_bias": [0.0] * 12,
            "imu_update_rate": 200.0,
            "cam_time_offset_ns": 0,
        }
    }


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_kalibr_equidistant_and_extrinsics(tmp_path):
    path = _write(tmp_path, "camchain-imucam-indoor_forward.yaml", KALIBR_FPV)
    calib = read_kalibr(path)
    assert (calib.width, calib.height) == (346, 260)
    assert calib.distortion_model == "equidistant"
    assert calib.fx == pytest.approx(172.98992850734132) and calib.cy == pytest.approx(134.99537889030861)
    assert calib.distortion[0] == pytest.approx(-0.027576733308582076)
    T = read_kalibr_extrinsics(path)
    assert T.shape == (4, 4) and T[2, 3] == pytest.approx(-0.027547385763471585)
    assert load_calibration(path) == calib


def test_kalibr_picks_camera_by_index(tmp_path):
    path = _write(tmp_path, "camchain.yaml", KALIBR_STEREO)
    right = read_kalibr(path, cam=1)
    assert right.distortion_model == "radtan" and right.cx == pytest.approx(174.39)
    assert right.distortion == pytest.approx((-0.3390, 0.1150, 0.0003, 0.0002))
    assert load_calibration(path, camera=1) == right
    assert load_calibration(path).fx == pytest.approx(226.38)
    with pytest.raises(InputError, match="no camera 'cam2'.*cam0, cam1"):
        read_kalibr(path, cam=2)
    with pytest.raises(InputError, match="no T_cam_imu"):
        read_kalibr_extrinsics(path)


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("camera_model: pinhole", "camera_model: omni", "camera_model 'omni' is not supported"),
        ("distortion_model: equidistant", "distortion_model: fov", "distortion_model 'fov' is not supported"),
        ("resolution: [346, 260]", "resolution: [346]", r"resolution must be \[width, height\]"),
        ("  intrinsics: [172.98992850734132, ", "  intrinsics: [", "intrinsics must have 4 values, got 3"),
        ("  camera_model: pinhole\n", "", "missing key 'camera_model' in cam0"),
        ("  - [0.0, 0.0, 0.0, 1.0]", "  - [0.0, 0.0, 1.0, 1.0]", "not a rigid transform"),
    ],
)
def test_kalibr_bad_files(tmp_path, old, new, message):
    assert old in KALIBR_FPV
    path = _write(tmp_path, "camchain.yaml", KALIBR_FPV.replace(old, new, 1))
    with pytest.raises(InputError, match=message) as info:
        read_kalibr(path) if "rigid" not in message else read_kalibr_extrinsics(path)
    assert str(info.value).startswith(str(path))


@pytest.mark.parametrize("text", [OPENCV_VECTOR, OPENCV_FILESTORAGE])
def test_opencv_yaml(tmp_path, text):
    path = _write(tmp_path, "left_event_camera_intrinsic_results.yaml", text)
    calib = read_opencv_yaml(path)
    assert (calib.width, calib.height) == (640, 480)
    assert calib.distortion_model == "radtan"
    assert calib.distortion == pytest.approx((-0.031982, 0.041966, -0.000507, -0.001031, 0.0))
    assert calib.intrinsics == pytest.approx([327.32749, 327.46184, 304.97749, 235.37621])
    assert load_calibration(path) == calib


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("distortion_model: plumb_bob", "distortion_model: polynomial", "'polynomial' is not supported"),
        ("data: [-0.031982, 0.041966, -0.000507, -0.001031, 0.0]", "data: [-0.03, 0.04, 0.0]",
         "must have 4 or 5 or 8 values, got 3"),
        ("image_height: 480\n", "", "missing key 'image_height'"),
        ("data: [327.32749, 0.0, 304.97749", "data: [327.32749, 1.5, 304.97749", "skew is not supported"),
    ],
)
def test_opencv_bad_files(tmp_path, old, new, message):
    assert old in OPENCV_VECTOR
    path = _write(tmp_path, "intrinsics.yaml", OPENCV_VECTOR.replace(old, new, 1))
    with pytest.raises(InputError, match=message):
        read_opencv_yaml(path)


def test_basalt_tumvie(tmp_path):
    path = _write(tmp_path, "camera-calibrationA.json", json.dumps(_tumvie_basalt(), indent=4))
    events_left = read_basalt(path, cam=2)
    assert (events_left.width, events_left.height) == (1280, 720)
    assert events_left.distortion_model == "equidistant"
    assert events_left.intrinsics == pytest.approx([1046.08, 1045.34, 640.62, 353.77])
    assert events_left.distortion == pytest.approx((-0.0196, 0.0053, -0.0082, 0.0017))
    assert load_calibration(path, camera=2) == events_left
    T = read_basalt_extrinsics(path, cam=3)
    assert T[:3, 3] == pytest.approx([0.03, -0.02, 0.03])
    np.testing.assert_allclose(T[:3, :3], quat_to_matrix(np.array([0, 0, 0.7071067811865476, 0.7071067811865476])))
    with pytest.raises(InputError, match="holds 4 cameras; choose one"):
        load_calibration(path)
    with pytest.raises(InputError, match="no camera 4"):
        read_basalt(path, cam=4)


def test_basalt_single_pinhole_and_unknown_type(tmp_path):
    data = _tumvie_basalt()
    root = data["value0"]
    pinhole = {"fx": 500.0, "fy": 501.0, "cx": 320.0, "cy": 240.0}
    root["intrinsics"] = [{"camera_type": "pinhole", "intrinsics": pinhole}]
    root["resolution"] = [[640, 480]]
    path = _write(tmp_path, "calib.json", json.dumps(data))
    assert load_calibration(path) == Calibration(640, 480, 500.0, 501.0, 320.0, 240.0)
    root["intrinsics"][0]["camera_type"] = "ds"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match="camera_type 'ds' is not supported"):
        read_basalt(path)
    del root["intrinsics"][0]["intrinsics"]["cy"]
    root["intrinsics"][0]["camera_type"] = "pinhole"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match="missing key 'cy'"):
        read_basalt(path)


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_plain_round_trip(tmp_path, suffix):
    calib = Calibration(346, 260, 226.4, 226.2, 173.6, 133.7, "radtan", (-0.33, 0.11, 0.0004, -0.001, 0.01))
    path = tmp_path / f"calib{suffix}"
    save_calibration(calib, path)
    assert read_plain_calibration(path) == calib
    assert load_calibration(path) == calib
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("width: 640\nheight: 480\nfx: 500\nfy: 500\ncx: 320\n", r"missing key\(s\) cy"),
        ("camera: {f: 500}\n", "unrecognised calibration layout"),
        ("width: 640\nheight: 480\nfx: 500\nfy: 500\ncx: 320\ncy: 240\nfocal: 3\n", r"unknown key\(s\) focal"),
        ("width: 640.5\nheight: 480\nfx: 500\nfy: 500\ncx: 320\ncy: 240\n", "two positive integers"),
        ("width: 640\nheight: 480\nfx: 500\nfy: 500\ncx: 320\ncy: 240\ndistortion_model: radtan\n"
         "distortion: [0.1, 0.2]\n", r"radtan takes \(4, 5, 8\) coefficients, got 2"),
        ("width: 640\nheight: 480\nfx: -5\nfy: 500\ncx: 320\ncy: 240\n", "must be positive"),
        ("[1, 2, 3]\n", "must hold a mapping"),
        ("cam0: {camera_model: pinhole\n", "invalid YAML"),
    ],
)
def test_bad_files_are_input_errors(tmp_path, text, message):
    path = _write(tmp_path, "calib.yaml", text)
    with pytest.raises(InputError, match=message) as info:
        load_calibration(path)
    assert info.value.path == str(path)


def test_unreadable_and_single_camera_index(tmp_path):
    with pytest.raises(InputError, match="cannot read calibration"):
        load_calibration(tmp_path / "missing.yaml")
    path = _write(tmp_path, "intrinsics.yaml", OPENCV_VECTOR)
    with pytest.raises(InputError, match="single camera; camera 1"):
        load_calibration(path, camera=1)
    bad_json = _write(tmp_path, "calib.json", '{"value0": ')
    with pytest.raises(InputError, match="invalid JSON"):
        load_calibration(bad_json)


def test_ecd_calib_txt_is_detected_and_needs_the_sensor_size(tmp_path):
    path = _write(tmp_path, "calib.txt", "199.092366 198.82882 132.192071 110.712251 -0.368436 0.150947 -0.000296 -0.000759 0.0\n")
    calib = load_calibration(path, resolution=(240, 180))
    assert (calib.width, calib.height, calib.fx, calib.cy) == (240, 180, 199.092366, 110.712251)
    assert calib.distortion_model == "radtan" and calib.distortion[:2] == (-0.368436, 0.150947)
    with pytest.raises(InputError, match="holds no resolution") as info:
        load_calibration(path)
    assert info.value.path == str(path)
    with pytest.raises(InputError, match="single camera; camera 1"):
        load_calibration(path, camera=1, resolution=(240, 180))
    # three numbers are not a calib.txt, and a .txt is not read as YAML
    with pytest.raises(InputError, match="not an Event Camera Dataset calib.txt: expected 4, 8 or 9 numbers"):
        load_calibration(_write(tmp_path, "three.txt", "1 2 3\n"), resolution=(240, 180))
    with pytest.raises(InputError, match="must hold a mapping"):
        load_calibration(_write(tmp_path, "three.yaml", "1 2 3\n"), resolution=(240, 180))


def test_parse_intrinsics():
    calib = parse_intrinsics("320.5, 321,160 , 120", 320, 240)
    assert calib == Calibration(320, 240, 320.5, 321.0, 160.0, 120.0)
    assert not calib.is_distorted
    for text in ("320,321,160", "a,b,c,d", "320,321,160,nan", "0,321,160,120"):
        with pytest.raises(ConfigError, match="--intrinsics"):
            parse_intrinsics(text, 320, 240)
