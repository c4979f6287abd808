"""Tiny simulated sequences and a tiny training configuration shared by the training tests."""

from pathlib import Path

import pytest

from eventvo.sim import SimConfig, simulate_sequence

from train_fixtures import tiny_train_config


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory) -> Path:
    """Two 1 s, 64x48 simulated sequences (21 depth maps each) in one folder."""
    folder = tmp_path_factory.mktemp("train_data")
    for seed, preset in enumerate(("slow_handheld", "fast_handheld")):
        simulate_sequence(SimConfig(preset=preset, resolution=(64, 48), duration_s=1.0, seed=seed), folder)
    return folder


@pytest.fixture
def tiny_config():
    """``tiny_config(data, out, **sections)``: :func:`train_fixtures.tiny_train_config`."""
    return tiny_train_config
