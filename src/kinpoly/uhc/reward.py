"""The UHC's per-step imitation reward (paper, appendix "UHC", reward function).

``r = w_jr r_jr + w_jp r_jp + w_jv r_jv + w_res r_res`` with ``r_x = exp(-k_x e_x)``:

====  ======  ======  =========================================================================
term  weight  scale   squared error ``e_x`` (per environment, summed over its components)
====  ======  ======  =========================================================================
jr    0.3     2       sum over the 24 bodies of the squared geodesic angle (rad) between the
                      simulated and target **world** body rotations (FK, root included)
jp    0.55    5       sum over the 24 joints of the squared distance (m) between simulated and
                      target **world** joint positions (FK)
jv    0.1     0.005   sum of squares of ``qvel - target_qvel`` (75): root linear velocity in world,
                      root angular velocity in the root frame (MuJoCo's free joint, as given),
                      69 hinge velocities
res   0.05    1       sum of squares of the *normalized* residual ``eta / scale``: the root force
                      (3, world) divided by ``ResidualNormalization.force`` (default 100 N) and the
                      torque (3, pelvis frame) by ``ResidualNormalization.torque`` (100 N m)
====  ======  ======  =========================================================================

Choices where the paper leaves room (ours): body rotations for ``jr`` are world rotations from FK (the
paper says every joint incl. the root, in world coordinates); ``jv`` compares qvel vectors as MuJoCo
defines them (the paper says "world", the root angular velocity here is in the root frame, like the
original release's qvel comparison); the residual normalization (the paper's ``|eta|^2`` on raw
newtons would make ``r_res`` vanish) is a parameter, 100 N / 100 N m by default - which makes ``eta``
the policy's unscaled action if the policy's residual output is scaled by those numbers.

Batched over N environments (leading dim N), torch, no Python loops over envs or joints.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import astuple, dataclass, fields

import torch

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import forward_kinematics
from kinpoly.humanoid.skeleton import NQ, NV

__all__ = [
    "REWARD_TERMS",
    "ResidualNormalization",
    "RewardInputs",
    "RewardScales",
    "RewardWeights",
    "imitation_reward",
    "joint_position_error",
    "joint_rotation_error",
    "joint_velocity_error",
    "prepare_reward_inputs",
    "residual_error",
    "weights_total",
]


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the four terms (paper: 0.3, 0.55, 0.1, 0.05; they sum to 1)."""

    jr: float = 0.3
    jp: float = 0.55
    jv: float = 0.1
    res: float = 0.05


@dataclass(frozen=True)
class RewardScales:
    """``k_x`` in ``r_x = exp(-k_x e_x)`` (paper: 2, 5, 0.005, 1)."""

    jr: float = 2.0
    jp: float = 5.0
    jv: float = 0.005
    res: float = 1.0


@dataclass(frozen=True)
class ResidualNormalization:
    """Our choice: per-component scales dividing the residual (N,6) = force (world, N), torque (N m)."""

    force: float = 100.0
    torque: float = 100.0

    def vector(self, like: torch.Tensor) -> torch.Tensor:
        """(6,) divisor ``[force]*3 + [torque]*3`` with ``like``'s dtype/device."""
        return torch.tensor([self.force] * 3 + [self.torque] * 3, dtype=like.dtype, device=like.device)


@dataclass(frozen=True)
class RewardInputs:
    """What the error functions read. Shapes: ``qvel``, ``target_qvel`` (N, 75); ``sim_jpos``,
    ``target_jpos`` (N, 24, 3) world FK; ``sim_jquat``, ``target_jquat`` (N, 24, 4) world FK wxyz;
    ``residual`` (N, 6) already normalized (dimensionless)."""

    qvel: torch.Tensor
    target_qvel: torch.Tensor
    sim_jpos: torch.Tensor
    sim_jquat: torch.Tensor
    target_jpos: torch.Tensor
    target_jquat: torch.Tensor
    residual: torch.Tensor


def _check(x: torch.Tensor, n: int, name: str) -> None:
    if x.ndim != 2 or x.shape[-1] != n:
        raise ValueError(f"{name} must have shape (N, {n}), got {tuple(x.shape)}")


def prepare_reward_inputs(qpos, qvel, target_qpos, target_qvel, residual,
                          residual_norm: ResidualNormalization = ResidualNormalization(),
                          sim_fk=None, target_fk=None) -> RewardInputs:
    """Check shapes, run FK on both poses (unless given: ``sim_fk`` / ``target_fk`` = (positions
    (N, 24, 3), quaternions (N, 24, 4))) and normalize the residual -> :class:`RewardInputs`."""
    qpos = torch.as_tensor(qpos)
    qvel, target_qpos, target_qvel, residual = (torch.as_tensor(v).to(qpos.dtype)
                                                 for v in (qvel, target_qpos, target_qvel, residual))
    for v, n, name in ((qpos, NQ, "qpos"), (qvel, NV, "qvel"), (target_qpos, NQ, "target_qpos"),
                       (target_qvel, NV, "target_qvel"), (residual, 6, "residual")):
        _check(v, n, name)
    n = qpos.shape[0]
    if any(v.shape[0] != n for v in (qvel, target_qpos, target_qvel, residual)):
        raise ValueError("all reward inputs must have the same batch size N")
    sim_fk = forward_kinematics(qpos) if sim_fk is None else sim_fk
    target_fk = forward_kinematics(target_qpos) if target_fk is None else target_fk
    return RewardInputs(qvel=qvel, target_qvel=target_qvel, sim_jpos=sim_fk[0], sim_jquat=sim_fk[1],
                        target_jpos=target_fk[0], target_jquat=target_fk[1],
                        residual=residual / residual_norm.vector(residual))


def joint_rotation_error(x: RewardInputs) -> torch.Tensor:
    """(N,): sum over the 24 bodies of the squared angle (rad) between sim and target world rotations."""
    ang = rot.quat_angle_between(x.sim_jquat, x.target_jquat)  # (N, 24), in [0, pi]
    return (ang * ang).sum(-1)


def joint_position_error(x: RewardInputs) -> torch.Tensor:
    """(N,): sum over the 24 joints of the squared world distance (m^2) between sim and target."""
    d = x.sim_jpos - x.target_jpos
    return (d * d).sum(dim=(-1, -2))


def joint_velocity_error(x: RewardInputs) -> torch.Tensor:
    """(N,): ``|qvel - target_qvel|^2`` over the 75 DoF velocities (MuJoCo's qvel convention)."""
    d = x.qvel - x.target_qvel
    return (d * d).sum(-1)


def residual_error(x: RewardInputs) -> torch.Tensor:
    """(N,): ``|eta / scale|^2`` of the normalized 6-D residual root force/torque."""
    return (x.residual * x.residual).sum(-1)


#: name -> squared-error function of :class:`RewardInputs`; ``r_name = exp(-scale.name * error)``
REWARD_TERMS: dict[str, Callable[[RewardInputs], torch.Tensor]] = {
    "jr": joint_rotation_error,
    "jp": joint_position_error,
    "jv": joint_velocity_error,
    "res": residual_error,
}
assert tuple(REWARD_TERMS) == tuple(f.name for f in fields(RewardWeights)) == \
    tuple(f.name for f in fields(RewardScales))


def imitation_reward(qpos, qvel, target_qpos, target_qvel, residual, *,
                     weights: RewardWeights = RewardWeights(), scales: RewardScales = RewardScales(),
                     residual_norm: ResidualNormalization = ResidualNormalization(),
                     sim_fk=None, target_fk=None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Imitation reward of N environments.

    qpos (N, 76), qvel (N, 75): simulated state; target_qpos (N, 76), target_qvel (N, 75): the reference
    frame it should match (target velocity from finite differences of the data); residual (N, 6): the
    residual root force (world, N) and torque (pelvis frame, N m) applied this step.

    Returns ``(total (N,), terms)``: ``terms[name]`` (N,) is the unweighted ``r_name`` in (0, 1] for each
    name of :data:`REWARD_TERMS`, and ``total = sum_name weights.name * terms[name]``. ``sim_fk`` /
    ``target_fk``: precomputed FK of the two poses (see :func:`prepare_reward_inputs`).
    """
    x = prepare_reward_inputs(qpos, qvel, target_qpos, target_qvel, residual, residual_norm, sim_fk, target_fk)
    terms = {name: torch.exp(-getattr(scales, name) * err_fn(x)) for name, err_fn in REWARD_TERMS.items()}
    total = sum(getattr(weights, name) * r for name, r in terms.items())
    return total, terms


def weights_total(weights: RewardWeights = RewardWeights()) -> float:
    """Sum of the weights (1.0 for the paper's)."""
    return float(sum(astuple(weights)))
