"""Train the learned controller by imitating the model-based teacher (DAgger), resumable like PPO.

The paper trains its controller with PPO alone, which needs far more samples than two CPU cores give in
a day (our PPO run: 1.4M samples, 5% held-out success). Here the policy (the same MCP network, the same
640-D observation and 75-D action) first learns to reproduce ``ComputedTorqueExpert``'s actions:

- Each iteration runs ``steps_per_iteration`` steps in ``n_envs`` imitation environments. Each
  environment executes the expert's action with probability ``beta`` (1 at the start, falling linearly to
  0 over ``expert_decay_iterations``) and the policy's mean action (plus ``action_noise``) otherwise;
  every visited state is labelled with the expert's action (DAgger: the states come more and more from
  the learner's own mistakes, the labels always from the teacher). ``action_noise`` widens those states:
  without it a student that tracks its training clips to 8 mm never sees a stumble and cannot recover
  from one on a held-out walk (0.1 took held-out locomotion from 61.7-74.5% to 89.4%: docs/RESULTS.md).
- Start frames are drawn more often where the reference moves fast (``speed_weight``): locomotion is
  where a policy that mimics the teacher goes wrong (it leans on the residual force instead of the
  feet), and standing clips dominate the data.
- ``heading_copies``: the clips again at random headings (``turned_copies``), for a controller that works
  whichever way the motion faces.
- ``mirror``: every training clip also mirrored left-right (``synth.mirror.mirror_clip``): a turn to the
  left becomes one to the right, a limp on one leg one on the other (twice the motion, same styles).
- ``weight_average`` d > 0: an exponential moving average of the policy's weights (each iteration
  ``avg = d avg + (1 - d) policy``; the normaliser copied) is kept beside the trained policy and written to
  ``average.pt`` with every checkpoint, in the checkpoint's format (``uhc eval`` and ``uhc export`` read
  it); the executed actions stay the trained policy's. Measured on 75-min fine-tunes of the shipped
  controller, neither option changed its success on training walks beyond the noise (docs/RESULTS.md).
- ``hard_fraction`` h > 0 (ours): start frames come with probability h from just before where the student
  recently failed (``failure_weights``: each student early termination counts at its reference frame,
  counts decay by ``hard_decay`` per iteration, and a start frame's weight is the count in the
  ``hard_window`` frames after it, within its clip, times its speed weight) and with 1 - h by the speed
  weights. Four of the shipped controller's six held-out failures are falls late in a turn after 80-110
  frames of good tracking, states a start drawn anywhere in a long clip rarely reaches. Measured on
  93-min fine-tunes of the shipped controller: better on training walks, worse on held-out ones (docs/RESULTS.md).
- With egocentric sequences (``scenes``), ``scene_envs`` more environments imitate their ground truth
  in their scenes (``kinpoly.uhc.scene_env``: the chair, the pushed box, the step box, the obstacle are
  simulated, and the teacher plans with them). Without them the controller never meets an object and
  fails every push and step-up (0/10, 0/8 test sequences in ``kinpoly data validate``) that the teacher
  performs (10/10, 8/8).
- ``init``: start from a trained controller's weights (fine-tuning), e.g. the shipped one.
- ``loop_frames`` n > 0 (ours): each iteration also labels n frames of the closed loop of ``kinpoly
  estimate`` (``loop_labels.LoopLabeller``: the kinematic policy ``loop_kin`` on the sequences under
  ``loop_scenes``, the student acting with ``action_noise``): states where the target is the kinematic
  policy's next pose from the simulated one, not a clip's next frame. The loop's settings (contact margin,
  residual limit, ...) are recorded in ``loop_estimate`` when the run starts, so a resumed run keeps them.
- Labels go to a ring buffer of ``buffer_size`` samples; ``updates_per_iteration`` Adam steps on
  minibatches minimise the Huber loss (squared below 1 action unit, linear above: rare large residual
  forces do not swamp the hinge targets) of the policy mean (normalised observations; the normaliser is
  updated with each iteration's observations).

The run folder has the PPO trainer's layout (``config.json``, atomic ``checkpoint.pt`` every
``checkpoint_minutes``, at the end and on SIGTERM, ``tb/``), and its checkpoint carries a PPO
``TrainConfig`` under ``config`` so that ``kinpoly uhc eval``, ``uhc export`` and ``uhc train --init`` (PPO
fine-tuning) read it unchanged; this module's own config is under ``distill``. ``resume`` continues at the
saved iteration with the saved networks, optimizer and config; the buffer is not saved (it refills from
the resumed policy's own states within a few iterations). The learning rate decays linearly; every
``validate_every`` iterations the policy runs ``validation_clips`` training clips from their first frame
(as ``uhc eval`` does) and, with scenes, ``validation_scenes`` training sequences (S_inter, as ``kinpoly
data validate``); the best one so far (the success rate, averaged over the two, then MPJPE) is copied to
``best.pt`` (model selection never sees the held-out split).
"""

from __future__ import annotations

import copy
import json
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from kinpoly.errors import KinpolyError
from kinpoly.motion.clip import MotionClip
from kinpoly.motion.fileio import atomic_path
from kinpoly.scene.sequence import EgoSequence
from kinpoly.synth.mirror import mirror_clip
from kinpoly.uhc.env import ACT_DIM, RESIDUAL_SCALE, EnvConfig, VecImitationEnv
from kinpoly.uhc.expert import ComputedTorqueExpert, ExpertConfig
from kinpoly.uhc.scene_env import SceneImitationEnv
from kinpoly.uhc.observation import OBS_DIM
from kinpoly.training import TrainingLoop, update_weight_average
from kinpoly.uhc.train import PolicyConfig, TrainConfig, build_networks


def validation_clips(clips: list, n: int, moving: float, seed: int) -> list:
    """``n`` training clips for the closed-loop check, a fixed random choice: ``round(moving * n)`` of them
    from the fastest quarter by mean horizontal root speed (locomotion, where the student fails; a random
    choice is mostly standing clips, which saturate at 100% and stop telling checkpoints apart: a
    checkpoint chosen that way scored 83.8% held-out against its predecessor's 94.6%), the rest from the
    other clips."""
    rng = np.random.default_rng(seed)
    speed = np.array([np.linalg.norm(c.qvel()[:, :2], axis=1).mean() for c in clips])
    order = np.argsort(-speed, kind="stable")
    fast, rest = order[:max(1, len(clips) // 4)], order[max(1, len(clips) // 4):]
    fast, rest = list(rng.permutation(fast)), list(rng.permutation(rest))
    k = min(len(fast), int(round(moving * n)))
    pick = fast[:k] + rest[:n - k]
    pick += fast[k:k + n - len(pick)]  # too few other clips: more fast ones
    return [clips[i] for i in sorted(pick)]


def validation_sequences(sequences: Sequence[EgoSequence], n: int, seed: int) -> list[EgoSequence]:
    """``n`` egocentric training sequences for the closed-loop check, a fixed random choice spread over the
    actions (as many of each as fit, the remainder to the first actions in alphabetical order)."""
    rng = np.random.default_rng(seed)
    by_action: dict[str, list] = {}
    for seq in sequences:
        by_action.setdefault(seq.action, []).append(seq)
    pools = [list(rng.permutation(len(v))) for _, v in sorted(by_action.items())]
    groups = [v for _, v in sorted(by_action.items())]
    pick: list[EgoSequence] = []
    while len(pick) < n and any(pools):
        for pool, group in zip(pools, groups):
            if pool and len(pick) < n:
                pick.append(group[pool.pop(0)])
    return pick


def turned_copies(clips: list[MotionClip], k: int, seed: int) -> list[MotionClip]:
    """``k`` more copies of every clip, each turned about the vertical by its own random yaw (uniform
    over the circle, fixed by ``seed``). The paper's observation has world-frame terms (root velocity,
    root position and rotation differences, the bodies' world rotations), so a controller trained on
    clips that all start facing one way is tested at other headings on motion it has not seen."""
    rng = np.random.default_rng(seed)
    return [c.rotated(float(rng.uniform(-np.pi, np.pi))) for _ in range(k) for c in clips]


def failure_weights(refs, failures: np.ndarray, base: np.ndarray, window: int) -> np.ndarray:
    """Start-frame probabilities (one per ``refs.start_frames``) proportional to ``base`` times the
    failure count (``failures``: one per reference frame) in the ``window`` frames after each start frame,
    within its clip; ``base`` itself where no failure is in reach."""
    total = np.concatenate([[0.0], np.cumsum(failures)])  # total[i] = failures before frame i
    starts = refs.start_frames
    end = np.minimum(starts + window, refs.clip_end[refs.clip_of_frame[starts]] - 1)
    weight = base * (total[end + 1] - total[starts + 1])
    if weight.sum() <= 0:
        return base
    return weight / weight.sum()


def _speed_weights(refs, speed_weight: float) -> np.ndarray:
    """Start-frame probabilities ∝ 1 + ``speed_weight`` * horizontal root speed (m/s, clipped at 2)."""
    speed = np.linalg.norm(refs.qvel[refs.start_frames, :2], axis=1)
    weight = 1.0 + speed_weight * np.clip(speed, 0.0, 2.0)
    return weight / weight.sum()


@dataclass
class DistillConfig:
    n_envs: int = 64
    steps_per_iteration: int = 32  # env steps per iteration (n_envs * this labelled samples)
    iterations: int = 400
    expert_decay_iterations: int = 20  # beta falls from 1 to 0 over these
    action_noise: float = 0.0  # std of Gaussian noise on the executed policy actions
    speed_weight: float = 4.0  # start frames drawn with probability ∝ 1 + this * root speed (m/s, ≤ 2)
    heading_copies: int = 0  # more copies of each training clip, each at a random heading (turned_copies)
    mirror: bool = False  # also every training clip mirrored left-right
    weight_average: float = 0.0  # decay per iteration of the weight average written to average.pt (0: none)
    hard_fraction: float = 0.0  # share of start frames drawn just before recent student failures
    hard_window: int = 60  # frames before a failure a start frame may be drawn from
    hard_decay: float = 0.95  # per iteration, of the failure counts
    buffer_size: int = 300_000
    batch_size: int = 512
    updates_per_iteration: int = 64
    lr: float = 3e-4
    lr_decay_iterations: int = 300  # lr falls linearly to lr_final_fraction * lr over these
    lr_final_fraction: float = 0.1
    validate_every: int = 20  # iterations between closed-loop checks on training clips (0: never)
    validation_clips: int = 16  # training clips (a fixed random choice) run from their first frame
    validation_moving: float = 0.5  # the fraction of them drawn from the fastest quarter (mean root speed)
    scene_envs: int = 32  # environments in the egocentric sequences' scenes (when sequences are given)
    validation_scenes: int = 10  # training sequences (as many of each action as fit) in the check
    loop_frames: int = 0  # closed-loop frames labelled per iteration (ours; needs a LoopLabeller)
    loop_scenes: str | None = None  # the folder of egocentric sequences the LoopLabeller runs (a record)
    loop_kin: str | None = None  # its kinematic-policy checkpoint (a record)
    loop_estimate: dict | None = None  # its loop's estimate.EstimateConfig as a dict (None: saved before the record)
    checkpoint_minutes: float = 5.0
    seed: int = 0
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)

    def learning_rate(self, iteration: int) -> float:
        if self.lr_decay_iterations <= 0:
            return self.lr
        frac = min(1.0, iteration / self.lr_decay_iterations)
        return self.lr * (1.0 - (1.0 - self.lr_final_fraction) * frac)

    def beta(self, iteration: int) -> float:
        """Probability that an environment executes the expert's action at ``iteration`` (0-based)."""
        if self.expert_decay_iterations <= 0:
            return 0.0
        return max(0.0, 1.0 - iteration / self.expert_decay_iterations)


def distill_config_from_dict(d: dict) -> DistillConfig:
    d = dict(d)
    policy = {k: tuple(v) if isinstance(v, list) else v for k, v in d.pop("policy", {}).items()}
    return DistillConfig(expert=ExpertConfig(**d.pop("expert", {})), env=EnvConfig(**d.pop("env", {})),
                         policy=PolicyConfig(**policy), **d)


class ReplayBuffer:
    """A fixed-size ring of (observation, action) pairs in float32."""

    def __init__(self, size: int):
        self.obs = np.zeros((size, OBS_DIM), dtype=np.float32)
        self.act = np.zeros((size, ACT_DIM), dtype=np.float32)
        self.size, self.filled, self.head = size, 0, 0

    def add(self, obs: np.ndarray, act: np.ndarray) -> None:
        idx = (self.head + np.arange(len(obs))) % self.size
        self.obs[idx], self.act[idx] = obs, act
        self.head = int((self.head + len(obs)) % self.size)
        self.filled = min(self.size, self.filled + len(obs))

    def sample(self, rng: np.random.Generator, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        idx = rng.integers(0, self.filled, size=n)
        return torch.from_numpy(self.obs[idx]), torch.from_numpy(self.act[idx])


class Distiller:
    """DAgger from ``ComputedTorqueExpert`` into the controller policy (see the module docstring)."""

    def __init__(self, clips: list[MotionClip], run_dir: str | Path, config: DistillConfig | None = None,
                 resume: bool = False, progress: bool = True, scenes: Sequence[EgoSequence] = (),
                 init: str | Path | None = None, loop=None):
        self.run_dir = Path(run_dir)
        self.progress = progress
        ckpt = self.run_dir / "checkpoint.pt"
        saved = None
        if resume:
            if not ckpt.is_file():
                raise KinpolyError("no checkpoint.pt to resume from", self.run_dir)
            saved = torch.load(ckpt, weights_only=False)
            if "distill" not in saved:
                raise KinpolyError("not a distillation run (no 'distill' config in its checkpoint)", ckpt)
            config = distill_config_from_dict(saved["distill"])
        elif ckpt.exists():
            raise KinpolyError("already holds a run; pass --resume to continue it or choose another folder",
                               self.run_dir)
        self.config = cfg = config or DistillConfig()
        if not 0.0 <= cfg.weight_average < 1.0:
            raise KinpolyError(f"weight_average must be in [0, 1), got {cfg.weight_average}", self.run_dir)
        if not 0.0 <= cfg.hard_fraction <= 1.0:
            raise KinpolyError(f"hard_fraction must be in [0, 1], got {cfg.hard_fraction}", self.run_dir)
        if cfg.loop_frames > 0 and loop is None:
            raise KinpolyError("loop_frames needs the closed loop's labeller (loop_labels.LoopLabeller)", self.run_dir)
        self.loop = loop if cfg.loop_frames > 0 else None
        torch.manual_seed(cfg.seed)
        self.policy, self.value, self.norm = build_networks(cfg.policy)
        self.optimizer = torch.optim.Adam(self.policy.mean_net.parameters(), lr=cfg.lr)
        self.iteration = 0
        if init is not None and saved is None:
            from kinpoly.uhc.evaluate import load_policy

            try:
                self.policy.load_state_dict(load_policy(init).state_dict())
            except RuntimeError as exc:
                raise KinpolyError(f"its network does not match this run's policy config ({exc})", init) from None
        if saved is not None:
            self.policy.load_state_dict(saved["policy"])
            self.value.load_state_dict(saved["value"])
            self.optimizer.load_state_dict(saved["optimizer"])
            self.iteration = int(saved["iteration"])
        self.average = None
        if cfg.weight_average > 0:
            self.average = copy.deepcopy(self.policy)  # starts at the initial (or --init) weights
            if saved is not None and "policy_average" in saved:
                self.average.load_state_dict(saved["policy_average"])
        self.rng = np.random.default_rng(cfg.seed + self.iteration)
        train = clips + [mirror_clip(c) for c in clips] if cfg.mirror else clips
        self.env = VecImitationEnv(train + turned_copies(train, cfg.heading_copies, cfg.seed), cfg.n_envs, cfg.env,
                                   seed=cfg.seed + self.iteration)
        self.env.refs.probabilities = _speed_weights(self.env.refs, cfg.speed_weight)
        self.scene_env = None
        if scenes and cfg.scene_envs > 0:
            self.scene_env = SceneImitationEnv(scenes, cfg.scene_envs, cfg.env, seed=cfg.seed + 1 + self.iteration,
                                               expert=cfg.expert)
            self.scene_env.refs.probabilities = _speed_weights(self.scene_env.refs, cfg.speed_weight)
        self.base_probabilities = [env.refs.probabilities.copy() for env in self.envs()]
        self.failures = [np.zeros(len(env.refs.qpos)) for env in self.envs()]
        if saved is not None and cfg.hard_fraction > 0:
            restored = saved.get("failures")
            if restored is not None and [len(f) for f in restored] == [len(f) for f in self.failures]:
                self.failures = [np.asarray(f, dtype=np.float64) for f in restored]
                self.update_start_probabilities()
        self.expert = ComputedTorqueExpert(cfg.expert)
        self.buffer = ReplayBuffer(cfg.buffer_size)
        self.validation = validation_clips(clips, cfg.validation_clips, cfg.validation_moving, cfg.seed)
        self.validation_scenes = validation_sequences(scenes, cfg.validation_scenes, cfg.seed)
        self.check = [c.name for c in self.validation] + [s.name for s in self.validation_scenes]
        self.best = saved.get("best") if saved is not None else None
        if self.best is not None and self.best.get("check") != self.check:
            # a score measured on another check set cannot be compared with this one's
            warnings.warn(f"{self.run_dir}: the check set differs from the one best.pt was chosen on; "
                          "the next check starts a new best", stacklevel=2)
            self.best = None
        self.run_dir.mkdir(parents=True, exist_ok=True)
        with atomic_path(self.run_dir / "config.json") as tmp:
            tmp.write_text(json.dumps({"distill": asdict(cfg)}, indent=1))

    def ppo_config(self) -> TrainConfig:
        """The PPO config a fine-tuning run (``uhc train --init``) starts from: same networks and env."""
        return TrainConfig(n_envs=self.config.n_envs, seed=self.config.seed, env=self.config.env,
                           policy=self.config.policy)

    def save(self) -> Path:
        ckpt = self.run_dir / "checkpoint.pt"
        payload = {"config": asdict(self.ppo_config()), "distill": asdict(self.config),
                   "iteration": self.iteration, "policy": self.policy.state_dict(),
                   "value": self.value.state_dict(), "optimizer": self.optimizer.state_dict(), "best": self.best}
        if self.average is not None:
            payload["policy_average"] = self.average.state_dict()
        if self.config.hard_fraction > 0:
            payload["failures"] = [f.astype(np.float32) for f in self.failures]
        with atomic_path(ckpt) as tmp:
            torch.save(payload, tmp)
        if self.average is not None:
            skip = ("optimizer", "policy_average", "best", "failures")
            averaged = {k: v for k, v in payload.items() if k not in skip}
            with atomic_path(self.run_dir / "average.pt") as tmp:
                torch.save({**averaged, "policy": payload["policy_average"],
                            "weight_average": self.config.weight_average}, tmp)
        return ckpt

    def update_start_probabilities(self) -> None:
        """Each environment's start-frame probabilities: ``1 - hard_fraction`` of the speed weights plus
        ``hard_fraction`` of ``failure_weights`` (see the module docstring)."""
        h = self.config.hard_fraction
        for env, base, failures in zip(self.envs(), self.base_probabilities, self.failures):
            hard = failure_weights(env.refs, failures, base, self.config.hard_window)
            env.refs.probabilities = (1.0 - h) * base + h * hard

    def validate(self) -> dict:
        """Closed-loop check on the validation clips (training clips, from their first frame, mean action,
        as ``uhc eval``; with scenes also the validation sequences' S_inter, averaged with it); the best
        policy so far (success rate, then MPJPE) is kept as ``best.pt``."""
        from kinpoly.uhc.evaluate import evaluate_clip, summarize
        from kinpoly.uhc.validate import validate_sequence

        self.policy.eval()
        summary = summarize([evaluate_clip(self.policy, c) for c in self.validation])
        success = summary["success_rate"]
        if self.validation_scenes:
            summary["scene_success_rate"] = float(np.mean([validate_sequence(self.policy, s)["success"]
                                                           for s in self.validation_scenes]))
            success = 0.5 * (success + summary["scene_success_rate"])
        self.policy.train()
        score = (success, -summary["mpjpe_mm"])
        if self.best is None or score > tuple(self.best["score"]):
            self.best = {"score": list(score), "iteration": self.iteration, "check": self.check, **summary}
            ckpt = self.save()
            with atomic_path(self.run_dir / "best.pt") as tmp:
                tmp.write_bytes(ckpt.read_bytes())
        return summary

    def envs(self) -> list[VecImitationEnv]:
        return [self.env] + ([self.scene_env] if self.scene_env is not None else [])

    def close(self) -> None:
        for env in self.envs():
            env.close()

    def expert_action(self, env: VecImitationEnv) -> np.ndarray:
        """(N, 75) the expert's action for every environment's current state, in action units."""
        if isinstance(env, SceneImitationEnv):
            return env.expert_action()
        raw = self.expert.action(*env.tracking_state())
        raw[:, 69:] /= RESIDUAL_SCALE
        return raw

    @torch.no_grad()
    def collect(self, obs: list[np.ndarray], beta: float) -> tuple[list[np.ndarray], dict]:
        """One iteration's rollout in every env (``obs``: each one's current observations); labels go to
        the buffer. Returns the next observations and stats (``scene_`` ones for the scene envs)."""
        cfg = self.config
        obs_list, act_list, stats = [], [], {}
        for k, env in enumerate(self.envs()):
            rewards, ended, terminated_count, student_steps = [], 0, 0, 0
            o = obs[k]
            for _ in range(cfg.steps_per_iteration):
                frame = env.frame.copy()
                label = self.expert_action(env)
                student = self.policy.mean(torch.as_tensor(o, dtype=torch.float32)).double().numpy()
                if cfg.action_noise > 0:
                    student = student + cfg.action_noise * self.rng.standard_normal(student.shape)
                use_expert = self.rng.random(len(o)) < beta
                action = np.where(use_expert[:, None], label, student)
                obs_list.append(o)
                act_list.append(label)
                o, reward, terminated, truncated, _ = env.step(action)
                rewards.append(reward)
                ended += int(np.sum(terminated | truncated))
                terminated_count += int(np.sum(terminated & ~use_expert))
                student_steps += int(np.sum(~use_expert))
                np.add.at(self.failures[k], frame[terminated & ~use_expert] + 1, 1.0)
            obs[k] = o
            self.failures[k] *= cfg.hard_decay
            prefix = "scene_" if isinstance(env, SceneImitationEnv) else ""
            stats.update({f"{prefix}mean_reward": float(np.mean(rewards)), f"{prefix}episodes_ended": ended,
                          # early terminations per 1000 steps the policy acted in (a fall-rate proxy)
                          f"{prefix}student_terminations_per_1000": 1000.0 * terminated_count / max(student_steps, 1)})
        if cfg.hard_fraction > 0:
            self.update_start_probabilities()
            stats["hard_failures"] = float(sum(f.sum() for f in self.failures))
        if self.loop is not None:
            loop_obs, loop_labels, loop_stats = self.loop.collect(self.policy, cfg.loop_frames)
            obs_list.append(loop_obs)
            act_list.append(loop_labels)
            stats.update(loop_stats, loop_samples=len(loop_obs))
        obs_batch = np.concatenate(obs_list)
        self.buffer.add(obs_batch, np.concatenate(act_list))
        self.norm.update(torch.as_tensor(obs_batch))
        return obs, stats

    def fit(self) -> float:
        """``updates_per_iteration`` Adam steps on buffer minibatches; mean loss."""
        cfg = self.config
        losses = []
        for _ in range(cfg.updates_per_iteration):
            obs, act = self.buffer.sample(self.rng, cfg.batch_size)
            loss = torch.nn.functional.huber_loss(self.policy.mean(obs), act, delta=1.0)
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
            losses.append(loss.item())
        return float(np.mean(losses))

    def train(self, iterations: int | None = None, max_minutes: float | None = None) -> list[dict]:
        """Run until ``config.iterations`` iterations in all (or ``iterations`` more, or ``max_minutes``);
        returns one stats dict per iteration."""
        cfg = self.config
        stop = cfg.iterations if iterations is None else min(cfg.iterations, self.iteration + iterations)
        obs = [env.reset()[0] for env in self.envs()]
        with TrainingLoop(self.run_dir, "uhc_distill", self.save, self.iteration, stop, cfg.checkpoint_minutes,
                          max_minutes, self.progress, "uhc distill") as loop:
            while loop.running():
                t0 = time.perf_counter()
                beta = cfg.beta(self.iteration)
                for group in self.optimizer.param_groups:
                    group["lr"] = cfg.learning_rate(self.iteration)
                obs, stats = self.collect(obs, beta)
                t1 = time.perf_counter()
                loss = self.fit()
                if self.average is not None:
                    update_weight_average(self.average, self.policy, self.config.weight_average)
                t2 = time.perf_counter()
                self.iteration += 1
                samples = sum(env.n for env in self.envs()) * cfg.steps_per_iteration + stats.get("loop_samples", 0)
                row = {"iteration": self.iteration, "beta": beta, "bc_loss": loss, **stats, "samples": samples,
                       "lr": self.optimizer.param_groups[0]["lr"],
                       "collect_samples_per_s": samples / (t1 - t0), "samples_per_s": samples / (t2 - t0)}
                if cfg.validate_every and self.iteration % cfg.validate_every == 0 and self.validation:
                    row.update({f"val_{k}": v for k, v in self.validate().items() if k != "clips"})
                loop.record(self.iteration, row, loss=f"{loss:.4f}", reward=f"{stats['mean_reward']:.3f}",
                            beta=f"{beta:.2f}")
        return loop.history
