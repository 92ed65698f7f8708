"""Pose-tracking metrics: E_root, E_cam, E_mpjpe, E_acc (Kin_poly appendix, "Evaluation Metrics").

All inputs are numpy arrays (anything ``np.asarray`` takes) in the project's conventions: world Z-up,
metres, quaternions ``wxyz``, one row per frame (30 Hz). ``pred`` is the estimate, ``gt`` the ground
truth; both must have the same shape.
"""

from __future__ import annotations

import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.metrics._checks import float_array, same_shape

__all__ = ["accel_error_mm", "camera_error", "mpjpe_mm", "pose_transforms", "root_error"]

M_TO_MM = 1000.0


def pose_transforms(poses: np.ndarray, name: str = "poses") -> np.ndarray:
    """4x4 homogeneous transforms (T, 4, 4) of poses (T, >=7): position ``[:, :3]``, quaternion ``[:, 3:7]``.

    The quaternion need not be unit length (it is normalised); a zero-length one is an error.
    """
    p = float_array(poses, name, ndim=2, shape="(T, 7) or (T, 76)")
    if p.shape[1] < 7:
        raise KinpolyError(f"{name} must have at least 7 columns (position 3, quaternion wxyz 4), got {p.shape}")
    norms = np.linalg.norm(p[:, 3:7], axis=1)
    if np.any(norms < 1e-9):
        raise KinpolyError(f"{name} has a zero-length quaternion (first at frame {int(np.argmax(norms < 1e-9))})")
    m = np.zeros((p.shape[0], 4, 4))
    m[:, :3, :3] = rot.quat_to_matrix(p[:, 3:7])
    m[:, :3, 3] = p[:, :3]
    m[:, 3, 3] = 1.0
    return m


def _transform_error(pred: np.ndarray, gt: np.ndarray, name_pred: str, name_gt: str) -> float:
    a = float_array(pred, name_pred, ndim=2, shape="(T, 7) or (T, 76)")
    b = float_array(gt, name_gt, ndim=2, shape="(T, 7) or (T, 76)")
    same_shape(a, b, name_pred, name_gt)
    m_pred = pose_transforms(a, name_pred)
    m_gt = pose_transforms(b, name_gt)
    # Inverse of a rigid transform [R p; 0 1] is [R^T -R^T p; 0 1] (exact, no np.linalg.inv needed).
    inv_gt = np.zeros_like(m_gt)
    r_t = np.swapaxes(m_gt[:, :3, :3], 1, 2)
    inv_gt[:, :3, :3] = r_t
    inv_gt[:, :3, 3] = -np.einsum("tij,tj->ti", r_t, m_gt[:, :3, 3])
    inv_gt[:, 3, 3] = 1.0
    diff = np.eye(4) - m_pred @ inv_gt
    return float(np.linalg.norm(diff, ord="fro", axis=(1, 2)).mean())


def root_error(pred_qpos: np.ndarray, gt_qpos: np.ndarray) -> float:
    """E_root (unitless): mean over frames of ``||I - M_t Mhat_t^{-1}||_F``.

    ``M_t`` is the 4x4 root transform of the estimate at frame t (rotation from the root quaternion
    ``qpos[t, 3:7]``, translation ``qpos[t, :3]`` in metres), ``Mhat_t`` that of the ground truth.

    Shapes: ``pred_qpos``, ``gt_qpos`` (T, 76) -- or any (T, >=7) with position and quaternion first.
    Returns a float: 0 for identical roots; a pure translation error of ``e`` metres contributes
    ``|e|`` (the top-right column of the difference); a rotation error of angle ``theta`` contributes
    ``2 sqrt(2) |sin(theta/2)|`` to the rotation block (``sqrt(2 * (2 - 2 cos theta))``) plus the
    translation block ``p - R_err p_hat``, which depends on where the world origin is (the metric is
    not invariant to moving the origin when the orientations differ -- the paper's definition).
    The value is symmetric in ``pred`` and ``gt`` for rigid transforms.
    """
    return _transform_error(pred_qpos, gt_qpos, "pred_qpos", "gt_qpos")


def camera_error(pred_cam: np.ndarray, gt_cam: np.ndarray) -> float:
    """E_cam (unitless): :func:`root_error` on camera poses (T, 7) = position (3, m) + quaternion (wxyz).

    The caller extracts the estimated camera trajectory (head pose plus the camera mount's offset).
    """
    return _transform_error(pred_cam, gt_cam, "pred_cam", "gt_cam")


def _joint_pair(pred: np.ndarray, gt: np.ndarray, min_frames: int) -> tuple[np.ndarray, np.ndarray]:
    a = float_array(pred, "pred_joints", ndim=3, last=3, min_frames=min_frames, shape="(T, J, 3)")
    b = float_array(gt, "gt_joints", ndim=3, last=3, min_frames=min_frames, shape="(T, J, 3)")
    same_shape(a, b, "pred_joints", "gt_joints")
    if a.shape[1] < 1:
        raise KinpolyError(f"pred_joints needs at least one joint, got {a.shape}")
    return a, b


def mpjpe_mm(pred_joints: np.ndarray, gt_joints: np.ndarray) -> float:
    """E_mpjpe (mm): root-relative mean per-joint position error.

    Shapes: (T, J, 3) joint positions in metres (MuJoCo body order, ``MotionClip.joint_positions()``;
    joint 0 is the pelvis/root). Each frame's joints are made root-relative by subtracting joint 0 of
    that frame (the paper: "computed after setting the root translation to zero"); the result is
    ``1000 * mean_{t, j} || (p_tj - p_t0) - (g_tj - g_t0) ||_2``. The root's own orientation is kept,
    so a root rotation error still shows up in the other joints.
    """
    a, b = _joint_pair(pred_joints, gt_joints, min_frames=1)
    rel_a = a - a[:, :1]
    rel_b = b - b[:, :1]
    return float(np.linalg.norm(rel_a - rel_b, axis=-1).mean() * M_TO_MM)


def accel_error_mm(pred_joints: np.ndarray, gt_joints: np.ndarray) -> float:
    """E_acc (mm/frame^2): mean per-joint error of joint accelerations.

    Shapes: (T, J, 3) joint positions in metres, T >= 3. The acceleration at each interior frame is
    the second finite difference ``x[t+1] - 2 x[t] + x[t-1]`` (per frame^2, *not* divided by dt^2),
    in mm; the result is ``mean_{t=1..T-2, j} || acc_pred_tj - acc_gt_tj ||_2``. Positions are used as
    given (world frame, not root-relative), so root motion counts.
    """
    a, b = _joint_pair(pred_joints, gt_joints, min_frames=3)
    acc_a = a[2:] - 2.0 * a[1:-1] + a[:-2]
    acc_b = b[2:] - 2.0 * b[1:-1] + b[:-2]
    return float(np.linalg.norm(acc_a - acc_b, axis=-1).mean() * M_TO_MM)
