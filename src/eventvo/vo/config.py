"""Settings of the VO engine: the patch graph, keyframing, initialisation and input windows.

:class:`VOConfig`'s field defaults are the paper's setting (the official ``default.yaml``); the
named presets in :data:`PRESETS` change only what the paper changes per dataset (the keyframe
threshold, and EDS's half-length windows) plus ``cpu-fast``, the setting that goes with the
``compact`` network for real-time tracking on a 2-core CPU. The presets live here only;
:func:`load_vo_config` accepts a preset name or a YAML file that overrides single fields (write
one out with :func:`eventvo.config.save_yaml` to start from a preset).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from ..config import load_yaml
from ..errors import ConfigError
from ..events.voxel import NORMALIZATIONS
from ..model.config import SAMPLING_METHODS

#: Motion models of the pose given to a new frame: ``damped_linear`` (the previous relative
#: motion scaled by ``motion_damping``) or ``static`` (the previous pose).
MOTION_MODELS = ("damped_linear", "static")
#: How frames removed by the keyframe test get their final pose: relative to the interpolation of
#: both ``neighbours``, or to the ``previous`` frame only (DEVO); see :mod:`eventvo.vo.history`.
REMOVED_POSES = ("neighbours", "previous")
#: Rules of the tracker's bundle adjustment: ``official`` (those of DEVO's inference kernel, which
#: the official weights were evaluated with) or ``training`` (those of the training BA); see
#: :data:`eventvo.ba.OFFICIAL_INFERENCE_RULES` and :data:`eventvo.ba.TRAINING_RULES`.
BA_RULES = ("official", "training")


@dataclass
class VOConfig:
    """How the tracker builds and optimises its patch graph (defaults: the paper's setting).

    Attributes:
        patches_per_frame: patches extracted from every voxel grid (a multiple of 4 for the
            default pooled multinomial sampling on a 2x2 grid).
        removal_window: edges whose patch comes from a frame older than this many (key)frames are
            dropped.
        optimization_window: BA optimises the poses of the last this many frames.
        patch_lifetime: a patch is connected to the frames within this many frames of its own.
        keyframe_threshold: mean flow (px, 1/4 resolution) between frames n-5 and n-3 below which
            frame n-4 is removed.
        keyframe_beta: weight of the full flow in the keyframe test's flow, the rest going to the
            flow of the translation alone (0.5: DEVO's test; 0: parallax only).
        keyframe_index: the keyframe test looks at frames n-i-1 and n-i+1 and removes n-i.
        removed_pose: final pose of a removed frame, one of :data:`REMOVED_POSES`.
        motion_model: initial pose of a new frame, one of :data:`MOTION_MODELS`.
        motion_damping: factor on the last relative motion in the damped linear model.
        init_frames: frames collected before the first optimisation.
        init_updates: updates (each followed by BA) run once ``init_frames`` are collected.
        init_min_frames: when the stream ends before ``init_frames`` frames are collected, the
            first optimisation runs on the frames collected if they are at least this many (0:
            never, as the official tracker: a short clip of little motion then ends untracked).
        init_mirror: run the first optimisation a second time, from the first run's inverse
            depths in reverse order, and keep the second run when its poses rotate less than
            half as much (:data:`~eventvo.vo.tracker.MIRROR_ROTATION`) and its flow revisions are
            no larger (a translation, and a larger rotation with the camera
            moving the other way and the depths reversed, explain a short start's flow about
            equally well; docs/design.md, "Default front-end").
        motion_probe_px: before initialisation, a frame is kept only if the median predicted flow
            of the previous frame's patches into it exceeds this (px, 1/4 resolution).
        depth_init_frames: after initialisation, a new frame's patch inverse depths start at the
            median over this many previous frames.
        ba_iterations: Gauss-Newton iterations per update.
        ba_rules: which edges BA uses and how it keeps inverse depths in range, one of
            :data:`BA_RULES`.
        final_updates: updates run by :meth:`~eventvo.vo.Tracker.finish` when the stream ends, so
            that the newest frames (optimised only once or twice so far) converge like the others.
        ba_lambda: damping of the depth block of BA.
        normalization: voxel grid normalisation (``std``: the paper's inference default).
        min_nonzero: leading grids with a smaller fraction of non-zero voxels are skipped.
        empty_nonzero: once tracking, grids with a smaller fraction of non-zero voxels carry no
            usable signal: they are skipped and their poses interpolated.
        sampling: patch-selection method at inference (None: the network's own default).
        mixed_precision: run the network under fp16 autocast on CUDA (never on CPU).
        max_failures: consecutive failed updates (non-finite or diverged BA) after which the
            tracker re-initialises.
        max_step: an update diverged when BA moves a camera of its window further than this from
            the previous frame, in units of the median depth of the window's patches.
        crop_346: crop one column on each side of 346-pixel-wide sensors (as the paper does).
        window_ms: window length for inputs without image timestamps, ms; with
            ``window_events_per_px``, the shortest window at the recording's mean event rate.
        window_events_per_px: when > 0, recordings are cut into windows of this many events per
            sensor pixel, whether or not they have image timestamps (the window then follows the
            event rate: short when the scene moves fast, long when it moves slowly).
        min_windows: with ``window_events_per_px``, windows are made smaller if needed so that a
            short recording still gives at least this many (0: no minimum).
        window_scale: windows anchored at image timestamps last this fraction of the mean image
            interval (0.5 on EDS).
        hot_pixel_ratio: when > 0, :func:`~eventvo.vo.track_file` first drops the events of pixels
            with more than this many times (1 + the median count of their 3x3 neighbourhood) events
            over the recording (:func:`~eventvo.events.filters.isolated_hot_pixel_mask`).
    """

    patches_per_frame: int = 96
    removal_window: int = 22
    optimization_window: int = 10
    patch_lifetime: int = 13
    keyframe_threshold: float = 15.0
    keyframe_beta: float = 0.5
    keyframe_index: int = 4
    removed_pose: str = "previous"
    motion_model: str = "damped_linear"
    motion_damping: float = 0.5
    init_frames: int = 8
    init_updates: int = 12
    init_min_frames: int = 0
    init_mirror: bool = False
    motion_probe_px: float = 2.0
    depth_init_frames: int = 3
    ba_iterations: int = 2
    ba_rules: str = "official"
    final_updates: int = 12
    ba_lambda: float = 1e-4
    normalization: str = "std"
    min_nonzero: float = 0.02
    empty_nonzero: float = 1e-3
    sampling: str | None = None
    mixed_precision: bool = True
    max_failures: int = 3
    max_step: float = 10.0
    crop_346: bool = True
    window_ms: float = 50.0
    window_events_per_px: float = 0.0
    min_windows: int = 0
    window_scale: float = 1.0
    hot_pixel_ratio: float = 0.0

    def __post_init__(self) -> None:
        positive = ("patches_per_frame", "removal_window", "optimization_window", "patch_lifetime",
                    "init_frames", "depth_init_frames", "ba_iterations", "max_failures")
        for name in positive:
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        least = self.init_min_frames
        if not isinstance(least, int) or isinstance(least, bool) or least == 1 or not 0 <= least <= self.init_frames:
            raise ConfigError(
                f"init_min_frames must be 0 (off) or an integer in 2..init_frames ({self.init_frames}), got {least!r}"
            )
        for name in ("init_updates", "final_updates"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not self.hot_pixel_ratio >= 0:
            raise ConfigError(f"hot_pixel_ratio must be >= 0 (0: no hot-pixel filter), got {self.hot_pixel_ratio}")
        if self.keyframe_index < 1:
            raise ConfigError(f"keyframe_index must be >= 1, got {self.keyframe_index}")
        if self.init_frames < self.keyframe_index + 2:
            raise ConfigError(
                f"init_frames ({self.init_frames}) must be >= keyframe_index + 2 ({self.keyframe_index + 2}): "
                "the keyframe test needs frames n-keyframe_index-1 .. n-keyframe_index+1"
            )
        if self.removed_pose not in REMOVED_POSES:
            raise ConfigError(f"removed_pose: unknown rule {self.removed_pose!r}; choose one of {', '.join(REMOVED_POSES)}")
        if self.ba_rules not in BA_RULES:
            raise ConfigError(f"ba_rules: unknown rules {self.ba_rules!r}; choose one of {', '.join(BA_RULES)}")
        if self.motion_model not in MOTION_MODELS:
            raise ConfigError(f"motion_model: unknown model {self.motion_model!r}; choose one of {', '.join(MOTION_MODELS)}")
        if self.normalization not in NORMALIZATIONS:
            raise ConfigError(
                f"normalization: unknown method {self.normalization!r}; choose one of {', '.join(NORMALIZATIONS)}"
            )
        if self.sampling is not None and self.sampling not in SAMPLING_METHODS:
            raise ConfigError(f"sampling: unknown method {self.sampling!r}; choose one of {', '.join(SAMPLING_METHODS)}")
        if not self.max_step > 0:
            raise ConfigError(f"max_step must be positive, got {self.max_step}")
        for name in ("keyframe_threshold", "motion_probe_px", "ba_lambda", "min_nonzero", "empty_nonzero"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.keyframe_beta <= 1.0:
            raise ConfigError(f"keyframe_beta must lie in [0, 1], got {self.keyframe_beta}")
        if not 0.0 <= self.motion_damping <= 1.0:
            raise ConfigError(f"motion_damping must lie in [0, 1], got {self.motion_damping}")
        if not self.window_events_per_px >= 0 or not isinstance(self.min_windows, int) or self.min_windows < 0:
            raise ConfigError(f"window_events_per_px and min_windows must be >= 0, got {self.window_events_per_px} "
                              f"and {self.min_windows!r}")
        if not self.window_ms > 0 or not self.window_scale > 0:
            raise ConfigError(f"window_ms and window_scale must be positive, got {self.window_ms} and {self.window_scale}")

    @property
    def recent_frames(self) -> int:
        """Newest frames that always stay in the window (BA window, keyframe test, depth and
        motion priors), whether or not an edge still refers to them."""
        return max(self.optimization_window, self.keyframe_index + 2, self.depth_init_frames, 2) + 1

    @property
    def capacity(self) -> int:
        """Frames the tracker keeps in memory at most.

        A patch of frame s keeps edges to frames s - lifetime + 1 .. s + lifetime - 1 while s lies
        in the removal window, so no edge reaches further back than removal_window +
        patch_lifetime frames; two more hold the new frame and the gauge frame.
        """
        return max(self.removal_window + self.patch_lifetime + 2, self.recent_frames + 2, self.init_frames + 1)

    @classmethod
    def preset(cls, name: str) -> VOConfig:
        """A copy of the named preset (see :data:`PRESETS`)."""
        try:
            return dataclasses.replace(PRESETS[name])
        except KeyError:
            raise ConfigError(f"unknown VO config {name!r}; choose one of {', '.join(PRESETS)} or give a YAML file") from None


_PAPER = VOConfig()

#: Named settings. ``paper``: the paper's default (keyframe threshold 15, used on every dataset
#: not listed); ``rpg``, ``mvsec``, ``uzh-fpv``: keyframe threshold 5; ``eds``: 25 with windows
#: half the image interval; ``cpu-fast``: the compact network's CPU setting (24 patches per frame,
#: patch lifetime 8, removal window 10, optimisation window 8: a few thousand edges per update
#: instead of ~40,000, and still tolerant of the flow errors a network makes; see docs/design.md,
#: "VO engine"; with the training BA's rules and removed frames placed between both neighbours,
#: the setting its accuracy was measured with). All others follow the official tracker's BA and
#: removed-frame rules (``ba_rules: official``, ``removed_pose: previous``), except ``classical``:
#: the setting of the feature-track front-end that needs no weights
#: (:class:`~eventvo.vo.klt.KLTSource`): windows of 0.2 events per pixel (at least 10 ms at the
#: mean event rate, at least 30 per recording), keyframes kept from 2 px of flow, a motion probe of 0.25 px (a
#: short clip of slow motion must still collect its initial frames; one that ends with fewer than
#: ``init_frames`` frames is tracked from those it has, two at least), with the training BA rules and
#: removed frames between both neighbours, the rules its accuracy was measured with.
PRESETS: dict[str, VOConfig] = {
    "paper": _PAPER,
    "rpg": dataclasses.replace(_PAPER, keyframe_threshold=5.0),
    "mvsec": dataclasses.replace(_PAPER, keyframe_threshold=5.0),
    "uzh-fpv": dataclasses.replace(_PAPER, keyframe_threshold=5.0),
    "eds": dataclasses.replace(_PAPER, keyframe_threshold=25.0, window_scale=0.5),
    "cpu-fast": dataclasses.replace(
        _PAPER,
        patches_per_frame=24,
        removal_window=10,
        optimization_window=8,
        patch_lifetime=8,
        removed_pose="neighbours",
        ba_rules="training",
    ),
    "classical": dataclasses.replace(
        _PAPER,
        patches_per_frame=64,
        removal_window=12,
        optimization_window=8,
        patch_lifetime=10,
        keyframe_threshold=2.0,
        keyframe_beta=0.75,
        motion_probe_px=0.25,
        window_events_per_px=0.2,
        window_ms=10.0,
        min_windows=30,
        removed_pose="neighbours",
        ba_rules="training",
        hot_pixel_ratio=10.0,
        init_mirror=True,
        init_min_frames=2,
    ),
}


def load_vo_config(spec: str | Path) -> VOConfig:
    """A preset by name (``paper``, ``eds``, ...) or a YAML file of :class:`VOConfig` fields
    (fields it leaves out keep the paper's defaults)."""
    text = str(spec)
    if text in PRESETS:
        return VOConfig.preset(text)
    path = Path(spec)
    if path.suffix.lower() not in (".yaml", ".yml") and not path.exists():
        raise ConfigError(f"unknown VO config {text!r}; choose one of {', '.join(PRESETS)} or give a YAML file")
    return load_yaml(VOConfig, path)


__all__ = ["BA_RULES", "MOTION_MODELS", "PRESETS", "REMOVED_POSES", "VOConfig", "load_vo_config"]
