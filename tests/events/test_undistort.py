"""Undistortion against the distortion models written out by hand, and against OpenCV directly."""

import cv2
import h5py
import numpy as np
import pytest
import torch

from eventvo.errors import ConfigError, InputError
from eventvo.events.calibration import Calibration
from eventvo.events.container import EventArray
from eventvo.events.undistort import Undistorter, new_pinhole, pinhole_voxel_grid, read_rectify_map
from eventvo.events.voxel import voxel_grid, voxel_grid_events

RADTAN = Calibration(240, 180, 199.1, 198.6, 132.2, 110.6, "radtan", (-0.368, 0.150, -0.0003, 0.0004, -0.02))
EQUIDISTANT = Calibration(346, 260, 172.99, 172.98, 163.34, 135.0, "equidistant", (-0.0276, -0.0066, 0.00086, -0.0003))


def distort_radtan(xn: np.ndarray, yn: np.ndarray, k: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Plumb-bob model on normalised coordinates: k1 k2 p1 p2 k3."""
    k1, k2, p1, p2, k3 = k
    r2 = xn**2 + yn**2
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = xn * radial + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn**2)
    yd = yn * radial + p1 * (r2 + 2 * yn**2) + 2 * p2 * xn * yn
    return xd, yd


def distort_equidistant(xn: np.ndarray, yn: np.ndarray, k: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Kannala-Brandt: theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)."""
    r = np.hypot(xn, yn)
    theta = np.arctan(r)
    theta_d = theta * (1 + k[0] * theta**2 + k[1] * theta**4 + k[2] * theta**6 + k[3] * theta**8)
    scale = np.where(r > 0, theta_d / np.maximum(r, 1e-300), 1.0)
    return xn * scale, yn * scale


def _redistort(calib: Calibration, pinhole: Calibration, rect: np.ndarray) -> np.ndarray:
    """Rectified pinhole pixels -> distorted sensor pixels through the hand-written model."""
    xn = (rect[..., 0].astype(np.float64) - pinhole.cx) / pinhole.fx
    yn = (rect[..., 1].astype(np.float64) - pinhole.cy) / pinhole.fy
    model = distort_radtan if calib.distortion_model == "radtan" else distort_equidistant
    xd, yd = model(xn, yn, calib.distortion)
    return np.stack([xd * calib.fx + calib.cx, yd * calib.fy + calib.cy], axis=-1)


def _events(calib: Calibration, n: int, seed: int = 0) -> EventArray:
    rng = np.random.default_rng(seed)
    return EventArray.from_arrays(
        rng.integers(0, calib.width, n), rng.integers(0, calib.height, n), np.sort(rng.integers(0, 10**6, n)),
        rng.integers(0, 2, n), calib.height, calib.width,
    )


@pytest.mark.parametrize("calib", [RADTAN, EQUIDISTANT], ids=["radtan", "equidistant"])
@pytest.mark.parametrize("alpha", [None, 0.0])
def test_map_inverts_the_forward_model(calib, alpha):
    und = Undistorter(calib, None if alpha is None else new_pinhole(calib, alpha))
    m = und.rectify_map
    assert m.shape == (calib.height, calib.width, 2) and m.dtype == np.float32
    ys, xs = np.mgrid[0 : calib.height, 0 : calib.width]
    # Only where the undistortion is defined (inside the pinhole's valid field of view).
    inside = (np.abs(m[..., 0] - calib.width / 2) < 2 * calib.width) & (
        np.abs(m[..., 1] - calib.height / 2) < 2 * calib.height
    )
    assert inside.mean() > 0.95
    back = _redistort(calib, und.pinhole, m)
    err = np.hypot(back[..., 0] - xs, back[..., 1] - ys)[inside]
    assert err.max() < 1e-4  # px; float32 storage of ~300 px coordinates allows ~3e-5


def test_map_matches_cv2_undistort_points_at_random_pixels():
    und = Undistorter(RADTAN)
    rng = np.random.default_rng(3)
    px = np.stack([rng.integers(0, RADTAN.width, 500), rng.integers(0, RADTAN.height, 500)], axis=-1)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-9)
    expected = cv2.undistortPoints(
        px.astype(np.float64)[:, None], RADTAN.K, np.array(RADTAN.distortion), P=RADTAN.K, criteria=criteria
    )[:, 0]
    np.testing.assert_allclose(und.rectify_map[px[:, 1], px[:, 0]], expected, atol=1e-3)

    fish = Undistorter(EQUIDISTANT)
    px = np.stack([rng.integers(0, EQUIDISTANT.width, 500), rng.integers(0, EQUIDISTANT.height, 500)], axis=-1)
    expected = cv2.fisheye.undistortPoints(
        px.astype(np.float64)[:, None], EQUIDISTANT.K, np.array(EQUIDISTANT.distortion), P=EQUIDISTANT.K
    )[:, 0]
    np.testing.assert_allclose(fish.rectify_map[px[:, 1], px[:, 0]], expected, atol=1e-3)


def test_undistort_looks_up_and_drops_outside():
    und = Undistorter(RADTAN)
    events = _events(RADTAN, 20000)
    out, dropped = und.undistort(events)
    rect = und.rectify_map[events.y, events.x]
    inside = (rect[:, 0] >= 0) & (rect[:, 0] <= RADTAN.width - 1)
    inside &= (rect[:, 1] >= 0) & (rect[:, 1] <= RADTAN.height - 1)
    assert 0 < dropped == int((~inside).sum())
    assert out.x.dtype == np.float32 and out.is_undistorted
    np.testing.assert_array_equal(out.x, rect[inside, 0])
    np.testing.assert_array_equal(out.y, rect[inside, 1])
    np.testing.assert_array_equal(out.t, events.t[inside])
    np.testing.assert_array_equal(out.p, events.p[inside])
    out.validate()

    kept, none_dropped = und.undistort(events, drop_outside=False)
    assert none_dropped == 0 and len(kept) == len(events)
    np.testing.assert_array_equal(kept.x, rect[:, 0])


def test_identity_without_distortion():
    calib = Calibration(64, 48, 50.0, 50.0, 32.0, 24.0)
    und = Undistorter(calib)
    assert und.is_identity and und.rectify_map is None and und.pinhole == calib
    events = _events(calib, 100)
    out, dropped = und.undistort(events)
    assert out is events and dropped == 0


def test_new_intrinsics_without_distortion_is_affine():
    calib = Calibration(64, 48, 50.0, 50.0, 32.0, 24.0)
    und = Undistorter(calib, (25.0, 25.0, 16.0, 12.0))
    assert not und.is_identity
    np.testing.assert_allclose(und.rectify_map[24, 32], [16.0, 12.0])
    np.testing.assert_allclose(und.rectify_map[0, 0], [0.0, 0.0])
    np.testing.assert_allclose(und.rectify_map[47, 63], [31.5, 23.5])


def test_from_rectify_map_and_reader(tmp_path):
    pinhole = Calibration(8, 6, 10.0, 10.0, 4.0, 3.0)
    m = np.zeros((6, 8, 2), np.float32)
    m[..., 0] = np.arange(8)[None, :] + 0.25
    m[..., 1] = np.arange(6)[:, None] * 0.5
    m[0, 7] = (-3.0, 0.0)
    path = tmp_path / "rectify_map.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("rectify_map", data=m)
    und = Undistorter.from_rectify_map(read_rectify_map(path), pinhole)
    events = EventArray.from_arrays([0, 7, 3], [0, 0, 5], [1, 2, 3], [1, 0, 1], 6, 8)
    out, dropped = und.undistort(events)
    assert dropped == 1
    np.testing.assert_array_equal(out.x, [0.25, 3.25])
    np.testing.assert_array_equal(out.y, [0.0, 2.5])
    np.testing.assert_array_equal(out.t, [1, 3])

    with h5py.File(tmp_path / "other.h5", "w") as f:
        f.create_dataset("map", data=m)
    with pytest.raises(InputError, match="no dataset 'rectify_map'"):
        read_rectify_map(tmp_path / "other.h5")
    with pytest.raises(ConfigError, match="8x6"):
        Undistorter.from_rectify_map(m, Calibration(16, 12, 10.0, 10.0, 8.0, 6.0))


def test_sensor_size_mismatch_and_already_undistorted():
    und = Undistorter(RADTAN)
    with pytest.raises(ConfigError, match="240x180 sensor but the events come from a 346x260"):
        und.undistort(_events(EQUIDISTANT, 10))
    out, _ = und.undistort(_events(RADTAN, 10))
    with pytest.raises(ValueError, match="already undistorted"):
        und.undistort(out)


def test_new_pinhole_matches_opencv():
    k, _ = cv2.getOptimalNewCameraMatrix(RADTAN.K, np.array(RADTAN.distortion), (240, 180), 0.0, (240, 180))
    np.testing.assert_allclose(new_pinhole(RADTAN).K, k)
    plain = Calibration(64, 48, 50.0, 50.0, 32.0, 24.0)
    assert new_pinhole(plain) == plain
    with pytest.raises(ConfigError):
        new_pinhole(RADTAN, 1.5)


def test_pinhole_voxel_grid_rectifies_raw_events_once():
    und = Undistorter(RADTAN, new_pinhole(RADTAN, 0.0))
    raw = _events(RADTAN, 3000)
    rect = und.undistort(raw, drop_outside=False)[0]
    expected = voxel_grid(rect.x, rect.y, rect.t, rect.p, und.pinhole.height, und.pinhole.width, 5)
    assert torch.equal(pinhole_voxel_grid(raw, 5, und), expected)
    # Events already rectified are binned where they are, not moved a second time.
    assert torch.equal(pinhole_voxel_grid(rect, 5, und), expected)
    assert torch.equal(pinhole_voxel_grid(raw, 5), voxel_grid_events(raw, 5))
    assert not torch.equal(pinhole_voxel_grid(raw, 5), expected)
