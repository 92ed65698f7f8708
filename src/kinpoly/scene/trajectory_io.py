"""Camera trajectories as users have them (SLAM / VIO output) -> the head camera of an ``EgoSequence``.

The one entry point is ``load_camera_trajectory``: read a file, express the camera in our camera frame,
resample to 30 Hz and align the world to the floor. Each step is a function of its own.

Formats
-------
* **TUM** (``.txt``): the TUM RGB-D benchmark's text format, also written by ORB-SLAM and evo: one pose
  per line, ``timestamp tx ty tz qx qy qz qw`` (seconds, metres, quaternion **xyzw**), ``#`` comments.
  The pose is camera-to-world. The camera axes are a convention of the producing system; ORB-SLAM and
  most visual SLAM use OpenCV's (x right, y down, z forward), the default here.
* **Aria MPS** (``.csv``): Project Aria's Machine Perception Services trajectory,
  ``closed_loop_trajectory.csv`` (columns ``graph_uid, tracking_timestamp_us, utc_timestamp_ns,
  {tx,ty,tz,qx,qy,qz,qw}_world_device, device_linear_velocity_{x,y,z}_device,
  angular_velocity_{x,y,z}_device, gravity_{x,y,z}_world, quality_score`` and, in newer outputs,
  ``geo_available`` and ``*_ecef_device``), or ``open_loop_trajectory.csv`` (the same with
  ``_odometry`` for ``_world`` and ``session_uid`` for ``graph_uid``). The pose is T_world_device
  (device-to-world), quaternion xyzw; time is ``tracking_timestamp_us``. Column names are from the
  projectaria_tools documentation ("MPS output - Trajectory") and its sample files. ``gravity_*`` is the
  gravity vector in the world frame (MPS writes ``[0, 0, -9.81]``; other sources such as Aria Digital
  Twin ground truth use ``[0, -9.81, 0]``), which ``align_to_floor`` uses when present.

Camera conventions (``CAMERA_CONVENTIONS``)
-------------------------------------------
A convention names the input camera's axes; ``to_kinpoly_frame`` right-multiplies each orientation by
the fixed rotation ``R_in_ours`` whose columns are our camera axes (x forward, y left, z up: the head
body's axes, ``scene.camera``) written in the input camera's axes, so ``R_world_ours = R_world_in @
R_in_ours``; positions do not change.

* ``"opencv"``: x right, y down, z forward (TUM / ORB-SLAM / COLMAP).
* ``"aria"``: the Aria *device* frame, which is the left SLAM camera's frame (projectaria_tools, "3D
  coordinate frame conventions"). That camera is mounted turned by 90 degrees: on a level head its
  axes point about x down, y left, z forward. This is our reading of two public trajectories (the MPS
  sample and an Aria Digital Twin ground-truth file: the device x axis is within 25 degrees of gravity
  while the wearer stands), not a documented number. The camera is also canted outward and downward by
  a device-specific rotation (``T_device_cpf`` of the device calibration); it is *not* removed, so
  the heading and pitch carry a constant offset of that size. With the calibration at hand, pass
  ``R_device_cpf @ CAMERA_CONVENTIONS["cpf"]`` as the convention instead.
* ``"cpf"``: Aria's central pupil frame: x left, y up, z forward.
* ``"kinpoly"``: ours (identity).

A (3, 3) rotation matrix (``R_in_ours``) is accepted wherever a convention name is.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.motion.clip import DEFAULT_FPS
from kinpoly.motion.fileio import atomic_path

#: convention name -> R_in_ours (columns: our x forward, y left, z up in the input camera's axes)
CAMERA_CONVENTIONS: dict[str, np.ndarray] = {
    "opencv": np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]),
    "aria": np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),
    "cpf": np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
    "kinpoly": np.eye(3),
}
#: the camera convention a file format implies when the caller names none
FORMAT_CONVENTIONS = {"tum": "opencv", "aria": "aria"}

_TUM_FIELDS = "timestamp tx ty tz qx qy qz qw"


@dataclass
class CameraTrajectory:
    """A camera trajectory: times ``t`` (N,) in seconds, strictly increasing; poses ``pose`` (N, 7),
    camera-to-world position (m) + quaternion wxyz, of a camera whose axes follow ``convention``;
    ``gravity`` (3,) the gravity vector in the same world frame when the source knows it (else None);
    ``source`` where it came from; ``transform`` (4, 4) the world change ``align_to_floor`` applied
    (``x_aligned = transform @ [x_input, 1]``), identity until then."""

    t: np.ndarray
    pose: np.ndarray
    gravity: np.ndarray | None = None
    source: str = ""
    convention: str = "kinpoly"
    transform: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __post_init__(self):
        self.t = np.asarray(self.t, dtype=np.float64).ravel()
        self.pose = np.asarray(self.pose, dtype=np.float64)
        where = self.source or None
        if self.pose.ndim != 2 or self.pose.shape[1] != 7 or len(self.pose) != len(self.t) or not len(self.t):
            raise KinpolyError(f"a trajectory needs t (N,) and pose (N, 7) with N >= 1, got {self.t.shape} "
                               f"and {self.pose.shape}", where)
        if len(self.t) > 1 and np.any(np.diff(self.t) <= 0):
            raise KinpolyError("trajectory timestamps must be strictly increasing", where)
        if self.gravity is not None:
            self.gravity = np.asarray(self.gravity, dtype=np.float64).ravel()
            if self.gravity.shape != (3,) or not np.linalg.norm(self.gravity) > 1e-9:
                raise KinpolyError(f"gravity must be a non-zero 3-vector, got {self.gravity}", where)

    @property
    def num_frames(self) -> int:
        return int(len(self.t))

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])


def _unit_quats(q: np.ndarray) -> np.ndarray:
    return rot.quat_standardize(q / np.linalg.norm(q, axis=-1, keepdims=True))


# -- TUM ----------------------------------------------------------------------------------------
def read_tum(path: str | Path) -> CameraTrajectory:
    """A TUM trajectory file (module doc); any malformed line is a ``KinpolyError`` naming its number."""
    path = Path(path)
    if not path.is_file():
        raise KinpolyError("file not found", path)
    try:
        lines = path.read_text().splitlines()
    except (UnicodeDecodeError, OSError) as exc:
        raise KinpolyError(f"not a readable text file ({exc})", path) from None
    rows, prev = [], None
    for lineno, line in enumerate(lines, start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        parts = [p for p in re.split(r"[\s,]+", text) if p]
        if len(parts) != 8:
            raise KinpolyError(f"line {lineno}: expected 8 numbers ({_TUM_FIELDS}), got {len(parts)}", path)
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise KinpolyError(f"line {lineno}: not a number in {text!r}", path) from None
        if not all(math.isfinite(v) for v in vals):
            raise KinpolyError(f"line {lineno}: NaN or infinite value", path)
        if math.sqrt(sum(v * v for v in vals[4:])) < 1e-9:
            raise KinpolyError(f"line {lineno}: zero-length quaternion", path)
        if prev is not None and vals[0] <= prev:
            raise KinpolyError(f"line {lineno}: timestamp {parts[0]} is not after the previous one", path)
        prev = vals[0]
        rows.append(vals)
    if not rows:
        raise KinpolyError(f"no poses in the file (expected lines '{_TUM_FIELDS}')", path)
    a = np.asarray(rows)
    quat = _unit_quats(a[:, [7, 4, 5, 6]])  # xyzw in the file
    return CameraTrajectory(t=a[:, 0], pose=np.concatenate([a[:, 1:4], quat], axis=1), source=str(path),
                            convention=FORMAT_CONVENTIONS["tum"])


def write_tum(path: str | Path, traj: CameraTrajectory) -> None:
    """Write ``traj`` as a TUM file (quaternions xyzw); atomically, no partial file on failure."""
    q = traj.pose[:, 3:]
    lines = [f"# {_TUM_FIELDS}  (camera convention: {traj.convention})"]
    lines += [f"{t:.9f} " + " ".join(f"{v:.9f}" for v in (*p[:3], x, y, z, w))
              for t, p, (w, x, y, z) in zip(traj.t, traj.pose, q)]
    with atomic_path(path) as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n")


# -- Aria MPS -----------------------------------------------------------------------------------
def _aria_columns(frame: str) -> list[str]:
    return [f"{c}_{frame}_device" for c in ("tx", "ty", "tz", "qx", "qy", "qz", "qw")]


def read_aria_mps(path: str | Path, graph_uid: str | None = None) -> CameraTrajectory:
    """An Aria MPS trajectory CSV (closed or open loop, module doc), read by column name.

    A closed-loop file can hold several world frames (one per ``graph_uid``) when the recording's map
    broke apart; poses of different frames cannot be mixed, so such a file needs ``graph_uid``.
    """
    path = Path(path)
    if not path.is_file():
        raise KinpolyError("file not found", path)
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            header = [h.strip() for h in (reader.fieldnames or [])]
            raw = list(reader)
    except (UnicodeDecodeError, OSError, csv.Error) as exc:
        raise KinpolyError(f"not a readable CSV file ({exc})", path) from None
    frame = "odometry" if "tx_odometry_device" in header and "tx_world_device" not in header else "world"
    uid_col = "graph_uid" if frame == "world" else "session_uid"
    needed = ["tracking_timestamp_us", *_aria_columns(frame)]
    missing = [c for c in needed if c not in header]
    if missing:
        raise KinpolyError(f"missing column(s) {', '.join(missing)}: not an Aria MPS trajectory "
                           f"(closed_loop_trajectory.csv); found {', '.join(header) or 'no header'}", path)
    grav_cols = [f"gravity_{a}_{frame}" for a in "xyz"]
    has_gravity = all(c in header for c in grav_cols)
    raw = [{k.strip(): v for k, v in r.items() if k is not None} for r in raw]
    if uid_col in header:
        uids: dict[str, int] = {}
        for r in raw:
            uids[r[uid_col]] = uids.get(r[uid_col], 0) + 1
        if graph_uid is not None:
            if graph_uid not in uids:
                raise KinpolyError(f"no rows with {uid_col} {graph_uid!r}; found {sorted(uids)}", path)
        elif len(uids) > 1:
            listing = ", ".join(f"{u} ({n} rows)" for u, n in sorted(uids.items(), key=lambda kv: -kv[1]))
            raise KinpolyError(f"the trajectory has {len(uids)} separate world frames ({uid_col}: {listing}); "
                               "choose one with graph_uid=", path)
    cols = needed + (grav_cols if has_gravity else [])
    rows, prev = [], None
    for i, r in enumerate(raw):
        lineno = i + 2  # the header is line 1
        if graph_uid is not None and r.get(uid_col) != graph_uid:
            continue
        try:
            vals = [float(r[c]) for c in cols]
        except (TypeError, ValueError):
            bad = next(c for c in cols if not _is_number(r.get(c)))
            raise KinpolyError(f"line {lineno}: column {bad} is not a number ({r.get(bad)!r})", path) from None
        if not all(math.isfinite(v) for v in vals):
            raise KinpolyError(f"line {lineno}: NaN or infinite value", path)
        if math.sqrt(sum(v * v for v in vals[4:8])) < 1e-9:
            raise KinpolyError(f"line {lineno}: zero-length quaternion", path)
        if prev is not None and vals[0] <= prev:
            raise KinpolyError(f"line {lineno}: tracking_timestamp_us {r['tracking_timestamp_us']} is not after "
                               "the previous one", path)
        prev = vals[0]
        rows.append(vals)
    if not rows:
        raise KinpolyError("no poses in the file", path)
    a = np.asarray(rows)
    gravity = a[:, 8:11].mean(axis=0) if has_gravity else None
    if gravity is not None and not np.linalg.norm(gravity) > 1e-9:
        gravity = None  # some exports write zeros when gravity is unknown
    quat = _unit_quats(a[:, [7, 4, 5, 6]])
    return CameraTrajectory(t=a[:, 0] * 1e-6, pose=np.concatenate([a[:, 1:4], quat], axis=1),
                            gravity=gravity, source=str(path), convention=FORMAT_CONVENTIONS["aria"])


def _is_number(text) -> bool:
    try:
        float(text)
        return True
    except (TypeError, ValueError):
        return False


# -- conversion, resampling, alignment ----------------------------------------------------------
def convention_matrix(convention) -> np.ndarray:
    """``R_in_ours`` (3, 3) of a convention name or a given rotation matrix."""
    if isinstance(convention, str):
        if convention not in CAMERA_CONVENTIONS:
            raise KinpolyError(f"unknown camera convention {convention!r}; known: {', '.join(CAMERA_CONVENTIONS)} "
                               "(or a 3x3 rotation matrix)")
        return CAMERA_CONVENTIONS[convention]
    r = np.asarray(convention, dtype=np.float64)
    if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
        raise KinpolyError(f"a camera convention matrix must be a 3x3 rotation, got {r.tolist()}")
    return r


def to_kinpoly_frame(traj: CameraTrajectory, convention=None) -> CameraTrajectory:
    """The same trajectory with each camera orientation expressed in our camera axes (x forward, y left,
    z up): ``R_world_ours = R_world_in @ R_in_ours``. ``convention`` defaults to ``traj.convention``."""
    r = convention_matrix(traj.convention if convention is None else convention)
    q_fix = rot.matrix_to_quat(r)
    quat = rot.quat_standardize(rot.quat_mul(traj.pose[:, 3:], np.broadcast_to(q_fix, traj.pose[:, 3:].shape)))
    return replace(traj, pose=np.concatenate([traj.pose[:, :3], quat], axis=1), convention="kinpoly")


def interpolate_poses(t: np.ndarray, pose: np.ndarray, t_new: np.ndarray) -> np.ndarray:
    """Poses (N, 7) at times ``t`` (N,) -> poses (M, 7) at ``t_new`` (M,) within ``[t[0], t[-1]]``:
    position linearly, orientation by slerp between the two neighbouring samples."""
    if len(t) == 1:
        return np.repeat(pose[:1], len(t_new), axis=0)
    i = np.clip(np.searchsorted(t, t_new, side="right") - 1, 0, len(t) - 2)
    w = np.clip((t_new - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0)
    pos = pose[i, :3] * (1.0 - w)[:, None] + pose[i + 1, :3] * w[:, None]
    quat = rot.quat_standardize(rot.quat_slerp(pose[i, 3:], pose[i + 1, 3:], w))
    return np.concatenate([pos, quat], axis=1)


def resample(traj: CameraTrajectory, fps: float = DEFAULT_FPS) -> CameraTrajectory:
    """Uniform samples at ``fps`` from the first timestamp to the last (the last one when the span is
    a whole number of frames), position linear, orientation slerp."""
    if not (math.isfinite(fps) and fps > 0):
        raise KinpolyError(f"fps must be positive, got {fps}")
    n = int(math.floor(traj.duration_s * fps + 1e-6)) + 1
    t_new = traj.t[0] + np.arange(n) / fps
    return replace(traj, t=t_new, pose=interpolate_poses(traj.t, traj.pose, t_new))


def default_camera_height() -> float:
    """Height (m) of our humanoid's head camera standing at rest: where ``align_to_floor`` puts the
    median camera height unless told otherwise."""
    from kinpoly.humanoid.fk import rest_qpos
    from kinpoly.scene.camera import head_camera_pose

    return float(head_camera_pose(rest_qpos()[None])[0, 2])


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (3, 3) taking unit vector ``a`` to unit vector ``b``."""
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.dot(a, b))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return rot.axis_angle_to_matrix(np.pi * perp / np.linalg.norm(perp))
    return rot.axis_angle_to_matrix(axis / s * math.atan2(s, c))


def align_to_floor(traj: CameraTrajectory, camera_height: float | None = None) -> CameraTrajectory:
    """The trajectory in a floor-aligned world, as ``EgoSequence`` wants it (Z-up, floor at z = 0).

    1. Level: rotate the world so that "up" becomes +z. Up is ``-gravity`` when the source gives
       gravity; else the mean of the camera's up axis (its z) over the trajectory, since heads are
       mostly upright (a trajectory spent looking down tilts this estimate by the mean pitch).
    2. Heading: rotate about z so that the first camera looks along +x; move the first camera to
       x = y = 0.
    3. Height: shift z so that the median camera height is ``camera_height`` (default
       ``default_camera_height()``, our humanoid standing; monocular SLAM has no metric floor).

    The camera must already be in our axes (``to_kinpoly_frame``). The rigid change applied is
    composed into ``transform``.
    """
    if traj.convention != "kinpoly":
        raise KinpolyError(f"align_to_floor needs the camera in kinpoly axes, not {traj.convention!r}: "
                           "convert it with to_kinpoly_frame first", traj.source or None)
    h = default_camera_height() if camera_height is None else float(camera_height)
    mats = rot.quat_to_matrix(traj.pose[:, 3:])
    if traj.gravity is not None:
        up = -traj.gravity / np.linalg.norm(traj.gravity)
    else:
        up = mats[:, :, 2].mean(axis=0)
        if np.linalg.norm(up) < 1e-6:
            raise KinpolyError("cannot estimate 'up': the camera's up axis averages to zero", traj.source or None)
        up = up / np.linalg.norm(up)
    level = _rotation_between(up, np.array([0.0, 0.0, 1.0]))
    yaw = float(rot.quat_yaw(rot.matrix_to_quat(level @ mats[0])))
    r = rot.axis_angle_to_matrix(np.array([0.0, 0.0, -yaw])) @ level
    pos = traj.pose[:, :3] @ r.T
    shift = np.array([-pos[0, 0], -pos[0, 1], h - float(np.median(pos[:, 2]))])
    quat = rot.quat_standardize(rot.quat_mul(np.broadcast_to(rot.matrix_to_quat(r), traj.pose[:, 3:].shape),
                                             traj.pose[:, 3:]))
    step = np.eye(4)
    step[:3, :3], step[:3, 3] = r, shift
    gravity = None if traj.gravity is None else r @ traj.gravity
    return replace(traj, pose=np.concatenate([pos + shift, quat], axis=1), gravity=gravity,
                   transform=step @ traj.transform)


def read_camera_trajectory(path: str | Path, fmt: str = "auto", graph_uid: str | None = None) -> CameraTrajectory:
    """Read a TUM (``.txt``) or Aria MPS (``.csv``) file; ``fmt`` "tum" / "aria" overrides the extension."""
    path = Path(path)
    if fmt == "auto":
        fmt = {".txt": "tum", ".tum": "tum", ".csv": "aria"}.get(path.suffix.lower(), "")
        if not fmt:
            raise KinpolyError("cannot tell the trajectory format from the extension (.txt: TUM, .csv: Aria "
                               "MPS); pass fmt='tum' or fmt='aria'", path)
    if fmt == "tum":
        if graph_uid is not None:
            raise KinpolyError("graph_uid applies to Aria MPS files only", path)
        return read_tum(path)
    if fmt == "aria":
        return read_aria_mps(path, graph_uid=graph_uid)
    raise KinpolyError(f"unknown trajectory format {fmt!r}; expected 'auto', 'tum' or 'aria'", path)


def load_camera_trajectory(path: str | Path, fmt: str = "auto", fps: float = DEFAULT_FPS, convention=None,
                           camera_height: float | None = None, graph_uid: str | None = None) -> CameraTrajectory:
    """Read, convert to our camera axes (``convention`` defaults to the format's: TUM "opencv", Aria
    "aria"), resample to ``fps`` and ``align_to_floor``: the head camera trajectory an estimator takes.
    Its ``pose`` (T, 7) is what ``EgoSequence.head_pose_input`` holds."""
    traj = to_kinpoly_frame(read_camera_trajectory(path, fmt, graph_uid=graph_uid), convention)
    return align_to_floor(resample(traj, fps), camera_height)
