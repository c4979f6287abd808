"""VO settings: presets, their YAML files, validation."""

from __future__ import annotations

import dataclasses

import pytest

from eventvo import ConfigError
from eventvo.config import load_yaml, save_yaml
from eventvo.vo import PRESETS, VOConfig, load_vo_config


def test_paper_defaults():
    c = VOConfig()
    assert (c.patches_per_frame, c.removal_window, c.optimization_window, c.patch_lifetime) == (96, 22, 10, 13)
    assert (c.keyframe_threshold, c.keyframe_index, c.motion_model, c.motion_damping) == (15.0, 4, "damped_linear", 0.5)
    assert (c.init_frames, c.init_updates, c.motion_probe_px, c.min_nonzero) == (8, 12, 2.0, 0.02)
    assert (c.ba_iterations, c.ba_lambda, c.normalization) == (2, 1e-4, "std")
    # the official tracker's BA and removed-frame rules
    assert (c.ba_rules, c.removed_pose) == ("official", "previous")
    assert c.keyframe_beta == 0.5  # DEVO's keyframe test: half the full flow, half the translation's


def test_per_dataset_presets():
    assert PRESETS["paper"] == VOConfig()
    for name in ("rpg", "mvsec", "uzh-fpv"):
        assert PRESETS[name] == dataclasses.replace(VOConfig(), keyframe_threshold=5.0)
    assert PRESETS["eds"] == dataclasses.replace(VOConfig(), keyframe_threshold=25.0, window_scale=0.5)
    fast = PRESETS["cpu-fast"]
    assert fast.patches_per_frame % 4 == 0 and fast.capacity < VOConfig().capacity
    assert (fast.ba_rules, fast.removed_pose) == ("training", "neighbours")


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_round_trip_through_yaml(name, tmp_path):
    path = tmp_path / f"{name}.yaml"
    save_yaml(PRESETS[name], path)
    assert load_yaml(VOConfig, path) == PRESETS[name]
    assert load_vo_config(path) == load_vo_config(name) == PRESETS[name]


def test_presets_are_copies():
    a = VOConfig.preset("cpu-fast")
    a.patches_per_frame = 4
    assert PRESETS["cpu-fast"].patches_per_frame == 24


def test_yaml_overrides_fields(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("keyframe_threshold: 7.5\nwindow_ms: 20\n")
    assert load_vo_config(path) == dataclasses.replace(VOConfig(), keyframe_threshold=7.5, window_ms=20)
    save_yaml(PRESETS["eds"], path)
    assert load_vo_config(path) == PRESETS["eds"]


@pytest.mark.parametrize("bad", [
    {"patch_lifetime": 0}, {"motion_model": "constant"}, {"normalization": "max"}, {"sampling": "best"},
    {"init_frames": 4}, {"motion_damping": 1.5}, {"removed_pose": "nearest"}, {"ba_rules": "fast"}, {"window_ms": 0},
    {"patches_per_frame": 2.5}, {"max_step": -1}, {"final_updates": -1}, {"keyframe_beta": 1.5},
    {"keyframe_beta": -0.1}, {"init_min_frames": 1}, {"init_min_frames": 9}, {"init_min_frames": -2},
    {"init_min_frames": 2.5},
])
def test_invalid_values_are_config_errors(bad):
    with pytest.raises(ConfigError):
        VOConfig(**bad)


def test_unknown_names_and_keys(tmp_path):
    with pytest.raises(ConfigError, match="unknown VO config 'fastest'"):
        load_vo_config("fastest")
    path = tmp_path / "typo.yaml"
    path.write_text("keyframe_treshold: 5\n")
    with pytest.raises(ConfigError, match="keyframe_treshold"):
        load_vo_config(path)
    with pytest.raises(ConfigError, match="cannot read"):
        load_vo_config(tmp_path / "absent.yaml")


def test_default_config_follows_the_network_size(tmp_path):
    from eventvo import CheckpointError
    from eventvo.model import DEVONet, ModelConfig, save_checkpoint
    from eventvo.vo import default_config_name, load_model

    assert default_config_name(DEVONet(ModelConfig.preset("devo"))) == "paper"
    compact = DEVONet(ModelConfig.preset("compact"))
    assert default_config_name(compact) == "cpu-fast"
    save_checkpoint(tmp_path / "c.pt", compact)
    model, _ = load_model(tmp_path / "c.pt")
    assert model.config == compact.config and not model.training
    with pytest.raises(CheckpointError, match="absent.pt"):
        load_model(tmp_path / "absent.pt")
