"""Events from TartanAir sequences (the paper's training data), into the simulator's sequence format.

A TartanAir trajectory folder holds ``image_left/NNNNNN_left.png`` (640x480 RGB),
``depth_left/NNNNNN_left_depth.npy`` (float32 z-depth, m) and ``pose_left.txt`` (one
``tx ty tz qx qy qz qw`` per frame, camera-to-world, NED), at 10 Hz, fx = fy = 320, cx = 320,
cy = 240.

Frame conventions. TartanAir's camera body and world frames are both NED (x forward, y right,
z down); eventvo's camera frame is optical (x right, y down, z forward). With the proper rotation

    P = [[0, 1, 0], [0, 0, 1], [1, 0, 0]]      (v_optical = P v_ned, det P = +1)

the pose in optical conventions is ``T' = P T P^T``: ``t' = P t`` and ``R' = P R P^T``, the pose
of the optical camera in the world frame ``P * NED``. Because P is a rotation (120 degrees about
(1, 1, 1)), the quaternion of ``P R P^T`` is ``q_P q q_P^-1``, whose vector part is ``P`` applied
to that of ``q``: permuting (qx, qy, qz) -> (qy, qz, qx). That is exactly the paper's column
permutation ``[1, 2, 0, 4, 5, 3, 6]``, which is therefore a rigid change of frame and not an
approximation. Depth and translation are then divided by 5 (the paper's scale).

Up-sampling. Between two frames the log intensity is interpolated at the adaptive render times,
either by linear blending (``linear``; ESIM's linear interpolation between frames then makes one
step per frame exact) or by motion compensation (``warp``, the default): both neighbouring frames
are warped to the intermediate pose (interpolated linearly / by SLERP) with their depth maps and
blended by time, each warp's inverse flow found by fixed-point iteration; where a warp fails
(disocclusion, outside the image) the other frame, else the linear blend, is used.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError
from ..events.calibration import Calibration
from ..trajectory import Trajectory
from ..rigid import invert_matrix, matrix_to_pose, pose_to_matrix
from .esim import SensorConfig, StepConfig, simulate_events
from .sequence import SimResult, write_sequence

#: NED body axes -> optical camera axes (v_optical = NED_TO_OPTICAL @ v_ned).
NED_TO_OPTICAL = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])

INTERPOLATIONS = ("warp", "linear")


@dataclass(frozen=True)
class TartanAirConfig:
    """How to turn a TartanAir trajectory into events.

    Attributes:
        fps: frame rate of the folder, Hz.
        scale: depth and translation are divided by it (the paper uses 5).
        intrinsics: (fx, fy, cx, cy), px; None: TartanAir's (320, 320, 320, 240) scaled to the
            image size.
        interpolation: ``warp`` (motion-compensated) or ``linear`` (log-intensity blending).
        max_depth_m: depths beyond this (before scaling; sky is ~10 km) count as no surface.
        seed: sensor draws and noise.
        sensor: the sensor model.
        stepping: adaptive render steps between frames (``warp`` only).
        compression: HDF5 compression of the output.
    """

    fps: float = 10.0
    scale: float = 5.0
    intrinsics: tuple[float, float, float, float] | None = None
    interpolation: str = "warp"
    max_depth_m: float = 1000.0
    seed: int = 0
    sensor: SensorConfig = field(default_factory=SensorConfig)
    stepping: StepConfig = field(default_factory=lambda: StepConfig(dt_min_us=1000))
    compression: str | None = None

    def __post_init__(self) -> None:
        if self.interpolation not in INTERPOLATIONS:
            raise ValueError(f"interpolation must be one of {', '.join(INTERPOLATIONS)}, got {self.interpolation!r}")
        if not (self.fps > 0 and self.scale > 0 and self.max_depth_m > 0):
            raise ValueError("fps, scale and max_depth_m must be > 0")
        if self.intrinsics is not None:
            object.__setattr__(self, "intrinsics", tuple(float(v) for v in self.intrinsics))
            if len(self.intrinsics) != 4:
                raise ValueError(f"intrinsics must be (fx, fy, cx, cy), got {self.intrinsics}")


def ned_to_camera(poses: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """(N, 7) TartanAir NED camera-to-world poses -> optical camera-to-world, translation / ``scale``."""
    m = pose_to_matrix(poses)
    p = np.eye(4)
    p[:3, :3] = NED_TO_OPTICAL
    out = p @ m @ p.T
    out[:, :3, 3] /= scale
    return matrix_to_pose(out)


def camera_to_ned(poses: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Inverse of :func:`ned_to_camera`."""
    m = pose_to_matrix(poses)
    m[:, :3, 3] *= scale
    p = np.eye(4)
    p[:3, :3] = NED_TO_OPTICAL
    return matrix_to_pose(p.T @ m @ p)


@dataclass(frozen=True, eq=False)
class TartanAirFolder:
    """The files of one TartanAir trajectory.

    Attributes:
        folder: the trajectory folder.
        images, depths: per frame, the PNG and the ``.npy`` paths.
        poses_ned: (N, 7) camera-to-world poses as in ``pose_left.txt`` (NED, metres).
    """

    folder: Path
    images: tuple[Path, ...]
    depths: tuple[Path, ...]
    poses_ned: np.ndarray

    def __len__(self) -> int:
        return len(self.images)


def read_tartanair(folder: str | Path) -> TartanAirFolder:
    """Index a TartanAir trajectory folder and check that images, depths and poses match."""
    folder = Path(folder)
    pose_path = folder / "pose_left.txt"
    for sub in ("image_left", "depth_left"):
        if not (folder / sub).is_dir():
            raise InputError(folder, f"no {sub}/ folder: not a TartanAir trajectory (expected image_left/, "
                                     "depth_left/, pose_left.txt)")
    if not pose_path.is_file():
        raise InputError(folder, "no pose_left.txt: not a TartanAir trajectory")
    images = tuple(sorted((folder / "image_left").glob("*_left.png")))
    depths = tuple(sorted((folder / "depth_left").glob("*_left_depth.npy")))
    if len(images) < 2:
        raise InputError(folder / "image_left", f"needs at least 2 frames *_left.png, found {len(images)}")
    stems = [p.name[: -len("_left.png")] for p in images]
    if [p.name[: -len("_left_depth.npy")] for p in depths] != stems:
        raise InputError(folder / "depth_left", f"depth maps do not match the {len(images)} images one to one")
    try:
        poses = np.loadtxt(pose_path, ndmin=2)
    except ValueError as exc:
        raise InputError(pose_path, f"not a table of numbers ({exc})") from None
    if poses.shape != (len(images), 7):
        raise InputError(pose_path, f"expected {len(images)} lines of 7 numbers (tx ty tz qx qy qz qw), "
                                    f"got shape {poses.shape}")
    return TartanAirFolder(folder, images, depths, poses)


@dataclass(frozen=True, eq=False)
class _Frame:
    """What :func:`~eventvo.sim.esim.simulate_events` needs of a render."""

    log_intensity: np.ndarray
    surface: None = None


class FrameInterpolator:
    """Log intensity at any time between the frames of a TartanAir folder.

    Args:
        data: the folder.
        calibration: its camera.
        poses: (N, 7) optical camera-to-world poses (scaled).
        interval_us: time between frames, µs.
        mode: ``warp`` or ``linear``.
        log_eps: ``eps`` of ``log(I + eps)``, intensities in [0, 1].
        scale, max_depth_m: see :class:`TartanAirConfig`.
    """

    def __init__(self, data: TartanAirFolder, calibration: Calibration, poses: np.ndarray, interval_us: int,
                 mode: str, log_eps: float, scale: float, max_depth_m: float):
        self.data = data
        self.calibration = calibration
        self.matrices = pose_to_matrix(poses)
        self.trajectory = Trajectory(np.arange(len(poses), dtype=np.int64) * interval_us, poses)
        self.interval = interval_us
        self.mode = mode
        self.log_eps = log_eps
        self.scale = scale
        self.max_depth = max_depth_m
        h, w = calibration.height, calibration.width
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        self.grid = np.stack([xx, yy], axis=-1)
        self.rays = np.stack([(xx - calibration.cx) / calibration.fx, (yy - calibration.cy) / calibration.fy,
                              np.ones_like(xx)], axis=-1)
        self._cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def image(self, i: int) -> np.ndarray:
        """(H, W) float32 grey intensity of frame ``i`` in [0, 1]."""
        path = self.data.images[i]
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise InputError(path, "cannot read image")
        c = self.calibration
        if img.shape[:2] != (c.height, c.width):
            raise InputError(path, f"image is {img.shape[1]}x{img.shape[0]}, expected {c.width}x{c.height}")
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32) / 255.0

    def depth(self, i: int) -> np.ndarray:
        """(H, W) float32 scaled z-depth of frame ``i`` (``inf`` beyond ``max_depth_m`` or invalid)."""
        path = self.data.depths[i]
        try:
            d = np.load(path).astype(np.float32)
        except (OSError, ValueError) as exc:
            raise InputError(path, f"cannot read depth map ({exc})") from None
        c = self.calibration
        if d.shape != (c.height, c.width):
            raise InputError(path, f"depth map has shape {d.shape}, expected {(c.height, c.width)}")
        d = np.where(np.isfinite(d) & (d > 0) & (d <= self.max_depth), d, np.inf).astype(np.float32)
        return d / np.float32(self.scale)

    def _frame(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(log intensity, depth) of frame ``i``, keeping only the two most recent frames."""
        if i not in self._cache:
            if len(self._cache) >= 2:
                self._cache.pop(min(self._cache))
            self._cache[i] = (np.log(self.image(i) + self.log_eps).astype(np.float32), self.depth(i))
        return self._cache[i]

    def _warp(self, i: int, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Frame ``i``'s log intensity seen from pose ``target`` (4, 4), and where that is valid."""
        log_i, depth = self._frame(i)
        c = self.calibration
        rel = invert_matrix(target) @ self.matrices[i]
        far = ~np.isfinite(depth)
        # Points at infinity (sky) move by the rotation only.
        pts = self.rays * np.where(far, 1.0, depth)[..., None]
        shift = np.where(far, 0.0, 1.0)[..., None] * rel[:3, 3].astype(np.float32)
        cam = pts @ rel[:3, :3].T.astype(np.float32) + shift
        z = cam[..., 2]
        ok = z > 1e-3
        zs = np.where(ok, z, 1.0)
        proj = np.stack([c.fx * cam[..., 0] / zs + c.cx, c.fy * cam[..., 1] / zs + c.cy], axis=-1)
        flow = np.where(ok[..., None], proj - self.grid, np.nan).astype(np.float32)
        # Inverse flow by fixed-point iteration: the source x of target y solves x + F(x) = y.
        src = self.grid.copy()
        for _ in range(4):
            f = cv2.remap(flow, src[..., 0], src[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            src = self.grid - np.nan_to_num(f, nan=1e6)
        f = cv2.remap(flow, src[..., 0], src[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                      borderValue=np.nan)
        resid = np.linalg.norm(src + f - self.grid, axis=-1)
        inside = (src[..., 0] >= 0) & (src[..., 0] <= c.width - 1) & (src[..., 1] >= 0) & (src[..., 1] <= c.height - 1)
        valid = inside & (resid < 0.5)
        out = cv2.remap(log_i, src[..., 0], src[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return out, valid

    def __call__(self, t_us: int) -> _Frame:
        i = min(int(t_us // self.interval), len(self.data) - 2)
        a = (t_us - i * self.interval) / self.interval
        if a <= 0.0:
            return _Frame(self._frame(i)[0])
        if a >= 1.0:
            return _Frame(self._frame(i + 1)[0])
        blend = ((1 - a) * self._frame(i)[0] + a * self._frame(i + 1)[0]).astype(np.float32)
        if self.mode == "linear":
            return _Frame(blend)
        target = pose_to_matrix(self.trajectory.interpolate(np.array([t_us]))[0])
        w0, v0 = self._warp(i, target)
        w1, v1 = self._warp(i + 1, target)
        both = (1 - a) * w0 + a * w1
        out = np.where(v0 & v1, both, np.where(v0, w0, np.where(v1, w1, blend)))
        return _Frame(out.astype(np.float32))


def tartanair_calibration(data: TartanAirFolder, intrinsics: tuple[float, float, float, float] | None) -> Calibration:
    """The camera of ``data``: ``intrinsics`` or TartanAir's scaled to the first image's size."""
    img = cv2.imread(str(data.images[0]), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(data.images[0], "cannot read image")
    h, w = img.shape[:2]
    fx, fy, cx, cy = intrinsics if intrinsics is not None else (w / 2, w / 2, w / 2, h / 2)
    return Calibration(w, h, fx, fy, cx, cy)


def simulate_tartanair(folder: str | Path, config: TartanAirConfig = TartanAirConfig()) -> SimResult:
    """Events, ground truth and depth of a TartanAir trajectory folder, in memory."""
    from .. import __version__

    data = read_tartanair(folder)
    calib = tartanair_calibration(data, config.intrinsics)
    rng = np.random.default_rng(config.seed)
    params = config.sensor.sample(rng)
    interval = int(round(1e6 / config.fps))
    poses = ned_to_camera(data.poses_ned, config.scale)
    source = FrameInterpolator(data, calib, poses, interval, config.interpolation, params.log_eps, config.scale,
                               config.max_depth_m)
    frame_t = np.arange(len(data), dtype=np.int64) * interval
    stepping = config.stepping
    if config.interpolation == "linear":
        # The kernel interpolates linearly itself: one step per frame is exact.
        stepping = StepConfig(max_change=1.0, dt_min_us=interval, dt_max_us=interval)
    step_t: list[int] = []
    events, steps = simulate_events(source, 0, int(frame_t[-1]), params, rng, stepping=stepping,
                                    must_hit=frame_t, on_step=lambda t, _: step_t.append(t))
    t_steps = np.asarray(step_t, np.int64)
    inv_depth = np.stack([1.0 / source.depth(i) for i in range(len(data))]).astype(np.float32)
    frames = np.stack([np.round(255 * source.image(i)).astype(np.uint8) for i in range(len(data))])
    metadata = {
        "generator": "eventvo.sim.tartanair",
        "eventvo_version": __version__,
        "source": str(data.folder),
        "seed": config.seed,
        "frames": len(data),
        "fps": config.fps,
        "scale": config.scale,
        "interpolation": config.interpolation,
        "frame_conversion": "NED -> optical: T' = P T P^T, P = [[0,1,0],[0,0,1],[1,0,0]] "
                            "(= columns [1,2,0,4,5,3,6]); translation and depth / scale",
        "sensor": params.to_dict(),
        "steps": {"accepted": len(steps.t) - 1, "rejected": steps.rejected},
        "depth": {"count": len(data), "kind": "inverse z-depth (1/m after scaling), 0 = no surface"},
    }
    groundtruth = Trajectory(t_steps, source.trajectory.interpolate(t_steps))
    return SimResult(events, calib, groundtruth, frame_t, inv_depth, poses, frames, metadata, steps)


def convert_tartanair(folder: str | Path, out_path: str | Path, config: TartanAirConfig = TartanAirConfig()) -> Path:
    """Simulate events for a TartanAir folder and write one sequence file (see :mod:`.sequence`)."""
    return write_sequence(simulate_tartanair(folder, config), out_path, config.compression)
