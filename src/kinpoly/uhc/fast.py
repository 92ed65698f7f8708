"""numpy mirrors of the controller's per-frame test-time calls, for one humanoid at a time: the 640-D
observation (:func:`observation`, ``uhc.observation.observation``), the learned policy's mean
(``rl.fast.GaussianMean``) and one control step (:func:`control`, ``uhc.evaluate.control``).

The observation's terms, frames and order are those of ``uhc.observation`` (not repeated here), in
float64 numpy; it takes both poses' body positions and quaternions as given (MuJoCo's, see
:class:`BodyKinematics`) instead of running FK. The torch modules stay the reference and what is
trained; ``tests/test_fastpath.py`` pins these to them.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from kinpoly.geometry import fast as rf
from kinpoly.humanoid.skeleton import NQ
from kinpoly.rl.fast import GaussianMean
from kinpoly.uhc.env import NU, RESIDUAL_SCALE
from kinpoly.uhc.expert import ComputedTorqueExpert
from kinpoly.uhc.observation import OBS_DIM

__all__ = ["BodyKinematics", "control", "controller_mean", "observation"]

FK = tuple[np.ndarray, np.ndarray]  # world body positions (24, 3), quaternions (24, 4) wxyz, MuJoCo order
_CONJ = np.array([1.0, -1.0, -1.0, -1.0])


class BodyKinematics:
    """The humanoid's body positions and quaternions of any pose, by MuJoCo's own kinematics
    (``mj_kinematics`` on a scratch ``MjData`` of ``model``; ``humanoid.fk`` equals it to 1e-15 m):
    a few microseconds per pose. ``body_ids`` (24,) are the humanoid's bodies in MuJoCo order
    (``SimLayout.humanoid_body_ids``)."""

    def __init__(self, model: mujoco.MjModel, body_ids: np.ndarray):
        self.model, self.data, self.body_ids = model, mujoco.MjData(model), body_ids

    def __call__(self, qpos: np.ndarray) -> FK:
        """Pose (76,) -> positions (24, 3), quaternions (24, 4) (copies)."""
        self.data.qpos[:NQ] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.xpos[self.body_ids], self.data.xquat[self.body_ids]


def observation(qpos: np.ndarray, qvel: np.ndarray, target_qpos: np.ndarray, sim_fk: FK, target_fk: FK) -> np.ndarray:
    """``T_AC`` of the controller for one humanoid: qpos (76,), qvel (75,), next-frame target (76,) and
    both poses' body positions/quaternions -> observation (640,) float64."""
    root = qpos[:3]
    q_sim, q_tgt = rf.quat_normalize(qpos[3:7]), rf.quat_normalize(target_qpos[3:7])
    yaw = rf.quat_yaw(q_sim)
    h_conj = np.array([math.cos(0.5 * yaw), 0.0, 0.0, -math.sin(0.5 * yaw)])
    heading = rf.heading_matrix(yaw)
    sim_pos, sim_quat = sim_fk
    tgt_pos, tgt_quat = target_fk
    root_rot = rf.quat_standardize(rf.quat_mul(h_conj, q_sim))
    rel = np.concatenate([tgt_pos - root, sim_pos - tgt_pos]) @ heading
    # conj(h) (q_tgt conj(q_sim)) h: the world rotation's vector part turned into the heading frame
    body_diff = rf.quat_mul_rows(tgt_quat, sim_quat * _CONJ)
    body_diff[:, 1:] = body_diff[:, 1:] @ heading
    # the hinge differences and the heading difference, wrapped
    angles = rf.wrap_angle(np.concatenate([target_qpos[7:NQ] - qpos[7:NQ], [rf.quat_yaw(q_tgt) - yaw]]))
    out = np.concatenate([
        root_rot,
        qpos[2:3], root_rot, qpos[7:NQ],
        target_qpos[2:3], rf.quat_standardize(rf.quat_mul(h_conj, q_tgt)), target_qpos[7:NQ],
        target_qpos[:3] - root, rf.quat_standardize(rf.quat_mul(q_tgt, rf.quat_conjugate(q_sim))), angles[:-1],
        qvel,
        angles[-1:],
        rel.ravel(),
        rf.quat_standardize_rows(sim_quat).ravel(),
        rf.quat_standardize_rows(body_diff).ravel(),
    ])
    assert out.shape == (OBS_DIM,)
    return out


def controller_mean(controller):
    """What :func:`control` takes for a controller: the model-based teacher itself, or the numpy mirror
    of a learned ``GaussianPolicy``'s mean (built once; a KinpolyError for a network without one)."""
    return controller if isinstance(controller, ComputedTorqueExpert) else GaussianMean(controller)


def control(controller, qpos: np.ndarray, qvel: np.ndarray, target: np.ndarray, target_vel: np.ndarray,
            sim_fk: FK, target_fk: FK, scene_qpos: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``uhc.evaluate.control`` with a :func:`controller_mean`: PD targets (69,) and the residual root
    force/torque (6,) driving the humanoid at ``qpos``/``qvel`` towards ``target`` (``target_vel`` and
    the scene objects' ``scene_qpos`` are the teacher's only)."""
    if isinstance(controller, ComputedTorqueExpert):
        action = controller.action(qpos, qvel, target, target_vel, scene_qpos)[0]
        return target[7:] + action[:NU], action[NU:]
    action = controller(observation(qpos, qvel, target, sim_fk, target_fk)).astype(np.float64)
    return target[7:] + action[:NU], action[NU:] * RESIDUAL_SCALE
