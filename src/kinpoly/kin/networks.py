"""The kinematic policy's two networks: ``pi_init`` (first-frame pose from the scene context) and
``pi_step`` (a recurrent Gaussian policy over ``c_t``), paper Sec. 3.2 and Appendix "Implementation".

* :class:`StepPolicy` - ``pi_step``: input normalizer -> GRU (1024 hidden) -> MLP (1024, 512, 256, ReLU)
  -> action mean (B, 144, layout in :mod:`kinpoly.kin.integrate`); a diagonal Gaussian with a FIXED std
  (0.04, a buffer) around it for the RL stage. Its API is ``rl.networks.GaussianPolicy``'s
  (``mean / distribution / act / log_prob / entropy``) with the GRU state passed in and returned:
  ``(B, hidden)`` tensors, :meth:`StepPolicy.initial_hidden` at a sequence start.
* :class:`StepEnsemble` (ours, test time only) - several ``pi_step`` read the same ``c_t``, each with
  its own GRU state; the action mean is the mean of theirs (``kinpoly kin export --ensemble``).
* :class:`InitPolicy` - ``pi_init``: input normalizer -> GRU over the first K frames' scene features
  (``kin.context.init_context``) -> MLP on its last state -> the pose at the first frame (B, 147),
  decoded into qpos by :func:`decode_init_output`. The paper gives no sizes for it; ours are 512 hidden
  and MLP (512, 256), over K = 30 frames (1 s).

``pi_init``'s output layout (:data:`INIT_OUTPUT_DIM` = 147), in the first camera's scene frame
(``kin.context.scene_frame``): root position offset from the first camera (3), root orientation as
``6D - IDENTITY_6D`` (6), the 23 joints' local rotations as ``6D - IDENTITY_6D`` (138). Both networks'
last layers start scaled by ``rl.networks.POLICY_OUTPUT_GAIN``, so an untrained ``pi_init`` puts the
rest pose's root at the camera facing the camera's heading and an untrained ``pi_step`` holds the pose.

The networks own their input normalizers (``rl.networks.RunningNorm``, saved in ``state_dict``); the
supervised trainer fits them once on the training data's ground-truth inputs and freezes them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.hinges import matrix_to_hinge
from kinpoly.humanoid.skeleton import NUM_JOINTS
from kinpoly.kin.context import CONTEXT_DIM, DT, INIT_CONTEXT_DIM, init_context, scene_frame
from kinpoly.kin.integrate import ACTION_DIM, identity_6d
from kinpoly.rl.networks import MLP, POLICY_OUTPUT_GAIN, RunningNorm

__all__ = [
    "ACTIVATIONS",
    "INIT_OUTPUT_DIM",
    "NORM_EPS",
    "InitPolicy",
    "NetworkConfig",
    "StepEnsemble",
    "StepPolicy",
    "build_policies",
    "decode_init_output",
]

INIT_OUTPUT_DIM = 3 + 6 + 6 * NUM_JOINTS  # 147
#: Variance floor of the input normalizers: a feature the training data barely moves (an unseen object
#: class, a size that never changes) must not be magnified 10^4 times when the policy's own poses move
#: it; std >= ~0.03 keeps the gain under ~30.
NORM_EPS = 1e-3
ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "silu": nn.SiLU, "tanh": nn.Tanh}


@dataclass
class NetworkConfig:
    """Sizes of ``pi_init`` and ``pi_step``; defaults are the paper's where it gives them."""

    step_hidden: int = 1024  # pi_step GRU hidden units (paper)
    step_mlp: tuple[int, ...] = (1024, 512, 256)  # pi_step MLP after the GRU (paper)
    init_hidden: int = 512  # pi_init GRU hidden units (ours; the paper gives none)
    init_mlp: tuple[int, ...] = (512, 256)  # pi_init MLP on the GRU's last state (ours)
    init_frames: int = 30  # frames pi_init reads to estimate the first pose (ours: 1 s)
    std: float = 0.04  # pi_step's fixed action std for the RL stage (paper)
    activation: str = "relu"  # the paper's ReLU


def _activation(name: str) -> type[nn.Module]:
    if name not in ACTIVATIONS:
        raise KinpolyError(f"unknown activation {name!r}; choose one of {', '.join(ACTIVATIONS)}")
    return ACTIVATIONS[name]


def _scale_last_layer(mlp: nn.Sequential) -> None:
    with torch.no_grad():
        mlp[-1].weight.mul_(POLICY_OUTPUT_GAIN)
        mlp[-1].bias.zero_()


class StepPolicy(nn.Module):
    """``pi_step``: ``(c_t (B, 107), hidden (B, H)) -> action mean (B, 144), next hidden (B, H)``, and the
    fixed-std Gaussian around the mean (see the module docstring)."""

    def __init__(self, hidden: int = 1024, mlp: tuple[int, ...] = (1024, 512, 256), std: float = 0.04,
                 activation: type[nn.Module] = nn.ReLU):
        super().__init__()
        self.norm = RunningNorm(CONTEXT_DIM, eps=NORM_EPS)
        self.gru = nn.GRUCell(CONTEXT_DIM, hidden)
        self.head = MLP(hidden, tuple(mlp), ACTION_DIM, activation)
        _scale_last_layer(self.head)
        self.register_buffer("std", torch.full((ACTION_DIM,), float(std)))

    @property
    def hidden_size(self) -> int:
        return self.gru.hidden_size

    def initial_hidden(self, batch: int) -> torch.Tensor:
        """The GRU state at a sequence start: zeros (batch, H) of the parameters' dtype and device."""
        w = self.gru.weight_hh
        return torch.zeros(batch, self.hidden_size, dtype=w.dtype, device=w.device)

    def _check(self, context: torch.Tensor, hidden: torch.Tensor) -> None:
        if context.ndim != 2 or context.shape[-1] != CONTEXT_DIM:
            raise KinpolyError(f"pi_step context must have shape (B, {CONTEXT_DIM}), got {tuple(context.shape)}")
        if hidden.shape != (context.shape[0], self.hidden_size):
            raise KinpolyError(f"pi_step hidden state must have shape ({context.shape[0]}, {self.hidden_size}), "
                               f"got {tuple(hidden.shape)}; start a sequence with initial_hidden(batch)")

    def mean(self, context: torch.Tensor, hidden: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Action mean (B, 144) and the next GRU state (B, H)."""
        self._check(context, hidden)
        hidden = self.gru(self.norm(context), hidden)
        return self.head(hidden), hidden

    forward = mean

    def distribution(self, context: torch.Tensor,
                     hidden: torch.Tensor) -> tuple[torch.distributions.Normal, torch.Tensor]:
        """The action distribution ``N(mean, std^2)`` and the next GRU state."""
        mean, hidden = self.mean(context, hidden)
        return torch.distributions.Normal(mean, self.std.expand_as(mean)), hidden

    def act(self, context: torch.Tensor, hidden: torch.Tensor,
            deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """An action (B, 144) (the mean when ``deterministic``), its log-probability (B,), next state."""
        dist, hidden = self.distribution(context, hidden)
        action = dist.mean if deterministic else dist.sample()
        return action, dist.log_prob(action).sum(-1), hidden

    def log_prob(self, context: torch.Tensor, action: torch.Tensor,
                 hidden: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Log-probability (B,) of ``action`` (B, 144) and the next state."""
        dist, hidden = self.distribution(context, hidden)
        return dist.log_prob(action).sum(-1), hidden

    def entropy(self) -> torch.Tensor:
        """Entropy of the action distribution (a scalar: the std is fixed)."""
        return (0.5 * math.log(2 * math.pi * math.e) + torch.log(self.std)).sum()


def decode_init_output(out: torch.Tensor, camera0: torch.Tensor) -> torch.Tensor:
    """``pi_init`` output (B, 147) and the first input cameras (B, 7) -> qpos (B, 76) in the world."""
    if out.ndim != 2 or out.shape[-1] != INIT_OUTPUT_DIM:
        raise KinpolyError(f"pi_init output must have shape (B, {INIT_OUTPUT_DIM}), got {tuple(out.shape)}")
    camera0 = camera0.to(out.dtype)
    _, heading = scene_frame(camera0)
    eye = identity_6d(out)
    root_pos = camera0[:, :3] + rot.quat_apply(heading, out[:, :3])
    root_quat = rot.quat_mul(heading, rot.matrix_to_quat(rot.sixd_to_matrix(out[:, 3:9] + eye)))
    joints = rot.sixd_to_matrix(out[:, 9:].reshape(-1, NUM_JOINTS, 6) + eye)
    hinges = matrix_to_hinge(joints).reshape(-1, 3 * NUM_JOINTS)
    return torch.cat([root_pos, rot.quat_standardize(root_quat), hinges], dim=-1)


class StepEnsemble(nn.Module):
    """Ours, for test time: ``(c_t (B, 107), hidden) -> the mean of the members' action means (B, 144),
    next hidden``, where ``hidden`` is a tuple with one ``(B, H_i)`` state per member. Only the mean is
    defined (no distribution: nothing trains an ensemble)."""

    def __init__(self, members: list[StepPolicy]):
        super().__init__()
        if len(members) < 2:
            raise KinpolyError(f"an ensemble needs at least 2 policies, got {len(members)}")
        self.members = nn.ModuleList(members)

    def initial_hidden(self, batch: int) -> tuple[torch.Tensor, ...]:
        """One zero state per member."""
        return tuple(m.initial_hidden(batch) for m in self.members)

    def mean(self, context: torch.Tensor, hidden: tuple[torch.Tensor, ...]
             ) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
        """The members' mean action (B, 144) and their next states."""
        if not isinstance(hidden, tuple) or len(hidden) != len(self.members):
            raise KinpolyError(f"an ensemble's hidden state is a tuple of {len(self.members)} states; "
                               "start a sequence with initial_hidden(batch)")
        actions, states = zip(*(m.mean(context, h) for m, h in zip(self.members, hidden)))
        return torch.stack(actions).mean(0), tuple(states)

    forward = mean


class InitPolicy(nn.Module):
    """``pi_init``: scene features of the first K frames (B, K, 33) -> first-frame pose output (B, 147);
    :meth:`qpos` goes from input cameras and objects straight to the first pose (B, 76)."""

    def __init__(self, hidden: int = 512, mlp: tuple[int, ...] = (512, 256), frames: int = 30,
                 activation: type[nn.Module] = nn.ReLU):
        super().__init__()
        if frames < 2:
            raise KinpolyError(f"pi_init must read at least 2 frames, got {frames}")
        self.frames = int(frames)
        self.norm = RunningNorm(INIT_CONTEXT_DIM, eps=NORM_EPS)
        self.gru = nn.GRU(INIT_CONTEXT_DIM, hidden, batch_first=True)
        self.head = MLP(hidden, tuple(mlp), INIT_OUTPUT_DIM, activation)
        _scale_last_layer(self.head)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        if features.ndim != 3 or features.shape[-1] != INIT_CONTEXT_DIM:
            raise KinpolyError(f"pi_init features must have shape (B, K, {INIT_CONTEXT_DIM}), "
                               f"got {tuple(features.shape)}")
        _, last = self.gru(self.norm(features))
        return self.head(last[-1])

    def qpos(self, camera: torch.Tensor, object_pose: torch.Tensor, object_static: torch.Tensor,
             dt: float = DT) -> torch.Tensor:
        """First-frame pose (B, 76) from input cameras (B, T, 7) and object poses (B, T, 7) (the first
        ``min(T, frames)`` frames are read) and object facts (B, 9)."""
        k = min(self.frames, camera.shape[1])
        dtype = self.gru.weight_hh_l0.dtype
        camera = camera[:, :k].to(dtype)
        features = init_context(camera, object_pose[:, :k].to(dtype), object_static.to(dtype), dt)
        return decode_init_output(self(features), camera[:, 0])


def build_policies(cfg: NetworkConfig) -> tuple[InitPolicy, StepPolicy]:
    """``pi_init`` and ``pi_step`` of a config."""
    act = _activation(cfg.activation)
    return (InitPolicy(cfg.init_hidden, cfg.init_mlp, cfg.init_frames, act),
            StepPolicy(cfg.step_hidden, cfg.step_mlp, cfg.std, act))
