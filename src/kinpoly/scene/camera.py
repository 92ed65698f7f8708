"""The head-mounted camera of a body pose (the paper's E_cam camera).

The camera sits at ``HEAD_CAMERA_OFFSET`` in the head body's frame (the ``egocentric`` camera of the
generated model) and its orientation is the head body's: x forward, y left, z up. A pose is position
(3) + quaternion wxyz (4).
"""

from __future__ import annotations

import numpy as np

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
