import dataclasses

import pytest
import torch

from eventvo import CheckpointError
from eventvo.model import DEVONet, ModelConfig, SamplingConfig, infer_config, load_checkpoint, save_checkpoint


@pytest.fixture(scope="module")
def devo_state():
    torch.manual_seed(0)
    return DEVONet(ModelConfig.preset("devo")).state_dict()


def assert_same_weights(model, state):
    got = model.state_dict()
    assert list(got) == list(state)
    for k, v in state.items():
        assert torch.equal(got[k], v), k


def test_official_ddp_layout(tmp_path, devo_state):
    path = tmp_path / "DEVO.pth"
    raw = {f"module.{k}": v for k, v in devo_state.items()}
    raw["module.update.lmbda"] = torch.tensor([1e-4])
    torch.save(raw, path)
    model, meta = load_checkpoint(path)
    assert_same_weights(model, devo_state)
    assert meta == {"source": "official", "layout": "state_dict", "ignored_keys": ["update.lmbda"]}
    assert model.config == ModelConfig.preset("devo")
    assert not model.training


def test_official_model_state_dict_layout(tmp_path, devo_state):
    path = tmp_path / "devo.pth"
    torch.save({"model_state_dict": devo_state, "steps": 240000}, path)
    model, meta = load_checkpoint(path)
    assert_same_weights(model, devo_state)
    assert meta["layout"] == "model_state_dict" and meta["ignored_keys"] == []


def test_size_is_inferred_from_shapes(tmp_path):
    cfg = ModelConfig.preset("compact")
    state = DEVONet(cfg).state_dict()
    path = tmp_path / "small.pth"
    torch.save({f"module.{k}": v for k, v in state.items()}, path)
    model, _ = load_checkpoint(path)
    for name in ("encoder_dim", "matching_dim", "context_dim", "scorer_dims", "bins", "corr_radius"):
        assert getattr(model.config, name) == getattr(cfg, name)
    assert_same_weights(model, state)
    assert infer_config(state).context_dim == cfg.context_dim


def test_eventvo_round_trip(tmp_path):
    cfg = dataclasses.replace(
        ModelConfig.preset("compact"), sampling=SamplingConfig(method="top_p", patches_per_frame=32, shift_quirk=False)
    )
    model = DEVONet(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    path = tmp_path / "ours.pt"
    save_checkpoint(path, model, {"trained_on": ["tartanair"], "steps": 10}, {"optimizer": opt.state_dict(), "step": 10})
    loaded, meta = load_checkpoint(path)
    assert loaded.config == cfg
    assert_same_weights(loaded, model.state_dict())
    assert meta["trained_on"] == ["tartanair"] and meta["steps"] == 10
    assert meta["training"]["step"] == 10
    opt.load_state_dict(meta["training"]["optimizer"])


def test_save_rejects_unloadable_metadata(tmp_path):
    model = DEVONet(ModelConfig.preset("compact"))
    with pytest.raises(TypeError, match="metadata.*object"):
        save_checkpoint(tmp_path / "x.pt", model, {"bad": object()})
    assert not (tmp_path / "x.pt").exists()


def test_mismatched_checkpoint_errors_are_clear(tmp_path, devo_state):
    state = dict(devo_state)
    del state["update.d.1.bias"]
    state["update.extra.weight"] = torch.zeros(3)
    state["patchify.inet.conv1.weight"] = torch.zeros(32, 4, 7, 7)
    path = tmp_path / "bad.pth"
    torch.save(state, path)
    with pytest.raises(CheckpointError) as info:
        load_checkpoint(path)
    msg = str(info.value)
    assert msg.startswith(str(path))
    assert "missing 1: update.d.1.bias" in msg
    assert "unexpected 1: update.extra.weight" in msg
    assert "patchify.inet.conv1.weight (32, 4, 7, 7) in the file, (32, 5, 7, 7) in the network" in msg


def test_missing_scorer_suggests_a_config(tmp_path, devo_state):
    path = tmp_path / "noscorer.pth"
    torch.save({k: v for k, v in devo_state.items() if not k.startswith("patchify.scorer")}, path)
    with pytest.raises(CheckpointError, match="score_map 'gradient' or 'none'"):
        load_checkpoint(path)
    model, _ = load_checkpoint(path, config=dataclasses.replace(ModelConfig(), score_map="gradient"))
    assert model.patchify.scorer is None


def test_unreadable_files(tmp_path):
    corrupt = tmp_path / "corrupt.pth"
    corrupt.write_bytes(b"\x00not a checkpoint at all" * 10)
    with pytest.raises(CheckpointError, match=r"corrupt.pth: not a PyTorch checkpoint \(neither"):
        load_checkpoint(corrupt)
    cut = tmp_path / "cut.pth"  # the start of a real checkpoint: its signature, then nothing usable
    torch.save({"a": torch.zeros(1000)}, cut)
    cut.write_bytes(cut.read_bytes()[:200])
    with pytest.raises(CheckpointError, match=r"cut.pth: not a PyTorch checkpoint or corrupt") as exc:
        load_checkpoint(cut)
    assert "weights_only" not in str(exc.value)
    with pytest.raises(CheckpointError, match=r"missing.pth: cannot read checkpoint"):
        load_checkpoint(tmp_path / "missing.pth")
    other = tmp_path / "list.pth"
    torch.save([1, 2, 3], other)
    with pytest.raises(CheckpointError, match=r"list.pth: not a DEVO checkpoint \(holds a list"):
        load_checkpoint(other)
    junk = tmp_path / "junk.pth"
    torch.save({"a": 1}, junk)
    with pytest.raises(CheckpointError, match="junk.pth: not a DEVO checkpoint"):
        load_checkpoint(junk)


class Opaque:
    pass


def test_pickled_objects_need_trust(tmp_path, devo_state):
    path = tmp_path / "pickled.pth"
    torch.save({"model_state_dict": devo_state, "args": Opaque()}, path)
    with pytest.raises(CheckpointError, match="pickled.pth: the file pickles objects other than tensors"):
        load_checkpoint(path)
    model, _ = load_checkpoint(path, trusted=True)
    assert_same_weights(model, devo_state)
