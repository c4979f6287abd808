"""ESIM-style event generation from log-intensity frames, with adaptive time steps.

Between two rendered frames each pixel's log intensity is taken as linear in time; every crossing
of the pixel's contrast threshold relative to its reference level emits an event at the exact
interpolated time and moves the reference by one threshold (several events per step where the
change spans several thresholds). Steps are adaptive: the next render time is chosen so that no
pixel changes by more than ``max_change`` thresholds, predicted from the last step's largest
per-pixel change rate; a render that overshoots is rejected and retried closer, so every accepted
step respects the bound unless it is already at ``dt_min_us``.

Sensor effects (:class:`SensorConfig`): independent ON / OFF thresholds per sequence, per-pixel
threshold mismatch, refractory period, leak (the reference drifts down, giving ON events), shot
noise, hot pixels and timestamp jitter. Every parameter may be a number or a (min, max) range drawn
uniformly per sequence by :meth:`SensorConfig.sample`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..events.container import EventArray
from ..kernels.sim import crossing_events, max_change

Range = float | tuple[float, float]

#: Smallest threshold a pixel can get from mismatch, log units.
MIN_THRESHOLD = 0.01
_NEVER = np.int64(-(1 << 62))
_NO_SURFACE = np.zeros(0, np.int32)


@dataclass(frozen=True)
class SensorConfig:
    """Event sensor model; a (min, max) pair means "draw uniformly per sequence".

    Attributes:
        contrast_pos, contrast_neg: ON and OFF contrast thresholds, log units (drawn independently;
            the paper draws both from U(0.16, 0.34)).
        mismatch_sigma: standard deviation of the per-pixel threshold around its nominal, log units.
        refractory_us: after an event a pixel emits nothing for this long, µs (its reference still
            follows the signal, as in ESIM).
        shot_noise_hz: rate of spurious events per pixel (either polarity, Poisson), Hz.
        leak_hz: rate of leak ON events per pixel of a static scene, Hz.
        hot_pixel_fraction: fraction of pixels that fire continuously.
        hot_pixel_hz: rate of each hot pixel, Hz.
        jitter_us: standard deviation of Gaussian timestamp noise, µs.
        log_eps: ``eps`` of ``log(I + eps)`` applied by the renderer (intensity in [0, 1]).
    """

    contrast_pos: Range = (0.16, 0.34)
    contrast_neg: Range = (0.16, 0.34)
    mismatch_sigma: Range = 0.02
    refractory_us: Range = 0.0
    shot_noise_hz: Range = 0.0
    leak_hz: Range = 0.0
    hot_pixel_fraction: Range = 0.0
    hot_pixel_hz: Range = 200.0
    jitter_us: Range = 0.0
    log_eps: float = 1e-3

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, list | tuple):
                if len(v) != 2 or not all(isinstance(x, int | float) for x in v):
                    raise ValueError(f"{f.name} must be a number or a [min, max] pair, got {v!r}")
                v = (float(v[0]), float(v[1]))
                object.__setattr__(self, f.name, v)
            lo, hi = (v, v) if not isinstance(v, tuple) else v
            if not (np.isfinite(lo) and np.isfinite(hi)) or lo > hi or lo < 0:
                raise ValueError(f"{f.name} must be >= 0 (and min <= max), got {v!r}")
        for name in ("contrast_pos", "contrast_neg"):
            v = getattr(self, name)
            if (v[0] if isinstance(v, tuple) else v) < MIN_THRESHOLD:
                raise ValueError(f"{name} must be >= {MIN_THRESHOLD}, got {v!r}")
        if not 0.0 <= (self.hot_pixel_fraction[1] if isinstance(self.hot_pixel_fraction, tuple)
                       else self.hot_pixel_fraction) <= 1.0:
            raise ValueError("hot_pixel_fraction must lie in [0, 1]")
        if self.log_eps <= 0:
            raise ValueError(f"log_eps must be > 0, got {self.log_eps}")

    def sample(self, rng: np.random.Generator) -> "SensorParams":
        """Concrete parameters for one sequence (ranges drawn uniformly, in field order)."""
        values = {}
        for f in dataclasses.fields(SensorParams):
            v = getattr(self, f.name)
            values[f.name] = float(rng.uniform(*v)) if isinstance(v, tuple) else float(v)
        return SensorParams(**values)


@dataclass(frozen=True)
class SensorParams:
    """The sensor of one sequence: :class:`SensorConfig` with every range drawn (same units)."""

    contrast_pos: float
    contrast_neg: float
    mismatch_sigma: float
    refractory_us: float
    shot_noise_hz: float
    leak_hz: float
    hot_pixel_fraction: float
    hot_pixel_hz: float
    jitter_us: float
    log_eps: float

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class StepConfig:
    """Adaptive render steps.

    Attributes:
        max_change: largest per-pixel log-intensity change per step, in thresholds of that pixel.
        dt_min_us, dt_max_us: bounds of a step, µs.
    """

    max_change: float = 1.0 / 3.0
    dt_min_us: int = 200
    dt_max_us: int = 20_000

    def __post_init__(self) -> None:
        if not 0 < self.max_change <= 1:
            raise ValueError(f"max_change must lie in (0, 1], got {self.max_change}")
        if not 1 <= self.dt_min_us <= self.dt_max_us:
            raise ValueError(f"need 1 <= dt_min_us <= dt_max_us, got {self.dt_min_us}, {self.dt_max_us}")


class EventSimulator:
    """Per-pixel sensor state; turns successive log-intensity frames into events.

    Args:
        params: the sensor.
        log_intensity: (H, W) first frame, at ``t_us``.
        t_us: its time, µs.
        rng: draws the mismatch, hot pixels, initial leak phases and the noise events.
    """

    def __init__(self, params: SensorParams, log_intensity: np.ndarray, t_us: int, rng: np.random.Generator):
        self.params = params
        self.height, self.width = log_intensity.shape
        n = self.height * self.width
        self.rng = rng
        sig = params.mismatch_sigma
        self.cp = np.maximum(params.contrast_pos + sig * rng.standard_normal(n), MIN_THRESHOLD)
        self.cn = np.maximum(params.contrast_neg + sig * rng.standard_normal(n), MIN_THRESHOLD)
        self.ref = log_intensity.ravel().astype(np.float64)
        if params.leak_hz > 0:
            # Random leak phases: a static sensor's pixels do not all fire at the same instant.
            self.ref -= rng.uniform(0.0, 1.0, n) * self.cp
        self.last_t = np.full(n, _NEVER, np.int64)
        n_hot = int(round(params.hot_pixel_fraction * n))
        self.hot = np.sort(rng.choice(n, size=n_hot, replace=False)) if n_hot else np.zeros(0, np.int64)
        self.hot_p = np.where(rng.uniform(size=n_hot) < 0.5, -1, 1).astype(np.int8)
        self.frame = log_intensity.ravel().copy()
        self.t = int(t_us)

    def change(self, log_intensity: np.ndarray, surface0: np.ndarray | None = None,
               surface1: np.ndarray | None = None) -> float:
        """Largest per-pixel change from the last frame to ``log_intensity``, in thresholds.

        ``surface0``, ``surface1``: (H, W) surface ids of the last and the new frame (see
        :class:`~eventvo.sim.render.RenderedFrame`); pixels where they differ are left out.
        """
        if surface0 is None or surface1 is None:
            surface0 = surface1 = _NO_SURFACE
        return float(max_change(self.frame, log_intensity.ravel(), self.cp, self.cn, surface0.ravel(),
                                surface1.ravel()))

    def _noise(self, t0: int, t1: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Shot-noise and hot-pixel events in (t0, t1]: pixel, t, p (unsorted)."""
        rng, prm = self.rng, self.params
        dt_s = (t1 - t0) * 1e-6
        n_pix = self.height * self.width
        n_shot = int(rng.poisson(prm.shot_noise_hz * n_pix * dt_s)) if prm.shot_noise_hz > 0 else 0
        pix = [rng.integers(0, n_pix, n_shot)]
        pol = [np.where(rng.uniform(size=n_shot) < 0.5, -1, 1).astype(np.int8)]
        if len(self.hot) and prm.hot_pixel_hz > 0:
            counts = rng.poisson(prm.hot_pixel_hz * dt_s, len(self.hot))
            pix.append(np.repeat(self.hot, counts))
            pol.append(np.repeat(self.hot_p, counts))
        pix = np.concatenate(pix).astype(np.int64)
        ts = rng.integers(t0 + 1, t1 + 1, len(pix)).astype(np.int64)
        return pix, ts, np.concatenate(pol)

    def step(self, log_intensity: np.ndarray, t_us: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Events in (t, t_us] for the frame ``log_intensity`` (H, W) at ``t_us``.

        Returns:
            pixel (N,) int64 (row-major index), t (N,) int64 µs, p (N,) int8, sorted by time.
        """
        t_us = int(t_us)
        if t_us <= self.t:
            raise ValueError(f"frames must advance in time: {t_us} <= {self.t}")
        frame = log_intensity.ravel()
        prm = self.params
        drift = self.cp * (prm.leak_hz * (t_us - self.t) * 1e-6)
        pix, ts, pol = crossing_events(self.frame, frame, self.t, t_us, self.ref, drift, self.cp, self.cn,
                                       self.last_t, int(round(prm.refractory_us)))
        if prm.shot_noise_hz > 0 or len(self.hot):
            npix, nts, npol = self._noise(self.t, t_us)
            pix, ts, pol = np.concatenate([pix, npix]), np.concatenate([ts, nts]), np.concatenate([pol, npol])
            order = np.argsort(ts, kind="stable")
            pix, ts, pol = pix[order], ts[order], pol[order]
        self.frame = frame.copy()
        self.t = t_us
        return pix, ts, pol


@dataclass(frozen=True, eq=False)
class StepLog:
    """What the adaptive stepping did.

    Attributes:
        t: (K,) int64 accepted render times, µs, the first being the start.
        change: (K - 1,) float64 largest per-pixel change of each accepted step, in thresholds.
        rejected: renders thrown away because they overshot the bound.
    """

    t: np.ndarray
    change: np.ndarray
    rejected: int

    @property
    def renders(self) -> int:
        return len(self.t) + self.rejected


def jitter_timestamps(t: np.ndarray, sigma_us: float, rng: np.random.Generator, t_min: int, t_max: int) -> np.ndarray:
    """``t`` plus rounded Gaussian noise of ``sigma_us``, clipped to [t_min, t_max] (not sorted)."""
    noise = np.round(rng.normal(0.0, sigma_us, len(t))).astype(np.int64)
    return np.clip(t + noise, t_min, t_max)


def simulate_events(
    render: Callable[[int], Any],
    t_start_us: int,
    t_end_us: int,
    params: SensorParams,
    rng: np.random.Generator,
    *,
    stepping: StepConfig = StepConfig(),
    must_hit: np.ndarray | None = None,
    on_step: Callable[[int, Any], None] | None = None,
    progress: Callable[[int], None] | None = None,
) -> tuple[EventArray, StepLog]:
    """Events of a scene over [t_start_us, t_end_us], rendering where the adaptive steps ask.

    Args:
        render: ``render(t_us) -> frame``, deterministic in ``t_us``; ``frame.log_intensity`` is the
            (H, W) log intensity and ``frame.surface`` None or (H, W) surface ids (pixels whose
            surface changes are exempt from the step bound, see :meth:`EventSimulator.change`).
        t_start_us, t_end_us: time span, µs.
        params: the sensor.
        rng: noise and mismatch draws (the result is a deterministic function of its state).
        stepping: the adaptive step bounds.
        must_hit: sorted times (µs) at which a step must end (for example depth-map times).
        on_step: called as ``on_step(t_us, frame)`` for the start and every accepted step.
        progress: called with the time reached after each accepted step.

    Returns:
        the events (time-sorted, raw uint16 coordinates) and the step log.
    """
    t_start_us, t_end_us = int(t_start_us), int(t_end_us)
    if t_end_us <= t_start_us:
        raise ValueError(f"empty time span [{t_start_us}, {t_end_us}]")
    hits = np.unique(np.asarray([] if must_hit is None else must_hit, np.int64))
    hits = hits[(hits > t_start_us) & (hits < t_end_us)]
    frame = render(t_start_us)
    if on_step is not None:
        on_step(t_start_us, frame)
    sim = EventSimulator(params, frame.log_intensity, t_start_us, rng)
    chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    times, changes = [t_start_us], []
    rejected = 0
    t = t_start_us
    dt = stepping.dt_min_us
    k = 0
    while t < t_end_us:
        while k < len(hits) and hits[k] <= t:
            k += 1
        limit = min(t_end_us, int(hits[k]) if k < len(hits) else t_end_us)
        t_next = min(t + dt, limit)
        new = render(t_next)
        change = sim.change(new.log_intensity, frame.surface, new.surface)
        step = t_next - t
        if change > stepping.max_change and step > stepping.dt_min_us:
            rejected += 1
            dt = max(stepping.dt_min_us, min(step - 1, int(step * 0.9 * stepping.max_change / change)))
            continue
        chunks.append(sim.step(new.log_intensity, t_next))
        frame = new
        if on_step is not None:
            on_step(t_next, frame)
        times.append(t_next)
        changes.append(change)
        t = t_next
        if progress is not None:
            progress(t)
        # Aim at 80 % of the bound from the last rate; grow at most 2x per step.
        ideal = step * 0.8 * stepping.max_change / change if change > 0 else float(stepping.dt_max_us)
        dt = int(np.clip(min(ideal, 2.0 * max(step, dt)), stepping.dt_min_us, stepping.dt_max_us))
    h, w = sim.height, sim.width
    pix = np.concatenate([c[0] for c in chunks])
    ts = np.concatenate([c[1] for c in chunks])
    pol = np.concatenate([c[2] for c in chunks])
    if params.jitter_us > 0:
        ts = jitter_timestamps(ts, params.jitter_us, rng, t_start_us, t_end_us)
        order = np.argsort(ts, kind="stable")
        pix, ts, pol = pix[order], ts[order], pol[order]
    events = EventArray((pix % w).astype(np.uint16), (pix // w).astype(np.uint16), ts, pol, h, w)
    return events, StepLog(np.asarray(times, np.int64), np.asarray(changes, np.float64), rejected)
