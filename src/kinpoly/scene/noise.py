"""Input noise for synthetic sequences: the head camera as VIO/SLAM reports it, the object as a detector.

A synthetic ``EgoSequence`` has exact ground truth; a real estimator sees neither the camera nor the
object exactly. ``apply_vio_noise`` turns the ground-truth camera into ``head_pose_input`` and
``apply_detection_noise`` turns the ground-truth object into ``object_pose_input``. Both take a
``numpy.random.Generator``, so a sequence's seed reproduces its noise.

VIO model (``VioNoise``)
------------------------
VIO drifts with the distance travelled, not with time: standing still, it holds its pose; walking, its
errors accumulate. The model is a *drifting world frame* ``D_t`` (a yaw rotation ``psi_t`` about world
z plus a translation), so the reported trajectory is ``p'_t = D_t(p_t)``, ``q'_t = Rz(psi_t) q_t``
and position and heading drift consistently (a heading error bends the rest of the walk, as in
odometry). Per frame, with ``dd_t = |p_t - p_{t-1}|`` the distance moved:

* translation increment ``drift_per_m * dd_t * u_t`` and heading increment
  ``yaw_drift_deg_per_m * dd_t * w_t``, where the drift rates ``u_t`` (3-vector, ``E|u|^2 = 1``) and
  ``w_t`` (``E w^2 = 1``) are random but change slowly: Ornstein-Uhlenbeck processes in the distance
  walked with correlation length ``drift_corr_m``. The heading increment pivots about the current
  position, so the reported pose does not jump; later motion is turned.
* So the drift after a walk of ``L`` metres has RMS ``per_m * sqrt(2 c^2 (L/c - 1 + exp(-L/c)))``
  (``c = drift_corr_m``, ``drift_rms``): ``per_m * L`` for walks shorter than ``c``, growing like
  ``sqrt(L)`` beyond.
* On top, white jitter: ``jitter_pos_m`` per axis on the position, ``jitter_rot_deg`` per axis on the
  orientation (a rotation in the camera's own frame).

Detection model (``DetectionNoise``)
------------------------------------
An object detector / 6-DoF pose estimator errs more the farther the object is, and errs alike on
consecutive frames (the view barely changes). The objects rest on the floor and stay upright, so the
noise is horizontal position (x, y) and yaw only: per axis ``sigma(d) * n_t`` with ``sigma(d) =
pos_std_m * (1 + d / distance_scale)`` (``d`` the camera-object distance of that frame) and yaw
``yaw_std_deg * n_t``, each ``n_t`` a unit-variance AR(1) process with correlation time
``corr_time_s`` (``n_t = a n_{t-1} + sqrt(1 - a^2) xi_t``, ``a = exp(-dt / corr_time_s)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.motion.clip import DEFAULT_FPS


@dataclass
class VioNoise:
    """How a VIO/SLAM system misreports the head camera (module doc)."""

    drift_per_m: float = 0.01  #: RMS position drift per metre walked: ~1% is typical of VIO odometry
    yaw_drift_deg_per_m: float = 0.1  #: RMS heading drift per metre: gravity fixes roll and pitch, not yaw
    drift_corr_m: float = 10.0  #: distance over which a drift keeps its direction: VIO biases change slowly
    jitter_pos_m: float = 0.003  #: white position noise per axis and frame: mm-level frame-to-frame noise
    jitter_rot_deg: float = 0.2  #: white rotation noise per axis and frame: a fraction of a degree
    clean: bool = False  #: no noise: the input comes back unchanged


@dataclass
class DetectionNoise:
    """How an object detector misreports an upright object's pose (module doc)."""

    pos_std_m: float = 0.03  #: horizontal position noise per axis near the camera: detectors err by cm
    yaw_std_deg: float = 5.0  #: heading noise: yaw is the least certain part of a box's 6-DoF estimate
    distance_scale: float = 2.0  #: distance (m) at which the position noise doubles: depth error grows
    corr_time_s: float = 0.5  #: correlation time of the errors: consecutive frames see nearly one view
    clean: bool = False  #: no noise: the input comes back unchanged


def _check_poses(poses: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(poses, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 7 or not len(a):
        raise KinpolyError(f"'{name}' must be (T, 7) poses (position + quaternion wxyz), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise KinpolyError(f"'{name}' has NaN or infinite values")
    return a


def _ou(steps: np.ndarray, corr: float, dim: int, rng: np.random.Generator) -> np.ndarray:
    """(T, dim) unit-variance (per component) Ornstein-Uhlenbeck samples at spacings ``steps`` (T,)
    (``steps[0]`` unused): exact discretization, stationary from the first sample."""
    xi = rng.standard_normal((len(steps), dim))
    a = np.exp(-steps / corr) if math.isfinite(corr) else np.ones(len(steps))
    b = np.sqrt(np.maximum(0.0, 1.0 - a * a))
    out = np.empty_like(xi)
    out[0] = xi[0]
    for k in range(1, len(steps)):
        out[k] = a[k] * out[k - 1] + b[k] * xi[k]
    return out


def drift_rms(per_m: float, distance_m: float, corr_m: float) -> float:
    """RMS drift after ``distance_m`` metres of a drift of ``per_m`` per metre with correlation length
    ``corr_m`` (module doc); the units of ``per_m`` (m/m or deg/m) carry over."""
    if not math.isfinite(corr_m):
        return per_m * distance_m
    x = distance_m / corr_m
    return per_m * corr_m * math.sqrt(2.0 * (x - 1.0 + math.exp(-x)))


def apply_vio_noise(head_pose: np.ndarray, noise: VioNoise, rng: np.random.Generator) -> np.ndarray:
    """Ground-truth camera poses (T, 7, world, quat wxyz) -> the poses a VIO system reports (T, 7)."""
    pose = _check_poses(head_pose, "head_pose")
    if noise.clean:
        return pose.copy()
    p = pose[:, :3]
    dd = np.concatenate([[0.0], np.linalg.norm(np.diff(p, axis=0), axis=1)])
    u = _ou(dd, noise.drift_corr_m, 3, rng) / math.sqrt(3.0)
    w = _ou(dd, noise.drift_corr_m, 1, rng)[:, 0]
    de = noise.drift_per_m * dd[:, None] * u
    dpsi = math.radians(noise.yaw_drift_deg_per_m) * dd * w
    psi = np.cumsum(dpsi)
    # D_t(x) = Rz(psi_t) x + c_t, c_t = c_{t-1} + Rz(psi_{t-1}) ((I - Rz(dpsi_t)) p_t + de_t)
    cd, sd = np.cos(dpsi), np.sin(dpsi)
    pivot = np.stack([p[:, 0] - (cd * p[:, 0] - sd * p[:, 1]), p[:, 1] - (sd * p[:, 0] + cd * p[:, 1]),
                      np.zeros(len(p))], axis=1)
    prev = rot.quat_to_matrix(rot.quat_from_yaw(np.concatenate([[0.0], psi[:-1]])))
    c = np.cumsum(np.einsum("tij,tj->ti", prev, pivot + de), axis=0)
    r_drift = rot.quat_to_matrix(rot.quat_from_yaw(psi))
    pos = np.einsum("tij,tj->ti", r_drift, p) + c
    quat = rot.quat_mul(rot.quat_from_yaw(psi), pose[:, 3:])
    pos = pos + noise.jitter_pos_m * rng.standard_normal(pos.shape)
    jitter = math.radians(noise.jitter_rot_deg) * rng.standard_normal((len(pos), 3))
    quat = rot.quat_standardize(rot.quat_normalize(rot.quat_mul(quat, rot.axis_angle_to_quat(jitter))))
    return np.concatenate([pos, quat], axis=1)


def apply_detection_noise(object_pose: np.ndarray, camera_pose: np.ndarray, noise: DetectionNoise,
                          rng: np.random.Generator, fps: float = DEFAULT_FPS) -> np.ndarray:
    """Ground-truth object poses (T, 7, world) seen from camera poses (T, 7, world) at ``fps`` -> the
    object poses a detector reports (T, 7): x, y and yaw perturbed, height and tilt kept."""
    obj = _check_poses(object_pose, "object_pose")
    cam = _check_poses(camera_pose, "camera_pose")
    if len(cam) != len(obj):
        raise KinpolyError(f"object_pose has {len(obj)} frames but camera_pose has {len(cam)}")
    if noise.clean:
        return obj.copy()
    n = _ou(np.full(len(obj), 1.0 / fps), noise.corr_time_s, 3, rng)
    dist = np.linalg.norm(obj[:, :3] - cam[:, :3], axis=1)
    sigma = noise.pos_std_m * (1.0 + dist / noise.distance_scale)
    out = obj.copy()
    out[:, :2] += sigma[:, None] * n[:, :2]
    yaw = math.radians(noise.yaw_std_deg) * n[:, 2]
    out[:, 3:] = rot.quat_standardize(rot.quat_normalize(rot.quat_mul(rot.quat_from_yaw(yaw), obj[:, 3:])))
    return out
