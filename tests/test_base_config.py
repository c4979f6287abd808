from dataclasses import dataclass, field

import pytest

from eventvo import ConfigError
from eventvo.config import from_dict, load_yaml, save_yaml


@dataclass
class Inner:
    a: int = 1
    b: tuple[int, ...] = (1, 2)


@dataclass
class Outer:
    name: str = "x"
    inner: Inner = field(default_factory=Inner)


def test_nested_round_trip(tmp_path):
    cfg = from_dict(Outer, {"name": "y", "inner": {"a": 5, "b": [3, 4]}})
    assert cfg == Outer("y", Inner(5, (3, 4)))
    save_yaml(cfg, tmp_path / "c.yaml")
    assert load_yaml(Outer, tmp_path / "c.yaml") == cfg


def test_unknown_key_is_error(tmp_path):
    with pytest.raises(ConfigError, match="unknown key.*typo.*valid keys: inner, name"):
        from_dict(Outer, {"typo": 1})
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match="bad.yaml: invalid YAML"):
        load_yaml(Outer, bad)


def test_base_key_overrides_the_named_file(tmp_path):
    """A file with ``base:`` changes single fields of its base, nested sections key by key,
    lists whole; the base path is relative to the file, and chains resolve."""
    (tmp_path / "a.yaml").write_text("name: a\ninner:\n  a: 3\n  b: [7, 8, 9]\n")
    sub = tmp_path / "stages"
    sub.mkdir()
    (sub / "b.yaml").write_text("base: ../a.yaml\ninner:\n  b: [1]\n")
    (sub / "c.yaml").write_text("base: b.yaml\nname: c\n")
    assert load_yaml(Outer, sub / "b.yaml") == Outer("a", Inner(3, (1,)))
    assert load_yaml(Outer, sub / "c.yaml") == Outer("c", Inner(3, (1,)))


@pytest.mark.parametrize("text, message", [
    ("base: missing.yaml\n", "base missing.yaml not found"),
    ("base: loop.yaml\n", "leads back"),
    ("base: 3\n", "base must be the path"),
])
def test_bad_base_is_config_error(tmp_path, text, message):
    (tmp_path / "loop.yaml").write_text("base: me.yaml\n")
    path = tmp_path / "me.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_yaml(Outer, path)
