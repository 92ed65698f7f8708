"""EgoPose (Yuan & Kitani 2019; the dynamics-based baseline of Kin_poly Table 1): a policy that reads the
*simulated* humanoid and the next egocentric inputs and outputs the pose the controller follows.

Each frame the policy reads ``T_AC`` of the simulated pose (``kin.context.context``: agent-centric root
height and orientation, joint angles, the next detected object and camera pose, the camera's velocity;
the object input is the Kin_poly paper's augmentation of its baselines) and outputs the controller's
target pose for the next frame *directly as a pose*: root position offset and orientation in the
simulated root's heading frame, and the 23 joints' local rotations (``6D - IDENTITY_6D``; the layout of
``kin.networks.decode_init_output``, read in the root's frame instead of the camera's). Nothing is
integrated (no ``T_finite``): the inputs map straight to the controller's targets. Its first pose comes
from its own ``pi_init`` (``kin.networks.InitPolicy``), trained with it.

At test time it runs in the loop of ``kinpoly.estimate`` (:class:`EgoPoseEstimator` subclasses
``StreamingEstimator``): the same controller, the same fail-safe (reset to the predicted pose when the
simulated and target joints are more than 0.5 m apart on average or the pelvis drops below 0.3 m; the
resets are counted).

Training - a deviation from EgoPose: the original learns this policy by reinforcement learning in the
simulator, per dataset. Ours is trained supervised, by behaviour cloning: input the ground-truth state
of frame ``t`` (with Gaussian noise on its root position, root orientation and joint angles, so that the
policy sees states off the demonstrations and learns to steer back - DART, Laskey et al. 2017) and the inputs,
target the ground-truth pose of ``t + 1``, loss ``L_SL`` (``kin.supervised.supervised_loss``).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from kinpoly.errors import KinpolyError
from kinpoly.estimate import EstimateConfig, EstimateResult, StreamingEstimator, stream
from kinpoly.humanoid.skeleton import NQ
from kinpoly.kin.context import CONTEXT_DIM, DT, context
from kinpoly.kin.networks import INIT_OUTPUT_DIM, NORM_EPS, InitPolicy, _scale_last_layer, decode_init_output
from kinpoly.kin.supervised import LossWeights, Window, supervised_loss
from kinpoly.rl.networks import MLP, RunningNorm

__all__ = ["EgoPoseEstimator", "EgoPoseStep", "egopose_loss", "run_egopose"]


class EgoPoseStep(nn.Module):
    """EgoPose's policy: contexts ``c_t`` (B, T, 107) -> input normalizer -> GRU -> MLP -> target-pose
    outputs (B, T, 147); :meth:`target` decodes one into qpos from the pose it was computed at. Its last
    layer starts scaled down: an untrained policy targets the rest pose where the humanoid stands."""

    def __init__(self, hidden: int = 256, mlp: tuple[int, ...] = (256,), activation: type[nn.Module] = nn.ReLU):
        super().__init__()
        self.norm = RunningNorm(CONTEXT_DIM, eps=NORM_EPS)
        self.gru = nn.GRU(CONTEXT_DIM, hidden, batch_first=True)
        self.head = MLP(hidden, tuple(mlp), INIT_OUTPUT_DIM, activation)
        _scale_last_layer(self.head)

    def initial_hidden(self, batch: int) -> torch.Tensor:
        """The GRU state at a sequence start: zeros (1, batch, H)."""
        w = self.gru.weight_hh_l0
        return torch.zeros(1, batch, self.gru.hidden_size, dtype=w.dtype, device=w.device)

    def forward(self, contexts: torch.Tensor, hidden: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Outputs (B, T, 147) and the GRU state (1, B, H) after the last frame."""
        if contexts.ndim != 3 or contexts.shape[-1] != CONTEXT_DIM:
            raise KinpolyError(f"EgoPose contexts must have shape (B, T, {CONTEXT_DIM}), got {tuple(contexts.shape)}")
        out, hidden = self.gru(self.norm(contexts), hidden)
        return self.head(out), hidden

    @staticmethod
    def target(qpos: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
        """The target pose (N, 76) of outputs (N, 147) computed at poses ``qpos`` (N, 76): read in the
        heading frame of each pose's root."""
        return decode_init_output(out, qpos[:, :7])


def egopose_loss(init_policy: InitPolicy, step: EgoPoseStep, window: Window, state_noise: np.ndarray | None = None,
                 weights: LossWeights | None = None, dt: float = DT) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Behaviour cloning on a window (B, L): ``L_SL`` of the targets computed at the ground-truth poses
    ``0 .. L-2`` (plus ``state_noise`` (B, L-1, 76), added to them, when given) against the poses
    ``1 .. L-1``, plus ``L_SL`` of ``pi_init``'s first pose (the term ``init``)."""
    b, length = window.qpos.shape[:2]
    q_in = window.qpos[:, :-1]
    if state_noise is not None:
        q_in = q_in + torch.as_tensor(state_noise, dtype=q_in.dtype, device=q_in.device)
    flat = lambda x: x.reshape(b * (length - 1), -1)  # noqa: E731
    c = context(flat(q_in), flat(window.camera[:, :-1]), flat(window.camera[:, 1:]), flat(window.object_input[:, 1:]),
                window.object_static.repeat_interleave(length - 1, dim=0), dt)
    out, _ = step(c.reshape(b, length - 1, CONTEXT_DIM))
    pred = step.target(flat(q_in), flat(out)).reshape(b, length - 1, NQ)
    present = window.object_present[:, None].expand(-1, length - 1)
    total, terms = supervised_loss(pred, window.qpos[:, 1:], window.object_true[:, 1:], present, weights)
    first = init_policy.qpos(window.camera, window.object_input, window.object_static, dt)
    init_total, _ = supervised_loss(first, window.qpos[:, 0], window.object_true[:, 0], window.object_present, weights)
    return total + init_total, {**terms, "init": init_total}


class EgoPoseEstimator(StreamingEstimator):
    """``StreamingEstimator`` with EgoPose's policy in place of ``pi_step`` + ``T_finite``: each frame's
    target is the policy's pose, computed at the *simulated* pose (always: EgoPose has no
    post-processing mode, ``config.regulated`` is not read); the control and the fail-safe are the
    loop's own. The recorded "kinematic" poses are these targets."""

    def _next_target(self, t: int) -> np.ndarray:
        q = torch.as_tensor(self.sim.qpos[None], dtype=torch.float32)
        cam = torch.as_tensor(np.array(self._camera[t:t + 2]), dtype=torch.float32)
        obj = torch.as_tensor(self._object_input(t + 1)[None], dtype=torch.float32)
        out, self._hidden = self.step_policy(context(q, cam[:1], cam[1:], obj, self._static, DT)[:, None], self._hidden)
        return self.step_policy.target(q.double(), out[:, 0].double())[0].numpy()


def run_egopose(init_policy: InitPolicy, step: EgoPoseStep, controller, camera: np.ndarray,
                object_class: str | None = None, object_size=None, object_pose: np.ndarray | None = None,
                config: EstimateConfig = EstimateConfig()) -> EstimateResult:
    """EgoPose in the simulator over a whole input (the arguments of ``estimate.estimate``)."""
    return stream(EgoPoseEstimator(init_policy, step, controller, object_class, object_size, config), camera,
                  object_pose)
