"""The head-mounted camera of a body pose (the paper's E_cam camera).

The camera sits at ``HEAD_CAMERA_OFFSET`` in the head body's frame (the ``egocentric`` camera of the
generated model) and its orientation is the head body's: x forward, y left, z up. A pose is position
(3) + quaternion wxyz (4).
"""

from __future__ import annotations

import numpy as np
import torch

from kinpoly.geometry import rotations as rot
from kinpoly.errors import KinpolyError
from kinpoly.humanoid.fk import forward_kinematics_np, lowest_point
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


#: where a first pose can be placed (:func:`place_start`)
START_PLACEMENTS = ("pi_init", "camera", "camera_floor")
#: the placement test time and dynamics-regulated training use unless told otherwise
DEFAULT_START = "camera_floor"


def check_start(placement: str) -> None:
    """Raise ``KinpolyError`` unless ``placement`` is one of :data:`START_PLACEMENTS`."""
    if placement not in START_PLACEMENTS:
        raise KinpolyError(f"start placement must be one of {', '.join(START_PLACEMENTS)}, got {placement!r}")


def place_start(qpos: np.ndarray, camera: np.ndarray, placement: str = "pi_init") -> np.ndarray:
    """The first pose (76,) translated (its orientation and joints kept) by ``placement`` (ours):

    * ``"pi_init"``: unchanged (the paper);
    * ``"camera"``: so that its head camera (:func:`head_camera_pose`) is at the first input camera
      position ``camera[:3]`` - the camera is worn on the head, so this holds for the true pose;
    * ``"camera_floor"``: horizontally as ``"camera"``, vertically so that its lowest geom touches the
      floor (z = 0): for a wearer who starts standing on the floor, as every sequence of our data does;
      not for one who starts on a raised surface.
    """
    check_start(placement)
    out = np.array(qpos, dtype=np.float64)
    if placement == "pi_init":
        return out
    out[:3] += np.asarray(camera, dtype=np.float64)[:3] - head_camera_pose(out[None])[0, :3]
    if placement == "camera_floor":
        out[2] -= lowest_point(out)
    return out
