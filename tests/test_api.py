"""The top-level API: every exported name resolves, and importing it stays light."""

import subprocess
import sys

import h5py
import numpy as np
import pytest

import eventvo
import eventvo.events


@pytest.mark.parametrize("module", [eventvo, eventvo.events], ids=lambda m: m.__name__)
def test_every_exported_name_resolves(module):
    for name in module.__all__:
        assert getattr(module, name) is not None, name
    assert set(module.__all__) <= set(dir(module))
    with pytest.raises(AttributeError, match="no attribute 'absent'"):
        module.absent  # noqa: B018


def test_top_level_names_are_the_defining_modules_objects():
    from eventvo.events.formats import open_recording
    from eventvo.vo import Tracker, VOConfig, load_model, track_file

    assert eventvo.open_recording is open_recording
    assert (eventvo.Tracker, eventvo.VOConfig, eventvo.load_model, eventvo.track_file) == (
        Tracker, VOConfig, load_model, track_file)


@pytest.mark.parametrize("args, unloaded", [
    (None, ("torch", "numba")),
    (["--version"], ("torch", "numba")),
    (["--help"], ("torch", "numba")),
    (["info", "{tmp}/events.txt"], ("torch",)),  # the text parser is a numba kernel
    (["info", "{tmp}/events.h5"], ("torch", "numba")),
])
def test_light_paths_do_not_load_torch(args, unloaded, tmp_path):
    """``import eventvo``, ``eventvo --help``/``--version`` and ``eventvo info`` start without
    torch (and, but for the text parser, without numba)."""
    n = 100
    (tmp_path / "events.txt").write_text("".join(f"{i * 1e-4:.6f} {i % 7} {i % 5} {i % 2}\n" for i in range(n)))
    with h5py.File(tmp_path / "events.h5", "w") as f:
        for key, values in (("x", np.arange(n) % 7), ("y", np.arange(n) % 5), ("t", np.arange(n) * 100),
                            ("p", np.arange(n) % 2)):
            f[f"events/{key}"] = values
    run = "" if args is None else (
        "import contextlib, io\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    try:\n"
        f"        assert eventvo.cli.main({[a.format(tmp=tmp_path) for a in args]!r}) == 0\n"
        "    except SystemExit as exc:\n"
        "        assert exc.code == 0\n"
    )
    code = f"import sys\nimport eventvo, eventvo.cli\n{run}assert not {{*{unloaded!r}}} & set(sys.modules), sorted(sys.modules)\n"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
