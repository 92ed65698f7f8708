"""The UHC's 640-D agent-centric observation ``T_AC(q_t, qdot_t, qhat_{t+1})`` (paper, appendix "UHC").

Batched over N environments (leading dim N), torch, no per-env or per-joint Python loops.

Frames used below
-----------------
* **world**: MuJoCo's Z-up world (x forward, y left).
* **heading frame** (the agent-centric frame): the frame whose origin is the *simulated* root
  (pelvis) position and whose axes are the world axes turned about world +Z by the *simulated* root's
  heading ``psi = quat_yaw(q_root)``. Its orientation is ``h = yaw_quat(q_root)``; a world vector
  ``v`` reads ``quat_apply_inverse(h, v)`` in it, a world orientation ``q`` reads ``conj(h) * q``.
  Every "agent-centric" term (target ones included) uses the heading of the **simulated** root, so the
  policy sees the target relative to where the humanoid currently is and faces.

Every quaternion in the observation is wxyz and standardized to ``w >= 0`` (one sign per rotation).

Terms, in the paper's order (sizes sum to 640)
-----------------------------------------------
=====================  ====  ===============================================================
name                   size  definition
=====================  ====  ===============================================================
root_rot_ac               4  ``h'_q``: sim root quaternion with its heading removed
sim_pose_ac              74  ``q'_t``: sim root height z (1), root_rot_ac (4), 69 hinge angles
target_pose_ac           74  ``qhat'``: target root height z (1), ``conj(h) * q_root_target`` (4),
                             69 target hinge angles
pose_diff                76  world: target root pos - sim root pos (3),
                             ``q_root_target * conj(q_root_sim)`` (4), wrapped hinge
                             differences target - sim in (-pi, pi] (69)
qvel                     75  MuJoCo's qvel (root linear velocity world, angular velocity in the
                             root frame, 69 hinge velocities)
heading_diff              1  ``wrap(yaw(target root) - yaw(sim root))``
target_jpos_ac           72  target FK joint positions minus the sim root position, in the heading
                             frame (24 x 3)
jpos_diff_ac             72  (sim - target) FK joint positions, rotated into the heading frame
sim_jrot_world           96  world quaternions of the 24 simulated bodies (FK)
jrot_diff_ac             96  per body ``conj(h) * (q_target_k * conj(q_sim_k)) * h``: the rotation
                             taking the sim body to the target body, expressed in the heading frame
                             (equals ``q'_target_k * conj(q'_sim_k)`` with ``q' = conj(h) * q``)
=====================  ====  ===============================================================

Notes on the paper's ambiguities (our choices): the paper writes ``(q_t - qhat_t)`` and
``(psi_t - psihat_t)`` but defines/describes them as target minus simulated, which we follow; its
equation lists the simulated ``j'^rot`` for the 96-D "global" term (its prose says the target's) -
we use the simulated bodies' world rotations; heights are world z (the floor is z = 0), not relative to
the simulated root.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import forward_kinematics
from kinpoly.humanoid.skeleton import NQ, NUM_BODIES, NV

__all__ = [
    "OBS_DIM",
    "OBS_TERMS",
    "ObsInputs",
    "heading_diff",
    "jpos_diff_ac",
    "jrot_diff_ac",
    "observation",
    "observation_slices",
    "pose_diff",
    "prepare_inputs",
    "qvel_term",
    "root_rot_ac",
    "sim_jrot_world",
    "sim_pose_ac",
    "target_jpos_ac",
    "target_pose_ac",
]

OBS_DIM = 640


@dataclass(frozen=True)
class ObsInputs:
    """Everything the observation terms read, computed once per call by :func:`prepare_inputs`.

    Shapes: ``qpos``, ``target_qpos`` (N, 76); ``qvel`` (N, 75); ``sim_jpos``, ``target_jpos``
    (N, 24, 3) world FK positions; ``sim_jquat``, ``target_jquat`` (N, 24, 4) world FK body
    quaternions (wxyz, w >= 0); ``heading`` (N, 4) the simulated root's pure-yaw quaternion ``h``.
    """

    qpos: torch.Tensor
    qvel: torch.Tensor
    target_qpos: torch.Tensor
    sim_jpos: torch.Tensor
    sim_jquat: torch.Tensor
    target_jpos: torch.Tensor
    target_jquat: torch.Tensor
    heading: torch.Tensor


def _check(x: torch.Tensor, n: int, name: str) -> None:
    if x.ndim != 2 or x.shape[-1] != n:
        raise ValueError(f"{name} must have shape (N, {n}), got {tuple(x.shape)}")


FK = tuple[torch.Tensor, torch.Tensor]  # world positions (N, 24, 3), quaternions (N, 24, 4)


def prepare_inputs(qpos: torch.Tensor, qvel: torch.Tensor, target_qpos: torch.Tensor,
                   sim_fk: FK | None = None, target_fk: FK | None = None) -> ObsInputs:
    """qpos (N, 76), qvel (N, 75), target_qpos (N, 76) -> :class:`ObsInputs` (FK of both poses, heading).

    ``sim_fk`` / ``target_fk``: the poses' FK ``(positions (N, 24, 3), quaternions (N, 24, 4))`` when the
    caller has it already (the environment keeps the reference clips' FK and the simulated state's, so
    each control step runs FK once); computed here otherwise.
    """
    qpos, qvel, target_qpos = (torch.as_tensor(x) for x in (qpos, qvel, target_qpos))
    _check(qpos, NQ, "qpos")
    _check(qvel, NV, "qvel")
    _check(target_qpos, NQ, "target_qpos")
    if not (qpos.shape[0] == qvel.shape[0] == target_qpos.shape[0]):
        raise ValueError("qpos, qvel and target_qpos must have the same batch size N")
    qvel = qvel.to(qpos.dtype)
    target_qpos = target_qpos.to(qpos.dtype)
    # unit root quaternions (MuJoCo's are; this guards hand-made inputs), inputs not modified
    qpos = torch.cat([qpos[:, :3], rot.quat_normalize(qpos[:, 3:7]), qpos[:, 7:]], dim=-1)
    target_qpos = torch.cat([target_qpos[:, :3], rot.quat_normalize(target_qpos[:, 3:7]),
                             target_qpos[:, 7:]], dim=-1)
    sim_fk = forward_kinematics(qpos) if sim_fk is None else sim_fk
    target_fk = forward_kinematics(target_qpos) if target_fk is None else target_fk
    return ObsInputs(
        qpos=qpos, qvel=qvel, target_qpos=target_qpos,
        sim_jpos=sim_fk[0], sim_jquat=sim_fk[1], target_jpos=target_fk[0], target_jquat=target_fk[1],
        heading=rot.yaw_quat(qpos[:, 3:7]),
    )


def _to_heading_frame_quat(h: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """World orientation(s) q (N, ..., 4) read in the heading frame h (N, 4): ``conj(h) * q``, w >= 0."""
    hc = rot.quat_conjugate(h)
    hc = hc.reshape(hc.shape[0], *([1] * (q.ndim - 2)), 4)
    return rot.quat_standardize(rot.quat_mul(hc, q))


def _to_heading_frame_vec(h: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """World vector(s) v (N, ..., 3) read in the heading frame h (N, 4): ``conj(h) v h``."""
    return rot.quat_apply_inverse(h.reshape(h.shape[0], *([1] * (v.ndim - 2)), 4), v)


# ---------------------------------------------------------------------------
# the ten terms
# ---------------------------------------------------------------------------


def root_rot_ac(x: ObsInputs) -> torch.Tensor:
    """``h'_q`` (N, 4): simulated root quaternion with its heading removed, ``conj(h) * q_root``."""
    return _to_heading_frame_quat(x.heading, x.qpos[:, 3:7])


def sim_pose_ac(x: ObsInputs) -> torch.Tensor:
    """``q'_t`` (N, 74): sim root height z (1), :func:`root_rot_ac` (4), the 69 hinge angles as in qpos."""
    return torch.cat([x.qpos[:, 2:3], root_rot_ac(x), x.qpos[:, 7:]], dim=-1)


def target_pose_ac(x: ObsInputs) -> torch.Tensor:
    """``qhat'`` (N, 74): target root height z (1), target root quaternion in the *simulated* heading
    frame ``conj(h_sim) * q_root_target`` (4), the target's 69 hinge angles."""
    q = _to_heading_frame_quat(x.heading, x.target_qpos[:, 3:7])
    return torch.cat([x.target_qpos[:, 2:3], q, x.target_qpos[:, 7:]], dim=-1)


def pose_diff(x: ObsInputs) -> torch.Tensor:
    """World pose difference (N, 76): target - sim root position (3); root rotation difference
    ``q_root_target * conj(q_root_sim)`` standardized (4, the world rotation taking the sim root to the
    target root); hinge differences target - sim wrapped to (-pi, pi] (69)."""
    dpos = x.target_qpos[:, :3] - x.qpos[:, :3]
    drot = rot.quat_standardize(rot.quat_mul(x.target_qpos[:, 3:7], rot.quat_conjugate(x.qpos[:, 3:7])))
    dhinge = rot.wrap_angle(x.target_qpos[:, 7:] - x.qpos[:, 7:])
    return torch.cat([dpos, drot, dhinge], dim=-1)


def qvel_term(x: ObsInputs) -> torch.Tensor:
    """``qdot_t`` (N, 75) as MuJoCo gives it: root linear velocity (world), root angular velocity
    (root frame), 69 hinge velocities."""
    return x.qvel


def heading_diff(x: ObsInputs) -> torch.Tensor:
    """Heading difference (N, 1): ``wrap(yaw(q_root_target) - yaw(q_root_sim))`` in (-pi, pi]."""
    d = rot.quat_yaw(x.target_qpos[:, 3:7]) - rot.quat_yaw(x.qpos[:, 3:7])
    return rot.wrap_angle(d).unsqueeze(-1)


def target_jpos_ac(x: ObsInputs) -> torch.Tensor:
    """``jhat'^pos`` (N, 72): target FK joint positions minus the *sim* root position, in the heading
    frame; 24 joints x (x, y, z), MuJoCo body order, flattened joint-major."""
    rel = x.target_jpos - x.qpos[:, None, :3]
    return _to_heading_frame_vec(x.heading, rel).reshape(-1, 3 * NUM_BODIES)


def jpos_diff_ac(x: ObsInputs) -> torch.Tensor:
    """``j'^pos - jhat'^pos`` (N, 72): (sim - target) FK joint positions rotated into the heading frame."""
    return _to_heading_frame_vec(x.heading, x.sim_jpos - x.target_jpos).reshape(-1, 3 * NUM_BODIES)


def sim_jrot_world(x: ObsInputs) -> torch.Tensor:
    """``j^rot`` (N, 96): world quaternions (wxyz, w >= 0) of the 24 simulated bodies, flattened."""
    return rot.quat_standardize(x.sim_jquat).reshape(-1, 4 * NUM_BODIES)


def jrot_diff_ac(x: ObsInputs) -> torch.Tensor:
    """``j'^rot (-) jhat'^rot`` (N, 96): per body ``q'_target_k * conj(q'_sim_k)`` with
    ``q' = conj(h) * q_world`` - i.e. the world rotation ``q_target_k * conj(q_sim_k)`` taking the sim
    body to the target body, conjugated into the heading frame (``conj(h) d h``); w >= 0, flattened."""
    sim = _to_heading_frame_quat(x.heading, x.sim_jquat)
    tgt = _to_heading_frame_quat(x.heading, x.target_jquat)
    d = rot.quat_standardize(rot.quat_mul(tgt, rot.quat_conjugate(sim)))
    return d.reshape(-1, 4 * NUM_BODIES)


#: name -> (term function of :class:`ObsInputs`, size), in the paper's concatenation order
OBS_TERMS: dict[str, tuple[Callable[[ObsInputs], torch.Tensor], int]] = {
    "root_rot_ac": (root_rot_ac, 4),
    "sim_pose_ac": (sim_pose_ac, 74),
    "target_pose_ac": (target_pose_ac, 74),
    "pose_diff": (pose_diff, 76),
    "qvel": (qvel_term, 75),
    "heading_diff": (heading_diff, 1),
    "target_jpos_ac": (target_jpos_ac, 72),
    "jpos_diff_ac": (jpos_diff_ac, 72),
    "sim_jrot_world": (sim_jrot_world, 96),
    "jrot_diff_ac": (jrot_diff_ac, 96),
}
assert sum(size for _, size in OBS_TERMS.values()) == OBS_DIM


def observation_slices() -> dict[str, slice]:
    """name -> slice of that term in the 640-D observation (for logging / debugging)."""
    out, start = {}, 0
    for name, (_, size) in OBS_TERMS.items():
        out[name] = slice(start, start + size)
        start += size
    return out


def observation(qpos: torch.Tensor, qvel: torch.Tensor, target_qpos: torch.Tensor,
                sim_fk: FK | None = None, target_fk: FK | None = None) -> torch.Tensor:
    """``T_AC``: qpos (N, 76), qvel (N, 75), next-frame target qpos (N, 76) -> observation (N, 640).

    The terms of :data:`OBS_TERMS` concatenated in order (see the module docstring for frames).
    Root quaternions are normalized first (MuJoCo keeps them unit anyway). ``sim_fk`` / ``target_fk``:
    precomputed FK of the two poses, as in :func:`prepare_inputs`.
    """
    x = prepare_inputs(qpos, qvel, target_qpos, sim_fk, target_fk)
    parts = []
    for name, (fn, size) in OBS_TERMS.items():
        p = fn(x)
        if p.shape != (x.qpos.shape[0], size):
            raise AssertionError(f"observation term {name} has shape {tuple(p.shape)}, expected (N, {size})")
        parts.append(p)
    return torch.cat(parts, dim=-1)
