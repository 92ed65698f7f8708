"""numpy mirrors of the kinematic policy's per-frame test-time calls, for one pose at a time:
``T_AC`` (:func:`context`, ``kin.context.context``), ``T_finite`` (:func:`t_finite`,
``kin.integrate.t_finite``), ``pi_step``'s mean (:class:`StepPolicyMean`, ``StepPolicy.mean``; an
ensemble's, :class:`StepEnsembleMean`, ``StepEnsemble.mean``) and the
velocity between two poses (:func:`forward_difference`, ``motion.clip.forward_differences``).

The definitions (terms, frames, layouts) are those of the reference modules and are not repeated here;
the formulas are the same ones in float64 numpy (``geometry.fast``), so they agree to float64 rounding
and the network to float32 rounding (``tests/test_fastpath.py``). The torch modules stay the
reference, batched and differentiable for training; these serve the causal loop of
``kinpoly.estimate``, where torch's per-call dispatch on a single frame costs more than the arithmetic.
"""

from __future__ import annotations

import math

import numpy as np

from kinpoly.geometry import fast as rf
from kinpoly.humanoid.hinges import BODY_HINGE_ORDERS
from kinpoly.humanoid.skeleton import NUM_JOINTS
from kinpoly.kin.context import CONTEXT_DIM, DT
from kinpoly.kin.integrate import IDENTITY_6D, JOINT_ROT, ROOT_ANGVEL, ROOT_LINVEL
from kinpoly.kin.networks import StepEnsemble, StepPolicy
from kinpoly.rl import fast as nf

__all__ = ["StepEnsembleMean", "StepPolicyMean", "context", "forward_difference", "hinge_to_matrix", "matrix_to_hinge",
           "step_mean", "t_finite"]

_HINGES = rf.EulerOrders(BODY_HINGE_ORDERS)
assert ROOT_ANGVEL == slice(0, 3) and ROOT_LINVEL == slice(3, 6)  # t_finite reads action[:6] as (2, 3)
_IDENTITY_6D = np.array(IDENTITY_6D)


def hinge_to_matrix(angles: np.ndarray) -> np.ndarray:
    """``humanoid.hinges.hinge_to_matrix`` of one pose: hinge angles (23, 3) -> local rotations (23, 3, 3)."""
    return _HINGES.to_matrix(angles)


def matrix_to_hinge(mats: np.ndarray) -> np.ndarray:
    """``humanoid.hinges.matrix_to_hinge`` of one pose: local rotations (23, 3, 3) -> hinge angles (23, 3)."""
    return _HINGES.from_matrix(mats)


def _conj_heading(yaw: float) -> np.ndarray:
    """``conj(yaw_quat(q))`` (4,) of a root whose heading is ``yaw``."""
    return np.array([math.cos(0.5 * yaw), 0.0, 0.0, -math.sin(0.5 * yaw)])


def context(qpos: np.ndarray, camera: np.ndarray, camera_next: np.ndarray, object_next: np.ndarray,
            object_static: np.ndarray, dt: float = DT) -> np.ndarray:
    """``T_AC`` of one frame: pose (76,), input cameras at t and t+1 (7,), input object pose at t+1 (7,),
    object facts (9,) -> ``c_t`` (107,) float64, the terms of ``kin.context.CONTEXT_TERMS`` in order."""
    quat = rf.quat_normalize(qpos[3:7])
    yaw = rf.quat_yaw(quat)
    h_conj = _conj_heading(yaw)
    root = qpos[:3]
    q0, q1 = rf.quat_normalize(camera[3:7]), rf.quat_normalize(camera_next[3:7])
    q0_inv = rf.quat_conjugate(q0) / max(float(q0 @ q0), 1e-12)  # rotations.quat_inverse
    # object and next camera positions relative to the root, camera linear and angular velocity
    vectors = np.concatenate([object_next[:3] - root, camera_next[:3] - root, (camera_next[:3] - camera[:3]) / dt,
                              rf.quat_to_axis_angle(rf.quat_mul(q1, q0_inv)) / dt]).reshape(4, 3)
    vectors = vectors @ rf.heading_matrix(yaw)  # into the heading frame
    present = object_static[0]
    obj_6d = rf.quat_to_6d(rf.quat_mul(h_conj, rf.quat_normalize(object_next[3:7])))
    out = np.concatenate([qpos[2:3], rf.quat_standardize(rf.quat_mul(h_conj, quat)), qpos[7:], object_static,
                          present * vectors[0], present * obj_6d,
                          vectors[1], rf.quat_to_6d(rf.quat_mul(h_conj, q1)), vectors[2], vectors[3]])
    assert out.shape == (CONTEXT_DIM,)
    return out


def t_finite(qpos: np.ndarray, action: np.ndarray, dt: float = DT) -> np.ndarray:
    """``T_finite`` of one frame: pose (76,) and action (144,) -> next pose (76,) float64."""
    action = np.asarray(action, dtype=np.float64)
    quat = rf.quat_normalize(qpos[3:7])
    # the root's angular and linear velocity from the heading frame into the world (quat_apply(h, .))
    omega, v = action[:6].reshape(2, 3) @ rf.heading_matrix(rf.quat_yaw(quat)).T
    turn = rf.axis_angle_to_quat(dt * omega)
    quat_next = rf.quat_standardize(rf.quat_normalize(rf.quat_mul(turn, quat)))
    delta = rf.sixd_to_matrix(action[JOINT_ROT].reshape(NUM_JOINTS, 6) + _IDENTITY_6D)
    joints = hinge_to_matrix(qpos[7:].reshape(NUM_JOINTS, 3))
    return np.concatenate([qpos[:3] + dt * v, quat_next, matrix_to_hinge(joints @ delta).ravel()])


class StepPolicyMean:
    """``StepPolicy.mean`` for one frame: ``(c_t (107,), hidden (H,)) -> action mean (144,), next hidden
    (H,)``, in the policy's dtype (float32); built once from the module (a snapshot of its weights)."""

    def __init__(self, policy: StepPolicy):
        self.norm = nf.Norm(policy.norm, policy.gru.weight_hh.detach().numpy().dtype)
        self.gru = nf.GRUCell(policy.gru)
        self.head = nf.MLP(policy.head)
        self.dtype = self.gru.w_hh.dtype

    def initial_hidden(self) -> np.ndarray:
        """The GRU state at a sequence start (H,) zeros."""
        return np.zeros(self.gru.hidden, dtype=self.dtype)

    def __call__(self, context: np.ndarray, hidden: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        hidden = self.gru(self.norm(np.asarray(context, dtype=self.dtype)), hidden)
        return self.head(hidden), hidden


class StepEnsembleMean:
    """``StepEnsemble.mean`` for one frame: the members' :class:`StepPolicyMean`, their mean action; the
    hidden state a tuple of the members' (H_i,) states."""

    def __init__(self, ensemble: StepEnsemble):
        self.members = [StepPolicyMean(m) for m in ensemble.members]

    def initial_hidden(self) -> tuple[np.ndarray, ...]:
        return tuple(m.initial_hidden() for m in self.members)

    def __call__(self, context: np.ndarray, hidden: tuple) -> tuple[np.ndarray, tuple]:
        actions, states = zip(*(m(context, h) for m, h in zip(self.members, hidden)))
        return np.mean(actions, axis=0), tuple(states)


def step_mean(policy) -> StepPolicyMean | StepEnsembleMean | None:
    """The numpy mirror of a ``StepPolicy`` or ``StepEnsemble`` (None for any other policy)."""
    if isinstance(policy, StepEnsemble):
        return StepEnsembleMean(policy)
    return StepPolicyMean(policy) if isinstance(policy, StepPolicy) else None


def forward_difference(q0: np.ndarray, q1: np.ndarray, dt: float = DT) -> np.ndarray:
    """``motion.clip.forward_differences`` of two poses (76,): the velocity (75,) that moves ``q0`` to
    ``q1`` in ``dt``: root linear (world), root angular (root frame), hinge rates."""
    r0 = q0[3:7]
    inv = rf.quat_conjugate(r0) / max(float(r0 @ r0), 1e-12)  # rotations.quat_inverse
    ang = rf.quat_to_axis_angle(rf.quat_mul(inv, q1[3:7]))
    return np.concatenate([(q1[:3] - q0[:3]) / dt, ang / dt, rf.wrap_angle(q1[7:] - q0[7:]) / dt])
