"""Camera trajectory files (TUM, Aria MPS), camera conventions, resampling and floor alignment."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.scene.trajectory_io import (
    CAMERA_CONVENTIONS,
    CameraTrajectory,
    align_to_floor,
    default_camera_height,
    load_camera_trajectory,
    read_aria_mps,
    read_tum,
    resample,
    to_kinpoly_frame,
    write_tum,
)

ARIA_COLUMNS = ["graph_uid", "tracking_timestamp_us", "utc_timestamp_ns", "tx_world_device", "ty_world_device",
                "tz_world_device", "qx_world_device", "qy_world_device", "qz_world_device", "qw_world_device",
                "device_linear_velocity_x_device", "device_linear_velocity_y_device",
                "device_linear_velocity_z_device", "angular_velocity_x_device", "angular_velocity_y_device",
                "angular_velocity_z_device", "gravity_x_world", "gravity_y_world", "gravity_z_world",
                "quality_score", "geo_available"]


def walk(n: int = 61, duration: float = 2.0, height: float = 1.6, seed: int = 0) -> CameraTrajectory:
    """A head camera in our axes walking along +x at 1 m/s from the origin, looking ahead with a little
    head sway (yaw, pitch); irregular timestamps."""
    rng = np.random.default_rng(seed)
    t = np.sort(np.concatenate([[0.0, duration], rng.uniform(0, duration, n - 2)]))
    pos = np.stack([t, 0.05 * np.sin(3 * t), height + 0.02 * np.sin(6 * t)], axis=1)
    yaw, pitch = 0.1 * np.sin(2 * t), 0.15 + 0.05 * np.cos(2 * t)
    quat = rot.quat_mul(rot.quat_from_yaw(yaw), rot.axis_angle_to_quat(pitch[:, None] * [0.0, 1.0, 0.0]))
    return CameraTrajectory(t=t, pose=np.concatenate([pos, quat], axis=1), source="walk")


def in_world(traj: CameraTrajectory, r_world: np.ndarray, offset, convention: str) -> tuple[np.ndarray, np.ndarray]:
    """Positions and camera quaternions of ``traj`` in another world (x_other = r_world x + offset) with
    the camera axes of ``convention``."""
    pos = traj.pose[:, :3] @ r_world.T + offset
    r_cam = r_world @ rot.quat_to_matrix(traj.pose[:, 3:]) @ CAMERA_CONVENTIONS[convention].T
    return pos, rot.matrix_to_quat(r_cam)


def tum_text(t, pos, quat) -> str:
    return "\n".join(f"{ti:.9f} {p[0]:.9f} {p[1]:.9f} {p[2]:.9f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f} {q[0]:.9f}"
                     for ti, p, q in zip(t, pos, quat)) + "\n"


def write_aria(path, t, pos, quat, gravity=(0.0, 0.0, -9.81), uids=None, columns=ARIA_COLUMNS):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        for k, (ti, p, q) in enumerate(zip(t, pos, quat)):
            row = {"graph_uid": uids[k] if uids else "a1b2", "tracking_timestamp_us": int(round(1e9 + ti * 1e6)),
                   "utc_timestamp_ns": -1, "tx_world_device": p[0], "ty_world_device": p[1], "tz_world_device": p[2],
                   "qx_world_device": q[1], "qy_world_device": q[2], "qz_world_device": q[3], "qw_world_device": q[0],
                   "gravity_x_world": gravity[0], "gravity_y_world": gravity[1], "gravity_z_world": gravity[2],
                   "quality_score": 0.9, "geo_available": 0}
            w.writerow({c: row.get(c, 0.0) for c in columns})


def assert_same_poses(a: np.ndarray, b: np.ndarray, atol: float = 1e-6):
    np.testing.assert_allclose(a[:, :3], b[:, :3], atol=atol)
    assert np.all(rot.quat_angle_between(a[:, 3:], b[:, 3:]) < 1e-5)


# -- TUM -----------------------------------------------------------------------------------------
def test_tum_round_trip_and_xyzw_order(tmp_path):
    traj = walk()
    write_tum(tmp_path / "w.txt", traj)
    back = read_tum(tmp_path / "w.txt")
    np.testing.assert_allclose(back.t, traj.t, atol=1e-9)
    assert_same_poses(back.pose, traj.pose)
    assert back.convention == "opencv" and back.gravity is None

    (tmp_path / "one.txt").write_text("# comment\n\n  \n1.5 1 2 3 0 0 0.70710678 0.70710678\n# end\n")
    one = read_tum(tmp_path / "one.txt")
    np.testing.assert_allclose(one.pose[0], [1, 2, 3, np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-8)
    assert one.t[0] == 1.5


@pytest.mark.parametrize("body, message", [
    ("0 0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n", "line 2: expected 8 numbers"),
    ("0 0 0 0 0 0 0 1\n1 0 0 x 0 0 0 1\n", "line 2: not a number"),
    ("# c\n0 0 0 nan 0 0 0 1\n", "line 2: NaN or infinite"),
    ("0 0 0 0 0 0 0 0\n", "line 1: zero-length quaternion"),
    ("1 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n", "line 2: timestamp 1 is not after"),
    ("# only a comment\n\n", "no poses"),
    ("", "no poses"),
])
def test_tum_malformed(tmp_path, body, message):
    path = tmp_path / "bad.txt"
    path.write_text(body)
    with pytest.raises(KinpolyError, match=message) as info:
        read_tum(path)
    assert info.value.path == path


def test_tum_missing_file(tmp_path):
    with pytest.raises(KinpolyError, match="file not found"):
        read_tum(tmp_path / "nope.txt")


# -- Aria MPS ------------------------------------------------------------------------------------
def test_aria_closed_loop(tmp_path):
    traj = walk()
    path = tmp_path / "closed_loop_trajectory.csv"
    write_aria(path, traj.t, traj.pose[:, :3], traj.pose[:, 3:], gravity=(0.0, -9.81, 0.0))
    back = read_aria_mps(path)
    np.testing.assert_allclose(back.t - back.t[0], traj.t, atol=1e-6)
    assert_same_poses(back.pose, traj.pose)
    np.testing.assert_allclose(back.gravity, [0.0, -9.81, 0.0])
    assert back.convention == "aria"


def test_aria_open_loop_and_no_gravity(tmp_path):
    traj = walk(n=5)
    cols = [c.replace("graph_uid", "session_uid").replace("_world_device", "_odometry_device")
            for c in ARIA_COLUMNS if not c.startswith("gravity")]
    path = tmp_path / "open_loop_trajectory.csv"
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for ti, p in zip(traj.t, traj.pose):
            w.writerow(["s", int(ti * 1e6), -1, *p[:3], p[4], p[5], p[6], p[3]] + [0.0] * 6 + [1.0, 0])
    back = read_aria_mps(path)
    assert back.gravity is None
    assert_same_poses(back.pose, traj.pose)


def test_aria_missing_columns_named(tmp_path):
    path = tmp_path / "t.csv"
    write_aria(path, [0.0], [[0, 0, 0]], [[1, 0, 0, 0]],
               columns=[c for c in ARIA_COLUMNS if c not in ("qw_world_device", "tracking_timestamp_us")])
    with pytest.raises(KinpolyError, match="tracking_timestamp_us, qw_world_device") as info:
        read_aria_mps(path)
    assert info.value.path == path


def test_aria_bad_rows(tmp_path):
    traj = walk(n=4)
    path = tmp_path / "t.csv"
    write_aria(path, traj.t, traj.pose[:, :3], traj.pose[:, 3:])
    lines = path.read_text().splitlines()
    lines[3] = lines[3].replace(lines[3].split(",")[3], "oops", 1)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(KinpolyError, match="line 4: column tx_world_device is not a number"):
        read_aria_mps(path)
    write_aria(path, [0.0, 0.0], [[0, 0, 0]] * 2, [[1, 0, 0, 0]] * 2)
    with pytest.raises(KinpolyError, match="line 3: tracking_timestamp_us .* not after"):
        read_aria_mps(path)


def test_aria_several_world_frames(tmp_path):
    traj = walk(n=6)
    path = tmp_path / "t.csv"
    write_aria(path, traj.t, traj.pose[:, :3], traj.pose[:, 3:], uids=["g1"] * 4 + ["g2"] * 2)
    with pytest.raises(KinpolyError, match=r"2 separate world frames .*g1 \(4 rows\)"):
        read_aria_mps(path)
    assert read_aria_mps(path, graph_uid="g2").num_frames == 2
    with pytest.raises(KinpolyError, match="no rows with graph_uid 'g3'"):
        read_aria_mps(path, graph_uid="g3")


# -- conventions ---------------------------------------------------------------------------------
@pytest.mark.parametrize("convention, axes", [
    # the input camera's x, y, z axes in the world when it looks along world +x, upright
    ("opencv", ([0, -1, 0], [0, 0, -1], [1, 0, 0])),  # right, down, forward
    ("aria", ([0, 0, -1], [0, 1, 0], [1, 0, 0])),  # down, left, forward
    ("cpf", ([0, 1, 0], [0, 0, 1], [1, 0, 0])),  # left, up, forward
    ("kinpoly", ([1, 0, 0], [0, 1, 0], [0, 0, 1])),
])
def test_conventions_look_forward_upright(convention, axes):
    r_world_cam = np.array(axes, dtype=float).T
    traj = CameraTrajectory(t=[0.0], pose=[[0, 0, 1.5, *rot.matrix_to_quat(r_world_cam)]], convention=convention)
    out = to_kinpoly_frame(traj)
    np.testing.assert_allclose(rot.quat_to_matrix(out.pose[0, 3:]), np.eye(3), atol=1e-9)
    assert out.convention == "kinpoly"
    np.testing.assert_allclose(out.pose[0, :3], [0, 0, 1.5])


def test_convention_matrix_and_errors():
    traj = walk(n=3)
    r = rot.axis_angle_to_matrix(np.array([0.0, 0.0, 0.3]))
    out = to_kinpoly_frame(traj, r)
    np.testing.assert_allclose(rot.quat_to_matrix(out.pose[:, 3:]), rot.quat_to_matrix(traj.pose[:, 3:]) @ r,
                               atol=1e-9)
    with pytest.raises(KinpolyError, match="unknown camera convention 'ros'"):
        to_kinpoly_frame(traj, "ros")
    with pytest.raises(KinpolyError, match="3x3 rotation"):
        to_kinpoly_frame(traj, np.diag([1.0, 1.0, -1.0]))


# -- resampling ----------------------------------------------------------------------------------
def test_resample_uniform_linear_and_slerp():
    t = np.array([0.0, 0.1, 0.45, 0.5, 1.0])
    yaw = 2.0 * t  # constant turn rate: slerp between samples is exact
    pose = np.concatenate([np.stack([3 * t, -t, 1 + 0 * t], axis=1), rot.quat_from_yaw(yaw)], axis=1)
    out = resample(CameraTrajectory(t=t + 7.0, pose=pose), fps=30)
    assert out.num_frames == 31
    np.testing.assert_allclose(np.diff(out.t), 1 / 30, atol=1e-12)
    tt = out.t - 7.0
    np.testing.assert_allclose(out.pose[:, :3], np.stack([3 * tt, -tt, 1 + 0 * tt], axis=1), atol=1e-12)
    np.testing.assert_allclose(rot.quat_yaw(out.pose[:, 3:]), 2.0 * tt, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(out.pose[:, 3:], axis=1), 1.0, atol=1e-12)


def test_resample_single_pose_and_bad_fps():
    one = CameraTrajectory(t=[2.0], pose=[[0, 0, 0, 1, 0, 0, 0]])
    assert resample(one).num_frames == 1
    with pytest.raises(KinpolyError, match="fps must be positive"):
        resample(one, fps=0)


# -- floor alignment -----------------------------------------------------------------------------
def tilted_world() -> tuple[np.ndarray, np.ndarray]:
    r = rot.axis_angle_to_matrix(np.array([0.4, -1.1, 2.0]))
    return r, np.array([2.0, -5.0, 0.7])


def test_align_with_gravity_recovers_the_walk():
    traj = walk()
    r, off = tilted_world()
    pos, quat = in_world(traj, r, off, "kinpoly")
    given = CameraTrajectory(t=traj.t, pose=np.concatenate([pos, quat], axis=1), gravity=r @ [0, 0, -9.81])
    h = float(np.median(traj.pose[:, 2]))
    out = align_to_floor(given, camera_height=h)
    # the walk starts at the origin looking along +x (yaw 0 at t = 0), so alignment returns it
    assert abs(rot.quat_yaw(traj.pose[0, 3:])) < 1e-12
    assert_same_poses(out.pose, traj.pose)
    np.testing.assert_allclose(out.gravity, [0, 0, -9.81], atol=1e-9)
    homog = np.concatenate([pos, np.ones((len(pos), 1))], axis=1)
    np.testing.assert_allclose((homog @ out.transform.T)[:, :3], out.pose[:, :3], atol=1e-9)


def test_align_without_gravity_uses_the_mean_up_axis():
    traj = walk()
    # remove the constant pitch so that the head is upright on average, as the estimate assumes
    flat = traj.pose.copy()
    flat[:, 3:] = rot.quat_from_yaw(rot.quat_yaw(traj.pose[:, 3:]))
    r, off = tilted_world()
    pos, quat = in_world(CameraTrajectory(t=traj.t, pose=flat), r, off, "kinpoly")
    out = align_to_floor(CameraTrajectory(t=traj.t, pose=np.concatenate([pos, quat], axis=1)))
    assert abs(np.median(out.pose[:, 2]) - default_camera_height()) < 1e-9
    np.testing.assert_allclose(out.pose[:, :2], flat[:, :2], atol=1e-6)
    up = rot.quat_to_matrix(out.pose[:, 3:])[:, :, 2]
    assert np.all(up[:, 2] > 0.999)


def test_align_needs_our_axes_and_default_height_is_standing():
    assert 1.4 < default_camera_height() < 1.8
    with pytest.raises(KinpolyError, match="to_kinpoly_frame"):
        align_to_floor(CameraTrajectory(t=[0.0], pose=[[0, 0, 0, 1, 0, 0, 0]], convention="opencv"))


# -- the one entry point -------------------------------------------------------------------------
def test_load_tum_from_a_y_down_slam_world(tmp_path):
    """ORB-SLAM style: OpenCV camera axes, world = the first camera's frame (y down, z forward)."""
    traj = walk()
    r_world = CAMERA_CONVENTIONS["opencv"].T  # ours -> the first camera's axes (camera looks along +x)
    pos, quat = in_world(traj, r_world, np.zeros(3), "opencv")
    (tmp_path / "slam.txt").write_text("# ORB-SLAM\n" + tum_text(traj.t + 1000.0, pos, quat))
    # monocular SLAM: the pitch makes the mean camera up a little off vertical; camera height given
    out = load_camera_trajectory(tmp_path / "slam.txt", camera_height=1.6)
    assert out.num_frames == 61 and np.allclose(np.diff(out.t), 1 / 30)
    mats = rot.quat_to_matrix(out.pose[:, 3:])
    assert np.all(mats[:, 2, 2] > 0.95)  # upright
    assert out.pose[-1, 0] > 1.9 and abs(out.pose[-1, 1]) < 0.1  # walked 2 m along +x
    np.testing.assert_allclose(out.pose[0, :2], 0.0, atol=1e-9)
    assert abs(np.median(out.pose[:, 2]) - 1.6) < 1e-9


def test_load_aria_y_up_world_with_gravity(tmp_path):
    """Aria Digital Twin style: device axes, a Y-up world, gravity (0, -9.81, 0) in the file."""
    traj = walk()
    r_world = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])  # ours (z up) -> y up
    pos, quat = in_world(traj, r_world, np.array([0.3, 1.7, -2.0]), "aria")
    write_aria(tmp_path / "closed_loop_trajectory.csv", traj.t, pos, quat, gravity=(0.0, -9.81, 0.0))
    out = load_camera_trajectory(tmp_path / "closed_loop_trajectory.csv", camera_height=1.6)
    expected = resample(traj)
    expected.pose[:, 2] += 1.6 - np.median(expected.pose[:, 2])
    assert_same_poses(out.pose, expected.pose, atol=1e-5)


def test_load_unknown_extension(tmp_path):
    (tmp_path / "x.json").write_text("{}")
    with pytest.raises(KinpolyError, match="fmt='tum'"):
        load_camera_trajectory(tmp_path / "x.json")
    with pytest.raises(KinpolyError, match="unknown trajectory format 'kitti'"):
        load_camera_trajectory(tmp_path / "x.json", fmt="kitti")
