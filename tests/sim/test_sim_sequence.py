"""Simulated sequences: determinism, the HDF5 / ECD files, read-back, the ``simulate`` command."""

import dataclasses

import h5py
import numpy as np
import pytest

import eventvo
from eventvo.cli import main
from eventvo.config import load_yaml, save_yaml
from eventvo.errors import ConfigError, InputError
from eventvo.sim import SimConfig, draw_trajectory, read_sequence, simulate, simulate_many, simulate_sequence
from eventvo.sim.render import Renderer
from eventvo.sim.scene import SceneConfig, generate_scene
from eventvo.sim.sequence import _rngs
from eventvo.sim.trajectories import sample_trajectory

TINY = SimConfig(preset="fast_handheld", duration_s=0.2, resolution=(64, 48), seed=4, depth_interval_ms=50,
                 scene=SceneConfig(kind="room", num_photos=2, num_procedural=2))


@pytest.fixture(scope="module")
def tiny():
    return simulate(TINY)


@pytest.fixture(scope="module")
def written(tiny, tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    path = simulate_sequence(dataclasses.replace(TINY, format="both"), out)
    return path, out / TINY.name


def test_same_seed_same_events_other_seed_other_events(tiny):
    again = simulate(TINY)
    for k in ("x", "y", "t", "p"):
        assert getattr(again.events, k).tobytes() == getattr(tiny.events, k).tobytes()
    other = simulate(dataclasses.replace(TINY, seed=5))
    assert len(other.events) != len(tiny.events) or not np.array_equal(other.events.t, tiny.events.t)


def test_a_given_trajectory_replaces_the_draw(tiny):
    drawn = draw_trajectory(TINY)
    again = simulate(TINY, trajectory=drawn)
    for k in ("x", "y", "t", "p"):
        assert getattr(again.events, k).tobytes() == getattr(tiny.events, k).tobytes()
    still = dataclasses.replace(drawn, rot_amp=np.zeros_like(drawn.rot_amp), pos_amp=np.zeros_like(drawn.pos_amp))
    held = simulate(TINY, trajectory=still)
    assert np.allclose(held.groundtruth.poses, held.groundtruth.poses[0], atol=1e-9)
    assert len(held.events) < len(tiny.events)  # a camera at rest sees only noise events


def test_result_is_a_plausible_sequence(tiny):
    ev = tiny.events
    ev.validate("sim")
    assert len(ev) > 1000 and 0.2 < np.mean(ev.p > 0) < 0.8
    assert ev.t_start >= 0 and ev.t_end <= 200_000
    gt = tiny.groundtruth
    assert gt.t[0] == 0 and gt.t[-1] == 200_000 and len(gt) == len(tiny.steps.t)
    assert np.array_equal(tiny.depth_t, [0, 50_000, 100_000, 150_000, 200_000])
    assert tiny.inv_depth.shape == (5, 48, 64) and (tiny.inv_depth > 0).all()  # a closed room
    assert np.allclose(tiny.depth_poses, gt.poses[np.searchsorted(gt.t, tiny.depth_t)])
    meta = tiny.metadata
    assert meta["seed"] == 4 and meta["preset"] == "fast_handheld" and meta["eventvo_version"] == eventvo.__version__
    assert 0.16 <= meta["sensor"]["contrast_pos"] <= 0.34 and meta["scene"]["kind"] == "room"


def test_depth_maps_are_the_rendered_inverse_depth(tiny):
    """Recompute the scene and trajectory from the seed: the stored map is 1 / rendered depth."""
    scene_rng, traj_rng, _ = _rngs(TINY.seed)
    calib = TINY.calibration()
    scene = generate_scene(TINY.scene, scene_rng, TINY.duration_s)
    traj = sample_trajectory(TINY.preset, scene, calib, TINY.duration_s, traj_rng)
    depth = Renderer(scene, calib).render_depth(traj.matrices(np.array([100_000]))[0])
    assert np.allclose(tiny.inv_depth[2], 1.0 / depth, rtol=1e-6)


def test_h5_file_reads_back_identically(tiny, written):
    path, _ = written
    seq = read_sequence(path)
    for k in ("x", "y", "t", "p"):
        assert np.array_equal(getattr(seq.events, k), getattr(tiny.events, k))
        assert np.array_equal(getattr(eventvo.read_events(path), k), getattr(tiny.events, k))
    rec = eventvo.open_recording(path)
    assert rec.calibration == tiny.calibration
    assert np.array_equal(rec.groundtruth.t, tiny.groundtruth.t)
    assert np.allclose(rec.groundtruth.poses, tiny.groundtruth.poses)
    assert rec.metadata["seed"] == TINY.seed
    assert len(seq) == 5 and np.array_equal(seq.depth_t, tiny.depth_t)
    assert np.allclose(seq.depth_poses, tiny.depth_poses)
    assert np.allclose(seq.inv_depth(3), tiny.inv_depth[3], rtol=1e-3)
    assert seq.inv_depth([4, 0, 4]).shape == (3, 48, 64)
    assert np.allclose(seq.depth(1), 1.0 / seq.inv_depth(1))
    with pytest.raises(IndexError):
        seq.inv_depth(5)
    with h5py.File(path) as f:
        assert f["depth/inv_depth"].dtype == np.float16 and f["depth/t"].dtype == np.int64


def test_ecd_folder_reads_back_identically(tiny, written):
    _, folder = written
    rec = eventvo.open_recording(folder)
    assert (rec.events.width, rec.events.height) == (64, 48)  # from the frames
    for k in ("x", "y", "t", "p"):
        assert np.array_equal(getattr(rec.events, k), getattr(tiny.events, k))
    assert rec.calibration.fx == pytest.approx(tiny.calibration.fx)
    assert np.allclose(rec.groundtruth.poses, tiny.groundtruth.poses, atol=1e-8)
    assert np.array_equal(rec.image_timestamps, tiny.depth_t)


def test_info_describes_a_simulated_file(written, capsys):
    assert main(["info", str(written[0])]) == 0
    out = capsys.readouterr().out
    assert "eventvo.sim" in out and "fast_handheld" in out and "ground truth" in out


def test_read_sequence_rejects_a_plain_event_file(tiny, tmp_path):
    path = tmp_path / "plain.h5"
    eventvo.write_h5(path, tiny.events)
    with pytest.raises(InputError, match="not a simulated sequence"):
        read_sequence(path)


def test_config_yaml_round_trip_and_errors(tmp_path):
    path = tmp_path / "sim.yaml"
    save_yaml(TINY, path)
    assert load_yaml(SimConfig, path) == TINY
    path.write_text("preset: slow_handheld\nsensor:\n  shot_noise_hz: [0.1, 1.0]\n")
    cfg = load_yaml(SimConfig, path)
    assert cfg.sensor.shot_noise_hz == (0.1, 1.0)
    for text in ("preset: teleport\n", "resolution: [4, 4]\n", "sensor:\n  leak: 1\n", "format: mp4\n"):
        path.write_text(text)
        with pytest.raises(ConfigError):
            load_yaml(SimConfig, path)


def test_cli_simulate_writes_one_file_per_seed(tmp_path, capsys):
    args = ["simulate", str(tmp_path), "--preset", "rotation", "--duration", "0.05", "--resolution", "40x30",
            "--seed", "10", "--num", "2", "--scene", "corridor"]
    assert main(args) == 0
    printed = capsys.readouterr().out.split()
    assert [p.split("/")[-1] for p in printed] == ["rotation_000010.h5", "rotation_000011.h5"]
    single = simulate(SimConfig(preset="rotation", duration_s=0.05, resolution=(40, 30), seed=11,
                                scene=SceneConfig(kind="corridor")))
    assert np.array_equal(eventvo.read_events(tmp_path / "rotation_000011.h5").t, single.events.t)


def test_cli_simulate_config_file_with_overrides(tmp_path, capsys):
    cfg = tmp_path / "sim.yaml"
    cfg.write_text("preset: rotation\nduration_s: 0.05\nresolution: [40, 30]\nscene:\n  kind: open\n")
    assert main(["simulate", str(tmp_path / "out"), "--config", str(cfg), "--seed", "2", "--format", "both"]) == 0
    meta = eventvo.open_recording(tmp_path / "out" / "rotation_000002.h5").metadata
    assert meta["seed"] == 2 and meta["scene"]["kind"] == "open" and meta["config"]["resolution"] == [40, 30]
    assert (tmp_path / "out" / "rotation_000002" / "events.txt").is_file()
    cfg.write_text("preset: rotation\nspeed: 3\n")
    assert main(["simulate", str(tmp_path / "out"), "--config", str(cfg)]) == 2
    assert "unknown key" in capsys.readouterr().err


@pytest.mark.parametrize("option,value", [("--resolution", "40by30"), ("--duration", "-1"), ("--num", "0"),
                                          ("--workers", "x"), ("--preset", "teleport"), ("--format", "mp4"),
                                          ("--illumination", "strobe"), ("--seed", "-3")])
def test_cli_simulate_bad_options_are_one_line_errors(tmp_path, capsys, option, value):
    assert main(["simulate", str(tmp_path), option, value]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("eventvo: error:") and "\n" not in err


@pytest.mark.slow
def test_worker_pool_gives_the_same_files_as_one_process(tmp_path):
    cfg = dataclasses.replace(TINY, duration_s=0.05, resolution=(40, 30))
    serial = simulate_many(cfg, tmp_path / "serial", 2, workers=1)
    pooled = simulate_many(cfg, tmp_path / "pool", 2, workers=2)
    for a, b in zip(serial, pooled):
        assert a.name == b.name
        for k in ("x", "y", "t", "p"):
            assert np.array_equal(getattr(eventvo.read_events(a), k), getattr(eventvo.read_events(b), k))
