"""Training configs: presets, YAML files, validation of values."""

from pathlib import Path

import pytest

from eventvo import ConfigError
from eventvo.config import from_dict, load_yaml, save_yaml
from eventvo.model import ModelConfig
from eventvo.train import PRESETS, TrainConfig, load_train_config

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_yaml_files_equal_presets(name):
    assert load_yaml(TrainConfig, CONFIGS / f"train_{name}.yaml") == TrainConfig.preset(name)
    assert load_train_config(CONFIGS / f"train_{name}.yaml") == load_train_config(name)


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("train_*.yaml")), ids=lambda p: p.name)
def test_every_training_yaml_loads(path):
    """The staged runs' files (pre-training, fine-tuning) stay loadable as the config grows."""
    cfg = load_train_config(path)
    assert cfg.unroll.revisions in ("ba", "direct")


def test_devo_preset_is_the_papers_training():
    cfg = TrainConfig.preset("devo")
    assert cfg == TrainConfig()
    assert cfg.model == ModelConfig.preset("devo") and cfg.patches_per_frame == 80
    assert (cfg.data.frames, cfg.unroll.iterations, cfg.unroll.init_frames, cfg.unroll.ba_iterations) == (15, 18, 8, 2)
    assert (cfg.loss.flow_weight, cfg.loss.pose_weight, cfg.loss.score_weight) == (0.1, 10.0, 0.05)
    assert (cfg.optim.lr, cfg.optim.weight_decay, cfg.optim.warmup, cfg.optim.clip) == (8e-5, 1e-6, 0.01, 10.0)
    assert cfg.optim.steps == 240_000 and cfg.loss.structure_only_steps == 1000
    assert cfg.augment.photometric_prob == 0.33


def test_compact_preset_runs_on_one_core():
    cfg = TrainConfig.preset("compact")
    assert cfg.model == ModelConfig.preset("compact")
    assert cfg.run.device == "cpu" and cfg.run.threads == 1 and cfg.run.workers == 0


def test_preset_is_a_copy():
    cfg = TrainConfig.preset("compact")
    cfg.data.frames = 3
    cfg.model.sampling.patches_per_frame = 4
    assert PRESETS["compact"].data.frames == 10 and PRESETS["compact"].model.sampling.patches_per_frame == 48


def test_yaml_round_trip(tmp_path):
    cfg = TrainConfig.preset("compact")
    save_yaml(cfg, tmp_path / "c.yaml")
    assert load_train_config(tmp_path / "c.yaml") == cfg


@pytest.mark.parametrize(
    "data, message",
    [
        ({"data": {"frames": 1}}, "data.frames must be >= 2"),
        ({"data": {"flow_min": 0.5, "flow_max": 0.1}}, "below data.flow_max"),
        ({"augment": {"crop": [8, 8]}}, "at least 16 px"),
        ({"augment": {"crop_mode": "corner"}}, "crop_mode"),
        ({"unroll": {"init_frames": 20}}, "cannot exceed data.frames"),
        ({"unroll": {"direct_far_rate": 0.3}}, "direct_far_rate applies only"),
        ({"unroll": {"revisions": "direct", "direct_far_rate": 1.5}}, "direct_far_rate must be in"),
        ({"loss": {"pose_weight": -1}}, "weights must be >= 0"),
        ({"optim": {"warmup": 1.5}}, "warmup in"),
        ({"run": {"precision": "fp16"}}, "run.precision"),
        ({"run": {"threads": 0}}, "run.threads"),
        ({"optim": {"learning_rate": 1}}, "unknown key"),
    ],
)
def test_bad_values_are_config_errors(data, message):
    with pytest.raises(ConfigError, match=message):
        from_dict(TrainConfig, data)


def test_unknown_preset_or_file():
    with pytest.raises(ConfigError, match="no such training config"):
        load_train_config("tiny")
    with pytest.raises(ConfigError, match="unknown training preset"):
        TrainConfig.preset("tiny")
