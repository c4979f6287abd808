"""Dataset loaders on tiny files written in each dataset's download layout.

Every ground-truth test builds the event camera's trajectory first, derives the file's frame
(IMU, body, marker) from it by the dataset's documented transform, and checks that the loader
recovers the camera's trajectory.
"""

import zipfile

import cv2
import h5py
import numpy as np
import pytest
import yaml
from eval_fixtures import (
    compose,
    events_columns,
    inverse,
    kalibr_camchain,
    poses_close,
    random_transform,
    tum_vie_gt_texts,
    walk,
    write_bag,
    write_basalt,
    write_basalt_mocap,
    write_dsec_h5,
    write_tar_gz,
    write_tum_seconds,
)

from eventvo.errors import ConfigError, InputError
from eventvo.eval.datasets import (
    DATASETS,
    eds,
    hku,
    list_sequences,
    load_sequence,
    mvsec,
    rpg,
    tartanair,
    tum_vie,
    uzh_fpv,
    vector,
)
from eventvo.events.container import EventArray
from eventvo.events.formats.hdf5 import write_h5
from eventvo.trajectory import Trajectory
from eventvo.rigid import quat_to_matrix

T0 = 1_540_000_000_000_000  # µs, a plausible absolute clock
TV0 = 5_000_000  # TUM-VIE stamps count from the recording start (its ms_to_idx starts at 0)


def stream(t0, t1, n=2000, w=346, h=260, seed=0):
    x, y, t, p = events_columns(n, t0, t1, w, h, seed)
    return EventArray.from_arrays(x, y, t, p, h, w)


# --- UZH-FPV --------------------------------------------------------------------------------------

def _fpv_calib(root, t_cam_imu, shift_s):
    kalibr_camchain(root / "indoor_forward_calib_davis" / "camchain-imucam-..indoor_forward_calib_davis_imu.yaml", [{
        "intrinsics": [172.98, 172.98, 163.33, 134.99], "distortion_model": "equidistant",
        "distortion_coeffs": [-0.0275, -0.0065, 0.0008, -0.0003], "resolution": [346, 260],
        "T_cam_imu": t_cam_imu, "timeshift_cam_imu": shift_s}])


def test_uzh_fpv_zip_layout(tmp_path):
    t_cam_imu, shift_s = random_transform(1), 0.0021
    cam = walk(200, T0, 10_000, seed=2)
    imu = compose(cam, right=t_cam_imu)  # T_world_imu = T_world_cam @ T_cam_imu
    imu = Trajectory(imu.t + int(shift_s * 1e6), imu.poses)  # the IMU clock: t_imu = t_cam + shift
    seq = tmp_path / "indoor_forward_3_davis_with_gt"
    seq.mkdir()
    write_tum_seconds(seq / "groundtruth.txt", imu, ["# timestamp tx ty tz qx qy qz qw"], with_id=True)
    img_t = T0 + np.arange(0, 2_000_000, 40_000)
    (seq / "images.txt").write_text("# id timestamp image_name\n" + "".join(
        f"{i} {t / 1e6:.6f} img/image_0_{i}.png\n" for i, t in enumerate(img_t)))
    (seq / "events.txt").write_text(f"{T0 / 1e6:.6f} 1 2 0\n")
    (tmp_path / "indoor_forward_3_davis.bag").write_bytes(b"")  # a worse-ranked duplicate is ignored
    _fpv_calib(tmp_path, t_cam_imu, shift_s)

    assert list_sequences("uzh_fpv", tmp_path) == ["indoor_forward_3"]
    spec = load_sequence("uzh_fpv", tmp_path, "indoor_forward_3")
    assert spec.events_path == seq and spec.events_topic is None
    assert spec.calibration.distortion_model == "equidistant" and spec.calibration.fx == 172.98
    assert poses_close(spec.groundtruth, cam)
    assert np.array_equal(spec.image_timestamps, img_t)
    assert spec.settings.keyframe_threshold == 5.0
    rule = spec.window_rule
    assert rule.mode == "after" and rule.duration_us == pytest.approx(40_000)
    w = spec.windows(stream(T0, T0 + 2_000_000))
    assert np.all(w.t_end - w.t_start == 40_000)
    # windows are kept only where stamped inside the ground-truth span
    assert w.stamp.min() >= cam.t[0] and w.stamp.max() <= cam.t[-1]
    assert len(w) == np.sum((img_t + 20_000 >= cam.t[0]) & (img_t + 20_000 <= cam.t[-1]))
    rec = spec.open()  # the ECD-style folder; the recording carries the camera-frame ground truth
    assert rec.events.t[0] == T0 and rec.groundtruth is spec.groundtruth and rec.calibration == spec.calibration


def test_uzh_fpv_bag_layout_and_missing_calibration(tmp_path):
    t_cam_imu = random_transform(3)
    cam = walk(50, T0, 20_000, seed=4)
    img_t = T0 + np.arange(0, 1_000_000, 33_333)
    write_bag(tmp_path / "indoor_forward_5_davis_with_gt.bag", ["/dvs/events"], {"/dvs/image_raw": img_t},
              {"/groundtruth/pose": ("pose", compose(cam, right=t_cam_imu))}, events_t0_us=T0)
    with pytest.raises(InputError, match="indoor_forward_calib_davis"):
        load_sequence("uzh_fpv", tmp_path, "indoor_forward_5")
    _fpv_calib(tmp_path, t_cam_imu, 0.0)
    spec = uzh_fpv.load(tmp_path, "indoor_forward_5")
    assert spec.events_topic == "/dvs/events" and spec.metadata["groundtruth_topic"] == "/groundtruth/pose"
    assert poses_close(spec.groundtruth, cam)
    assert np.array_equal(spec.image_timestamps, img_t)
    with pytest.raises(InputError, match="indoor_forward_3.*not found"):
        uzh_fpv.load(tmp_path, "indoor_forward_3")


# --- VECtor ---------------------------------------------------------------------------------------

def _vector_calib(root, t_cam0_body, t_cam0_cam2):
    c = root / "0_calib"
    c.mkdir()
    (c / "left_event_camera_intrinsic_results.yaml").write_text(yaml.safe_dump({
        "image_width": 640, "image_height": 480, "camera_name": "left_event",
        "camera_matrix": {"rows": 3, "cols": 3, "data": [327.3, 0, 304.9, 0, 327.4, 235.4, 0, 0, 1]},
        "distortion_model": "plumb_bob",
        "distortion_coefficients": {"rows": 1, "cols": 5, "data": [-0.03, 0.1, 0.0, 0.0, 0.0]}}))
    (c / "camera_mocap_extrinsic_results1.yaml").write_text(
        "%YAML:1.0\n" + yaml.safe_dump({"cam0": {"T_cam_body": t_cam0_body.tolist()}}))
    (c / "small_scale_joint_camera_extrinsic_results.yaml").write_text(yaml.safe_dump({
        "cam1": {"T_cam0_cam1": np.eye(4).tolist()},
        "cam2": {"T_cam0_cam2": t_cam0_cam2.ravel().tolist()},  # flat 16 numbers are accepted too
    }))


def test_vector_layout(tmp_path):
    t_cam0_body, t_cam0_cam2 = random_transform(5), random_transform(6)
    cam = walk(300, T0, 10_000, seed=7)
    body = compose(cam, right=inverse(t_cam0_cam2) @ t_cam0_body)  # T_w_body = T_w_evs inv(T_cam0_evs) T_cam0_body
    _vector_calib(tmp_path, t_cam0_body, t_cam0_cam2)
    img_start = T0 + np.arange(0, 3_000_000, 33_333)
    for name, zipped in (("corner_slow", False), ("robot_fast", True)):
        seq = tmp_path / name
        x, y, t, p = events_columns(5000, T0, T0 + 3_000_000, 640, 480, seed=8)
        write_dsec_h5(seq / f"{name}1.synced.left_event.hdf5", x, y, t, p, relative=True, compress=True)
        write_tum_seconds(seq / f"{name}1.synced.gt.txt", body, ["# VECtor ground truth", "# timestamp px py pz qx qy qz qw"])
        text = "# timestamps of the left camera\n# t_start t_end\n" + "".join(
            f"{a / 1e6:.6f} {(a + 10_000) / 1e6:.6f}\n" for a in img_start)
        if zipped:
            with zipfile.ZipFile(seq / f"{name}1.synced.left_camera.zip", "w") as z:
                z.writestr(f"{name}1.synced.left_camera/timestamp.txt", text)
        else:
            (seq / f"{name}1.synced.left_camera").mkdir()
            (seq / f"{name}1.synced.left_camera" / "timestamp.txt").write_text(text)
    assert vector.find(tmp_path) == ["corner_slow", "robot_fast"]
    slow = load_sequence("vector", tmp_path, "corner_slow")
    assert poses_close(slow.groundtruth, cam)
    assert np.array_equal(slow.image_timestamps, img_start + 5_000)  # exposure midpoints
    assert slow.calibration.distortion_model == "radtan" and slow.calibration.cx == 304.9
    assert slow.window_rule.duration_us == pytest.approx(2 * 33_333, rel=1e-4)
    fast = load_sequence("vector", tmp_path, "robot_fast")
    assert fast.window_rule.duration_us == pytest.approx(33_333 / 2, rel=1e-4)
    assert fast.settings.keyframe_threshold == 15.0
    rec = slow.open()
    assert rec.events.t[0] >= T0 and rec.groundtruth is slow.groundtruth  # t_offset applied
    w = slow.windows(rec.events)
    assert len(w) > 10 and not w.empty.all()


def test_vector_missing_calibration_is_named(tmp_path):
    seq = tmp_path / "desk_normal"
    x, y, t, p = events_columns(100, T0, T0 + 100_000, 640, 480, seed=9)
    write_dsec_h5(seq / "desk_normal1.synced.left_event.hdf5", x, y, t, p, relative=True, compress=False)
    (seq / "desk_normal1.synced.left_camera").mkdir()
    (seq / "desk_normal1.synced.left_camera" / "timestamp.txt").write_text("h\nh\n1.0 1.01\n1.033 1.043\n")
    with pytest.raises(InputError, match="left_event_camera_intrinsic_results.yaml"):
        vector.load(tmp_path, "desk_normal")


# --- HKU ------------------------------------------------------------------------------------------

def test_hku_bag_with_published_and_file_calibration(tmp_path):
    cam = walk(100, T0, 20_000, seed=10)
    img_t = T0 + np.arange(0, 2_000_000, 33_333)
    bag = tmp_path / "HKU_aggressive_translation.bag"
    imu = compose(cam, right=hku.PUBLISHED_T_CAM_IMU)
    write_bag(bag, ["/davis_right/events", "/davis_left/events"],
              {"/davis_right/image_raw": img_t + 7, "/davis_left/image_raw": img_t},
              {"/cpy_uav/viconros/odometry": ("odometry", imu)}, events_t0_us=T0)
    (tmp_path / "hku_dark_normal.bag").write_bytes(b"")
    assert hku.find(tmp_path) == ["aggressive_translation", "dark_normal"]
    spec = load_sequence("hku", tmp_path, "aggressive_translation")
    assert spec.events_topic == "/davis_left/events"  # chosen by name, not by order in the bag
    assert np.array_equal(spec.image_timestamps, img_t)
    assert spec.calibration == hku.PUBLISHED_LEFT and "published" in spec.metadata["calibration_file"]
    assert poses_close(spec.groundtruth, cam)
    rec = spec.open()
    assert len(rec.events) == 12 and rec.events.t[0] == T0  # the left topic's 3 packets of 4 events
    # with a camchain under the root, its cam0 is used
    t_cam_imu = random_transform(11)
    bag.unlink()
    write_bag(bag, ["/davis_left/events"], {"/davis_left/image_raw": img_t},
              {"/cpy_uav/viconros/odometry": ("pose", compose(cam, right=t_cam_imu))}, events_t0_us=T0)
    kalibr_camchain(tmp_path / "calib" / "stereo-camchain-imucam.yaml", [{
        "intrinsics": [250.0, 249.0, 170.0, 130.0], "distortion_model": "radtan",
        "distortion_coeffs": [-0.3, 0.1, 0.001, 0.001], "resolution": [346, 260], "T_cam_imu": t_cam_imu}])
    spec = hku.load(tmp_path, "aggressive_translation")
    assert spec.calibration.fx == 250.0 and poses_close(spec.groundtruth, cam)
    with pytest.raises(InputError, match="cannot read ROS bag"):
        hku.load(tmp_path, "dark_normal")


def test_bag_without_the_event_topic_lists_its_topics(tmp_path):
    write_bag(tmp_path / "hku_hdr_agg.bag", ["/other/events"], {"/davis_left/image_raw": T0 + np.arange(3) * 33_000}, {})
    with pytest.raises(InputError, match=r"no left event topic.*/other/events \(dvs_msgs/msg/EventArray\)"):
        hku.load(tmp_path, "hdr_agg")


# --- EDS ------------------------------------------------------------------------------------------

def _eds_sequence(root, name, gt, img_t):
    seq = root / name
    seq.mkdir(parents=True)
    x, y, t, p = events_columns(3000, T0, T0 + 2_000_000, 640, 480, seed=12)
    with h5py.File(seq / "events.h5", "w") as f:
        for k, v in zip("xytp", (x.astype(np.uint16), y.astype(np.uint16), t, p.astype(np.int8))):
            f.create_dataset(k, data=v)
    (seq / "images_timestamps.txt").write_text("".join(f"{int(v)}\n" for v in img_t))
    write_tum_seconds(seq / "stamped_groundtruth.txt", gt, ["# timestamp tx ty tz qx qy qz qw"])
    (seq / "images").mkdir()
    return seq


def test_eds_layout_windows_and_calibration(tmp_path):
    gt = walk(150, T0, 10_000, seed=13)
    img_t = T0 + np.arange(0, 1_500_000, 1e6 / 75)
    _eds_sequence(tmp_path, "00_peanuts_dark", gt, np.rint(img_t))
    assert eds.find(tmp_path) == ["00_peanuts_dark"]
    spec = load_sequence("eds", tmp_path, "00_peanuts_dark")
    assert spec.calibration == eds.PUBLISHED_EVENT_CAMERA
    assert poses_close(spec.groundtruth, gt)  # used as distributed
    assert spec.window_rule.duration_us == pytest.approx(1e6 / 75 / 2, rel=1e-3)
    assert (spec.settings.keyframe_threshold, spec.settings.hot_pixel_sigma) == (25.0, 10.0)
    kalibr_camchain(tmp_path / "calib0.yaml", [
        {"intrinsics": [766.5, 767.5, 291.0, 227.4], "distortion_model": "radtan",
         "distortion_coeffs": [-0.37, 0.17, 0.004, 0.004], "resolution": [640, 480]},
        {"intrinsics": [560.85, 560.63, 313.0, 217.3], "distortion_model": "radtan",
         "distortion_coeffs": [-0.098, 0.21, -0.005, -0.004], "resolution": [640, 480]}])
    spec = eds.load(tmp_path, "00_peanuts_dark")
    assert spec.calibration.fx == 560.85 and spec.metadata["calibration_file"].endswith("calib0.yaml")
    w = spec.windows(spec.open().events)
    assert np.allclose(w.t_end - w.t_start, np.ceil(1e6 / 75 / 2), atol=1)


# --- TUM-VIE --------------------------------------------------------------------------------------

def _tum_vie_calib(root, which, t_imu_cam2, t_imu_marker):
    write_basalt(root / f"camera-calibration{which}.json", [np.eye(4), np.eye(4), t_imu_cam2, np.eye(4)],
                 {"fx": 1050.0, "fy": 1049.0, "cx": 640.0, "cy": 360.0, "k1": 0.1, "k2": 0.01, "k3": 0.0, "k4": 0.0})
    write_basalt_mocap(root / f"mocap-imu-calibration{which}.json", t_imu_marker)


def test_tum_vie_archive_and_extracted_layouts(tmp_path):
    t_imu_cam2, t_imu_marker = random_transform(14), random_transform(15)
    cam = walk(240, TV0, 8_333, seed=16)
    marker = compose(cam, right=inverse(t_imu_cam2) @ t_imu_marker)  # T_w_marker = T_w_cam inv(T_imu_cam) T_imu_marker
    img_t = TV0 + np.arange(0, 2_000_000, 50_000)
    mocap_txt, stamps_txt = tum_vie_gt_texts(marker, img_t)
    _tum_vie_calib(tmp_path, "A", t_imu_cam2, t_imu_marker)
    _tum_vie_calib(tmp_path, "B", np.eye(4), np.eye(4))
    x, y, t, p = events_columns(4000, TV0, TV0 + 2_000_000, 1280, 720, seed=17)
    # mocap-desk: calibration A, ground truth still in the downloaded archive
    write_dsec_h5(tmp_path / "mocap-desk-events_left.h5", x, y, t, p, relative=False, compress=False)
    write_tar_gz(tmp_path / "mocap-desk-vi_gt_data.tar.gz", {
        "mocap-desk-vi_gt_data/left_images/00000.jpg": "",
        "mocap-desk-vi_gt_data/left_images/image_timestamps_left.txt": stamps_txt,
        "mocap-desk-vi_gt_data/mocap_data.txt": mocap_txt})
    # mocap-1d-trans: calibration B, everything extracted into one folder
    seq = tmp_path / "mocap-1d-trans"
    write_dsec_h5(seq / "mocap-1d-trans-events_left.h5", x, y, t, p, relative=False, compress=False)
    (seq / "left_images").mkdir()
    (seq / "left_images" / "image_timestamps_left.txt").write_text(stamps_txt)
    (seq / "mocap_data.txt").write_text(mocap_txt)
    assert tum_vie.find(tmp_path) == ["mocap-1d-trans", "mocap-desk"]
    desk = load_sequence("tum_vie", tmp_path, "mocap-desk")
    assert desk.metadata["calibration_set"] == "A" and desk.metadata["groundtruth_source"].endswith(".tar.gz")
    assert poses_close(desk.groundtruth, cam)
    assert (desk.calibration.width, desk.calibration.height, desk.calibration.fx) == (1280, 720, 1050.0)
    assert desk.calibration.distortion_model == "equidistant"
    assert desk.window_rule.duration_us == 25_000 and desk.settings.hot_pixel_sigma == 6.0
    assert desk.metadata["mocap_time_offsets_not_applied"]["mocap_to_imu_offset_ns"] == 1250
    one_d = tum_vie.load(tmp_path, "mocap-1d-trans")
    assert one_d.metadata["calibration_set"] == "B"
    assert poses_close(one_d.groundtruth, marker)  # calibration B here is the identity
    w = desk.windows(desk.open().events)
    assert np.all(w.t_end - w.t_start == 25_000) and np.all(np.diff(w.t_start) == 50_000)


def test_tum_vie_needs_the_right_calibration_set(tmp_path):
    _tum_vie_calib(tmp_path, "A", np.eye(4), np.eye(4))
    x, y, t, p = events_columns(10, TV0, TV0 + 1000, 1280, 720, seed=18)
    write_dsec_h5(tmp_path / "mocap-6dof-events_left.h5", x, y, t, p, relative=False, compress=False)
    with pytest.raises(InputError, match="calibration B"):
        tum_vie.load(tmp_path, "mocap-6dof")
    assert tum_vie.calibration_set("loop-floor3") == "A" and tum_vie.calibration_set("mocap-3d-trans") == "B"


# --- RPG ------------------------------------------------------------------------------------------

def test_rpg_bag_names_and_hand_eye(tmp_path):
    cam = walk(60, T0, 20_000, seed=19)
    img_t = T0 + np.arange(0, 1_200_000, 40_000)
    marker = compose(cam, right=inverse(rpg.T_MARKER_CAM0))
    write_bag(tmp_path / "rpg_bin_edited.bag", ["/davis/left/events", "/davis/right/events"],
              {"/davis/left/image_raw": img_t}, {"/optitrack/davis_stereo": ("pose", marker)}, size=(240, 180))
    write_bag(tmp_path / "boxes2.bag", ["/davis_left/events"], {"/davis_left/image_raw": img_t}, {}, size=(240, 180))
    write_bag(tmp_path / "reader.bag", ["/davis_left/events"], {"/davis_left/image_raw": img_t}, {}, size=(240, 180))
    assert rpg.find(tmp_path) == ["bin", "boxes2", "reader"]
    spec = load_sequence("rpg", tmp_path, "bin")
    assert spec.events_topic == "/davis/left/events" and spec.calibration == rpg.PUBLISHED_LEFT
    assert poses_close(spec.groundtruth, cam)
    assert spec.settings.keyframe_threshold == 5.0
    boxes = rpg.load(tmp_path, "boxes2")
    assert boxes.groundtruth is None and boxes.window_rule.valid_us is None
    assert boxes.events_topic == "/davis_left/events"


# --- MVSEC ----------------------------------------------------------------------------------------

def test_mvsec_layout_and_event_index_windows(tmp_path):
    cam = walk(100, T0, 10_000, seed=20)
    n = 1000
    t_ev = np.sort(np.random.default_rng(21).integers(T0, T0 + 1_000_000, n))
    img_t = T0 + np.arange(50_000, 1_000_000, 50_000)
    inds = np.searchsorted(t_ev, img_t)
    with h5py.File(tmp_path / "indoor_flying1_data.hdf5", "w") as f:
        ev = np.c_[np.arange(n) % 346, np.arange(n) % 260, t_ev / 1e6, np.where(np.arange(n) % 3, 1.0, -1.0)]
        f.create_dataset("davis/left/events", data=ev)
        f.create_dataset("davis/left/image_raw_ts", data=img_t / 1e6)
        f.create_dataset("davis/left/image_raw_event_inds", data=inds)
    with h5py.File(tmp_path / "indoor_flying1_gt.hdf5", "w") as f:
        f.create_dataset("davis/left/pose", data=cam.matrices())
        f.create_dataset("davis/left/pose_ts", data=cam.t / 1e6)
    kalibr_camchain(tmp_path / "indoor_flying_calib" / "camchain-imucam-indoor_flying.yaml", [
        {"intrinsics": [226.38, 226.15, 173.65, 133.73], "distortion_model": "equidistant",
         "distortion_coeffs": [-0.048, 0.009, -0.004, 0.0004], "resolution": [346, 260]},
        {"intrinsics": [226.48, 226.35, 174.5, 133.2], "distortion_model": "equidistant",
         "distortion_coeffs": [-0.046, 0.004, 0.0, 0.0], "resolution": [346, 260]}])
    assert mvsec.find(tmp_path) == ["indoor_flying1"]
    spec = load_sequence("mvsec", tmp_path, "indoor_flying1")
    assert spec.events_topic == "davis/left" and spec.calibration.fx == 226.38
    assert np.allclose(spec.groundtruth.positions, cam.positions) and np.abs(spec.groundtruth.t - cam.t).max() <= 1
    events = EventArray.from_arrays(ev[:, 0], ev[:, 1], np.rint(ev[:, 2] * 1e6), ev[:, 3], 260, 346)
    w = spec.windows(events)
    inside = (img_t[1:] >= spec.groundtruth.t[0]) & (img_t[1:] <= spec.groundtruth.t[-1])
    assert np.array_equal(w.start, inds[:-1][inside]) and np.array_equal(w.stop, inds[1:][inside])
    assert np.array_equal(w.stamp, img_t[1:][inside])
    rec = spec.open()
    assert len(rec.events) == n and np.array_equal(spec.windows(rec.events).counts, w.counts)


# --- TartanAir and simulated ----------------------------------------------------------------------

def test_tartanair_ned_poses_become_optical_frame(tmp_path):
    ned = walk(20, 0, 1, seed=22)
    folder = tmp_path / "abandonedfactory" / "Easy" / "P000"
    (folder / "image_left").mkdir(parents=True)
    (folder / "depth_left").mkdir()
    for i in range(20):
        name = f"{i:06d}_left"
        if i == 0:
            cv2.imwrite(str(folder / "image_left" / f"{name}.png"), np.zeros((480, 640, 3), np.uint8))
        else:
            (folder / "image_left" / f"{name}.png").write_bytes(b"")
        np.save(folder / "depth_left" / f"{name}_depth.npy", np.zeros((1, 1), np.float32))
    np.savetxt(folder / "pose_left.txt", ned.poses)
    assert tartanair.find(tmp_path) == ["abandonedfactory/Easy/P000"]
    spec = load_sequence("tartanair", tmp_path, "abandonedfactory/Easy/P000")
    p = np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0.0]])  # optical axes (x right, y down, z forward) in NED
    r_ned = quat_to_matrix(ned.quaternions)
    assert np.allclose(spec.groundtruth.positions, ned.positions @ p.T)
    assert np.allclose(quat_to_matrix(spec.groundtruth.quaternions), p @ r_ned @ p.T)
    # ... which is the paper's column permutation [1, 2, 0, 4, 5, 3, 6] (quaternion sign aside)
    assert np.allclose(spec.groundtruth.positions, ned.positions[:, [1, 2, 0]])
    permuted = ned.poses[:, [4, 5, 3, 6]]
    assert np.allclose(np.abs(np.sum(spec.groundtruth.quaternions * permuted, axis=1)), 1.0)
    assert np.array_equal(spec.groundtruth.t, np.arange(20) * 100_000)
    assert (spec.calibration.fx, spec.calibration.cx, spec.calibration.cy) == (320, 320, 240)
    assert spec.window_rule.mode == "between"
    with pytest.raises(InputError, match="no event stream"):
        spec.open()
    events = stream(0, 1_900_000, w=640, h=480)
    w = spec.windows(events)
    assert len(w) == 19 and np.array_equal(w.stamp, np.arange(1, 20) * 100_000)


def test_simulated_sequences_are_eventvo_h5_files(tmp_path):
    gt = walk(30, 0, 10_000, seed=23)
    events = stream(0, 300_000, w=64, h=48)
    from eventvo.events.calibration import Calibration

    calib = Calibration(64, 48, 50.0, 50.0, 32.0, 24.0)
    (tmp_path / "runs").mkdir()
    write_h5(tmp_path / "runs" / "seq_a.h5", events, calibration=calib, groundtruth=gt,
             image_timestamps=np.arange(0, 300_000, 20_000))
    write_h5(tmp_path / "seq_b.h5", events, groundtruth=gt)
    write_h5(tmp_path / "seq_c.h5", events, calibration=calib, groundtruth=gt)
    with h5py.File(tmp_path / "seq_c.h5", "a") as f:  # a simulator file: depth maps at the frame times
        f.create_dataset("depth/t", data=np.arange(0, 300_000, 100_000))
        f.create_dataset("depth/inv_depth", data=np.zeros((3, 48, 64), np.float16))
        f.create_dataset("depth/poses", data=gt.interpolate(np.arange(0, 300_000, 100_000)))
    with h5py.File(tmp_path / "foreign.h5", "w") as f:
        f.create_dataset("x", data=np.zeros(3))
    assert list_sequences("simulated", tmp_path) == ["runs/seq_a", "seq_b", "seq_c"]
    a = load_sequence("simulated", tmp_path, "runs/seq_a")
    assert a.calibration == calib and poses_close(a.groundtruth, gt)
    assert a.window_rule.mode == "between" and len(a.windows(events)) == 14
    b = load_sequence("simulated", tmp_path, "seq_b")
    assert b.window_rule.mode == "fixed"
    wb = b.windows(events)
    assert np.all(wb.t_end - wb.t_start == 50_000)
    c = load_sequence("simulated", tmp_path, "seq_c")
    assert c.window_rule.mode == "between" and "depth/t" in c.window_rule.description
    assert np.array_equal(c.windows(events).stamp, [100_000, 200_000])
    # A stream read elsewhere (the oracle reads the file for its depth maps) is adopted as open() gives it.
    from eventvo.sim.sequence import read_sequence

    opened, adopted = c.open(), c.adopt(read_sequence(tmp_path / "seq_c.h5").recording)
    assert np.array_equal(adopted.events.t, opened.events.t) and adopted.calibration == opened.calibration
    assert adopted.metadata == opened.metadata and poses_close(adopted.groundtruth, opened.groundtruth)


def test_registry_and_root_errors(tmp_path):
    assert list(DATASETS)[:7] == ["uzh_fpv", "vector", "hku", "eds", "tum_vie", "rpg", "mvsec"]
    with pytest.raises(ConfigError, match="unknown dataset"):
        list_sequences("kitti", tmp_path)
    with pytest.raises(InputError, match="not a folder"):
        list_sequences("eds", tmp_path / "missing")
    for name in DATASETS:
        assert list_sequences(name, tmp_path) == []
