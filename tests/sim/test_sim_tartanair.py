"""TartanAir adapter: frame conversion, a tiny folder in TartanAir's layout, interpolation quality."""

import dataclasses

import cv2
import numpy as np
import pytest

from eventvo.errors import InputError
from eventvo.events import Calibration
from eventvo.sim import read_sequence
from eventvo.sim.esim import SensorConfig, StepConfig
from eventvo.sim.render import Renderer
from eventvo.sim.scene import SceneConfig, generate_scene
from eventvo.sim.tartanair import (
    FrameInterpolator,
    TartanAirConfig,
    camera_to_ned,
    convert_tartanair,
    ned_to_camera,
    read_tartanair,
    tartanair_calibration,
)
from eventvo.sim.trajectories import sample_trajectory
from eventvo.rigid import pose_to_matrix, quat_normalize

W, H, N = 64, 48, 4
CALIB = Calibration(W, H, W / 2, W / 2, W / 2, H / 2)  # TartanAir's camera scaled to 64 x 48


def random_poses(n, rng):
    return np.concatenate([rng.normal(0, 3, (n, 3)), quat_normalize(rng.normal(size=(n, 4)))], axis=1)


def test_conversion_is_the_papers_column_permutation():
    poses = random_poses(50, np.random.default_rng(0))
    ours = ned_to_camera(poses, scale=5.0)
    paper = poses[:, [1, 2, 0, 4, 5, 3, 6]].copy()
    paper[:, :3] /= 5.0
    assert np.allclose(ours[:, :3], paper[:, :3])
    # Quaternions up to sign (ours has qw >= 0).
    assert np.allclose(np.abs(np.sum(ours[:, 3:] * quat_normalize(paper[:, 3:]), axis=1)), 1.0)
    assert np.allclose(camera_to_ned(ours, 5.0)[:, :3], poses[:, :3])


def test_ned_forward_is_the_optical_axis():
    # A NED camera at the origin looking along world north (x), level.
    pose = np.array([[0.0, 0, 0, 0, 0, 0, 1]])
    m = pose_to_matrix(ned_to_camera(pose))[0]
    # Its optical axis (camera z) points along the converted world's third axis, which is NED x.
    assert np.allclose(m[:3, 2], [0, 0, 1]) and np.allclose(m[:3, 0], [1, 0, 0])


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """N frames of a synthetic room written exactly as TartanAir stores them (depth x 5, NED poses)."""
    root = tmp_path_factory.mktemp("tartanair") / "P000"
    (root / "image_left").mkdir(parents=True)
    (root / "depth_left").mkdir()
    scene = generate_scene(SceneConfig(kind="room", num_photos=2, num_procedural=2), np.random.default_rng(1))
    traj = sample_trajectory("fast_handheld", scene, CALIB, 0.4, np.random.default_rng(2))
    renderer = Renderer(scene, CALIB)
    t = np.arange(N) * 100_000
    for i, m in enumerate(traj.matrices(t)):
        f = renderer.render(m)
        grey = np.clip(np.round(255 * (np.exp(f.log_intensity) - 1e-3)), 0, 255).astype(np.uint8)
        cv2.imwrite(str(root / "image_left" / f"{i:06d}_left.png"), cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR))
        np.save(root / "depth_left" / f"{i:06d}_left_depth.npy", (f.depth * 5.0).astype(np.float32))
    np.savetxt(root / "pose_left.txt", camera_to_ned(traj.poses(t), scale=5.0))
    return root, renderer, traj


def test_folder_is_indexed_and_poses_come_back(folder):
    root, _, traj = folder
    data = read_tartanair(root)
    assert len(data) == N
    assert tartanair_calibration(data, None) == CALIB
    back = ned_to_camera(data.poses_ned, 5.0)
    assert np.allclose(back, traj.poses(np.arange(N) * 100_000), atol=1e-6)


@pytest.mark.parametrize("mode", ["linear", "warp"])
def test_events_ground_truth_and_depth_in_the_sequence_format(folder, tmp_path, mode):
    root, renderer, traj = folder
    cfg = TartanAirConfig(interpolation=mode, stepping=StepConfig(dt_min_us=5000, dt_max_us=20_000),
                          sensor=SensorConfig(contrast_pos=0.2, contrast_neg=0.2))
    path = convert_tartanair(root, tmp_path / "p000.h5", cfg)
    seq = read_sequence(path)
    assert len(seq.events) > 100 and seq.events.t_end <= (N - 1) * 100_000
    assert np.array_equal(seq.depth_t, np.arange(N) * 100_000)
    assert np.allclose(seq.depth_poses, traj.poses(seq.depth_t), atol=1e-6)
    expected = 1.0 / renderer.render(traj.matrices(np.array([200_000]))[0]).depth
    assert np.allclose(seq.inv_depth(2), expected, rtol=2e-3)
    gt = seq.groundtruth
    assert gt.t[0] == 0 and gt.t[-1] == (N - 1) * 100_000
    if mode == "linear":
        assert np.array_equal(gt.t, seq.depth_t)
    else:
        assert len(gt) > 2 * N
    assert seq.metadata["interpolation"] == mode and seq.metadata["frames"] == N


def test_motion_compensated_interpolation_beats_blending(folder):
    """Midway between two frames, the warp is closer to the true view than the cross-fade."""
    root, renderer, traj = folder
    data = read_tartanair(root)
    poses = ned_to_camera(data.poses_ned, 5.0)
    errs = {}
    for mode in ("linear", "warp"):
        source = FrameInterpolator(data, CALIB, poses, 100_000, mode, 1e-3, 5.0, 1000.0)
        errs[mode] = []
        for t in (50_000, 150_000, 250_000):
            # The truth at the interpolated pose (the adapter interpolates poses between frames).
            pose = source.trajectory.interpolate(np.array([t]))[0]
            truth = renderer.render(pose_to_matrix(pose)).log_intensity
            errs[mode].append(np.median(np.abs(source(t).log_intensity - truth)[4:-4, 4:-4]))
    assert np.mean(errs["warp"]) < 0.5 * np.mean(errs["linear"]), errs


def test_layout_errors_name_the_problem(folder, tmp_path):
    with pytest.raises(InputError, match="image_left"):
        read_tartanair(tmp_path)
    root, _, _ = folder
    bad = tmp_path / "bad"
    (bad / "image_left").mkdir(parents=True)
    (bad / "depth_left").mkdir()

    def copy(name):
        (bad / name).write_bytes((root / name).read_bytes())

    for i in range(2):
        copy(f"image_left/{i:06d}_left.png")
    copy("depth_left/000000_left_depth.npy")
    (bad / "pose_left.txt").write_text("0 0 0 0 0 0 1\n0 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match="do not match"):
        read_tartanair(bad)
    copy("depth_left/000001_left_depth.npy")
    (bad / "pose_left.txt").write_text("0 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match="pose_left.txt"):
        read_tartanair(bad)


def test_config_validation():
    with pytest.raises(ValueError):
        TartanAirConfig(interpolation="cubic")
    with pytest.raises(ValueError):
        dataclasses.replace(TartanAirConfig(), intrinsics=(1.0, 2.0))
