"""Supervised learning of the kinematic policy (paper Alg. 1 and Eq. ``L_SL``).

* :data:`LOSS_TERMS` / :func:`supervised_loss` - every term of ``L_SL``, returned by name.
* :class:`SequenceBank` / :class:`Window` - EgoSequences as tensors, cut into training windows.
* :func:`rollout` - Alg. 1's inner loop: ``pi_init`` on the first frames, then ``pi_step`` fed its own
  integrated pose (``T_AC -> pi_step -> T_finite``), differentiable end to end.
* :class:`SupervisedTrainer` - Adam on windows batched across sequences, with a run folder; with
  ``init_only`` (ours, ``kin train --mode init``) it trains pi_init alone on :func:`first_frame_loss`
  and keeps pi_step as ``init`` has it.

Inputs the policy sees: the camera as VIO reports it (``head_pose_input``) and the object as the
detector reports it (``object_pose_input``); the loss compares with the ground truth (``qpos``,
``object_pose``). Alg. 1 fills a memory with rollouts, then runs 10 epochs of updates on it; since the
rollout is differentiable we backpropagate through each batch's rollout right away instead (one update
per batch of fresh windows), which is the same objective without storing graphs.

Run folder: ``config.json`` (the full :class:`SLConfig`), ``checkpoint.pt`` (both networks with their
input normalizers, the optimizer, the step count and the window sampler's random state; replaced
atomically every ``checkpoint_minutes`` and at the end) and ``tb/`` (TensorBoard: the loss and each
term, gradient norm, frames/s). With ``validate_every`` set, every that many updates the controller
tracks the policy's estimate on a fixed set of training sequences (``kin.check``, the ``sl_post`` loop
of the evaluation), its numbers go to TensorBoard, and ``best.pt`` keeps the best so far - the SL loss
does not tell how trackable an estimate is. ``resume`` continues with the saved config from the saved step, drawing
the same windows an uninterrupted run would have.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import forward_kinematics_matrices
from kinpoly.humanoid.hinges import hinge_to_matrix
from kinpoly.humanoid.skeleton import FOOT_INDICES, NQ, NUM_JOINTS
from kinpoly.kin.context import DT, context, init_context, object_static, pose_in_frame
from kinpoly.kin.integrate import t_finite
from kinpoly.kin.networks import InitPolicy, NetworkConfig, StepEnsemble, StepPolicy, build_policies
from kinpoly.motion.fileio import atomic_path
from kinpoly.scene.sequence import EgoSequence, load_sequences
from kinpoly.sim.simulator import FALL_PELVIS_HEIGHT
from kinpoly.training import TrainingLoop, float_state, half_parameters, open_run

__all__ = [
    "LOSS_TERMS",
    "LossInputs",
    "LossWeights",
    "SLConfig",
    "SequenceBank",
    "SupervisedTrainer",
    "Window",
    "config_from_dict",
    "estimate_sequence",
    "export_ensemble",
    "export_member",
    "export_policies",
    "fit_normalizers",
    "load_checkpoint",
    "load_policies",
    "prepare_loss_inputs",
    "rollout",
    "rotation_error_sq",
    "supervised_loss",
    "window_loss",
]

# ---------------------------------------------------------------------------
# L_SL
# ---------------------------------------------------------------------------


def rotation_error_sq(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Squared rotation difference ``|a (-) b|^2`` of rotation matrices (..., 3, 3) -> (...):
    ``||a - b||_F^2 / 2 = 2 (1 - cos theta)`` for the angle theta between them, i.e. ``theta^2`` for
    small angles; smooth everywhere (no quaternion sign, no arccos)."""
    return 0.5 * (a - b).square().sum((-1, -2))


@dataclass(frozen=True)
class LossInputs:
    """What the loss terms read, made by :func:`prepare_loss_inputs`; N = frames of all windows.

    ``pred_qpos`` / ``true_qpos`` (N, 76); ``*_jpos`` (N, 24, 3) world FK positions; ``*_root_rot``
    (N, 3, 3) root rotations; ``*_joint_rot`` (N, 23, 3, 3) local joint rotations; ``*_object_pos``
    (N, 3) and ``*_object_rot`` (N, 3, 3) the ground-truth object in each pose's heading frame;
    ``object_present`` (N,) 1.0 where the frame's sequence has an object.
    """

    pred_qpos: torch.Tensor
    true_qpos: torch.Tensor
    pred_jpos: torch.Tensor
    true_jpos: torch.Tensor
    pred_root_rot: torch.Tensor
    true_root_rot: torch.Tensor
    pred_joint_rot: torch.Tensor
    true_joint_rot: torch.Tensor
    pred_object_pos: torch.Tensor
    true_object_pos: torch.Tensor
    pred_object_rot: torch.Tensor
    true_object_rot: torch.Tensor
    object_present: torch.Tensor


def prepare_loss_inputs(pred_qpos: torch.Tensor, true_qpos: torch.Tensor, object_pose: torch.Tensor,
                        object_present: torch.Tensor) -> LossInputs:
    """Predicted and true poses (..., 76), the true object poses (..., 7) and presence flags (...)
    (any matching leading dims, flattened) -> :class:`LossInputs`."""
    if pred_qpos.shape[-1] != NQ or pred_qpos.shape != true_qpos.shape:
        raise KinpolyError(f"predicted and true qpos must have the same shape (..., {NQ}), "
                           f"got {tuple(pred_qpos.shape)} and {tuple(true_qpos.shape)}")
    lead = pred_qpos.shape[:-1]
    if object_pose.shape != (*lead, 7) or object_present.shape != lead:
        raise KinpolyError(f"object_pose must be {(*lead, 7)} and object_present {tuple(lead)}, got "
                           f"{tuple(object_pose.shape)} and {tuple(object_present.shape)}")
    dtype = pred_qpos.dtype
    pred, true = pred_qpos.reshape(-1, NQ), true_qpos.reshape(-1, NQ).to(dtype)
    obj = object_pose.reshape(-1, 7).to(dtype)
    present = object_present.reshape(-1).to(dtype)
    out = {}
    for tag, q in (("pred", pred), ("true", true)):
        jpos, jrot = forward_kinematics_matrices(q)
        heading = rot.yaw_quat(rot.quat_normalize(q[:, 3:7]))
        out[f"{tag}_object_pos"], out[f"{tag}_object_rot"] = pose_in_frame(q[:, :3], heading, obj)
        out[f"{tag}_jpos"], out[f"{tag}_root_rot"] = jpos, jrot[:, 0]
        out[f"{tag}_joint_rot"] = hinge_to_matrix(q[:, 7:].reshape(-1, NUM_JOINTS, 3))
    return LossInputs(pred_qpos=pred, true_qpos=true, object_present=present, **out)


def root_rot_loss(x: LossInputs) -> torch.Tensor:
    """``|r~rot (-) r^rot|^2`` (N,): world root rotation."""
    return rotation_error_sq(x.pred_root_rot, x.true_root_rot)


def root_pos_loss(x: LossInputs) -> torch.Tensor:
    """``|r~pos - r^pos|^2`` (N,): world root position (m^2)."""
    return (x.pred_qpos[:, :3] - x.true_qpos[:, :3]).square().sum(-1)


def object_rot_loss(x: LossInputs) -> torch.Tensor:
    """``|o'~rot (-) o'^rot|^2`` (N,): the true object's orientation seen from the predicted vs the true
    pose's heading frame (0 without an object)."""
    return x.object_present * rotation_error_sq(x.pred_object_rot, x.true_object_rot)


def object_pos_loss(x: LossInputs) -> torch.Tensor:
    """``|o'~pos - o'^pos|^2`` (N,): the true object's position relative to the predicted vs the true
    root, in each one's heading frame (0 without an object)."""
    return x.object_present * (x.pred_object_pos - x.true_object_pos).square().sum(-1)


def joint_rot_loss(x: LossInputs) -> torch.Tensor:
    """``|j~rot (-) j^rot|^2`` (N,): the 23 local joint rotations, summed."""
    return rotation_error_sq(x.pred_joint_rot, x.true_joint_rot).sum(-1)


def joint_pos_loss(x: LossInputs) -> torch.Tensor:
    """``|j~pos - j^pos|^2`` (N,): the 24 FK joint positions relative to their root (world axes, as
    E_mpjpe measures them; the root's own error is :func:`root_pos_loss`), summed (m^2)."""
    pred = x.pred_jpos - x.pred_jpos[:, :1]
    true = x.true_jpos - x.true_jpos[:, :1]
    return (pred - true).square().sum((-1, -2))


def foot_pos_loss(x: LossInputs) -> torch.Tensor:
    """``|f~pos - f^pos|^2`` (N,): world positions of the ankles and toes, summed (m^2). Not a term of
    the paper's L_SL (its weight is 0 by default): ours, aimed at estimates whose feet sink into or
    float above the floor, which the controller tracks badly (``benchmarks/trackability.py``). At
    weight 5 it brought the lowest point nearer the truth's but the estimate tracked worse (docs/RESULTS.md)."""
    return (x.pred_jpos[:, FOOT_INDICES] - x.true_jpos[:, FOOT_INDICES]).square().sum((-1, -2))


def foot_sink_loss(x: LossInputs) -> torch.Tensor:
    """``sum max(0, f^z - f~z)^2`` (N,): how far the ankles and toes are *below* the truth's (m^2); a
    foot above them costs nothing. Ours, off by default: the one-sided variant of :func:`foot_pos_loss`,
    since an estimate whose feet float tracked better than one whose feet sink (docs/RESULTS.md)."""
    sink = x.true_jpos[:, FOOT_INDICES, 2] - x.pred_jpos[:, FOOT_INDICES, 2]
    return sink.clamp_min(0.0).square().sum(-1)


#: name -> (per-frame error of :class:`LossInputs` (N,), whether it only counts frames with an object)
LOSS_TERMS: dict[str, tuple[Callable[[LossInputs], torch.Tensor], bool]] = {
    "root_rot": (root_rot_loss, False),
    "root_pos": (root_pos_loss, False),
    "object_rot": (object_rot_loss, True),
    "object_pos": (object_pos_loss, True),
    "joint_rot": (joint_rot_loss, False),
    "joint_pos": (joint_pos_loss, False),
    "foot_pos": (foot_pos_loss, False),
    "foot_sink": (foot_sink_loss, False),
}


@dataclass
class LossWeights:
    """Weight of each ``L_SL`` term (the paper's equation weights its six terms 1; ``foot_pos`` and
    ``foot_sink`` are ours and off by default)."""

    root_rot: float = 1.0
    root_pos: float = 1.0
    object_rot: float = 1.0
    object_pos: float = 1.0
    joint_rot: float = 1.0
    joint_pos: float = 1.0
    foot_pos: float = 0.0
    foot_sink: float = 0.0


assert [f.name for f in fields(LossWeights)] == list(LOSS_TERMS)


def supervised_loss(pred_qpos: torch.Tensor, true_qpos: torch.Tensor, object_pose: torch.Tensor,
                    object_present: torch.Tensor,
                    weights: LossWeights | None = None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """``L_SL``: the weighted sum and each term, averaged over frames (object terms over the frames
    that have an object; 0 when none has). Shapes as in :func:`prepare_loss_inputs`."""
    weights = weights or LossWeights()
    x = prepare_loss_inputs(pred_qpos, true_qpos, object_pose, object_present)
    frames_with_object = x.object_present.sum()
    terms = {}
    for name, (fn, object_only) in LOSS_TERMS.items():
        err = fn(x)
        terms[name] = err.sum() / frames_with_object.clamp_min(1.0) if object_only else err.mean()
    total = sum(getattr(weights, name) * value for name, value in terms.items())
    return total, terms


# ---------------------------------------------------------------------------
# data
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Window:
    """Frames ``[start, start + L)`` of B sequences as tensors.

    ``qpos`` (B, L, 76) ground truth; ``camera`` (B, L, 7) input camera (``head_pose_input``);
    ``object_input`` (B, L, 7) detected object pose, ``object_true`` (B, L, 7) true object pose (both
    the identity pose at the origin without an object); ``object_static`` (B, 9) from
    ``kin.context.object_static``.
    """

    qpos: torch.Tensor
    camera: torch.Tensor
    object_input: torch.Tensor
    object_true: torch.Tensor
    object_static: torch.Tensor

    @property
    def object_present(self) -> torch.Tensor:
        """(B,) 1.0 for windows of sequences with an object."""
        return self.object_static[:, 0]

    @property
    def length(self) -> int:
        return int(self.qpos.shape[1])

    def to(self, device: str | torch.device) -> "Window":
        return Window(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})


class SequenceBank:
    """EgoSequences held as arrays, cut into :class:`Window` batches. All must be at ``1 / dt`` fps."""

    def __init__(self, sequences: Sequence[EgoSequence], dt: float = DT, dtype: torch.dtype = torch.float32):
        if not sequences:
            raise KinpolyError("no sequences to train on")
        self.dt, self.dtype = float(dt), dtype
        self.names = [s.name for s in sequences]
        self._arrays = []
        for s in sequences:
            if abs(1.0 / s.fps - dt) > 1e-9:
                raise KinpolyError(f"sequence {s.name!r} is at {s.fps:g} fps; the kinematic policy runs at "
                                   f"{1.0 / dt:g} fps (resample it)", s.path or None)
            if s.num_frames < 2:
                raise KinpolyError(f"sequence {s.name!r} has {s.num_frames} frame(s); at least 2 are needed",
                                   s.path or None)
            rest = np.zeros((s.num_frames, 7))
            rest[:, 3] = 1.0
            self._arrays.append({
                "qpos": s.qpos, "camera": s.head_pose_input,
                "object_input": rest if s.object_pose_input is None else s.object_pose_input,
                "object_true": rest if s.object_pose is None else s.object_pose,
                "object_static": object_static(s.object_class, s.object_size if s.object_class else None)})
        self.lengths = np.array([len(a["qpos"]) for a in self._arrays])

    def __len__(self) -> int:
        return len(self._arrays)

    def window(self, indices: Sequence[int], starts: Sequence[int], length: int) -> Window:
        """Frames ``[start, start + length)`` of each listed sequence."""
        parts = {k: [] for k in ("qpos", "camera", "object_input", "object_true", "object_static")}
        for i, s in zip(indices, starts):
            a = self._arrays[i]
            if s < 0 or s + length > len(a["qpos"]):
                raise KinpolyError(f"frames [{s}, {s + length}) are outside sequence {self.names[i]!r} "
                                   f"({len(a['qpos'])} frames)")
            for k in parts:
                parts[k].append(a[k] if k == "object_static" else a[k][s:s + length])
        return Window(**{k: torch.as_tensor(np.stack(v), dtype=self.dtype) for k, v in parts.items()})

    def whole(self, index: int) -> Window:
        """All frames of one sequence (B = 1)."""
        return self.window([index], [0], int(self.lengths[index]))

    def sample(self, rng: np.random.Generator, batch: int, length: int) -> Window:
        """``batch`` windows of ``length`` frames from sequences at least that long (uniformly over
        them, with replacement) at uniform start frames."""
        eligible = np.flatnonzero(self.lengths >= length)
        if eligible.size == 0:
            raise KinpolyError(f"no sequence has {length} frames (the longest has {self.lengths.max()})")
        idx = rng.choice(eligible, size=batch)
        starts = rng.integers(0, self.lengths[idx] - length + 1)
        return self.window(idx, starts, length)


# ---------------------------------------------------------------------------
# Alg. 1 rollout
# ---------------------------------------------------------------------------


def rollout(init_policy: InitPolicy, step_policy: StepPolicy, window: Window, dt: float = DT) -> torch.Tensor:
    """Alg. 1's autoregressive estimate (B, L, 76) of a window: ``q~_1 = pi_init(first frames)``, then
    ``q~_{t+1} = T_finite(q~_t, mean pi_step(T_AC(q~_t, o_{t+1}, h_{t+1})))``; differentiable."""
    q = init_policy.qpos(window.camera, window.object_input, window.object_static, dt)
    cam, obj, static = (x.to(q.dtype) for x in (window.camera, window.object_input, window.object_static))
    hidden = step_policy.initial_hidden(q.shape[0])
    poses = [q]
    for t in range(window.length - 1):
        c = context(q, cam[:, t], cam[:, t + 1], obj[:, t + 1], static, dt)
        action, hidden = step_policy.mean(c, hidden)
        q = t_finite(q, action, dt)
        poses.append(q)
    return torch.stack(poses, dim=1)


def window_loss(init_policy: InitPolicy, step_policy: StepPolicy, window: Window,
                weights: LossWeights | None = None, dt: float = DT) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """:func:`supervised_loss` of the :func:`rollout` of a window against its ground truth."""
    pred = rollout(init_policy, step_policy, window, dt)
    present = window.object_present[:, None].expand(-1, window.length)
    return supervised_loss(pred, window.qpos, window.object_true, present, weights)


def first_frame_loss(init_policy: InitPolicy, window: Window, weights: LossWeights | None = None,
                     dt: float = DT) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """:func:`supervised_loss` of ``pi_init``'s first pose of each window (read from its first
    ``init_policy.frames`` frames) against the window's first true pose: pi_init's own objective (ours;
    in Alg. 1 it learns only through the rollout's loss)."""
    q = init_policy.qpos(window.camera, window.object_input, window.object_static, dt)
    return supervised_loss(q[:, None], window.qpos[:, :1], window.object_true[:, :1],
                           window.object_present[:, None], weights)


@torch.no_grad()
def estimate_sequence(init_policy: InitPolicy, step_policy: StepPolicy, sequence: EgoSequence,
                      dt: float = DT) -> np.ndarray:
    """The kinematic policy's estimate (T, 76) of a whole sequence from its inputs (camera, detected
    object), as numpy float64."""
    device = next(init_policy.parameters()).device
    window = SequenceBank([sequence], dt).whole(0).to(device)
    return rollout(init_policy, step_policy, window, dt)[0].double().cpu().numpy()


@torch.no_grad()
def fit_normalizers(init_policy: InitPolicy, step_policy: StepPolicy, bank: SequenceBank) -> None:
    """Set both networks' input statistics from the ground-truth inputs of every frame in ``bank``
    (``pi_step``: ``c_t`` of the true poses; ``pi_init``: its features over consecutive K-frame
    chunks), then freeze them."""
    k = init_policy.frames
    for i in range(len(bank)):
        w = bank.whole(i)
        q, cam, obj, static = (x.double() for x in (w.qpos[0], w.camera[0], w.object_input[0], w.object_static))
        t = q.shape[0]
        step_policy.norm.update(context(q[:-1], cam[:-1], cam[1:], obj[1:], static.expand(t - 1, -1), bank.dt))
        for first in range(0, t - 1, k):  # every chunk has at least 2 frames
            s = slice(first, min(t, first + k))
            init_policy.norm.update(init_context(cam[None, s], obj[None, s], static, bank.dt))
    init_policy.norm.freeze()
    step_policy.norm.freeze()


# ---------------------------------------------------------------------------
# training
# ---------------------------------------------------------------------------


@dataclass
class SLConfig:
    """Supervised training of the kinematic policy (Alg. 1)."""

    window_min: int = 60  # shortest training window (frames)
    window_max: int = 120  # longest; each batch draws one length in [min, max]
    batch_size: int = 16  # windows per update, from different sequences
    iterations: int = 20000  # updates in all
    lr: float = 5e-4  # Adam; the paper's policy learning rate
    grad_clip: float = 1.0  # max global gradient norm (ours: BPTT through 120 steps)
    checkpoint_minutes: float = 5.0
    seed: int = 0
    device: str = "cpu"
    network: NetworkConfig = field(default_factory=NetworkConfig)
    loss: LossWeights = field(default_factory=LossWeights)
    init: str | None = None  # a kinematic-policy checkpoint whose networks (sizes, weights, normalizers) start the run
    validate_every: int = 0  # updates between closed-loop checks (``kin.check``) that pick best.pt (0: never)
    validate_sequences: int = 16  # training sequences of the check
    uhc: str = "checkpoints/uhc/uhc_scene.pt"  # the check's controller checkpoint, or "expert"
    failsafe_m: float = 0.5  # the check's fail-safe distance (as at test time)
    fall_height: float = FALL_PELVIS_HEIGHT
    init_only: bool = False  # ours: train pi_init alone (first_frame_loss on windows of its frames); pi_step kept from init


def config_from_dict(d: dict) -> SLConfig:
    """Inverse of ``dataclasses.asdict`` for :class:`SLConfig` (JSON lists back to tuples); unknown keys
    are an error naming them."""
    d = dict(d)
    net = {k: tuple(v) if isinstance(v, list) else v for k, v in d.pop("network", {}).items()}
    try:
        return SLConfig(network=NetworkConfig(**net), loss=LossWeights(**d.pop("loss", {})), **d)
    except TypeError as exc:
        raise KinpolyError(f"not a kinematic-policy training config ({exc})") from None


def _check_config(cfg: SLConfig) -> None:
    if not 2 <= cfg.window_min <= cfg.window_max:
        raise KinpolyError(f"training windows need 2 <= window_min <= window_max, got "
                           f"{cfg.window_min} and {cfg.window_max}")
    if cfg.batch_size < 1 or cfg.lr <= 0 or cfg.grad_clip <= 0:
        raise KinpolyError("batch_size, lr and grad_clip must be positive")
    if cfg.validate_every < 0 or cfg.validate_sequences < 1:
        raise KinpolyError("validate_every must be >= 0 and validate_sequences >= 1")
    if cfg.init_only and not cfg.init:
        raise KinpolyError("training pi_init alone keeps pi_step from a checkpoint: give init (--init)")


#: checkpoint formats holding both policies: SL runs and dynamics-regulated runs (``kin.dyna``)
SL_FORMAT, DYNA_FORMAT = "kinpoly-kin-sl", "kinpoly-kin-dyna"


def load_checkpoint(path: Path, ensemble: bool = False) -> dict:
    """A kinematic-policy checkpoint (SL or dynamics-regulated run, or an export of one) as saved; an
    ensemble file (:func:`export_ensemble`) only with ``ensemble`` (it is for estimation: nothing trains
    or averages one)."""
    if not path.is_file():
        raise KinpolyError("checkpoint not found", path)
    saved = torch.load(path, weights_only=False, map_location="cpu")
    if not isinstance(saved, dict) or saved.get("format") not in (SL_FORMAT, DYNA_FORMAT):
        raise KinpolyError("not a kinematic-policy checkpoint", path)
    if "ensemble" in saved and not ensemble:
        raise KinpolyError("an ensemble of kinematic policies (kin export --ensemble) is for estimation "
                           "only; train or average one of its members (kin export ENSEMBLE OUT.pt --member K)",
                           path)
    return saved


def network_config(saved: dict) -> NetworkConfig:
    """The network sizes a loaded checkpoint was trained with."""
    return NetworkConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in saved["config"]["network"].items()})


def checkpoint_file(checkpoint: str | Path) -> Path:
    """A checkpoint file, or a run folder's ``checkpoint.pt``."""
    path = Path(checkpoint)
    return path / "checkpoint.pt" if path.is_dir() else path


def load_policies(checkpoint: str | Path) -> tuple[InitPolicy, StepPolicy, object]:
    """``pi_init``, ``pi_step`` (eval mode, on the CPU) and the training config (``SLConfig``, or
    ``kin.dyna.DynaConfig`` for a dynamics-regulated run) of a checkpoint or run folder; of an ensemble
    file (:func:`export_ensemble`) its first member's pi_init and config, and a ``StepEnsemble``."""
    saved = load_checkpoint(checkpoint_file(checkpoint), ensemble=True)
    if saved["format"] == SL_FORMAT:
        cfg = config_from_dict(saved["config"])
    else:
        from kinpoly.kin.dyna import dyna_config_from_dict

        cfg = dyna_config_from_dict(saved["config"])
    members = saved.get("ensemble", [saved])
    nets = [_networks(m) for m in members]
    step_policy = StepEnsemble([n[1] for n in nets]) if "ensemble" in saved else nets[0][1]
    return nets[0][0].eval(), step_policy.eval(), cfg


def _networks(saved: dict) -> tuple[InitPolicy, StepPolicy]:
    init_policy, step_policy = build_policies(network_config(saved))
    init_policy.load_state_dict(float_state(saved["init_policy"]))
    step_policy.load_state_dict(float_state(saved["step_policy"]))
    return init_policy, step_policy


def export_ensemble(checkpoints: Sequence[str | Path], out: str | Path, **extra) -> Path:
    """Ours: several kinematic policies (checkpoints, run folders or exports, of any network sizes) as
    one file for estimation: ``ensemble``, each member as :func:`export_policies` writes it (fp16) with
    its ``file``, and the first one's format, config and step; ``load_policies`` reads it as the first
    member's ``pi_init`` and a ``StepEnsemble`` of every member's ``pi_step`` (its action: the mean of
    theirs); :func:`export_member` writes one member back as a plain file; plus ``extra``."""
    files = [checkpoint_file(c) for c in checkpoints]
    if len(files) < 2:
        raise KinpolyError(f"an ensemble needs at least 2 checkpoints, got {len(files)}")
    members = [{"file": str(f), **_export_payload([load_checkpoint(f)], [f])} for f in files]
    first = members[0]
    payload = {"format": first["format"], "config": first["config"], "step": first["step"],
               "ensemble": members, **extra}
    return _save(payload, out)


def export_member(ensemble: str | Path, index: int, out: str | Path) -> Path:
    """Member ``index`` (0-based) of an ensemble file as the plain export it was made from (to train or
    average it)."""
    path = Path(ensemble)
    saved = load_checkpoint(path, ensemble=True)
    members = saved.get("ensemble")
    if members is None:
        raise KinpolyError("not an ensemble (kin export --ensemble)", path)
    if not 0 <= index < len(members):
        raise KinpolyError(f"has members 0-{len(members) - 1}, not {index}", path)
    payload = {k: v for k, v in members[index].items() if k != "file"}
    return _save(payload, out)


def export_policies(checkpoint: str | Path | Sequence[str | Path], out: str | Path, **extra) -> Path:
    """The two networks of a training checkpoint (or run folder; SL or dynamics-regulated) as a small
    file: config, step, parameters in fp16 (normalizer statistics kept), no optimizer state, plus
    ``extra`` (e.g. the metrics it reached). ``load_policies`` reads it.

    Given several checkpoints (of one run, or of runs started from one checkpoint: the same kind,
    network sizes and normalizer statistics), the
    file holds the uniform average of their parameters (a weight "soup", ours), its config that of
    the first, its step the largest, and ``averaged_from`` lists the files and their steps."""
    items = [checkpoint] if isinstance(checkpoint, (str, Path)) else list(checkpoint)
    if not items:
        raise KinpolyError("export needs at least one checkpoint")
    files = [checkpoint_file(c) for c in items]
    payload = {**_export_payload([load_checkpoint(f) for f in files], files), **extra}
    return _save(payload, out)


def _save(payload: dict, out: str | Path) -> Path:
    with atomic_path(out) as tmp:
        torch.save(payload, tmp)
    return Path(out)


def _export_payload(saved: list[dict], files: list[Path]) -> dict:
    """The plain export of loaded checkpoints (one, or several to average: see :func:`export_policies`)."""
    first = saved[0]
    for f, s in zip(files[1:], saved[1:]):
        if s["format"] != first["format"] or network_config(s) != network_config(first):
            raise KinpolyError(f"not the same kind of run or network sizes as {files[0]}; average the "
                               "checkpoints of one run (or of runs started from one checkpoint)", f)
    nets = dict(zip(("init_policy", "step_policy"), build_policies(network_config(first))))
    payload = {"format": first["format"], "config": first["config"], "step": max(s["step"] for s in saved)}
    for key, net in nets.items():
        params = {k for k, _ in net.named_parameters()}
        payload[key] = half_parameters(_average_states([s[key] for s in saved], params, files), params)
    if len(saved) > 1:
        payload["averaged_from"] = [{"file": str(f), "step": s["step"]} for f, s in zip(files, saved)]
    return payload


def _average_states(states: list[dict], params: set[str], files: list[Path]) -> dict:
    """The parameters of ``states`` averaged (in float64, stored as float32); every other entry (the
    normalizers) must be the same in all of them."""
    if len(states) == 1:
        return states[0]
    out = {}
    for name, value in states[0].items():
        if name in params:
            out[name] = (sum(s[name].double() for s in states) / len(states)).float()
            continue
        for f, s in zip(files[1:], states[1:]):
            if not torch.equal(s[name], value):
                raise KinpolyError(f"its {name} differs from that of {files[0]} (averaging needs the "
                                   "checkpoints of one run, or of runs started from one checkpoint, whose "
                                   "normalizers are the same)", f)
        out[name] = value
    return out


class SupervisedTrainer:
    """Alg. 1 on a folder (or list) of EgoSequences, with the run folder of the module docstring.

    ``resume=True`` reads the config from ``run_dir/checkpoint.pt`` (``config`` is then ignored);
    a folder that already holds a checkpoint is refused otherwise. A new run with ``config.init`` starts
    from that checkpoint's networks (SL or dynamics-regulated, or an export), whose sizes replace
    ``config.network``; the optimizer starts afresh.
    """

    def __init__(self, data: str | Path | Sequence[EgoSequence], run_dir: str | Path,
                 config: SLConfig | None = None, resume: bool = False, progress: bool = True):
        self.run_dir = Path(run_dir)
        self.progress = progress
        saved = open_run(self.run_dir, resume, load_checkpoint)
        if saved is not None:
            if saved["format"] != SL_FORMAT:
                raise KinpolyError("holds a dynamics-regulated run; resume it with --mode dyna",
                                   self.run_dir / "checkpoint.pt")
            config = config_from_dict(saved["config"])
        self.config = cfg = config or SLConfig()
        _check_config(cfg)
        sequences = load_sequences(data)
        self.bank = SequenceBank(sequences)
        if not cfg.init_only and self.bank.lengths.max() < cfg.window_min:
            raise KinpolyError(f"no training sequence has window_min = {cfg.window_min} frames "
                               f"(the longest has {self.bank.lengths.max()}); lower window_min")
        warm = load_checkpoint(checkpoint_file(cfg.init)) if saved is None and cfg.init else None
        if warm is not None:
            cfg.network = network_config(warm)
        torch.manual_seed(cfg.seed)
        self.init_policy, self.step_policy = build_policies(cfg.network)
        self.rng = np.random.default_rng(cfg.seed)
        self.step, self.best = 0, None
        source = saved or warm
        if source is not None:
            self.init_policy.load_state_dict(float_state(source["init_policy"]))
            self.step_policy.load_state_dict(float_state(source["step_policy"]))
        else:
            fit_normalizers(self.init_policy, self.step_policy, self.bank)
        if saved is not None:
            self.rng.bit_generator.state = saved["rng_state"]
            self.step, self.best = int(saved["step"]), saved.get("best")
        self.validation, self.controller = [], None
        if cfg.validate_every:
            from kinpoly.kin.check import check_sequences
            from kinpoly.uhc.evaluate import load_controller

            self.validation = check_sequences(sequences, cfg.validate_sequences)
            self.controller = load_controller(cfg.uhc)
        self.init_policy.to(cfg.device)
        self.step_policy.to(cfg.device)
        self.optimizer = torch.optim.Adam(self.parameters(), lr=cfg.lr)
        if saved is not None:
            self.optimizer.load_state_dict(saved["optimizer"])
        self.run_dir.mkdir(parents=True, exist_ok=True)
        with atomic_path(self.run_dir / "config.json") as tmp:
            tmp.write_text(json.dumps(asdict(cfg), indent=1))

    def parameters(self) -> list[torch.nn.Parameter]:
        """What the optimizer trains: both networks, or pi_init alone (``init_only``)."""
        if self.config.init_only:
            return list(self.init_policy.parameters())
        return [*self.init_policy.parameters(), *self.step_policy.parameters()]

    def save(self, name: str = "checkpoint.pt") -> Path:
        path = self.run_dir / name
        payload = {"format": SL_FORMAT, "config": asdict(self.config), "step": self.step,
                   "init_policy": self.init_policy.state_dict(), "step_policy": self.step_policy.state_dict(),
                   "optimizer": self.optimizer.state_dict(), "rng_state": self.rng.bit_generator.state,
                   "best": self.best}
        with atomic_path(path) as tmp:
            torch.save(payload, tmp)
        return path

    def validate(self) -> dict:
        """The closed-loop check (``kin.check``: the controller tracks this policy's estimate on training
        sequences, as ``sl_post`` does at test time); writes ``best.pt`` when it improves."""
        from kinpoly.kin.check import closed_loop_check, improved_best

        cfg = self.config
        check = closed_loop_check(self.init_policy.cpu(), self.step_policy.cpu(), self.controller, self.validation,
                                  cfg.failsafe_m, cfg.fall_height, regulated=False)
        self.init_policy.to(cfg.device)
        self.step_policy.to(cfg.device)
        best = improved_best(self.best, check, self.step)
        if best is not None:
            self.best = best
            self.save("best.pt")
        return check

    def sample_window(self) -> Window:
        """The next training batch: one length in ``[window_min, window_max]`` (capped at the longest
        sequence), ``batch_size`` windows of it."""
        cfg = self.config
        if cfg.init_only:  # pi_init's own input length (a shorter sequence is read whole)
            length = min(self.init_policy.frames, int(self.bank.lengths.max()))
        else:
            length = min(int(self.rng.integers(cfg.window_min, cfg.window_max + 1)), int(self.bank.lengths.max()))
        return self.bank.sample(self.rng, cfg.batch_size, length).to(cfg.device)

    def update(self) -> dict:
        """One Adam step on a fresh batch; returns the loss, its terms, the gradient norm, frames/s, and
        ``skipped`` (1 when the gradient was not finite - a joint passing exactly through its Euler
        gimbal lock - and the step was left out rather than writing NaN into the weights)."""
        t0 = time.perf_counter()
        window = self.sample_window()
        if self.config.init_only:
            loss, terms = first_frame_loss(self.init_policy, window, self.config.loss)
        else:
            loss, terms = window_loss(self.init_policy, self.step_policy, window, self.config.loss)
        if not torch.isfinite(loss):
            raise KinpolyError(f"the supervised loss became {loss.item()} at step {self.step}; lower lr "
                               f"(now {self.config.lr}) or grad_clip", self.run_dir)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.parameters(), self.config.grad_clip)
        skipped = not torch.isfinite(grad_norm)
        if not skipped:
            self.optimizer.step()
        self.step += 1
        frames = window.qpos.shape[0] * window.length
        row = {"step": self.step, "loss": loss.item(), **{k: v.item() for k, v in terms.items()},
               "grad_norm": grad_norm.item(), "skipped": int(skipped), "window": window.length,
               "frames_per_s": frames / (time.perf_counter() - t0)}
        if self.config.validate_every and self.step % self.config.validate_every == 0:
            row.update(self.validate())
        return row

    def train(self, iterations: int | None = None, max_minutes: float | None = None) -> list[dict]:
        """Update until ``config.iterations`` steps in all (or ``iterations`` more, or ``max_minutes``);
        saves a checkpoint every ``checkpoint_minutes`` and at the end. Returns one stats dict per step."""
        cfg = self.config
        stop = cfg.iterations if iterations is None else min(cfg.iterations, self.step + iterations)
        self.init_policy.train()
        self.step_policy.train()
        with TrainingLoop(self.run_dir, "kin_sl", self.save, self.step, stop, cfg.checkpoint_minutes, max_minutes,
                          self.progress, "kin init" if cfg.init_only else "kin sl", "step") as loop:
            while loop.running():
                row = self.update()
                loop.record(self.step, row, loss=f"{row['loss']:.4f}", fps=f"{row['frames_per_s']:.0f}")
        return loop.history
