"""Forward kinematics of the humanoid in torch (batched, differentiable) and geom extents.

``forward_kinematics(qpos)`` maps the 76-d qpos (root position 3, root quaternion wxyz 4, 23 x 3 hinge
angles in MuJoCo body order, each body's hinges in its ``HINGE_ORDERS`` order) to world body positions (B, 24, 3) and orientations, in MuJoCo body order.
It reproduces ``mujoco.mj_kinematics`` on the generated model (``xpos`` / ``xquat``); joints sit at body
origins, so body positions are the joint positions.
"""

from __future__ import annotations

import numpy as np
import torch

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.hinges import hinge_to_matrix
from kinpoly.humanoid.skeleton import BODIES, MUJOCO_PARENTS, NQ, NUM_BODIES, body_offsets

_OFFSETS = body_offsets()


def forward_kinematics_matrices(qpos: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """qpos (..., 76) -> world positions (..., 24, 3) and rotation matrices (..., 24, 3, 3)."""
    if qpos.shape[-1] != NQ:
        raise ValueError(f"qpos must have {NQ} entries in its last axis, got shape {tuple(qpos.shape)}")
    offsets = torch.as_tensor(_OFFSETS, dtype=qpos.dtype, device=qpos.device)
    root_rot = rot.quat_to_matrix(rot.quat_normalize(qpos[..., 3:7]))
    local_rot = hinge_to_matrix(qpos[..., 7:].reshape(*qpos.shape[:-1], NUM_BODIES - 1, 3))
    positions = [qpos[..., :3]]
    rotations = [root_rot]
    for k in range(1, NUM_BODIES):
        p = MUJOCO_PARENTS[k]
        positions.append(positions[p] + (rotations[p] @ offsets[k].unsqueeze(-1)).squeeze(-1))
        rotations.append(rotations[p] @ local_rot[..., k - 1, :, :])
    return torch.stack(positions, dim=-2), torch.stack(rotations, dim=-3)


def forward_kinematics(qpos: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """qpos (..., 76) -> world positions (..., 24, 3) and quaternions wxyz (..., 24, 4), MuJoCo order."""
    pos, mats = forward_kinematics_matrices(qpos)
    return pos, rot.matrix_to_quat(mats)


def forward_kinematics_np(qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Numpy convenience wrapper: qpos (..., 76) -> positions (..., 24, 3), matrices (..., 24, 3, 3)."""
    pos, mats = forward_kinematics_matrices(torch.as_tensor(np.asarray(qpos, dtype=np.float64)))
    return pos.numpy(), mats.numpy()


def geom_extent(body_pos: np.ndarray, body_rot: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """How far (..., 24) each body's geom reaches along unit vectors ``direction`` (..., 3): the largest
    ``p . u`` over the geom, for body positions (..., 24, 3) and rotations (..., 24, 3, 3) (exact for the
    humanoid's spheres, capsules and boxes)."""
    u = np.asarray(direction, dtype=np.float64)
    out = []
    for k, spec in enumerate(BODIES):
        p, r = body_pos[..., k, :], body_rot[..., k, :, :]
        local_u = np.einsum("...ji,...j->...i", r, u)  # the direction in the body frame
        if spec.geom_type == "capsule":
            ends = np.asarray(spec.fromto, dtype=np.float64).reshape(2, 3)
            reach = np.maximum(local_u @ ends[0], local_u @ ends[1]) + spec.geom_size[0]
        elif spec.geom_type == "sphere":
            reach = local_u @ np.asarray(spec.geom_pos, dtype=np.float64) + spec.geom_size[0]
        else:  # box: centre plus the half-sizes projected on the direction
            reach = local_u @ np.asarray(spec.geom_pos, dtype=np.float64) + np.abs(local_u) @ np.asarray(spec.geom_size)
        out.append(np.einsum("...i,...i->...", p, u) + reach)
    return np.stack(out, axis=-1)


def geom_lowest_z(body_pos: np.ndarray, body_rot: np.ndarray) -> np.ndarray:
    """Lowest point (..., 24) of each body's geom given body positions (..., 24, 3) and rotations."""
    return -geom_extent(body_pos, body_rot, np.array([0.0, 0.0, -1.0]))


def lowest_point(qpos: np.ndarray) -> np.ndarray:
    """Lowest z (...,) over all humanoid geoms for qpos (..., 76)."""
    pos, mats = forward_kinematics_np(qpos)
    return geom_lowest_z(pos, mats).min(axis=-1)


def rest_qpos() -> np.ndarray:
    """The rest pose (all hinges zero, identity root) standing with its lowest geom on the floor."""
    q = np.zeros(NQ)
    q[3] = 1.0
    q[2] = -lowest_point(q)
    return q


def rest_height() -> float:
    """Standing height (m) of the rest pose: floor to the top of the head geom."""
    q = rest_qpos()
    pos, _ = forward_kinematics_np(q)
    head = [k for k, b in enumerate(BODIES) if b.name == "Head"][0]
    return float(pos[head, 2] + BODIES[head].geom_size[0])
