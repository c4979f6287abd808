"""Camera trajectories: inside the free box, smooth, consistent poses, valid views."""

import numpy as np
import pytest

from eventvo.errors import EventvoError
from eventvo.sim.render import Renderer
from eventvo.sim.scene import SceneConfig, generate_scene
from eventvo.sim.trajectories import PRESETS, look_rotation, random_trajectory, sample_trajectory, so3_exp
from eventvo.rigid import pose_to_matrix, quat_to_matrix


@pytest.fixture(scope="module", params=["room", "corridor", "open"])
def scene(request):
    return generate_scene(SceneConfig(kind=request.param, num_photos=2, num_procedural=2), np.random.default_rng(11))


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_trajectories_stay_inside_the_free_box(scene, preset):
    rng = np.random.default_rng(0)
    t = np.linspace(0, 30e6, 30001)
    for _ in range(5):
        pos = random_trajectory(preset, scene, rng).positions(t)
        assert np.all(pos >= scene.free_min - 1e-9) and np.all(pos <= scene.free_max + 1e-9)


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_velocity_and_angular_velocity_are_continuous(room_scene, preset):
    traj = random_trajectory(preset, room_scene, np.random.default_rng(1))
    t = np.arange(0, 3_000_000, 1000)
    pos = traj.positions(t)
    # Finite differences agree with the analytic velocity.
    fd = (pos[2:] - pos[:-2]) / 2e-3
    assert np.allclose(fd, traj.velocities(t)[1:-1], atol=1e-3)
    # Angular velocity from consecutive rotations changes by little per ms: no jumps.
    rot = traj.rotations(t)
    rel = np.einsum("nji,njk->nik", rot[:-1], rot[1:])
    angle = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)) / 1e-3
    assert np.abs(np.diff(angle)).max() < 0.05 * max(angle.max(), 1.0)
    speed = np.linalg.norm(traj.velocities(t), axis=1)
    if PRESETS[preset].path == "loop":
        assert speed.min() > 0.05  # forward motion never stops


def test_poses_matrices_and_rotations_agree(room_scene):
    traj = random_trajectory("drone", room_scene, np.random.default_rng(2))
    t = np.array([0, 123_456, 2_000_000])
    poses = traj.poses(t)
    assert np.allclose(np.linalg.norm(poses[:, 3:], axis=1), 1)
    assert np.allclose(pose_to_matrix(poses), traj.matrices(t))
    assert np.allclose(quat_to_matrix(poses[:, 3:]), traj.rotations(t))
    g = traj.sample(t)
    assert np.array_equal(g.t, t) and np.allclose(g.poses, poses)


def test_look_rotation_points_the_optical_axis_at_the_heading():
    r = look_rotation(np.array([0.0, np.pi / 2]), np.array([0.0, np.deg2rad(30)]))
    assert np.allclose(r[0][:, 2], [1, 0, 0]) and np.allclose(r[0][:, 1], [0, 0, -1])
    assert np.allclose(r[1][:, 2], [0, np.cos(np.deg2rad(30)), np.sin(np.deg2rad(30))])
    assert np.allclose(np.linalg.det(r), 1)


def test_so3_exp_matches_rodrigues_about_an_axis():
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    r = so3_exp(np.array([0.7 * axis, [0.0, 0.0, 0.0]]))
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    expected = np.eye(3) * np.cos(0.7) + np.sin(0.7) * k + (1 - np.cos(0.7)) * np.outer(axis, axis)
    assert np.allclose(r[0], expected) and np.allclose(r[1], np.eye(3))


def test_sampled_trajectories_see_surfaces(scene, small_calib):
    traj = sample_trajectory("slow_handheld", scene, small_calib, 2.0, np.random.default_rng(3))
    renderer = Renderer(scene, small_calib)
    for m in traj.matrices(np.linspace(0, 2e6, 5)):
        assert np.isfinite(renderer.render_depth(m)).mean() >= 0.85


def test_impossible_view_requirement_raises(small_calib):
    scene = generate_scene(SceneConfig(kind="open", num_photos=1, num_procedural=1), np.random.default_rng(0))
    with pytest.raises(EventvoError, match="try another seed"):
        sample_trajectory("rotation", scene, small_calib, 1.0, np.random.default_rng(0), min_valid=1.01, tries=3)


def test_unknown_preset():
    with pytest.raises(ValueError, match="slow_handheld"):
        random_trajectory("teleport", None, np.random.default_rng(0))
