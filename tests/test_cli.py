import subprocess
import sys

from eventvo.cli import main


def test_version_and_help(capsys):
    try:
        main(["--version"])
    except SystemExit as exc:
        assert exc.code == 0
    assert "eventvo" in capsys.readouterr().out


def test_usage_error_is_one_line(capsys):
    try:
        main(["no-such-command"])
    except SystemExit as exc:
        assert exc.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "invalid choice" in err


def test_missing_input_is_one_line_error(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "eventvo.cli", "info", str(tmp_path / "missing.h5")],
        capture_output=True, text=True,
    )
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1
    assert "missing.h5" in r.stderr and "Traceback" not in r.stderr


def _write_small_h5(path, with_calib=True):
    import numpy as np

    from eventvo import Calibration, EventArray
    from eventvo.events.formats import write_h5

    rng = np.random.default_rng(0)
    n = 20_000
    ev = EventArray.from_arrays(
        rng.integers(0, 64, n), rng.integers(0, 48, n), np.sort(rng.integers(0, 400_000, n)), rng.integers(0, 2, n), 48, 64
    )
    calib = Calibration(64, 48, 50.0, 50.0, 32.0, 24.0) if with_calib else None
    write_h5(path, ev, calibration=calib)
    return ev


def test_info_describes_file(tmp_path, capsys):
    f = tmp_path / "seq.h5"
    _write_small_h5(f)
    assert main(["info", str(f)]) == 0
    out = capsys.readouterr().out
    assert "20,000" in out and "64x48" in out and "fx=50" in out


def test_show_writes_png_and_rejects_empty_window(tmp_path, capsys):
    f = tmp_path / "seq.h5"
    _write_small_h5(f)
    png = tmp_path / "view.png"
    assert main(["show", str(f), "--out", str(png), "--window-ms", "20"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = tmp_path / "none.png"
    assert main(["show", str(f), "--out", str(bad), "--t0", "100"]) == 2
    assert "no events" in capsys.readouterr().err
    assert not bad.exists()


def test_show_scale_ignores_hot_pixels_and_missing_folder_is_a_user_error(tmp_path, capsys):
    import numpy as np

    from eventvo.cli import colour_limit

    frame = np.zeros((48, 64))
    rng = np.random.default_rng(0)
    frame[rng.integers(0, 48, 800), rng.integers(0, 64, 800)] = rng.choice([-1.0, 1.0], 800)
    frame[:2, :3] = 55.0  # six hot pixels
    assert colour_limit(frame) == 1.0
    assert colour_limit(np.zeros(5)) == 1.0
    f = tmp_path / "seq.h5"
    _write_small_h5(f)
    assert main(["show", str(f), "--out", str(tmp_path / "missing" / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and "internal" not in err


def test_run_on_a_recording_of_nothing_but_hot_pixels_is_one_clear_line(tmp_path, capsys):
    import numpy as np

    from eventvo import Calibration, EventArray
    from eventvo.events.formats import write_h5

    # two pixels firing all the time on an otherwise dark sensor: nothing is left to track
    t = np.arange(0, 400_000, 50, dtype=np.int64)
    x = np.where(np.arange(t.size) % 2 == 0, 10, 40)
    ev = EventArray.from_arrays(x, np.full(t.size, 20), t, np.ones(t.size, np.int64), 48, 64)
    f = tmp_path / "hot.h5"
    write_h5(f, ev, calibration=Calibration(64, 48, 50.0, 50.0, 32.0, 24.0))
    out = tmp_path / "traj.txt"
    assert main(["run", str(f), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "hot.h5" in err[0] and "only events of hot pixels" in err[0]
    assert not out.exists()


def test_info_gives_units_and_warns_when_ground_truth_barely_overlaps(tmp_path, capsys):
    import numpy as np

    from eventvo import EventArray, Trajectory
    from eventvo.events.formats import write_h5

    rng = np.random.default_rng(0)
    n = 5000
    ev = EventArray.from_arrays(rng.integers(0, 64, n), rng.integers(0, 48, n), np.sort(rng.integers(0, 1_000_000, n)),
                                rng.integers(0, 2, n), 48, 64)
    gt = Trajectory.from_arrays(np.arange(900_000, 1_100_000, 10_000), np.c_[np.zeros((20, 6)), np.ones(20)])
    f = tmp_path / "seq.h5"
    write_h5(f, ev, groundtruth=gt)
    assert main(["info", str(f)]) == 0
    out = capsys.readouterr().out
    assert "path 0.00 m" in out and "the ground truth covers 10% of the events, the events 53% of" in out


def test_simulate_both_prints_both_outputs(tmp_path, capsys):
    out = tmp_path / "sim"
    assert main(["simulate", str(out), "--format", "both", "--duration", "0.05", "--resolution", "32x24"]) == 0
    lines = capsys.readouterr().out.split()
    assert len(lines) == 2 and lines[0].endswith(".h5") and lines[1] == lines[0][:-3]
    assert all(__import__("pathlib").Path(p).exists() for p in lines)


def test_cold_numba_cache_is_announced_once(tmp_path, monkeypatch, capsys):
    import eventvo.cli as cli

    (tmp_path / "kern_mod.py").write_text(
        "import numba\n\n@numba.njit(cache=True)\ndef twice(x):\n    return 2 * x\n\n\n"
        "@numba.njit(cache=True)\ndef never_called(x):\n    return x\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(cli, "_NOTED", [])
    import kern_mod

    assert cli.note_kernel_compilation(["kern_mod"]) == 1
    assert "compiling the numba kernels" in capsys.readouterr().err
    assert kern_mod.twice(3) == 6  # compiles and writes the cache
    assert cli.note_kernel_compilation(["kern_mod"]) == 0  # warm, although never_called has no cache
    monkeypatch.setattr(cli, "_NOTED", [])
    assert cli.note_kernel_compilation(["kern_mod"]) == 0
    assert capsys.readouterr().err == ""
