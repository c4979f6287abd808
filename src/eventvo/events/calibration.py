"""Camera calibration of an event sensor."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from ..config import to_dict
from ..errors import ConfigError, InputError
from ..fileio import atomic_path, read_text
from ..transforms import pose_to_matrix

#: Distortion models and how many coefficients each takes.
DISTORTION_MODELS = {
    "none": (0,),
    "radtan": (4, 5, 8),  # OpenCV plumb-bob: k1 k2 p1 p2 [k3 [k4 k5 k6]]
    "equidistant": (4,),  # Kannala-Brandt / OpenCV fisheye: k1 k2 k3 k4
}


@dataclass(frozen=True)
class Calibration:
    """Pinhole intrinsics plus an optional distortion model.

    Attributes:
        width, height: sensor size, px.
        fx, fy, cx, cy: intrinsics, px.
        distortion_model: ``none``, ``radtan`` (plumb-bob) or ``equidistant`` (KB4 / fisheye).
        distortion: the model's coefficients, in OpenCV order.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion_model: str = "none"
    distortion: tuple[float, ...] = field(default=())

    def __post_init__(self) -> None:
        if self.distortion_model not in DISTORTION_MODELS:
            raise ValueError(
                f"unknown distortion model {self.distortion_model!r}; use one of {', '.join(DISTORTION_MODELS)}"
            )
        object.__setattr__(self, "distortion", tuple(float(c) for c in self.distortion))
        if self.distortion_model == "none" and any(self.distortion):
            raise ValueError("distortion coefficients given for distortion model 'none'")
        if self.distortion_model != "none" and len(self.distortion) not in DISTORTION_MODELS[self.distortion_model]:
            raise ValueError(
                f"{self.distortion_model} takes {DISTORTION_MODELS[self.distortion_model]} coefficients, "
                f"got {len(self.distortion)}"
            )
        if min(self.fx, self.fy) <= 0 or self.width <= 0 or self.height <= 0:
            raise ValueError("focal lengths and resolution must be positive")

    @property
    def intrinsics(self) -> np.ndarray:
        """(4,) float64 ``fx fy cx cy``, px."""
        return np.array([self.fx, self.fy, self.cx, self.cy])

    @property
    def K(self) -> np.ndarray:
        """(3, 3) camera matrix."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @property
    def is_distorted(self) -> bool:
        return self.distortion_model != "none" and any(self.distortion)


def read_ecd_calib(path, width: int, height: int) -> Calibration:
    """Event Camera Dataset ``calib.txt``: one line ``fx fy cx cy k1 k2 p1 p2 k3`` (radtan).

    The file has no resolution, so the caller passes the sensor size.
    """
    path = Path(path)
    return _ecd_from(path, read_text(path, "calibration"), width, height)


def _ecd_from(path: Path, text: str, width: int, height: int) -> Calibration:
    try:
        vals = [float(v) for v in text.split()]
    except ValueError:
        raise InputError(path, "calibration must be numbers: fx fy cx cy [k1 k2 p1 p2 k3]") from None
    if len(vals) not in (4, 8, 9):
        raise InputError(path, f"expected 4, 8 or 9 numbers (fx fy cx cy k1 k2 p1 p2 k3), got {len(vals)}")
    dist = tuple(vals[4:])
    # calib.txt orders radtan as k1 k2 p1 p2 k3, which is OpenCV's order as well.
    model = "radtan" if any(dist) else "none"
    try:
        return Calibration(width, height, *vals[:4], distortion_model=model, distortion=dist if any(dist) else ())
    except ValueError as exc:
        raise InputError(path, str(exc)) from None


# Calibration files: Kalibr camchain YAML, OpenCV / ROS camera_info YAML, Basalt JSON and our own.

#: Kalibr distortion models and the Calibration model each maps to.
_KALIBR_MODELS = {"radtan": "radtan", "equidistant": "equidistant", "none": "none"}
#: OpenCV / ROS ``distortion_model`` names.
_OPENCV_MODELS = {
    "plumb_bob": "radtan",
    "radtan": "radtan",
    "rational_polynomial": "radtan",
    "equidistant": "equidistant",
    "fisheye": "equidistant",
    "none": "none",
}
#: Basalt ``camera_type`` -> (Calibration model, names of the distortion coefficients in OpenCV order).
_BASALT_MODELS = {
    "pinhole": ("none", ()),
    "kb4": ("equidistant", ("k1", "k2", "k3", "k4")),
    "pinhole-radtan8": ("radtan", ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")),
}
_PLAIN_FIELDS = ("width", "height", "fx", "fy", "cx", "cy", "distortion_model", "distortion")


class _OpenCVLoader(yaml.SafeLoader):
    """Safe YAML loader that also reads OpenCV FileStorage files (``!!opencv-matrix`` mappings)."""


_OpenCVLoader.add_constructor(
    "tag:yaml.org,2002:opencv-matrix", lambda loader, node: loader.construct_mapping(node, deep=True)
)


def _read_document(path: Path) -> dict:
    """Parse a JSON or YAML calibration file into a mapping (OpenCV's ``%YAML:1.0`` header tolerated)."""
    return _parse_document(path, read_text(path, "calibration"))


def _parse_document(path: Path, text: str) -> dict:
    """:func:`_read_document` of the text ``text`` read from ``path``."""
    try:
        if path.suffix.lower() == ".json" or text.lstrip().startswith("{"):
            data = json.loads(text)
        else:
            # OpenCV writes "%YAML:1.0", which is not a valid YAML directive.
            if text.startswith("%YAML:"):
                text = text.split("\n", 1)[1] if "\n" in text else ""
            data = yaml.load(text, Loader=_OpenCVLoader)  # noqa: S506 - a SafeLoader subclass
    except json.JSONDecodeError as exc:
        raise InputError(path, f"invalid JSON ({exc.msg}, line {exc.lineno})") from None
    except yaml.YAMLError as exc:
        raise InputError(path, f"invalid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise InputError(path, "calibration file must hold a mapping")
    return data


def _numbers(path: Path, value, what: str, counts: tuple[int, ...]) -> list[float]:
    """``value`` as a flat list of floats whose length is one of ``counts``."""
    flat = np.asarray(value, dtype=object).ravel().tolist() if isinstance(value, (list, tuple)) else None
    if flat is None or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in flat):
        raise InputError(path, f"{what} must be a list of numbers, got {value!r}")
    if not all(np.isfinite(flat)):
        raise InputError(path, f"{what} must be finite numbers, got {value!r}")
    if len(flat) not in counts:
        expected = " or ".join(str(c) for c in counts)
        raise InputError(path, f"{what} must have {expected} values, got {len(flat)}")
    return [float(v) for v in flat]


def _resolution(path: Path, value, what: str) -> tuple[int, int]:
    """``[width, height]`` as two positive ints."""
    if (
        not isinstance(value, (list, tuple))
        or len(value) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value)
    ):
        raise InputError(path, f"{what} must be [width, height] as two positive integers, got {value!r}")
    return int(value[0]), int(value[1])


def _key(path: Path, mapping: dict, key: str, where: str):
    if not isinstance(mapping, dict) or key not in mapping:
        raise InputError(path, f"missing key '{key}' in {where}")
    return mapping[key]


def _build(path: Path, width: int, height: int, fx, fy, cx, cy, model: str, dist) -> Calibration:
    if model == "none":
        if any(dist):
            raise InputError(path, "non-zero distortion coefficients given for distortion model 'none'")
        dist = ()
    try:
        return Calibration(width, height, fx, fy, cx, cy, distortion_model=model, distortion=tuple(dist))
    except ValueError as exc:
        raise InputError(path, str(exc)) from None


def _transform(path: Path, value, what: str) -> np.ndarray:
    """A 4x4 rigid transform given as a nested list."""
    m = np.asarray(_numbers(path, value, what, (16,))).reshape(4, 4)
    if not np.allclose(m[3], [0, 0, 0, 1]) or not np.allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3), atol=1e-4):
        raise InputError(
            path, f"{what} is not a rigid transform (rotation not orthonormal or last row not 0 0 0 1)"
        )
    return m


def _kalibr_camera(path: Path, data: dict, cam: int) -> dict:
    name = f"cam{cam}"
    if name not in data:
        cams = sorted(k for k in data if isinstance(k, str) and k.startswith("cam"))
        raise InputError(path, f"no camera '{name}' in Kalibr camchain (cameras: {', '.join(cams) or 'none'})")
    camera = data[name]
    if not isinstance(camera, dict):
        raise InputError(path, f"'{name}' must be a mapping")
    return camera


def read_kalibr(path: str | Path, cam: int = 0) -> Calibration:
    """Camera ``cam<cam>`` of a Kalibr camchain YAML (``camchain.yaml`` / ``camchain-imucam.yaml``).

    Supports ``camera_model: pinhole`` with ``distortion_model`` ``radtan`` (k1 k2 r1 r2, which is
    OpenCV's k1 k2 p1 p2), ``equidistant`` (k1..k4) or ``none``.
    """
    path = Path(path)
    return _kalibr_from(path, _read_document(path), cam)


def _kalibr_from(path: Path, data: dict, cam: int) -> Calibration:
    camera = _kalibr_camera(path, data, cam)
    where = f"cam{cam}"
    model = _key(path, camera, "camera_model", where)
    if model != "pinhole":
        raise InputError(path, f"{where}: camera_model '{model}' is not supported (only pinhole)")
    fx, fy, cx, cy = _numbers(path, _key(path, camera, "intrinsics", where), f"{where}.intrinsics", (4,))
    dist_model = camera.get("distortion_model", "none")
    if dist_model not in _KALIBR_MODELS:
        raise InputError(
            path, f"{where}: distortion_model '{dist_model}' is not supported (use {', '.join(_KALIBR_MODELS)})"
        )
    model = _KALIBR_MODELS[dist_model]
    coeffs = camera.get("distortion_coeffs", [])
    counts = {"radtan": (4,), "equidistant": (4,), "none": (len(coeffs) if isinstance(coeffs, list) else 0,)}
    dist = _numbers(path, coeffs, f"{where}.distortion_coeffs", counts[model])
    width, height = _resolution(path, _key(path, camera, "resolution", where), f"{where}.resolution")
    return _build(path, width, height, fx, fy, cx, cy, model, dist)


def read_kalibr_extrinsics(path: str | Path, cam: int = 0) -> np.ndarray:
    """(4, 4) ``T_cam_imu`` of camera ``cam<cam>`` in a Kalibr camchain-imucam YAML (maps IMU to camera frame)."""
    path = Path(path)
    camera = _kalibr_camera(path, _read_document(path), cam)
    if "T_cam_imu" not in camera:
        raise InputError(path, f"cam{cam} has no T_cam_imu (a camchain without IMU; use the camchain-imucam file)")
    return _transform(path, camera["T_cam_imu"], f"cam{cam}.T_cam_imu")


def read_opencv_yaml(path: str | Path) -> Calibration:
    """OpenCV / ROS ``camera_info`` YAML, as VECtor ships it.

    Keys: ``image_width``, ``image_height``, ``camera_matrix: {rows, cols, data}``,
    ``distortion_coefficients: {data}``, optional ``distortion_model`` (``plumb_bob`` when absent).
    OpenCV FileStorage files (``%YAML:1.0``, ``!!opencv-matrix``) are read as well.
    """
    path = Path(path)
    data = _read_document(path)
    return _opencv_from(path, data)


def _opencv_from(path: Path, data: dict) -> Calibration:
    k = _numbers(path, _key(path, _key(path, data, "camera_matrix", "file"), "data", "camera_matrix"),
                 "camera_matrix.data", (9,))
    if k[1] != 0 or k[3] != 0 or k[6:] != [0.0, 0.0, 1.0]:
        raise InputError(path, "camera_matrix must be [fx 0 cx; 0 fy cy; 0 0 1] (skew is not supported)")
    name = data.get("distortion_model", "plumb_bob")
    if name not in _OPENCV_MODELS:
        raise InputError(path, f"distortion_model '{name}' is not supported (use {', '.join(_OPENCV_MODELS)})")
    model = _OPENCV_MODELS[name]
    coeffs = _key(path, data.get("distortion_coefficients", {"data": []}), "data", "distortion_coefficients")
    counts = DISTORTION_MODELS[model] if model != "none" else (len(coeffs) if isinstance(coeffs, list) else 0,)
    dist = _numbers(path, coeffs, "distortion_coefficients.data", counts)
    width = _key(path, data, "image_width", "file")
    height = _key(path, data, "image_height", "file")
    width, height = _resolution(path, [width, height], "image_width, image_height")
    return _build(path, width, height, k[0], k[4], k[2], k[5], model, dist)


def _basalt_root(path: Path, data: dict) -> dict:
    root = _key(path, data, "value0", "file")
    for key in ("intrinsics", "resolution"):
        if not isinstance(_key(path, root, key, "value0"), list):
            raise InputError(path, f"value0.{key} must be a list")
    if len(root["intrinsics"]) != len(root["resolution"]):
        raise InputError(
            path, f"value0 has {len(root['intrinsics'])} intrinsics but {len(root['resolution'])} resolutions"
        )
    return root


def _basalt_index(path: Path, root: dict, cam: int | None) -> int:
    n = len(root["intrinsics"])
    if cam is None:
        if n != 1:
            raise InputError(
                path, f"Basalt calibration holds {n} cameras; choose one by index "
                "(TUM-VIE: 0/1 = left/right frames, 2/3 = left/right events)"
            )
        return 0
    if not 0 <= cam < n:
        raise InputError(path, f"no camera {cam} in Basalt calibration (it holds {n}: 0..{n - 1})")
    return cam


def read_basalt(path: str | Path, cam: int | None = None) -> Calibration:
    """Camera ``cam`` of a Basalt calibration JSON, as TUM-VIE ships it (``camera-calibration{A,B}.json``).

    Supports ``camera_type`` ``kb4`` (equidistant k1..k4), ``pinhole`` and ``pinhole-radtan8``.
    ``cam`` may be omitted only for single-camera files.
    """
    path = Path(path)
    return _basalt_from(path, _read_document(path), cam)


def _basalt_from(path: Path, data: dict, cam: int | None) -> Calibration:
    root = _basalt_root(path, data)
    i = _basalt_index(path, root, cam)
    entry = root["intrinsics"][i]
    where = f"value0.intrinsics[{i}]"
    kind = _key(path, entry, "camera_type", where)
    if kind not in _BASALT_MODELS:
        raise InputError(path, f"{where}: camera_type '{kind}' is not supported (use {', '.join(_BASALT_MODELS)})")
    model, names = _BASALT_MODELS[kind]
    values = _key(path, entry, "intrinsics", where)
    params = [_key(path, values, k, f"{where}.intrinsics") for k in ("fx", "fy", "cx", "cy", *names)]
    params = _numbers(path, params, f"{where}.intrinsics", (len(params),))
    width, height = _resolution(path, root["resolution"][i], f"value0.resolution[{i}]")
    return _build(path, width, height, *params[:4], model, params[4:])


def read_basalt_extrinsics(path: str | Path, cam: int | None = None) -> np.ndarray:
    """(4, 4) ``T_imu_cam`` of camera ``cam`` in a Basalt calibration JSON (maps camera to IMU frame)."""
    path = Path(path)
    root = _basalt_root(path, _read_document(path))
    i = _basalt_index(path, root, cam)
    poses = _key(path, root, "T_imu_cam", "value0")
    if not isinstance(poses, list) or len(poses) <= i:
        raise InputError(path, f"value0.T_imu_cam has no entry for camera {i}")
    where = f"value0.T_imu_cam[{i}]"
    pose = _numbers(path, [_key(path, poses[i], k, where) for k in ("px", "py", "pz", "qx", "qy", "qz", "qw")],
                    where, (7,))
    if not np.isclose(np.linalg.norm(pose[3:]), 1.0, atol=1e-3):
        raise InputError(path, f"{where}: quaternion is not unit length")
    return pose_to_matrix(np.asarray(pose))


def read_plain_calibration(path: str | Path) -> Calibration:
    """eventvo's own YAML / JSON calibration: the :class:`Calibration` fields as keys."""
    path = Path(path)
    return _plain_from(path, _read_document(path))


def _plain_from(path: Path, data: dict) -> Calibration:
    unknown = sorted(set(data) - set(_PLAIN_FIELDS))
    if unknown:
        raise InputError(
            path, f"unknown key(s) {', '.join(map(str, unknown))}; valid keys: {', '.join(_PLAIN_FIELDS)}"
        )
    missing = [k for k in _PLAIN_FIELDS[:6] if k not in data]
    if missing:
        raise InputError(path, f"missing key(s) {', '.join(missing)}")
    width, height = _resolution(path, [data["width"], data["height"]], "width, height")
    fx, fy, cx, cy = _numbers(path, [data[k] for k in ("fx", "fy", "cx", "cy")], "fx, fy, cx, cy", (4,))
    model = data.get("distortion_model", "none")
    if model not in DISTORTION_MODELS:
        raise InputError(path, f"distortion_model '{model}' is not supported (use {', '.join(DISTORTION_MODELS)})")
    dist = data.get("distortion", [])
    if not isinstance(dist, list):
        raise InputError(path, f"distortion must be a list of numbers, got {dist!r}")
    dist = _numbers(path, dist, "distortion", (len(dist),))
    return _build(path, width, height, fx, fy, cx, cy, model, dist)


def _detect(data: dict) -> str:
    if isinstance(data.get("value0"), dict) and "intrinsics" in data["value0"]:
        return "basalt"
    if "camera_matrix" in data:
        return "opencv"
    if any(isinstance(k, str) and k.startswith("cam") and isinstance(v, dict) and "intrinsics" in v
           for k, v in data.items()):
        return "kalibr"
    if "fx" in data and "width" in data:
        return "plain"
    return "unknown"


def _is_ecd_calib(text: str) -> bool:
    """A bare list of 4, 8 or 9 numbers: the Event Camera Dataset's ``calib.txt``."""
    tokens = text.split()
    try:
        [float(v) for v in tokens]
    except ValueError:
        return False
    return len(tokens) in (4, 8, 9)


def load_calibration(path: str | Path, camera: int | None = None,
                     resolution: tuple[int, int] | None = None) -> Calibration:
    """Read a calibration file of any supported layout, detected from its content.

    Layouts: Kalibr camchain YAML (``camera`` picks ``cam<camera>``, default cam0), Basalt JSON
    (``camera`` required when the file holds several cameras), OpenCV / ROS YAML, eventvo's own
    YAML / JSON, and the Event Camera Dataset's ``calib.txt`` (single camera: ``camera`` must be
    None or 0).

    Args:
        resolution: (width, height) of the sensor, px: needed only by ``calib.txt``, which does
            not store it (pass the events' sensor size).
    """
    path = Path(path)
    text = read_text(path, "calibration")
    if _is_ecd_calib(text):
        if camera not in (None, 0):
            raise InputError(path, f"the file holds a single camera; camera {camera} does not exist")
        if resolution is None:
            raise InputError(path, "an Event Camera Dataset calib.txt holds no resolution; give the sensor size "
                                   "(the events' width and height)")
        return _ecd_from(path, text, *resolution)
    if path.suffix.lower() == ".txt":
        raise InputError(path, "not an Event Camera Dataset calib.txt: expected 4, 8 or 9 numbers "
                               "(fx fy cx cy [k1 k2 p1 p2 [k3]])")
    data = _parse_document(path, text)
    kind = _detect(data)
    if kind == "kalibr":
        return _kalibr_from(path, data, 0 if camera is None else camera)
    if kind == "basalt":
        return _basalt_from(path, data, camera)
    if kind == "unknown":
        raise InputError(
            path, "unrecognised calibration layout; expected a Kalibr camchain (cam0: ...), a Basalt JSON "
            "(value0: ...), an OpenCV YAML (camera_matrix: ...) or eventvo's own (width, height, fx, fy, cx, cy)"
        )
    if camera not in (None, 0):
        raise InputError(path, f"the file holds a single camera; camera {camera} does not exist")
    return _opencv_from(path, data) if kind == "opencv" else _plain_from(path, data)


def check_calibration(path: str | Path, camera: int | None = None) -> None:
    """Raise the :class:`InputError` that :func:`load_calibration` would for an unusable file, without
    the sensor size, so that a command rejects a bad ``--calib`` before it reads any event."""
    path = Path(path)
    if _is_ecd_calib(read_text(path, "calibration")):
        if camera not in (None, 0):
            raise InputError(path, f"the file holds a single camera; camera {camera} does not exist")
        return
    load_calibration(path, camera)


def save_calibration(calib: Calibration, path: str | Path) -> None:
    """Write eventvo's own calibration format: JSON for a ``.json`` suffix, YAML otherwise (atomic)."""
    path = Path(path)
    data = to_dict(calib)
    with atomic_path(path) as tmp:
        if path.suffix.lower() == ".json":
            tmp.write_text(json.dumps(data, indent=2) + "\n")
        else:
            tmp.write_text(yaml.safe_dump(data, sort_keys=False))


def intrinsics_values(text: str) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy), px, from ``"fx,fy,cx,cy"`` (commas and/or spaces), e.g. ``--intrinsics``;
    checked before any event is read (the sensor size is checked by :func:`parse_intrinsics`)."""
    try:
        values = [float(p) for p in text.replace(",", " ").split()]
    except ValueError:
        values = []
    if len(values) != 4 or not all(np.isfinite(values)):
        raise ConfigError(f"--intrinsics: expected four numbers fx,fy,cx,cy (px), got {text!r}")
    if not (values[0] > 0 and values[1] > 0):
        raise ConfigError(f"--intrinsics: focal lengths fx, fy must be positive, got {text!r}")
    return values[0], values[1], values[2], values[3]


def parse_intrinsics(text: str, width: int, height: int) -> Calibration:
    """Undistorted pinhole calibration from ``"fx,fy,cx,cy"`` (see :func:`intrinsics_values`)."""
    values = intrinsics_values(text)
    try:
        return Calibration(int(width), int(height), *values)
    except ValueError as exc:
        raise ConfigError(f"--intrinsics: {exc}") from None
