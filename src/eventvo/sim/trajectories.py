"""Smooth camera trajectories with motion presets, evaluable at any time.

A trajectory is a base path plus sums of sinusoids: positions and the rotation vector of a
camera-frame wobble are sums of a few sinusoids of random amplitude, frequency and phase, so
velocity and angular velocity are continuous (the path is infinitely differentiable). The base
path either *hovers* around a centre looking in a fixed direction (handheld, rotation-dominant) or
follows a figure-eight *loop* looking along its velocity (forward motion, drone flight); the
figure-eight's speed never vanishes, so the heading is smooth too. Amplitudes are bounded so that
the camera never leaves the scene's free box, and a sampled trajectory is kept only if the views
along it see enough surfaces (valid depth).

Camera frame: x right, y down, z forward (optical). World: z up. Poses are camera-to-world
``(tx, ty, tz, qx, qy, qz, qw)`` as in :mod:`eventvo.rigid`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import EventvoError
from ..events.calibration import Calibration
from ..trajectory import Trajectory
from ..rigid import matrix_to_quat
from .render import Renderer
from .scene import Scene

#: Sinusoids summed per axis.
NUM_SINES = 3


@dataclass(frozen=True)
class MotionPreset:
    """Ranges the random trajectory parameters are drawn from.

    Attributes:
        path: ``hover`` (around a centre, fixed heading) or ``loop`` (figure-eight, heading along it).
        speed_mps: (min, max) mean speed along a ``loop``, m/s.
        pos_amp_m: (min, max) per-axis amplitude of the position wobble, m.
        pos_freq_hz: (min, max) frequencies of the position wobble, Hz (drawn log-uniformly).
        rot_amp_deg: (min, max) amplitude of the pitch and yaw wobble (roll gets half), degrees.
        rot_freq_hz: (min, max) frequencies of the rotation wobble, Hz.
        pitch_deg: (min, max) base pitch (positive looks up), degrees.
    """

    path: str
    speed_mps: tuple[float, float] = (0.0, 0.0)
    pos_amp_m: tuple[float, float] = (0.05, 0.2)
    pos_freq_hz: tuple[float, float] = (0.1, 0.5)
    rot_amp_deg: tuple[float, float] = (3.0, 10.0)
    rot_freq_hz: tuple[float, float] = (0.1, 0.5)
    pitch_deg: tuple[float, float] = (-10.0, 10.0)


PRESETS: dict[str, MotionPreset] = {
    "slow_handheld": MotionPreset("hover", pos_amp_m=(0.05, 0.2), pos_freq_hz=(0.1, 0.5),
                                  rot_amp_deg=(3.0, 10.0), rot_freq_hz=(0.1, 0.5)),
    "fast_handheld": MotionPreset("hover", pos_amp_m=(0.1, 0.3), pos_freq_hz=(0.5, 2.0),
                                  rot_amp_deg=(8.0, 20.0), rot_freq_hz=(0.5, 2.0)),
    "drone": MotionPreset("loop", speed_mps=(1.5, 3.0), pos_amp_m=(0.1, 0.4), pos_freq_hz=(0.3, 1.5),
                          rot_amp_deg=(10.0, 30.0), rot_freq_hz=(0.5, 2.0), pitch_deg=(-20.0, 10.0)),
    "rotation": MotionPreset("hover", pos_amp_m=(0.0, 0.02), pos_freq_hz=(0.1, 0.5),
                             rot_amp_deg=(20.0, 45.0), rot_freq_hz=(0.2, 0.8)),
    "forward": MotionPreset("loop", speed_mps=(0.5, 1.5), pos_amp_m=(0.02, 0.08), pos_freq_hz=(0.2, 1.0),
                            rot_amp_deg=(1.0, 4.0), rot_freq_hz=(0.2, 1.0), pitch_deg=(-5.0, 5.0)),
}


def _sines(t: np.ndarray, amp: np.ndarray, freq: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """(N, 3) sums over k of ``amp[j, k] * sin(2 pi freq[j, k] t + phase[j, k])``; ``t`` (N,) s."""
    arg = 2 * np.pi * freq[None] * t[:, None, None] + phase[None]
    return np.sum(amp[None] * np.sin(arg), axis=-1)


def _sines_rate(t: np.ndarray, amp: np.ndarray, freq: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """Time derivative of :func:`_sines`, per second."""
    arg = 2 * np.pi * freq[None] * t[:, None, None] + phase[None]
    return np.sum(amp[None] * 2 * np.pi * freq[None] * np.cos(arg), axis=-1)


def so3_exp(w: np.ndarray) -> np.ndarray:
    """(N, 3) rotation vectors -> (N, 3, 3) rotation matrices (Rodrigues)."""
    w = np.asarray(w, np.float64)
    theta = np.linalg.norm(w, axis=-1)[:, None, None]
    k = np.zeros((len(w), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    k -= np.swapaxes(k, 1, 2)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24, (1 - np.cos(safe)) / safe**2)
    return np.eye(3)[None] + a * k + b * (k @ k)


def look_rotation(yaw: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """(N, 3, 3) camera-to-world rotations of a camera looking at heading ``yaw``, ``pitch`` (rad).

    Zero roll: the camera's x axis stays horizontal and its y axis points downwards.
    """
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    z = np.stack([cp * cy, cp * sy, sp], axis=-1)
    x = np.stack([sy, -cy, np.zeros_like(yaw)], axis=-1)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-1)


@dataclass(frozen=True, eq=False)
class CameraTrajectory:
    """An analytic camera-to-world trajectory (see the module docstring).

    Attributes:
        preset: name of the preset it was drawn from.
        center: (3,) world position of the path's centre, m.
        loop_axes: (2,) half-extents of the figure-eight along world x and y, m (0 for ``hover``).
        loop_omega: angular rate of the figure-eight parameter, rad/s.
        loop_phase: its phase at t = 0, rad.
        yaw, pitch: base heading (``hover``) and base pitch, rad.
        pos_amp, pos_freq, pos_phase: (3, K) position wobble (m, Hz, rad) along world x, y, z.
        rot_amp, rot_freq, rot_phase: (3, K) rotation wobble (rad, Hz, rad) about camera x, y, z.
    """

    preset: str
    center: np.ndarray
    loop_axes: np.ndarray
    loop_omega: float
    loop_phase: float
    yaw: float
    pitch: float
    pos_amp: np.ndarray
    pos_freq: np.ndarray
    pos_phase: np.ndarray
    rot_amp: np.ndarray
    rot_freq: np.ndarray
    rot_phase: np.ndarray

    def _loop(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Figure-eight offset (N, 3) and velocity (N, 3) at ``t`` (N,) s."""
        phi = self.loop_omega * t + self.loop_phase
        ax, ay = self.loop_axes
        zeros = np.zeros_like(t)
        pos = np.stack([ax * np.sin(phi), 0.5 * ay * np.sin(2 * phi), zeros], axis=-1)
        vel = self.loop_omega * np.stack([ax * np.cos(phi), ay * np.cos(2 * phi), zeros], axis=-1)
        return pos, vel

    def positions(self, t_us: np.ndarray) -> np.ndarray:
        """(N, 3) camera centres at ``t_us`` (N,) µs, world frame, m."""
        t = np.atleast_1d(np.asarray(t_us, np.float64)) * 1e-6
        return self.center + self._loop(t)[0] + _sines(t, self.pos_amp, self.pos_freq, self.pos_phase)

    def velocities(self, t_us: np.ndarray) -> np.ndarray:
        """(N, 3) linear velocities at ``t_us``, m/s (analytic derivative of :meth:`positions`)."""
        t = np.atleast_1d(np.asarray(t_us, np.float64)) * 1e-6
        return self._loop(t)[1] + _sines_rate(t, self.pos_amp, self.pos_freq, self.pos_phase)

    def rotations(self, t_us: np.ndarray) -> np.ndarray:
        """(N, 3, 3) camera-to-world rotations at ``t_us`` (N,) µs."""
        t = np.atleast_1d(np.asarray(t_us, np.float64)) * 1e-6
        if self.loop_omega != 0.0:
            vel = self._loop(t)[1]
            yaw = np.arctan2(vel[:, 1], vel[:, 0])
        else:
            yaw = np.full_like(t, self.yaw)
        base = look_rotation(yaw, np.full_like(t, self.pitch))
        return base @ so3_exp(_sines(t, self.rot_amp, self.rot_freq, self.rot_phase))

    def matrices(self, t_us: np.ndarray) -> np.ndarray:
        """(N, 4, 4) camera-to-world transforms at ``t_us`` (N,) µs."""
        rot = self.rotations(t_us)
        m = np.zeros((len(rot), 4, 4))
        m[:, :3, :3] = rot
        m[:, :3, 3] = self.positions(t_us)
        m[:, 3, 3] = 1.0
        return m

    def poses(self, t_us: np.ndarray) -> np.ndarray:
        """(N, 7) camera-to-world poses ``(tx, ty, tz, qx, qy, qz, qw)`` at ``t_us`` (N,) µs."""
        return np.concatenate([self.positions(t_us), matrix_to_quat(self.rotations(t_us))], axis=1)

    def sample(self, t_us: np.ndarray) -> Trajectory:
        """The trajectory at the given (strictly increasing) times as a :class:`~eventvo.Trajectory`."""
        t_us = np.asarray(t_us, np.int64)
        return Trajectory(t_us, self.poses(t_us))

    def summary(self) -> dict:
        """JSON-able parameters for sequence metadata."""
        def r(a):
            return np.round(np.asarray(a, np.float64), 6).tolist()

        return {
            "preset": self.preset, "center": r(self.center), "loop_axes": r(self.loop_axes),
            "loop_omega": float(self.loop_omega), "loop_phase": float(self.loop_phase),
            "yaw": float(self.yaw), "pitch": float(self.pitch),
            "pos_amp": r(self.pos_amp), "pos_freq": r(self.pos_freq), "pos_phase": r(self.pos_phase),
            "rot_amp": r(self.rot_amp), "rot_freq": r(self.rot_freq), "rot_phase": r(self.rot_phase),
        }


def _wobble(rng: np.random.Generator, amp: np.ndarray, freq: tuple[float, float]):
    """(3, K) amplitudes summing to ``amp`` (3,) per axis, log-uniform frequencies, uniform phases."""
    weights = rng.dirichlet(np.ones(NUM_SINES), size=3)
    lo, hi = np.log(max(freq[0], 1e-3)), np.log(max(freq[1], 1e-3))
    return (amp[:, None] * weights, np.exp(rng.uniform(lo, hi, (3, NUM_SINES))),
            rng.uniform(0, 2 * np.pi, (3, NUM_SINES)))


def _figure_eight_length(ax: float, ay: float) -> float:
    phi = np.linspace(0, 2 * np.pi, 2001)
    pts = np.stack([ax * np.sin(phi), 0.5 * ay * np.sin(2 * phi)], axis=1)
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def random_trajectory(preset: str, scene: Scene, rng: np.random.Generator) -> CameraTrajectory:
    """Draw one trajectory of ``preset`` that stays inside ``scene``'s free box at all times."""
    if preset not in PRESETS:
        raise ValueError(f"unknown motion preset {preset!r}; use one of {', '.join(PRESETS)}")
    p = PRESETS[preset]
    half = 0.5 * (scene.free_max - scene.free_min)
    mid = 0.5 * (scene.free_max + scene.free_min)
    amp = np.minimum(rng.uniform(*p.pos_amp_m, 3), 0.5 * half)
    room = half - amp
    pitch = np.deg2rad(rng.uniform(*p.pitch_deg))
    if scene.kind == "open":
        # Look slightly down so that the ground, not the sky, fills the lower part of the view.
        pitch -= np.deg2rad(10.0)
    if p.path == "loop":
        # The figure-eight spans +-ax along x and +-ay / 2 along y.
        loop_axes = room[:2] * rng.uniform(0.6, 1.0, 2) * np.array([1.0, 2.0])
        room = room - np.array([loop_axes[0], 0.5 * loop_axes[1], 0.0])
        length = _figure_eight_length(*loop_axes)
        omega = 2 * np.pi * rng.uniform(*p.speed_mps) / max(length, 1e-6)
        loop_phase = rng.uniform(0, 2 * np.pi)
    else:
        loop_axes, omega, loop_phase = np.zeros(2), 0.0, 0.0
    center = mid + rng.uniform(-1.0, 1.0, 3) * np.maximum(room, 0.0)
    rot_amp = np.deg2rad(rng.uniform(*p.rot_amp_deg, 3)) * np.array([1.0, 1.0, 0.5])
    pos = _wobble(rng, amp, p.pos_freq_hz)
    rot = _wobble(rng, rot_amp, p.rot_freq_hz)
    return CameraTrajectory(preset, center, loop_axes, omega, loop_phase, rng.uniform(-np.pi, np.pi), pitch,
                            *pos, *rot)


def sample_trajectory(
    preset: str,
    scene: Scene,
    calibration: Calibration,
    duration_s: float,
    rng: np.random.Generator,
    *,
    min_valid: float = 0.85,
    checks: int = 8,
    tries: int = 50,
) -> CameraTrajectory:
    """A random trajectory of ``preset`` whose views see surfaces, not sky, throughout.

    Renders depth at ``checks`` times over ``duration_s`` at quarter resolution and keeps the first
    draw where every view has at least ``min_valid`` of its pixels on a surface.

    Raises:
        EventvoError: when no draw in ``tries`` passes (a scene too open for the camera).
    """
    small = Calibration(
        max(1, calibration.width // 4), max(1, calibration.height // 4), calibration.fx / 4, calibration.fy / 4,
        (calibration.cx + 0.5) / 4 - 0.5, (calibration.cy + 0.5) / 4 - 0.5,
        calibration.distortion_model, calibration.distortion,
    )
    renderer = Renderer(scene, small)
    times = np.linspace(0.0, duration_s * 1e6, checks)
    for _ in range(tries):
        traj = random_trajectory(preset, scene, rng)
        if all(np.isfinite(renderer.render_depth(m)).mean() >= min_valid for m in traj.matrices(times)):
            return traj
    raise EventvoError(
        f"no {preset} trajectory in {tries} draws sees surfaces in >= {min_valid:.0%} of the view "
        f"throughout this {scene.kind} scene; try another seed"
    )
