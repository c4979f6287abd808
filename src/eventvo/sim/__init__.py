"""Event simulator: procedural textured scenes, smooth camera trajectories, ESIM-style events.

DEVO is trained on simulated events only; this package makes such data with ground-truth poses
and depth, from synthetic scenes (:func:`simulate_sequence`) or from TartanAir frames
(:func:`convert_tartanair`), into one self-describing HDF5 sequence format read back by
:func:`read_sequence`.
"""

from .esim import EventSimulator, SensorConfig, SensorParams, StepConfig, StepLog, crossing_events, simulate_events
from .render import RenderedFrame, Renderer
from .scene import Illumination, Scene, SceneConfig, generate_scene
from .sequence import (
    SimConfig,
    SimResult,
    SimSequence,
    draw_trajectory,
    read_sequence,
    simulate,
    simulate_many,
    simulate_sequence,
    write_ecd_sequence,
    write_sequence,
)
from .tartanair import TartanAirConfig, convert_tartanair, ned_to_camera, read_tartanair, simulate_tartanair
from .trajectories import PRESETS, CameraTrajectory, MotionPreset, random_trajectory, sample_trajectory

__all__ = [
    "PRESETS",
    "CameraTrajectory",
    "EventSimulator",
    "Illumination",
    "MotionPreset",
    "RenderedFrame",
    "Renderer",
    "Scene",
    "SceneConfig",
    "SensorConfig",
    "SensorParams",
    "SimConfig",
    "SimResult",
    "SimSequence",
    "StepConfig",
    "StepLog",
    "TartanAirConfig",
    "convert_tartanair",
    "crossing_events",
    "draw_trajectory",
    "generate_scene",
    "ned_to_camera",
    "random_trajectory",
    "read_sequence",
    "read_tartanair",
    "sample_trajectory",
    "simulate",
    "simulate_events",
    "simulate_many",
    "simulate_sequence",
    "simulate_tartanair",
    "write_ecd_sequence",
    "write_sequence",
]
