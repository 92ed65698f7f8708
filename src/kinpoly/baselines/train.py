"""Supervised training of the baselines, their files, and one runner for both.

* :class:`BaselineConfig` - the method and its network and training settings.
* :class:`BaselineTrainer` - Adam on windows of egocentric sequences (``kin.supervised.SequenceBank``):
  PoseReg on ``L_SL`` of its per-frame poses, EgoPose by behaviour cloning (``baselines.egopose``).
* :func:`load_baseline` / :func:`export_baseline` - a checkpoint or an exported fp16 file.
* :func:`run_baseline` - a trained baseline over one input, as an ``estimate.EstimateResult``.

Run folder, as the kinematic policy's SL trainer's: ``config.json`` (the full :class:`BaselineConfig`),
``checkpoint.pt`` (the networks with their input normalizers, the optimizer, the step count and the
window sampler's random state; replaced atomically every ``checkpoint_minutes``, at the end and on
SIGTERM) and ``tb/`` (TensorBoard: the loss and its terms, gradient norm, frames/s). ``resume``
continues with the saved config from the saved step, drawing what an uninterrupted run would have.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from kinpoly.baselines.egopose import EgoPoseStep, egopose_loss, run_egopose
from kinpoly.baselines.posereg import PoseRegNet, posereg_loss, run_posereg
from kinpoly.errors import KinpolyError
from kinpoly.estimate import EstimateConfig, EstimateResult
from kinpoly.humanoid.skeleton import NQ
from kinpoly.kin.networks import ACTIVATIONS, InitPolicy
from kinpoly.kin.supervised import LossWeights, SequenceBank, Window, fit_normalizers
from kinpoly.motion.fileio import atomic_path
from kinpoly.scene.sequence import EgoSequence, load_sequences
from kinpoly.training import TrainingLoop, float_state, half_parameters, open_run

__all__ = ["FORMAT", "METHODS", "BaselineConfig", "BaselineTrainer", "build_model", "config_from_dict",
           "export_baseline", "load_baseline", "model_loss", "run_baseline"]

METHODS = ("posereg", "egopose")
FORMAT = "kinpoly-baseline"


@dataclass
class BaselineConfig:
    """One baseline's network and its supervised training (sizes are ours, CPU-sized: neither paper
    gives them for these baselines)."""

    method: str = "posereg"  # posereg (kinematic) or egopose (target poses for the controller)
    hidden: int = 256  # GRU hidden units (EgoPose's pi_init too)
    mlp: tuple[int, ...] = (256,)  # MLP after the GRU
    activation: str = "relu"
    init_frames: int = 30  # egopose: frames its pi_init reads (1 s, as Kin_poly's)
    state_noise: float = 0.1  # egopose: std of the noise on the cloned state: root position (m), root turn and
    #                           joint angles (rad)
    window_min: int = 60  # shortest training window (frames)
    window_max: int = 120  # longest; each batch draws one length in [min, max]
    batch_size: int = 16  # windows per update
    iterations: int = 20000  # updates in all
    lr: float = 5e-4  # Adam
    grad_clip: float = 1.0  # max global gradient norm
    checkpoint_minutes: float = 5.0
    seed: int = 0
    device: str = "cpu"
    loss: LossWeights = field(default_factory=LossWeights)


def config_from_dict(d: dict) -> BaselineConfig:
    """Inverse of ``dataclasses.asdict`` for :class:`BaselineConfig`; unknown keys are an error."""
    d = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
    try:
        cfg = BaselineConfig(loss=LossWeights(**d.pop("loss", {})), **d)
    except TypeError as exc:
        raise KinpolyError(f"not a baseline training config ({exc})") from None
    _check_config(cfg)
    return cfg


def _check_config(cfg: BaselineConfig) -> None:
    if cfg.method not in METHODS:
        raise KinpolyError(f"unknown baseline {cfg.method!r}; choose one of {', '.join(METHODS)}")
    if cfg.activation not in ACTIVATIONS:
        raise KinpolyError(f"unknown activation {cfg.activation!r}; choose one of {', '.join(ACTIVATIONS)}")
    if not 2 <= cfg.window_min <= cfg.window_max:
        raise KinpolyError(f"training windows need 2 <= window_min <= window_max, got "
                           f"{cfg.window_min} and {cfg.window_max}")
    if cfg.batch_size < 1 or cfg.lr <= 0 or cfg.grad_clip <= 0 or cfg.hidden < 1 or cfg.state_noise < 0:
        raise KinpolyError("batch_size, lr, grad_clip and hidden must be positive, state_noise not negative")


def build_model(cfg: BaselineConfig) -> nn.ModuleDict:
    """The networks of a config: ``{"net": PoseRegNet}`` or ``{"init": InitPolicy, "step": EgoPoseStep}``."""
    _check_config(cfg)
    act = ACTIVATIONS[cfg.activation]
    if cfg.method == "posereg":
        return nn.ModuleDict({"net": PoseRegNet(cfg.hidden, cfg.mlp, act)})
    return nn.ModuleDict({"init": InitPolicy(cfg.hidden, cfg.mlp, cfg.init_frames, act),
                          "step": EgoPoseStep(cfg.hidden, cfg.mlp, act)})


def model_loss(model: nn.ModuleDict, cfg: BaselineConfig, window: Window,
               rng: np.random.Generator | None = None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The training loss of a window: PoseReg's ``L_SL``, or EgoPose's behaviour-cloning loss with state
    noise drawn from ``rng`` (none without one)."""
    if cfg.method == "posereg":
        return posereg_loss(model["net"], window, cfg.loss)
    noise = None
    if rng is not None and cfg.state_noise > 0:
        b, length = window.qpos.shape[:2]
        # root position (m) and joint angles (rad) by state_noise; the root quaternion's components by
        # half of it, which turns the root (heading included) by about state_noise rad
        scale = np.full(NQ, cfg.state_noise)
        scale[3:7] *= 0.5
        noise = rng.normal(0.0, 1.0, (b, length - 1, NQ)) * scale
    return egopose_loss(model["init"], model["step"], window, noise, cfg.loss)


def _fit_normalizers(model: nn.ModuleDict, bank: SequenceBank) -> None:
    if "net" in model:
        model["net"].fit_normalizer(bank)
    else:
        fit_normalizers(model["init"], model["step"], bank)


def _load_checkpoint(path: str | Path) -> dict:
    path = Path(path)
    path = path / "checkpoint.pt" if path.is_dir() else path
    if not path.is_file():
        raise KinpolyError("baseline checkpoint not found (train one with `kinpoly baselines train`)", path)
    try:
        saved = torch.load(path, weights_only=False, map_location="cpu")
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the user's, named
        raise KinpolyError(f"cannot read the checkpoint ({type(exc).__name__})", path) from None
    if not isinstance(saved, dict) or saved.get("format") != FORMAT:
        raise KinpolyError("not a baseline checkpoint (train one with `kinpoly baselines train`)", path)
    return saved


def load_baseline(checkpoint: str | Path) -> tuple[nn.ModuleDict, BaselineConfig]:
    """The networks (eval mode, CPU) and config of a checkpoint, run folder or exported file."""
    saved = _load_checkpoint(checkpoint)
    cfg = config_from_dict(saved["config"])
    model = build_model(cfg)
    model.load_state_dict(float_state(saved["model"]))
    return model.eval(), cfg


def export_baseline(checkpoint: str | Path, out: str | Path, **extra) -> Path:
    """A checkpoint (or run folder) as a small file: config, step, parameters in fp16 (normalizer
    statistics kept), no optimizer, plus ``extra`` (e.g. its metrics). :func:`load_baseline` reads it."""
    saved = _load_checkpoint(checkpoint)
    params = {k for k, _ in build_model(config_from_dict(saved["config"])).named_parameters()}
    payload = {"format": FORMAT, "method": saved["config"]["method"], "config": saved["config"],
               "step": saved["step"], "model": half_parameters(saved["model"], params), **extra}
    with atomic_path(out) as tmp:
        torch.save(payload, tmp)
    return Path(out)


@torch.no_grad()
def run_baseline(model: nn.ModuleDict, cfg: BaselineConfig, controller, camera: np.ndarray,
                 object_class: str | None = None, object_size=None, object_pose: np.ndarray | None = None,
                 config: EstimateConfig = EstimateConfig()) -> EstimateResult:
    """A baseline over a whole input (``estimate.estimate_sequence_inputs``): PoseReg kinematically (the
    controller is not used), EgoPose in the simulator with ``controller`` and the fail-safe of ``config``."""
    if cfg.method == "posereg":
        return run_posereg(model["net"], camera, object_class, object_size, object_pose)
    return run_egopose(model["init"], model["step"], controller, camera, object_class, object_size, object_pose,
                       config)


class BaselineTrainer:
    """Supervised training of a baseline on a folder (or list) of EgoSequences, with the run folder of the
    module docstring. ``resume=True`` reads the config from ``run_dir/checkpoint.pt`` (``config`` is then
    ignored); a folder that already holds a checkpoint is refused otherwise."""

    def __init__(self, data: str | Path | Sequence[EgoSequence], run_dir: str | Path,
                 config: BaselineConfig | None = None, resume: bool = False, progress: bool = True):
        self.run_dir = Path(run_dir)
        self.progress = progress
        saved = open_run(self.run_dir, resume, _load_checkpoint)
        if saved is not None:
            config = config_from_dict(saved["config"])
        self.config = cfg = config or BaselineConfig()
        _check_config(cfg)
        sequences = load_sequences(data)
        self.bank = SequenceBank(sequences)
        if self.bank.lengths.max() < cfg.window_min:
            raise KinpolyError(f"no training sequence has window_min = {cfg.window_min} frames "
                               f"(the longest has {self.bank.lengths.max()}); lower window_min")
        torch.manual_seed(cfg.seed)
        self.model = build_model(cfg)
        self.rng = np.random.default_rng(cfg.seed)
        self.step = 0
        if saved is not None:
            self.model.load_state_dict(saved["model"])
            self.rng.bit_generator.state = saved["rng_state"]
            self.step = int(saved["step"])
        else:
            _fit_normalizers(self.model, self.bank)
        self.model.to(cfg.device)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=cfg.lr)
        if saved is not None:
            self.optimizer.load_state_dict(saved["optimizer"])
        self.run_dir.mkdir(parents=True, exist_ok=True)
        with atomic_path(self.run_dir / "config.json") as tmp:
            tmp.write_text(json.dumps(asdict(cfg), indent=1))

    def save(self) -> Path:
        ckpt = self.run_dir / "checkpoint.pt"
        payload = {"format": FORMAT, "method": self.config.method, "config": asdict(self.config), "step": self.step,
                   "model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(),
                   "rng_state": self.rng.bit_generator.state}
        with atomic_path(ckpt) as tmp:
            torch.save(payload, tmp)
        return ckpt

    def update(self) -> dict:
        """One Adam step on a fresh batch (one length in ``[window_min, window_max]``, capped at the
        longest sequence); returns the loss, its terms, the gradient norm, ``skipped`` (a non-finite
        gradient is left out) and frames/s."""
        t0 = time.perf_counter()
        cfg = self.config
        length = min(int(self.rng.integers(cfg.window_min, cfg.window_max + 1)), int(self.bank.lengths.max()))
        window = self.bank.sample(self.rng, cfg.batch_size, length).to(cfg.device)
        loss, terms = model_loss(self.model, cfg, window, self.rng)
        if not torch.isfinite(loss):
            raise KinpolyError(f"the {cfg.method} loss became {loss.item()} at step {self.step}; lower lr "
                               f"(now {cfg.lr}) or grad_clip", self.run_dir)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), cfg.grad_clip)
        skipped = not torch.isfinite(grad_norm)
        if not skipped:
            self.optimizer.step()
        self.step += 1
        return {"step": self.step, "loss": loss.item(), **{k: v.item() for k, v in terms.items()},
                "grad_norm": grad_norm.item(), "skipped": int(skipped), "window": length,
                "frames_per_s": cfg.batch_size * length / (time.perf_counter() - t0)}

    def train(self, iterations: int | None = None, max_minutes: float | None = None) -> list[dict]:
        """Update until ``config.iterations`` steps in all (or ``iterations`` more, or ``max_minutes``);
        checkpoints as the module docstring says. Returns one stats dict per step."""
        cfg = self.config
        stop = cfg.iterations if iterations is None else min(cfg.iterations, self.step + iterations)
        self.model.train()
        with TrainingLoop(self.run_dir, cfg.method, self.save, self.step, stop, cfg.checkpoint_minutes, max_minutes,
                          self.progress, cfg.method, "step") as loop:
            while loop.running():
                row = self.update()
                loop.record(self.step, row, loss=f"{row['loss']:.4f}", fps=f"{row['frames_per_s']:.0f}")
        return loop.history
