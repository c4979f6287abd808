"""Tiny files in the benchmark datasets' download layouts (for the dataset-loader tests)."""

from __future__ import annotations

import json
import tarfile
from pathlib import Path

import h5py
import hdf5plugin
import numpy as np
import yaml

from eventvo.trajectory import Trajectory
from eventvo.rigid import invert_matrix, matrix_to_pose, pose_to_matrix, quat_normalize


def walk(n: int, t0_us: int, dt_us: int, seed: int) -> Trajectory:
    """A smooth random camera trajectory (metres)."""
    rng = np.random.default_rng(seed)
    pos = np.cumsum(rng.normal(size=(n, 3)) * 0.02, axis=0)
    q = quat_normalize(np.cumsum(rng.normal(size=(n, 4)) * 0.02, axis=0) + [0, 0, 0, 1])
    return Trajectory.from_arrays(t0_us + np.arange(n, dtype=np.int64) * dt_us, np.c_[pos, q])


def random_transform(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return pose_to_matrix(np.r_[rng.normal(size=3) * 0.1, quat_normalize(rng.normal(size=4))])


def compose(traj: Trajectory, left: np.ndarray | None = None, right: np.ndarray | None = None) -> Trajectory:
    """``left @ T @ right`` per pose, by plain matrix products."""
    m = traj.matrices()
    if left is not None:
        m = left @ m
    if right is not None:
        m = m @ right
    return Trajectory(traj.t.copy(), matrix_to_pose(m))


def poses_close(a: Trajectory, b: Trajectory) -> bool:
    """Same stamps, positions and orientations (quaternion sign ignored)."""
    dots = np.abs(np.sum(a.quaternions * b.quaternions, axis=1))
    return (np.array_equal(a.t, b.t) and np.allclose(a.positions, b.positions, atol=1e-9)
            and np.allclose(dots, 1.0, atol=1e-9))


def write_tum_seconds(path: Path, traj: Trajectory, header: list[str], with_id: bool = False) -> None:
    rows = [f"{i} " * with_id + f"{t / 1e6:.6f} " + " ".join(f"{v:.12f}" for v in p)
            for i, (t, p) in enumerate(zip(traj.t, traj.poses))]
    path.write_text("\n".join(header + rows) + "\n")


def kalibr_camchain(path: Path, cams: list[dict]) -> None:
    data = {}
    for i, c in enumerate(cams):
        entry = {
            "camera_model": "pinhole",
            "intrinsics": list(c["intrinsics"]),
            "distortion_model": c["distortion_model"],
            "distortion_coeffs": list(c["distortion_coeffs"]),
            "resolution": list(c["resolution"]),
            "rostopic": c.get("rostopic", f"/cam{i}/image_raw"),
        }
        if "T_cam_imu" in c:
            entry["T_cam_imu"] = np.asarray(c["T_cam_imu"]).tolist()
        if "timeshift_cam_imu" in c:
            entry["timeshift_cam_imu"] = c["timeshift_cam_imu"]
        data[f"cam{i}"] = entry
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data, sort_keys=False))


def events_columns(n: int, t0_us: int, t1_us: int, width: int, height: int, seed: int):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(t0_us, t1_us, n)).astype(np.int64)
    return rng.integers(0, width, n), rng.integers(0, height, n), t, rng.integers(0, 2, n)


# --- ROS bags -------------------------------------------------------------------------------------

_DVS_EVENT = "uint16 x\nuint16 y\ntime ts\nbool polarity\n"
_DVS_ARRAY = "std_msgs/Header header\nuint32 height\nuint32 width\ndvs_msgs/Event[] events\n"


def _typestore():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    types = {}
    types.update(get_types_from_msg(_DVS_EVENT, "dvs_msgs/msg/Event"))
    types.update(get_types_from_msg(_DVS_ARRAY, "dvs_msgs/msg/EventArray"))
    ts.register(types)
    return ts


def _header(ts, t_us: int, seq: int = 0):
    T = ts.types
    return T["std_msgs/msg/Header"](seq=seq, stamp=T["builtin_interfaces/msg/Time"](sec=int(t_us // 1_000_000),
                                    nanosec=int(t_us % 1_000_000) * 1000), frame_id="")


def write_bag(path: Path, event_topics: list[str], image_topics: dict[str, np.ndarray],
              pose_topics: dict[str, tuple[str, Trajectory]], size=(346, 260), events_t0_us: int = 0) -> None:
    """A ROS 1 bag: a few dvs_msgs/EventArray packets, tiny images at the given stamps, poses.

    pose_topics: topic -> (``pose`` | ``odometry``, trajectory).
    """
    from rosbags.rosbag1 import Writer

    ts = _typestore()
    T = ts.types
    path.parent.mkdir(parents=True, exist_ok=True)
    w, h = size
    with Writer(path) as writer:
        for topic in event_topics:
            conn = writer.add_connection(topic, "dvs_msgs/msg/EventArray", typestore=ts)
            for k in range(3):
                t = events_t0_us + k * 10_000
                evs = [T["dvs_msgs/msg/Event"](x=j, y=j, ts=_header(ts, t + j).stamp, polarity=bool(j % 2)) for j in range(4)]
                msg = T["dvs_msgs/msg/EventArray"](header=_header(ts, t, k), height=h, width=w, events=evs)
                writer.write(conn, t * 1000, ts.serialize_ros1(msg, "dvs_msgs/msg/EventArray"))
        for topic, stamps in image_topics.items():
            conn = writer.add_connection(topic, "sensor_msgs/msg/Image", typestore=ts)
            for k, t in enumerate(stamps):
                msg = T["sensor_msgs/msg/Image"](header=_header(ts, int(t), k), height=2, width=2, encoding="mono8",
                                                 is_bigendian=0, step=2, data=np.zeros(4, np.uint8))
                writer.write(conn, int(t) * 1000, ts.serialize_ros1(msg, "sensor_msgs/msg/Image"))
        for topic, (kind, traj) in pose_topics.items():
            msgtype = "nav_msgs/msg/Odometry" if kind == "odometry" else "geometry_msgs/msg/PoseStamped"
            conn = writer.add_connection(topic, msgtype, typestore=ts)
            for k, (t, p) in enumerate(zip(traj.t, traj.poses)):
                pose = T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                    orientation=T["geometry_msgs/msg/Quaternion"](x=p[3], y=p[4], z=p[5], w=p[6]))
                if kind == "odometry":
                    cov = np.zeros(36)
                    twist = T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](x=0, y=0, z=0),
                                                         angular=T["geometry_msgs/msg/Vector3"](x=0, y=0, z=0))
                    msg = T["nav_msgs/msg/Odometry"](
                        header=_header(ts, int(t), k), child_frame_id="body",
                        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
                        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=cov))
                else:
                    msg = T["geometry_msgs/msg/PoseStamped"](header=_header(ts, int(t), k), pose=pose)
                writer.write(conn, int(t) * 1000, ts.serialize_ros1(msg, msgtype))


# --- HDF5 -----------------------------------------------------------------------------------------

def write_dsec_h5(path: Path, x, y, t_abs, p, *, relative: bool, compress: bool) -> None:
    """events/{x,y,t,p} + ms_to_idx (+ t_offset when ``relative``), as VECtor / TUM-VIE ship them."""
    path.parent.mkdir(parents=True, exist_ok=True)
    opts = dict(hdf5plugin.Zstd()) if compress else {}
    off = int(t_abs[0]) if relative else 0
    t = (t_abs - off).astype(np.uint32 if relative else np.int64)
    with h5py.File(path, "w") as f:
        g = f.create_group("events")
        g.create_dataset("x", data=np.asarray(x, np.uint16), **opts)
        g.create_dataset("y", data=np.asarray(y, np.uint16), **opts)
        g.create_dataset("t", data=t, **opts)
        g.create_dataset("p", data=np.asarray(p, np.uint8), **opts)
        ms = np.searchsorted(t, np.arange(int(t[-1]) // 1000 + 2) * 1000).astype(np.uint64)
        f.create_dataset("ms_to_idx", data=ms)
        if relative:
            f.create_dataset("t_offset", data=np.array([off], np.int64))


# --- Basalt JSON (TUM-VIE) --------------------------------------------------------------------------

def _pose7(m: np.ndarray) -> dict:
    return dict(zip(("px", "py", "pz", "qx", "qy", "qz", "qw"), matrix_to_pose(m).tolist()))


def write_basalt(path: Path, t_imu_cams: list[np.ndarray], event_intrinsics: dict) -> None:
    frame = {"camera_type": "kb4", "intrinsics": {"fx": 700.0, "fy": 700.0, "cx": 512.0, "cy": 512.0,
                                                  "k1": 0.01, "k2": 0.0, "k3": 0.0, "k4": 0.0}}
    event = {"camera_type": "kb4", "intrinsics": event_intrinsics}
    data = {"value0": {
        "T_imu_cam": [_pose7(m) for m in t_imu_cams],
        "intrinsics": [frame, frame, event, event],
        "resolution": [[1024, 1024], [1024, 1024], [1280, 720], [1280, 720]],
    }}
    path.write_text(json.dumps(data, indent=1))


def write_basalt_mocap(path: Path, t_imu_marker: np.ndarray) -> None:
    data = {"value0": {"T_imu_marker": _pose7(t_imu_marker), "T_moc_world": _pose7(np.eye(4)),
                       "mocap_time_offset_ns": 0, "mocap_to_imu_offset_ns": 1250}}
    path.write_text(json.dumps(data, indent=1))


def tum_vie_gt_texts(marker: Trajectory, image_stamps: np.ndarray) -> tuple[str, str]:
    mocap = "# timestamp[us] px py pz qx qy qz qw\n" + "".join(
        f"{t} " + " ".join(f"{v:.12f}" for v in p) + "\n" for t, p in zip(marker.t, marker.poses))
    stamps = "# timestamp[us]\n" + "".join(f"{int(t)}\n" for t in image_stamps)
    return mocap, stamps


def write_tar_gz(path: Path, members: dict[str, str]) -> None:
    import io

    with tarfile.open(path, "w:gz") as tar:
        for name, text in members.items():
            data = text.encode()
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))


def inverse(m: np.ndarray) -> np.ndarray:
    return invert_matrix(m)
