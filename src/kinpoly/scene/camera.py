"""The head-mounted camera of a body pose (the paper's E_cam camera).

The camera sits at ``HEAD_CAMERA_OFFSET`` in the head body's frame (the ``egocentric`` camera of the
generated model) and its orientation is the head body's: x forward, y left, z up. A pose is position
(3) + quaternion wxyz (4).
"""

from __future__ import annotations

import numpy as np
import torch

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import forward_kinematics_np
from kinpoly.humanoid.mjcf import HEAD_CAMERA_OFFSET
from kinpoly.humanoid.skeleton import MUJOCO_NAMES

HEAD = MUJOCO_NAMES.index("Head")


def head_camera_pose(qpos: np.ndarray, offset=HEAD_CAMERA_OFFSET) -> np.ndarray:
    """qpos (T, 76) -> camera poses (T, 7): head position + R_head @ offset, and the head quaternion."""
    pos, mats = forward_kinematics_np(np.atleast_2d(qpos))
    r = mats[:, HEAD]
    p = pos[:, HEAD] + r @ np.asarray(offset, dtype=np.float64)
    return np.concatenate([p, rot.quat_standardize(rot.matrix_to_quat(r))], axis=1)


def head_camera_from_bodies(body_pos: torch.Tensor, body_quat: torch.Tensor, offset=HEAD_CAMERA_OFFSET) -> torch.Tensor:
    """:func:`head_camera_pose` of known body poses (positions (N, 24, 3), quaternions (N, 24, 4) wxyz,
    MuJoCo order, torch) without running FK again -> camera poses (N, 7)."""
    q = body_quat[:, HEAD]
    off = torch.as_tensor(np.asarray(offset, dtype=np.float64), dtype=q.dtype).expand(q.shape[0], 3)
    return torch.cat([body_pos[:, HEAD] + rot.quat_apply(q, off), rot.quat_standardize(q)], dim=-1)
