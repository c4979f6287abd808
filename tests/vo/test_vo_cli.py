"""``eventvo run`` and ``eventvo demo`` on tiny simulated files with a random-weight network."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml

from eventvo.cli import EXIT_OK, EXIT_TRACKING_FAILED, main
from eventvo.config import save_yaml
from eventvo.events import read_events, write_txt
from eventvo.model import save_checkpoint
from eventvo.sim import SimConfig, simulate_sequence
from eventvo.trajectory import read_tum
from eventvo.vo import VOConfig
from eventvo.vo import demo as demo_module
from eventvo.vo import output as output_module
from eventvo.vo import weights as weights_module

from vo_fixtures import tiny_model

TINY_SIM = SimConfig(preset="fast_handheld", duration_s=0.6, resolution=(96, 72), seed=2)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("vo_cli")
    seq = simulate_sequence(TINY_SIM, root)
    weights = root / "tiny.pt"
    save_checkpoint(weights, tiny_model(), {"note": "random weights for tests"})
    config = root / "random.yaml"
    save_yaml(dataclasses.replace(VOConfig.preset("cpu-fast"), patches_per_frame=16, motion_probe_px=0.0,
                                  window_ms=40.0), config)
    return seq, weights, config


def outputs(folder):
    return sorted(p.name for p in folder.iterdir())


def ran(code, text):
    """A run that wrote its outputs: status 0, or 3 exactly when its evaluation failed (the random
    network of these tests tracks badly; the outputs are what is checked)."""
    return code == (3 if "result     FAILED" in text else 0)


def test_run_writes_a_tum_trajectory_plot_and_cloud(files, tmp_path, capsys):
    seq, weights, config = files
    out, plot, ply = tmp_path / "traj.txt", tmp_path / "traj.png", tmp_path / "map.ply"
    code = main(["run", str(seq), "--weights", str(weights), "--config", str(config), "--out", str(out),
                 "--plot", str(plot), "--ply", str(ply), "--quiet", "--seed", "3"])
    text = capsys.readouterr().out
    assert ran(code, text)
    traj = read_tum(out)
    events = read_events(seq)
    assert len(traj) == int(np.ceil((events.t_end - events.t_start + 1) / 40_000))  # one pose per 40 ms window
    assert np.isfinite(traj.poses).all()
    assert plot.stat().st_size > 1000 and ply.read_bytes().startswith(b"ply\n")
    for word in ("grids", "keyframes", "wall time", "grids/s", "ATE", "MPE"):
        assert word in text
    # seconds in the file, µs precision, camera-to-world
    assert out.read_text().splitlines()[1].split()[0].count(".") == 1
    again = tmp_path / "again.txt"
    assert main(["run", str(seq), "--weights", str(weights), "--config", str(config), "--out", str(again),
                 "--quiet", "--seed", "3"]) == code
    assert again.read_text() == out.read_text()  # same seed, same trajectory


def test_run_default_output_and_window_options(files, tmp_path, capsys):
    seq, weights, config = files
    local = tmp_path / "seq.h5"
    local.write_bytes(seq.read_bytes())
    code = main(["run", str(local), "--weights", str(weights), "--config", str(config), "--quiet",
                 "--window-events", "4000"])
    assert ran(code, capsys.readouterr().out)
    traj = read_tum(tmp_path / "seq_traj.txt")
    assert len(traj) == int(np.ceil(len(read_events(seq)) / 4000))


def expect_error(capsys, argv, *words):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("eventvo: error:")
    for w in words:
        assert w in err, err


def test_bad_inputs_give_one_line_errors_and_no_output(files, tmp_path, capsys):
    seq, weights, config = files
    out = tmp_path / "t.txt"
    base = ["--weights", str(weights), "--config", str(config), "--out", str(out), "--quiet"]
    expect_error(capsys, ["run", str(tmp_path / "missing.h5"), *base], "missing.h5", "does not exist")
    corrupt = tmp_path / "corrupt.h5"
    corrupt.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\x00" * 64)
    expect_error(capsys, ["run", str(corrupt), *base], "corrupt.h5")
    nocalib = tmp_path / "events.txt"
    write_txt(nocalib, read_events(seq))
    expect_error(capsys, ["run", str(nocalib), "--resolution", "96x72", *base], "no calibration", "--intrinsics")
    expect_error(capsys, ["run", str(seq), *base[:2], "--config", "nonsense", *base[4:]], "nonsense")
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text(yaml.safe_dump({"patch_lifetime": 0}))
    expect_error(capsys, ["run", str(seq), *base[:2], "--config", str(bad_yaml), *base[4:]], "patch_lifetime")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    expect_error(capsys, ["run", str(seq), "--weights", str(junk), *base[2:]], "junk.pt")
    expect_error(capsys, ["run", str(seq), *base, "--intrinsics", "1,2,3"], "--intrinsics")
    expect_error(capsys, ["run", str(seq), *base, "--device", "tpu"], "--device")
    expect_error(capsys, ["run", str(seq), *base, "--camera", "1"], "--camera", "--calib")
    expect_error(capsys, ["run", str(seq), *base[:4], "--out", str(tmp_path / "no" / "t.txt"), "--quiet"], "does not exist")
    sparse = tmp_path / "sparse.txt"  # 300 events over 0.6 s: every grid below the 2 % rule
    write_txt(sparse, read_events(seq).slice_index(0, 300))
    expect_error(capsys, ["run", str(sparse), "--resolution", "96x72", "--intrinsics", "77,77,47.5,35.5", *base],
                 "no usable voxel grid")
    assert outputs(tmp_path) == sorted(["bad.yaml", "corrupt.h5", "events.txt", "junk.pt", "sparse.txt"])


def test_run_and_demo_without_weights_use_the_feature_tracks(files, tmp_path, capsys, monkeypatch):
    seq, _, _ = files
    monkeypatch.setattr(weights_module, "BUNDLED_WEIGHTS", tmp_path / "weights" / "compact.pt")
    out = tmp_path / "t.txt"
    # the exit code also says whether the ground truth judged the run a failure (a rough front-end)
    assert main(["run", str(seq), "--quiet", "--out", str(out)]) in (EXIT_OK, EXIT_TRACKING_FAILED)
    text = capsys.readouterr().out
    assert "front-end  feature tracks" in text and "no trained weights" in text
    assert "events each" in text  # no image timestamps: windows from the event count
    assert len(read_tum(out)) >= VOConfig.preset("classical").min_windows
    monkeypatch.setenv("EVENTVO_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(demo_module, "DEMO_SEQUENCE", TINY_SIM)
    cached = demo_module.demo_path(TINY_SIM)
    cached.parent.mkdir(parents=True)
    cached.write_bytes(seq.read_bytes())
    assert main(["demo", "--quiet", "--out", str(tmp_path / "demo")]) in (EXIT_OK, EXIT_TRACKING_FAILED)
    assert "front-end   feature tracks" in capsys.readouterr().out


def test_demo_tracks_the_cached_sequence(files, tmp_path, capsys, monkeypatch):
    seq, weights, config = files
    monkeypatch.setenv("EVENTVO_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(demo_module, "DEMO_SEQUENCE", TINY_SIM)
    cached = demo_module.demo_path(TINY_SIM)
    cached.parent.mkdir()
    cached.write_bytes(seq.read_bytes())  # as if simulated by an earlier demo
    out = tmp_path / "demo"
    code = main(["demo", "--weights", str(weights), "--config", str(config), "--out", str(out), "--quiet"])
    text = capsys.readouterr().out
    assert ran(code, text)
    assert outputs(out) == ["groundtruth.txt", "trajectory.png", "trajectory.txt"]
    assert "ATE" in text
    assert len(read_tum(out / "trajectory.txt")) == 15  # 0.6 s in 40 ms windows
    assert list(cached.parent.iterdir()) == [cached]


def test_demo_sequence_is_simulated_once(tmp_path, monkeypatch):
    monkeypatch.setenv("EVENTVO_CACHE", str(tmp_path / "cache"))
    tiny = dataclasses.replace(TINY_SIM, duration_s=0.1, resolution=(32, 24))
    path, simulated = demo_module.demo_sequence(tiny)
    assert simulated and path.parent == tmp_path / "cache" and len(read_events(path)) > 0
    stamp = path.stat().st_mtime_ns
    assert demo_module.demo_sequence(tiny) == (path, False) and path.stat().st_mtime_ns == stamp
    assert demo_module.demo_sequence(tiny, refresh=True) == (path, True)
    other = demo_module.demo_path(dataclasses.replace(tiny, seed=3))
    assert other != path and other.parent == path.parent


def test_demo_with_ground_truth_flow_needs_no_weights(files, tmp_path, capsys, monkeypatch):
    seq, _, _ = files
    monkeypatch.setattr(weights_module, "BUNDLED_WEIGHTS", tmp_path / "weights" / "compact.pt")
    monkeypatch.setenv("EVENTVO_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(demo_module, "DEMO_SEQUENCE", TINY_SIM)
    cached = demo_module.demo_path(TINY_SIM)
    cached.parent.mkdir()
    cached.write_bytes(seq.read_bytes())
    out = tmp_path / "demo"
    config = tmp_path / "probe_off.yaml"  # 0.6 s at 96x72 is too short for the 2 px motion probe
    save_yaml(dataclasses.replace(VOConfig.preset("cpu-fast"), motion_probe_px=0.0), config)
    assert main(["demo", "--ground-truth-flow", "--config", str(config), "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "ground-truth flow" in text and "result     ok" in text
    mpe = float(text.split("MPE")[1].split("%/m")[0])
    assert mpe < 2.0
    assert outputs(out) == ["groundtruth.txt", "trajectory.png", "trajectory.txt"]


def test_tracking_that_never_initialises_exits_3_and_names_the_setting(files, tmp_path, capsys):
    seq, weights, config = files
    out = tmp_path / "t.txt"
    code = main(["run", str(seq), "--weights", str(weights), "--config", str(config), "--out", str(out), "--quiet",
                 "--set", "motion_probe_px=1000"])
    text = capsys.readouterr().out
    assert code == 3 and out.is_file()  # ran, wrote its outputs, and failed
    assert "never initialised" in text and "14 of 15 grids moved less than motion_probe_px=1000" in text
    assert "--set motion_probe_px=250" in text
    # 0.6 s in 200 ms windows: fewer windows than the frames needed to start
    code = main(["run", str(seq), "--weights", str(weights), "--config", str(config), "--out", str(out), "--quiet",
                 "--window-ms", "200"])
    text = capsys.readouterr().out
    assert code == 3 and "the 3 windows (back-to-back 200 ms) are fewer than the init_frames=" in text
    # the default front-end starts a stream that ends early from two frames: one window is too few
    code = main(["run", str(seq), "--out", str(out), "--quiet", "--window-ms", "1000"])
    text = capsys.readouterr().out
    assert code == 3 and "the 1 windows (back-to-back 1000 ms) are fewer than the init_min_frames=2 frames" in text
    assert "use shorter windows (--window-ms " in text


def test_options_are_rejected_before_any_work(files, tmp_path, capsys, monkeypatch):
    import eventvo.cli as cli

    def no_work(*args, **kwargs):
        raise AssertionError("work started before the options were checked")

    monkeypatch.setattr(cli, "_tracking_setup", no_work)
    monkeypatch.setattr(cli, "_open_input", no_work)
    seq, weights, config = files
    out = tmp_path / "t.txt"
    base = [str(seq), "--weights", str(weights), "--config", str(config), "--out", str(out), "--quiet"]
    garbage = tmp_path / "garbage.txt"
    garbage.write_text("this is not a calibration\n")
    binary = tmp_path / "binary.txt"
    binary.write_bytes(np.random.default_rng(0).integers(0, 256, 2000, dtype=np.uint8).tobytes())
    expect_error(capsys, ["run", *base, "--intrinsics", "1,2,3"], "--intrinsics", "four numbers")
    expect_error(capsys, ["run", *base, "--calib", str(garbage)], "garbage.txt", "calib.txt")
    expect_error(capsys, ["run", *base, "--calib", str(binary)], "binary.txt", "not a text file")
    expect_error(capsys, ["run", *base, "--window-ms", "-5"], "--window-ms", "positive")
    expect_error(capsys, ["run", *base, "--set", "patch_lifetime=0"], "--set", "patch_lifetime")
    with pytest.raises(SystemExit) as exc:  # a usage error, from the parser
        main(["run", *base, "--set", "no_such_setting=1"])
    assert exc.value.code == 2 and "unknown VO setting" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("content", [b"hello world\n", bytes(np.random.default_rng(1).integers(0, 256, 3000,
                                                                                               dtype=np.uint8))])
def test_a_file_that_is_no_checkpoint_is_said_so_briefly(files, tmp_path, capsys, content):
    seq, _, config = files
    junk = tmp_path / "junk.txt"
    junk.write_bytes(content)
    expect_error(capsys, ["run", str(seq), "--weights", str(junk), "--config", str(config), "--quiet",
                          "--out", str(tmp_path / "t.txt")], "junk.txt", "not a PyTorch checkpoint")


def test_far_points_are_left_out_of_the_cloud():
    rng = np.random.default_rng(0)
    cloud = rng.normal(size=(200, 3))
    far = np.array([[1000.0, 0, 0], [0, -900.0, 5], [3, 4, 1200.0]])
    kept = output_module.drop_far_points(np.r_[cloud, far])
    np.testing.assert_array_equal(kept, cloud)


def test_no_poses_past_the_last_event(files, tmp_path, capsys):
    """An ECD folder whose events.txt was cut (a slice) while images.txt runs on: poses only for the
    image windows that hold events."""
    _, weights, config = files
    folder = simulate_sequence(dataclasses.replace(TINY_SIM, format="ecd"), tmp_path)
    lines = (folder / "events.txt").read_text().splitlines()
    cut = [ln for ln in lines if float(ln.split()[0]) < 0.3]
    (folder / "events.txt").write_text("\n".join(cut) + "\n")
    t_last = float(cut[-1].split()[0])
    out = tmp_path / "t.txt"
    code = main(["run", str(folder), "--weights", str(weights), "--config", str(config), "--out", str(out), "--quiet"])
    text = capsys.readouterr().out
    assert ran(code, text) and "windows without events left out" in text
    stamps = read_tum(out).t / 1e6
    image_t = np.array([float(ln.split()[0]) for ln in (folder / "images.txt").read_text().splitlines()])
    assert image_t[-1] > 0.5 and stamps.max() <= t_last + np.diff(image_t).mean()
    assert len(stamps) == np.count_nonzero(image_t <= t_last)
