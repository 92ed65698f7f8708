"""Train the universal humanoid controller with PPO, checkpointing atomically and resuming after a kill.

A run lives in one folder: ``config.json`` (the full config), ``checkpoint.pt`` (networks, optimizers,
observation statistics, iteration, start-frame probabilities; replaced atomically every
``checkpoint_minutes``, at the end and on SIGTERM) and ``tb/`` (TensorBoard: reward and its terms, approx-KL, clip
fraction, value loss, episode length, termination rate, samples/s). ``resume`` continues from the saved
iteration with the saved config; environments start fresh episodes.

Rollouts run in this process by default; with ``workers`` (or ``ray_address``) they run on Ray actors,
each owning ``n_envs`` environments (``kinpoly.rl.ray_workers``), and PPO gets the same batch layout.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from pathlib import Path

import numpy as np
import torch

from kinpoly.errors import KinpolyError
from kinpoly.motion.clip import MotionClip
from kinpoly.motion.fileio import atomic_path
from kinpoly.rl.networks import GaussianPolicy, MCPMean, MLPMean, RunningNorm, ValueNet
from kinpoly.rl.ppo import PPO, PPOConfig
from kinpoly.rl.rollout import collect
from kinpoly.training import TrainingLoop, float_state, half_parameters
from kinpoly.uhc.env import ACT_DIM, EnvConfig, ReferenceMotions, VecImitationEnv
from kinpoly.uhc.observation import OBS_DIM, observation


@dataclass
class PolicyConfig:
    kind: str = "mcp"  # "mcp" (the paper's) or "mlp" ("UHC w/o MCP")
    std: float = 0.1  # the paper's fixed action std
    n_primitives: int = 8
    primitive_hidden: tuple[int, ...] = (512, 256)
    composer_hidden: tuple[int, ...] = (300, 200)
    mlp_hidden: tuple[int, ...] = (1024, 512)
    value_hidden: tuple[int, ...] = (512, 256)


@dataclass
class TrainConfig:
    n_envs: int = 64  # environments stepped together (per Ray worker when there are workers)
    iterations: int = 1000  # PPO updates
    checkpoint_minutes: float = 5.0
    seed: int = 0
    value_refresh_iterations: int = 50  # re-score start frames by value every this many updates (0: uniform)
    workers: int = 0  # Ray rollout actors (0: in this process; 0 with ray_address: one per cluster CPU)
    ray_address: str | None = None  # Ray cluster to run the workers on (None: a local Ray)
    env: EnvConfig = field(default_factory=EnvConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)

    @property
    def rollout_steps(self) -> int:
        """Steps per environment per update so that one update sees ``ppo.batch_size`` samples."""
        return max(1, -(-self.ppo.batch_size // (self.n_envs * max(1, self.workers))))

    @property
    def uses_ray(self) -> bool:
        return self.workers > 0 or self.ray_address is not None


def config_from_dict(d: dict) -> TrainConfig:
    """Inverse of ``dataclasses.asdict`` for ``TrainConfig`` (JSON lists back to tuples)."""
    d = dict(d)
    policy = {k: tuple(v) if isinstance(v, list) else v for k, v in d.pop("policy", {}).items()}
    return TrainConfig(env=EnvConfig(**d.pop("env", {})), policy=PolicyConfig(**policy),
                       ppo=PPOConfig(**d.pop("ppo", {})), **d)


def build_networks(cfg: PolicyConfig) -> tuple[GaussianPolicy, ValueNet, RunningNorm]:
    norm = RunningNorm(OBS_DIM)
    if cfg.kind == "mcp":
        mean = MCPMean(OBS_DIM, ACT_DIM, cfg.n_primitives, cfg.primitive_hidden, cfg.composer_hidden)
    elif cfg.kind == "mlp":
        mean = MLPMean(OBS_DIM, ACT_DIM, cfg.mlp_hidden)
    else:
        raise KinpolyError(f"unknown policy kind {cfg.kind!r}; choose 'mcp' or 'mlp'")
    return GaussianPolicy(mean, ACT_DIM, cfg.std, obs_norm=norm), ValueNet(OBS_DIM, cfg.value_hidden, obs_norm=norm), norm


def export_weights(checkpoint: str | Path, out: str | Path, **extra) -> Path:
    """Write the networks of a training checkpoint (or run folder) as a small file for shipping and
    evaluation: config, iteration, policy and value parameters in fp16 (normalizer statistics kept in
    float64), no optimizer state, plus ``extra`` (e.g. the metrics it reached). ``load_policy`` reads it
    and ``Trainer(init=...)`` starts a new run from it."""
    path = Path(checkpoint)
    path = path / "checkpoint.pt" if path.is_dir() else path
    if not path.is_file():
        raise KinpolyError("checkpoint not found", path)
    saved = torch.load(path, weights_only=False, map_location="cpu")
    config = config_from_dict(saved["config"])
    policy, value, _ = build_networks(config.policy)
    payload = {"config": saved["config"], "iteration": saved["iteration"], "format": "kinpoly-uhc-weights",
               "policy": half_parameters(saved["policy"], {k for k, _ in policy.named_parameters()}),
               "value": half_parameters(saved["value"], {k for k, _ in value.named_parameters()}), **extra}
    with atomic_path(out) as tmp:
        torch.save(payload, tmp)
    return Path(out)


def _set_start_probabilities(env: VecImitationEnv, probabilities: np.ndarray) -> None:
    env.refs.probabilities = probabilities


class Trainer:
    """PPO on ``VecImitationEnv`` with the run folder described in the module docstring.

    ``workers`` and ``ray_address``, when given, replace the config's (a resumed run may move to
    another cluster or another number of workers). ``env`` is the in-process environment (None with
    Ray workers); ``refs`` the reference motions whose start-frame distribution is trained and saved.
    """

    def __init__(self, clips: list[MotionClip], run_dir: str | Path, config: TrainConfig | None = None,
                 resume: bool = False, progress: bool = True, workers: int | None = None,
                 ray_address: str | None = None, init: str | Path | None = None):
        self.run_dir = Path(run_dir)
        self.progress = progress
        ckpt = self.run_dir / "checkpoint.pt"
        warm = None
        if init is not None:  # a new run from shipped weights: their config and iteration, fresh optimizers
            if resume:
                raise KinpolyError("--init starts a new run from weights; --resume continues a run: pick one")
            if not Path(init).is_file():
                raise KinpolyError("weights to start from not found", init)
            warm = torch.load(init, weights_only=False, map_location="cpu")
            if "policy" not in warm or "config" not in warm:
                raise KinpolyError("not a kinpoly UHC checkpoint or weights file", init)
            config = config or config_from_dict(warm["config"])
        if resume:
            if not ckpt.is_file():
                raise KinpolyError("no checkpoint.pt to resume from", self.run_dir)
            saved = torch.load(ckpt, weights_only=False)
            config = config_from_dict(saved["config"])
        elif ckpt.exists():
            raise KinpolyError("already holds a run; pass --resume to continue it or choose another folder",
                               self.run_dir)
        overrides = {k: v for k, v in (("workers", workers), ("ray_address", ray_address)) if v is not None}
        self.config = cfg = replace(config or TrainConfig(), **overrides)
        torch.manual_seed(cfg.seed)
        self.policy, self.value, self.norm = build_networks(cfg.policy)
        self.ppo = PPO(self.policy, self.value, cfg.ppo)
        self.iteration = 0
        if resume:
            self.policy.load_state_dict(saved["policy"])
            self.value.load_state_dict(saved["value"])
            self.ppo.policy_optimizer.load_state_dict(saved["policy_optimizer"])
            self.ppo.value_optimizer.load_state_dict(saved["value_optimizer"])
            self.iteration = int(saved["iteration"])
        if warm is not None:
            self.policy.load_state_dict(float_state(warm["policy"]))
            self.value.load_state_dict(float_state(warm["value"]))
            self.iteration = int(warm["iteration"])
        self.env, self.collector = None, None
        if cfg.uses_ray:
            from kinpoly.rl.ray_workers import RayCollector

            # "one physics thread per core" means the actor's own core here, not every core of its node
            env_cfg = replace(cfg.env, nthread=cfg.env.nthread or 1)
            self.refs = ReferenceMotions(clips)
            self.collector = RayCollector(partial(VecImitationEnv, clips, cfg.n_envs, env_cfg), self.policy,
                                          self.value, cfg.workers, cfg.seed, cfg.ray_address, env_cfg.nthread)
            cfg.workers = self.collector.workers
        else:
            self.env = VecImitationEnv(clips, cfg.n_envs, cfg.env, seed=cfg.seed)
            self.refs = self.env.refs
        if resume:
            self._set_start_probabilities(np.asarray(saved["start_probabilities"]))
        self.run_dir.mkdir(parents=True, exist_ok=True)
        with atomic_path(self.run_dir / "config.json") as tmp:
            tmp.write_text(json.dumps(asdict(self.config), indent=1))

    def save(self) -> Path:
        ckpt = self.run_dir / "checkpoint.pt"
        payload = {"config": asdict(self.config), "iteration": self.iteration,
                   "policy": self.policy.state_dict(), "value": self.value.state_dict(),
                   "policy_optimizer": self.ppo.policy_optimizer.state_dict(),
                   "value_optimizer": self.ppo.value_optimizer.state_dict(),
                   "start_probabilities": self.refs.probabilities}
        with atomic_path(ckpt) as tmp:
            torch.save(payload, tmp)
        return ckpt

    def close(self) -> None:
        """Release the simulator or the Ray workers."""
        if self.collector is not None:
            self.collector.close()
        else:
            self.env.close()

    def _set_start_probabilities(self, probabilities: np.ndarray) -> None:
        self.refs.probabilities = probabilities
        if self.collector is not None:
            self.collector.call_envs(_set_start_probabilities, probabilities)

    def refresh_start_values(self) -> None:
        """Score every start frame (reference pose, zero velocity) with the value net: ``p ∝ exp(-v/τ)``."""
        refs = self.refs
        qpos = refs.qpos[refs.start_frames]
        obs = []
        for i in range(0, len(qpos), 4096):
            q = torch.as_tensor(qpos[i:i + 4096])
            obs.append(observation(q, torch.zeros(len(q), qpos.shape[1] - 1),
                                   torch.as_tensor(refs.qpos[refs.start_frames[i:i + 4096] + 1])))
        with torch.no_grad():
            values = self.value(torch.cat(obs).float()).numpy()
        refs.set_values(values)
        self._set_start_probabilities(refs.probabilities)

    def train(self, iterations: int | None = None, max_minutes: float | None = None) -> list[dict]:
        """Run until ``config.iterations`` updates in all (or ``iterations`` more, or ``max_minutes``);
        returns one stats dict per update."""
        cfg = self.config
        stop = cfg.iterations if iterations is None else min(cfg.iterations, self.iteration + iterations)
        state = None
        with TrainingLoop(self.run_dir, "uhc", self.save, self.iteration, stop, cfg.checkpoint_minutes, max_minutes,
                          self.progress, "uhc train") as loop:
            while loop.running():
                t0 = time.perf_counter()
                if self.collector is None:
                    batch, stats, state = collect(self.env.step, lambda: self.env.reset()[0], self.policy,
                                                  self.value, cfg.rollout_steps, cfg.ppo.gamma, cfg.ppo.gae_lambda,
                                                  state, obs_norm=self.norm)
                else:
                    batch, stats = self.collector.collect(self.policy, self.value, cfg.rollout_steps, cfg.ppo.gamma,
                                                          cfg.ppo.gae_lambda, obs_norm=self.norm)
                t1 = time.perf_counter()
                update = self.ppo.update(batch)
                t2 = time.perf_counter()
                self.iteration += 1
                samples = len(batch["obs"])
                row = {"iteration": self.iteration, **stats, **update, "samples": samples,
                       "collect_samples_per_s": samples / (t1 - t0), "samples_per_s": samples / (t2 - t0)}
                if cfg.value_refresh_iterations and self.iteration % cfg.value_refresh_iterations == 0:
                    self.refresh_start_values()
                loop.record(self.iteration, row, reward=f"{stats['mean_reward']:.3f}", sps=f"{row['samples_per_s']:.0f}")
        return loop.history
