"""Pose perturbations that training starts from: a tipped pelvis under an unchanged upper and lower body.

In the closed loop the simulated pelvis can tip 30-60 degrees from its target while the chest stays near
its own (the lumbar and hip joints bend to make up for it; ``benchmarks/loop_errors.py --trace``).
``tip_pelvis`` makes such a state from a reference pose, so that a controller can be taught how to come
back from it (``EnvConfig.tip_fraction``).
"""

from __future__ import annotations

import numpy as np
import torch

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import lowest_point
from kinpoly.humanoid.hinges import hinge_to_matrix, matrix_to_hinge
from kinpoly.humanoid.skeleton import MUJOCO_NAMES, NQ, NUM_JOINTS

#: hinge rows (0-based over the 23 non-root bodies) of the pelvis's children
_PELVIS_CHILDREN = [MUJOCO_NAMES.index(n) - 1 for n in ("L_Hip", "R_Hip", "Torso")]


def tip_pelvis(qpos: np.ndarray, axis_angle: np.ndarray) -> np.ndarray:
    """qpos (N, 76) with each pelvis turned by ``axis_angle`` (N, 3; radians, in the pelvis's own frame).

    The hips and the torso are counter-rotated so that every other body keeps its world orientation; the
    root is then raised or lowered so that the pose's lowest geom point stays at its height (the bodies
    below and above the pelvis move with its joints, by up to ~8 cm at 40 degrees).
    """
    q = np.array(qpos, dtype=np.float64)
    aa = np.asarray(axis_angle, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != NQ or aa.shape != (len(q), 3):
        raise ValueError(f"expected qpos (N, {NQ}) and axis_angle (N, 3), got {q.shape} and {aa.shape}")
    turn = torch.as_tensor(aa)
    q[:, 3:7] = rot.quat_mul(torch.as_tensor(q[:, 3:7]), rot.axis_angle_to_quat(turn)).numpy()
    inverse = rot.axis_angle_to_matrix(-turn).numpy()
    local = hinge_to_matrix(q[:, 7:].reshape(len(q), NUM_JOINTS, 3))
    local[:, _PELVIS_CHILDREN] = inverse[:, None] @ local[:, _PELVIS_CHILDREN]
    q[:, 7:] = matrix_to_hinge(local).reshape(len(q), -1)
    q[:, 2] += lowest_point(qpos) - lowest_point(q)
    return q


def random_tilts(rng: np.random.Generator, n: int, max_deg: float) -> np.ndarray:
    """(n, 3) axis-angles about random horizontal axes of the pelvis frame, angles uniform in [0, max_deg]."""
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    angle = np.radians(rng.uniform(0.0, max_deg, n))
    return np.stack([np.cos(phi), np.sin(phi), np.zeros(n)], axis=1) * angle[:, None]
