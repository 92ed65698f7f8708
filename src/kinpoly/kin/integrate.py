"""``T_finite``: the kinematic policy's action integrated into the next pose (paper Eq. 1, dt = 1/30 s),
and its inverse, which turns two consecutive ground-truth poses into the action that links them.

Action layout (:data:`ACTION_DIM` = 144), in the paper's order ``(omega_t, v_t, j^rot_{t+1})``
---------------------------------------------------------------------------------------------
===============  =======  ==================================================================
slice            size     meaning
===============  =======  ==================================================================
``ROOT_ANGVEL``  0:3      root angular velocity ``omega`` (rad/s), world angular velocity
                          expressed in the agent-centric (heading) frame of ``q_t``
``ROOT_LINVEL``  3:6      root linear velocity ``v`` (m/s), world velocity expressed in the
                          heading frame of ``q_t``
``JOINT_ROT``    6:144    next joint rotations, 23 joints x 6 (MuJoCo body order): each joint's
                          local rotation *relative to its current one*, ``D = R_t^T R_{t+1}``,
                          as ``matrix_to_6d(D) - IDENTITY_6D``
===============  =======  ==================================================================

The heading frame is the UHC's (``kinpoly.kin.context``): world axes turned about +Z by the root's
heading at t. Integration, with ``h = yaw_quat(q_root,t)`` and ``R_h`` its matrix:

* ``p_{t+1} = p_t + dt R_h v``
* ``q_root,t+1 = exp(dt R_h omega) * q_root,t`` (a world-frame rotation increment; w >= 0)
* ``R_{t+1} = R_t sixd_to_matrix(IDENTITY_6D + d)`` per joint, then back to each body's hinge angles
  (``humanoid.hinges.matrix_to_hinge``).

Why the joint part is relative and offset by the identity: a zero action then means "keep the pose,
stand still" (a freshly initialized policy whose last layer is scaled down starts there), the 6D is
continuous (no Euler or quaternion-sign jumps) and Gaussian noise on it (RL, std 0.04) perturbs each
joint by a small rotation about its current one. It carries the same information as the paper's
absolute ``j^rot_{t+1}`` (``q_t`` is known), and the loss is on the resulting pose either way.

Everything is batched over B and differentiable. :func:`t_finite_inverse` is exact up to float
rounding for per-frame root turns below pi and for hinge angles in the canonical Euler ranges
(middle angle within +-pi/2), which is how every pose in our data is stored.
"""

from __future__ import annotations

import numpy as np
import torch

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.hinges import hinge_to_matrix, matrix_to_hinge
from kinpoly.humanoid.skeleton import NQ, NUM_JOINTS
from kinpoly.kin.context import DT

__all__ = [
    "ACTION_DIM",
    "IDENTITY_6D",
    "JOINT_ROT",
    "ROOT_ANGVEL",
    "ROOT_LINVEL",
    "identity_6d",
    "split_action",
    "t_finite",
    "t_finite_inverse",
]

ROOT_ANGVEL = slice(0, 3)
ROOT_LINVEL = slice(3, 6)
JOINT_ROT = slice(6, 6 + 6 * NUM_JOINTS)
ACTION_DIM = 6 + 6 * NUM_JOINTS  # 144
#: 6D of the identity rotation (first two columns of I)
IDENTITY_6D = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)


def identity_6d(like: torch.Tensor) -> torch.Tensor:
    """:data:`IDENTITY_6D` as a (6,) tensor of ``like``'s dtype and device."""
    return torch.tensor(IDENTITY_6D, dtype=like.dtype, device=like.device)


def _check_qpos(q: torch.Tensor, name: str) -> None:
    if q.ndim != 2 or q.shape[-1] != NQ:
        raise KinpolyError(f"{name} must have shape (B, {NQ}), got {tuple(q.shape)}")


def split_action(action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Action (B, 144) -> root angular velocity (B, 3), root linear velocity (B, 3), joint rotation
    changes as matrices ``D`` (B, 23, 3, 3) (see the module docstring)."""
    if action.ndim != 2 or action.shape[-1] != ACTION_DIM:
        raise KinpolyError(f"action must have shape (B, {ACTION_DIM}), got {tuple(action.shape)}")
    d6 = action[:, JOINT_ROT].reshape(-1, NUM_JOINTS, 6) + identity_6d(action)
    return action[:, ROOT_ANGVEL], action[:, ROOT_LINVEL], rot.sixd_to_matrix(d6)


def t_finite(qpos: torch.Tensor, action: torch.Tensor, dt: float = DT) -> torch.Tensor:
    """``T_finite``: current pose (B, 76) and action (B, 144) -> next pose (B, 76) after ``dt`` s."""
    _check_qpos(qpos, "qpos")
    if action.shape[0] != qpos.shape[0]:
        raise KinpolyError(f"qpos and action have different batch sizes ({qpos.shape[0]} vs {action.shape[0]})")
    omega, v, delta = split_action(action.to(qpos.dtype))
    quat = rot.quat_normalize(qpos[:, 3:7])
    heading = rot.yaw_quat(quat)
    pos_next = qpos[:, :3] + dt * rot.quat_apply(heading, v)
    turn = rot.axis_angle_to_quat(dt * rot.quat_apply(heading, omega))
    quat_next = rot.quat_standardize(rot.quat_normalize(rot.quat_mul(turn, quat)))
    joints = hinge_to_matrix(qpos[:, 7:].reshape(-1, NUM_JOINTS, 3))
    hinges_next = matrix_to_hinge(joints @ delta).reshape(-1, 3 * NUM_JOINTS)
    return torch.cat([pos_next, quat_next, hinges_next], dim=-1)


def t_finite_inverse(qpos: torch.Tensor, qpos_next: torch.Tensor, dt: float = DT) -> torch.Tensor:
    """The action (B, 144) that :func:`t_finite` turns from ``qpos`` (B, 76) into ``qpos_next`` (B, 76):
    ground-truth actions for consecutive frames."""
    _check_qpos(qpos, "qpos")
    _check_qpos(qpos_next, "qpos_next")
    if qpos.shape[0] != qpos_next.shape[0]:
        raise KinpolyError(f"qpos and qpos_next have different batch sizes ({qpos.shape[0]} vs {qpos_next.shape[0]})")
    qpos_next = qpos_next.to(qpos.dtype)
    quat = rot.quat_normalize(qpos[:, 3:7])
    heading = rot.yaw_quat(quat)
    v = rot.quat_apply_inverse(heading, (qpos_next[:, :3] - qpos[:, :3]) / dt)
    dts = torch.full(qpos.shape[:1], dt, dtype=qpos.dtype, device=qpos.device)
    omega_world = rot.quat_to_angular_velocity(quat, rot.quat_normalize(qpos_next[:, 3:7]), dts, frame="world")
    omega = rot.quat_apply_inverse(heading, omega_world)
    joints = hinge_to_matrix(qpos[:, 7:].reshape(-1, NUM_JOINTS, 3))
    joints_next = hinge_to_matrix(qpos_next[:, 7:].reshape(-1, NUM_JOINTS, 3))
    d6 = rot.matrix_to_6d(joints.transpose(-1, -2) @ joints_next) - identity_6d(qpos)
    return torch.cat([omega, v, d6.reshape(-1, 6 * NUM_JOINTS)], dim=-1)


def keep_root_momentum(q_next, q_from, v_from, share: float, dt: float = DT):
    """Ours (``EstimateConfig.root_momentum``): the target pose ``q_next`` (..., 76) with its root's
    horizontal step from ``q_from`` (..., 76) made of ``1 - share`` of the step ``T_finite`` took and
    ``share`` of the simulated root's own horizontal velocity ``v_from`` (..., >= 2; m/s, world):
    ``p*_xy = p_xy + (1 - share) (p_next_xy - p_xy) + share dt v_xy``. ``share`` 0 returns ``q_next``
    as it is (the paper's target); the height, orientation and joints are never changed. Numpy arrays or
    torch tensors (a new one either way)."""
    if not 0.0 <= share <= 1.0:
        raise KinpolyError(f"root momentum share must be in [0, 1], got {share}")
    out = q_next.copy() if isinstance(q_next, np.ndarray) else q_next.clone()
    if share:
        out[..., :2] = q_from[..., :2] + (1.0 - share) * (q_next[..., :2] - q_from[..., :2]) + share * dt * v_from[..., :2]
    return out
