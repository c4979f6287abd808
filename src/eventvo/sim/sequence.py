"""Simulated sequences: configuration, generation, and the self-describing HDF5 file.

A sequence file is an eventvo HDF5 sequence (written by :func:`eventvo.events.formats.write_h5`:
events, ``ms_to_idx``, calibration, ``groundtruth`` at the render rate, ``metadata`` JSON) plus a
``depth`` group for training:

* ``depth/t`` (K,) i8, µs: times of the depth maps (every ``depth_interval_ms``);
* ``depth/inv_depth`` (K, H, W) f2: inverse z-depth, 1/m, 0 where a pixel sees no surface;
* ``depth/poses`` (K, 7) f8: camera-to-world pose at each ``depth/t``.

The metadata records everything needed to reproduce or describe the sequence: seed, the full
config, the drawn sensor parameters (thresholds, noise), the trajectory and scene summaries, the
step statistics and the eventvo version. The same seed gives byte-identical events.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import h5py
import numpy as np

from ..config import to_dict
from ..errors import ConfigError, InputError
from ..events.calibration import DISTORTION_MODELS, Calibration
from ..events.container import EventArray
from ..events.formats import read_h5, write_ecd, write_h5
from ..events.recording import Recording
from ..fileio import atomic_path
from ..trajectory import Trajectory
from .esim import SensorConfig, StepConfig, StepLog, simulate_events
from .render import Renderer
from .scene import Scene, SceneConfig, generate_scene
from .trajectories import PRESETS, CameraTrajectory, sample_trajectory

OUTPUT_FORMATS = ("h5", "ecd", "both")
#: HDF5 compressions of :func:`eventvo.events.formats.write_h5` (depth maps use gzip whenever one is set).
COMPRESSIONS = (None, "gzip", "blosc", "zstd")


@dataclass(frozen=True)
class SimConfig:
    """One simulated sequence.

    Attributes:
        preset: camera motion, one of :data:`~eventvo.sim.trajectories.PRESETS`.
        duration_s: length, s.
        resolution: (width, height), px.
        seed: everything random (scene, trajectory, sensor, noise) follows from it.
        fx, fy, cx, cy: intrinsics, px; defaults fx = fy = 0.8 * width (a 64 degree horizontal
            field of view, close to a DAVIS240C's) and the image centre.
        distortion_model, distortion: lens model rendered into the events (``none``, ``radtan``,
            ``equidistant``) and its OpenCV coefficients.
        supersample: sub-pixel rays per pixel side (1: mip-mapping only).
        depth_interval_ms: spacing of the stored depth maps, ms.
        format: ``h5``, ``ecd`` (Event Camera Dataset text folder, with frames) or ``both``.
        compression: HDF5 compression of events and depth maps (None, ``gzip``, ``blosc``, ``zstd``).
        scene, sensor, stepping: scene generator, sensor model, adaptive render steps.
    """

    preset: str = "slow_handheld"
    duration_s: float = 2.0
    resolution: tuple[int, int] = (240, 180)
    seed: int = 0
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    distortion_model: str = "none"
    distortion: tuple[float, ...] = ()
    supersample: int = 1
    depth_interval_ms: float = 50.0
    format: str = "h5"
    compression: str | None = None
    scene: SceneConfig = field(default_factory=SceneConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    stepping: StepConfig = field(default_factory=StepConfig)

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}; use one of {', '.join(PRESETS)}")
        if not self.duration_s > 0:
            raise ValueError(f"duration_s must be > 0, got {self.duration_s}")
        if len(self.resolution) != 2 or min(self.resolution) < 8:
            raise ValueError(f"resolution must be (width, height) >= 8 px, got {self.resolution}")
        object.__setattr__(self, "resolution", (int(self.resolution[0]), int(self.resolution[1])))
        if self.format not in OUTPUT_FORMATS:
            raise ValueError(f"format must be one of {', '.join(OUTPUT_FORMATS)}, got {self.format!r}")
        if self.supersample < 1:
            raise ValueError(f"supersample must be >= 1, got {self.supersample}")
        if not self.depth_interval_ms > 0:
            raise ValueError(f"depth_interval_ms must be > 0, got {self.depth_interval_ms}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if self.distortion_model not in DISTORTION_MODELS:
            raise ValueError(f"distortion_model must be one of {', '.join(DISTORTION_MODELS)}")
        if self.format != "h5" and (self.distortion_model == "equidistant" or len(self.distortion) > 5):
            raise ValueError("the ECD format stores radtan distortion with at most 5 coefficients; use format h5")
        if self.compression not in COMPRESSIONS:
            names = ", ".join(map(str, COMPRESSIONS))
            raise ValueError(f"compression must be one of {names}, got {self.compression!r}")
        self.calibration()

    def calibration(self) -> Calibration:
        """The simulated camera."""
        w, h = self.resolution
        return Calibration(
            w, h,
            0.8 * w if self.fx is None else float(self.fx),
            0.8 * w if self.fy is None else float(self.fy),
            (w - 1) / 2 if self.cx is None else float(self.cx),
            (h - 1) / 2 if self.cy is None else float(self.cy),
            self.distortion_model, self.distortion,
        )

    @property
    def name(self) -> str:
        """File stem of the sequence: ``<preset>_<seed:06d>``."""
        return f"{self.preset}_{self.seed:06d}"


@dataclass(frozen=True, eq=False)
class SimResult:
    """A simulated sequence in memory.

    Attributes:
        events: time-sorted events, µs.
        calibration: the camera.
        groundtruth: camera-to-world poses at every accepted render step.
        depth_t: (K,) int64 times of the depth maps, µs.
        inv_depth: (K, H, W) float32 inverse z-depth, 1/m, 0 where no surface.
        depth_poses: (K, 7) camera-to-world poses at ``depth_t``.
        frames: (K, H, W) uint8 intensity images at ``depth_t`` (what a frame camera would see).
        metadata: JSON-able description (seed, config, sensor, scene, trajectory, steps, version).
        steps: the adaptive stepping log.
    """

    events: EventArray
    calibration: Calibration
    groundtruth: Trajectory
    depth_t: np.ndarray
    inv_depth: np.ndarray
    depth_poses: np.ndarray
    frames: np.ndarray
    metadata: dict
    steps: StepLog


def draw_trajectory(config: SimConfig) -> CameraTrajectory:
    """The trajectory :func:`simulate` draws for ``config`` (to be modified and passed back)."""
    return _draw(config)[1]


def _draw(config: SimConfig, trajectory: CameraTrajectory | None = None
          ) -> tuple[Scene, CameraTrajectory, np.random.Generator]:
    """The scene, the trajectory (``trajectory`` if given, else the preset's draw) and the sensor's
    random stream of ``config``."""
    scene_rng, traj_rng, sensor_rng = _rngs(config.seed)
    scene = generate_scene(config.scene, scene_rng, config.duration_s)
    if trajectory is None:
        trajectory = sample_trajectory(config.preset, scene, config.calibration(), config.duration_s, traj_rng)
    return scene, trajectory, sensor_rng


def _rngs(seed: int) -> list[np.random.Generator]:
    """Independent streams for scene, trajectory and sensor, so that changing one part of the
    config (say the noise) leaves the others as they were."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3)]


def simulate(config: SimConfig, progress: Callable[[int], None] | None = None,
             trajectory: CameraTrajectory | None = None) -> SimResult:
    """Simulate one sequence in memory (deterministic in ``config`` and ``trajectory``).

    Args:
        progress: called with the simulated time reached, µs, after each render step.
        trajectory: the camera's path instead of the preset's random draw (the scene and the
            sensor are still drawn from ``config.seed``); see :func:`draw_trajectory`.
    """
    from .. import __version__

    calib = config.calibration()
    scene, traj, sensor_rng = _draw(config, trajectory)
    params = config.sensor.sample(sensor_rng)
    renderer = Renderer(scene, calib, config.supersample, params.log_eps)
    t_end = int(round(config.duration_s * 1e6))
    interval = int(round(config.depth_interval_ms * 1000))
    depth_t = np.arange(0, t_end + 1, interval, dtype=np.int64)
    wanted = set(depth_t.tolist())
    step_t: list[int] = []
    depths: list[np.ndarray] = []
    frames: list[np.ndarray] = []

    def render(t_us: int):
        return renderer.render(traj.matrices(np.array([t_us]))[0], t_us)

    def on_step(t_us: int, frame) -> None:
        step_t.append(t_us)
        if t_us in wanted:
            with np.errstate(divide="ignore"):
                depths.append((1.0 / frame.depth).astype(np.float32))
            intensity = np.exp(frame.log_intensity.astype(np.float64)) - params.log_eps
            frames.append(np.clip(np.round(255 * intensity), 0, 255).astype(np.uint8))

    events, steps = simulate_events(render, 0, t_end, params, sensor_rng, stepping=config.stepping,
                                    must_hit=depth_t, on_step=on_step, progress=progress)
    t_steps = np.asarray(step_t, np.int64)
    groundtruth = Trajectory(t_steps, traj.poses(t_steps))
    metadata = {
        "generator": "eventvo.sim",
        "eventvo_version": __version__,
        "seed": config.seed,
        "preset": config.preset,
        "duration_s": config.duration_s,
        "config": to_dict(config),
        "sensor": params.to_dict(),
        "scene": scene.summary(),
        "trajectory": traj.summary(),
        "steps": {
            "accepted": len(steps.t) - 1,
            "rejected": steps.rejected,
            "largest_change_thresholds": float(steps.change.max()) if len(steps.change) else 0.0,
        },
        "depth": {"interval_ms": config.depth_interval_ms, "count": len(depth_t),
                  "kind": "inverse z-depth (1/m), 0 = no surface"},
    }
    return SimResult(events, calib, groundtruth, depth_t, np.stack(depths), traj.poses(depth_t),
                     np.stack(frames), metadata, steps)


def write_sequence(result: SimResult, path: str | Path, compression: str | None = None) -> Path:
    """Write ``result`` as one HDF5 sequence file (module docstring), atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:
        write_h5(tmp, result.events, calibration=result.calibration, groundtruth=result.groundtruth,
                 metadata=result.metadata, compression=compression)
        opts = {"compression": "gzip", "compression_opts": 4, "shuffle": True} if compression else {}
        with h5py.File(tmp, "a") as f:
            g = f.create_group("depth")
            g.attrs["kind"] = "inverse z-depth, 1/m; 0 where the pixel sees no surface"
            g.create_dataset("t", data=result.depth_t)
            k, h, w = result.inv_depth.shape
            g.create_dataset("inv_depth", data=result.inv_depth.astype(np.float16), chunks=(1, h, w), **opts)
            g.create_dataset("poses", data=result.depth_poses)
    return path


def write_ecd_sequence(result: SimResult, folder: str | Path) -> Path:
    """Write ``result`` as an Event Camera Dataset folder (events, calib, ground truth, frames).

    The frames (PNG, at the depth-map times) also give ECD readers the sensor size.
    """
    folder = Path(folder)
    (folder / "images").mkdir(parents=True, exist_ok=True)
    names = []
    for i, image in enumerate(result.frames):
        name = f"images/frame_{i:08d}.png"
        with atomic_path(folder / name) as tmp:
            cv2.imwrite(str(tmp), image)
        names.append(name)
    rec = Recording(result.events, folder, "ecd", result.calibration, result.groundtruth, result.depth_t,
                    result.metadata)
    write_ecd(folder, rec, image_paths=names)
    return folder


def simulate_sequence(config: SimConfig, out_dir: str | Path = ".",
                      progress: Callable[[int], None] | None = None) -> Path:
    """Simulate ``config`` and write it under ``out_dir`` as ``<name>.h5`` and / or ``<name>/`` (ECD).

    Returns the HDF5 file, or the ECD folder when ``config.format`` is ``ecd``.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    result = simulate(config, progress)
    out = None
    if config.format in ("h5", "both"):
        out = write_sequence(result, out_dir / f"{config.name}.h5", config.compression)
    if config.format in ("ecd", "both"):
        folder = write_ecd_sequence(result, out_dir / config.name)
        out = out or folder
    return out


def _run_one(config: SimConfig, out_dir: str) -> str:
    return str(simulate_sequence(config, out_dir))


def simulate_many(config: SimConfig, out_dir: str | Path, num: int, workers: int = 1,
                  progress: Callable[[float], None] | None = None) -> list[Path]:
    """``num`` sequences with seeds ``config.seed + k``, in ``workers`` processes.

    Args:
        progress: called with the number of simulated seconds newly completed.

    Returns:
        the written paths, in seed order.
    """
    if num < 1 or workers < 1:
        raise ConfigError(f"num and workers must be >= 1, got {num} and {workers}")
    configs = [dataclasses.replace(config, seed=config.seed + k) for k in range(num)]
    if workers == 1:
        paths = []
        for c in configs:
            done = [0]

            def report(t_us: int) -> None:
                progress((t_us - done[0]) * 1e-6)
                done[0] = t_us

            paths.append(simulate_sequence(c, out_dir, report if progress is not None else None))
        return paths
    import concurrent.futures
    import multiprocessing

    # spawn: a forked child would inherit the parent's thread pools (torch, BLAS) in an unknown state.
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = {pool.submit(_run_one, c, str(out_dir)): i for i, c in enumerate(configs)}
        paths: list[Path | None] = [None] * num
        for fut in concurrent.futures.as_completed(futures):
            paths[futures[fut]] = Path(fut.result())
            if progress is not None:
                progress(config.duration_s)
    return paths


@dataclass(frozen=True, eq=False)
class SimSequence:
    """A simulated sequence file opened for training: the recording plus lazy depth maps.

    Depth maps are read on demand (each access opens the file, which keeps instances safe to
    share with forked data-loader workers).

    Attributes:
        path: the file.
        recording: events, calibration, ground truth and metadata.
        depth_t: (K,) int64 depth-map times, µs.
        depth_poses: (K, 7) camera-to-world poses at ``depth_t``.
    """

    path: Path
    recording: Recording
    depth_t: np.ndarray
    depth_poses: np.ndarray

    def __len__(self) -> int:
        return len(self.depth_t)

    @property
    def events(self) -> EventArray:
        return self.recording.events

    @property
    def calibration(self) -> Calibration:
        return self.recording.calibration

    @property
    def groundtruth(self) -> Trajectory:
        return self.recording.groundtruth

    @property
    def metadata(self) -> dict:
        return self.recording.metadata

    def inv_depth(self, index: int | np.ndarray) -> np.ndarray:
        """Inverse depth map(s) (H, W) or (n, H, W) float32, 1/m (0: no surface), by index."""
        idx = np.asarray(index)
        n = len(self)
        if idx.size and (idx.min() < -n or idx.max() >= n):
            raise IndexError(f"depth index {index} out of range for {n} maps")
        with h5py.File(self.path, "r") as f:
            ds = f["depth/inv_depth"]
            maps = [ds[int(i) % n].astype(np.float32) for i in idx.reshape(-1)]
        return maps[0] if idx.ndim == 0 else np.stack(maps).reshape(idx.shape + maps[0].shape)

    def depth(self, index: int) -> np.ndarray:
        """Depth map (H, W) float32, metres (``inf``: no surface)."""
        inv = self.inv_depth(index)
        with np.errstate(divide="ignore"):
            return 1.0 / inv


def read_sequence(path: str | Path) -> SimSequence:
    """Open a simulated sequence file (events read now, depth maps on demand)."""
    path = Path(path)
    rec = read_h5(path)
    depth_t, poses = read_depth_index(path)
    return SimSequence(path, rec, depth_t, poses)


def read_depth_index(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(K,) int64 depth-map times (µs) and (K, 7) their camera-to-world poses of a simulated
    sequence file, checked against the depth maps' count (the maps themselves are not read)."""
    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            if "depth" not in f or not all(k in f["depth"] for k in ("t", "inv_depth", "poses")):
                raise InputError(path, "no depth group (depth/t, depth/inv_depth, depth/poses): not a simulated "
                                       "sequence; write one with `eventvo simulate`")
            depth_t = f["depth/t"][...].astype(np.int64)
            poses = f["depth/poses"][...].astype(np.float64)
            shape = f["depth/inv_depth"].shape
    except OSError as exc:
        raise InputError(path, f"cannot read HDF5 file ({exc})") from None
    if shape[0] != len(depth_t) or len(poses) != len(depth_t):
        raise InputError(path, f"depth group is inconsistent: {len(depth_t)} times, {shape[0]} maps, "
                               f"{len(poses)} poses")
    return depth_t, poses


