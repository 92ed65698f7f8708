"""The controller's imitation environment: N humanoids imitating reference clips, stepped together.

Per control step (30 Hz) each environment's action ``a`` (75,) is the paper's: PD targets
``q_ref(t+1)[7:] + a[:69]`` (residual to the next reference frame's hinge angles) and a residual root
force/torque ``eta = a[69:]`` applied as ``eta * RESIDUAL_SCALE`` (N, N m). The observation is the 640-D
``T_AC`` of the simulated state and the next reference frame; the reward is the paper's imitation reward
of the state reached against that frame. An episode starts at a sampled frame of a sampled clip with the
reference pose and velocity, lasts at most ``episode_len`` frames or until the clip ends (truncation),
and terminates early when the mean joint position deviation exceeds ``termination_m`` (0.5 m) or the
simulation diverges. With ``tip_fraction`` > 0 that share of the episodes starts with the pelvis alone
tipped (``kinpoly.humanoid.perturb``).

``VecImitationEnv`` is the batched form (arrays (N, ...) in and out, finished environments reset in the
same call, their last observation in ``info["final_obs"]``); ``ImitationEnv`` is one environment
with the Gymnasium API (registered as ``kinpoly/UHCImitation-v0``).
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch

from kinpoly.errors import KinpolyError
from kinpoly.humanoid.fk import forward_kinematics
from kinpoly.humanoid.perturb import random_tilts, tip_pelvis
from kinpoly.humanoid.skeleton import NQ, NUM_JOINTS
from kinpoly.motion.clip import MotionClip
from kinpoly.sim.batched import BatchedHumanoidSim
from kinpoly.sim.simulator import compose_state
from kinpoly.uhc.observation import OBS_DIM, observation
from kinpoly.uhc.reward import ResidualNormalization, imitation_reward

NU = 3 * NUM_JOINTS  # 69 PD targets
ACT_DIM = NU + 6
#: residual force (N) and torque (N m) per unit of action; equal to the reward's normalization, so
#: ``r_res = exp(-|eta|^2)`` on the action itself as in the paper
RESIDUAL_SCALE = np.array([ResidualNormalization().force] * 3 + [ResidualNormalization().torque] * 3)


class ReferenceMotions:
    """All reference clips in one array, and the start-frame distribution.

    Start frames are sampled uniformly over every frame that has a next frame, or - after
    ``set_values`` - by the paper's rule ``p_j ∝ exp(-v_j / tau)`` (hard states, of low value, more often).
    """

    def __init__(self, clips: list[MotionClip], tau: float = 2.0):
        if not clips:
            raise KinpolyError("no reference clips")
        usable = [c for c in clips if c.num_frames >= 2]
        if not usable:
            raise KinpolyError("every reference clip has fewer than 2 frames")
        self.clips = usable
        self.qpos = np.concatenate([c.qpos for c in usable])
        self.qvel = np.concatenate([c.qvel() for c in usable])
        lengths = np.array([c.num_frames for c in usable])
        self.clip_start = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        self.clip_end = self.clip_start + lengths  # exclusive
        self.clip_of_frame = np.repeat(np.arange(len(usable)), lengths)
        # a start frame needs a next frame to imitate
        self.start_frames = np.concatenate([np.arange(s, e - 1) for s, e in zip(self.clip_start, self.clip_end)])
        self.tau = tau
        self.probabilities = np.full(len(self.start_frames), 1.0 / len(self.start_frames))
        # FK of every reference frame, once: positions (F, 24, 3) and quaternions (F, 24, 4)
        self.jpos, self.jquat = reference_fk(self.qpos)

    def fk(self, frames: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """FK (positions (n, 24, 3), quaternions (n, 24, 4)) of the reference frames ``frames`` (n,)."""
        idx = torch.as_tensor(frames)
        return self.jpos[idx], self.jquat[idx]

    def set_values(self, values: np.ndarray) -> None:
        """Value estimates (one per start frame) -> sampling probabilities ``softmax(-v / tau)``."""
        v = np.asarray(values, dtype=np.float64)
        if v.shape != self.start_frames.shape or not np.all(np.isfinite(v)):
            raise KinpolyError(f"values must be finite with shape {self.start_frames.shape}, got {v.shape}")
        logits = -v / self.tau
        p = np.exp(logits - logits.max())
        self.probabilities = p / p.sum()

    def sample_starts(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.choice(self.start_frames, size=n, p=self.probabilities)


def reference_fk(qpos: np.ndarray, chunk: int = 4096) -> tuple[torch.Tensor, torch.Tensor]:
    """FK of many frames (F, 76) in chunks: positions (F, 24, 3), quaternions (F, 24, 4), float64."""
    parts = [forward_kinematics(torch.as_tensor(qpos[i:i + chunk])) for i in range(0, len(qpos), chunk)]
    return torch.cat([p for p, _ in parts]), torch.cat([q for _, q in parts])


def _mean_joint_distance(a: torch.Tensor, b: torch.Tensor) -> np.ndarray:
    """(N,) mean over joints of the distance between joint positions a, b (N, 24, 3)."""
    return torch.linalg.norm(a - b, dim=-1).mean(dim=-1).numpy()


@dataclass(frozen=True)
class EnvConfig:
    episode_len: int = 300  # frames, the paper's
    termination_m: float = 0.5  # mean joint position deviation that ends an episode
    nthread: int | None = None  # physics threads (None: one per core)
    tip_fraction: float = 0.0  # share of episodes whose start pose has its pelvis tipped (humanoid.perturb)
    tip_max_deg: float = 40.0  # the tip's angle, uniform in [0, this], about a random horizontal pelvis axis

    def __post_init__(self):
        if not 0.0 <= self.tip_fraction <= 1.0:
            raise KinpolyError(f"tip_fraction must be in [0, 1], got {self.tip_fraction}")
        if not 0.0 <= self.tip_max_deg <= 180.0:
            raise KinpolyError(f"tip_max_deg must be in [0, 180] degrees, got {self.tip_max_deg}")


class VecImitationEnv:
    """N imitation environments stepped together (see the module docstring)."""

    def __init__(self, clips: list[MotionClip], n: int, config: EnvConfig = EnvConfig(), seed: int = 0):
        self.refs = ReferenceMotions(clips)
        self.n, self.config = n, config
        self.sim = self._make_sim()
        self.rng = np.random.default_rng(seed)
        self.frame = np.zeros(n, dtype=np.int64)  # absolute index of the current reference frame
        self.steps = np.zeros(n, dtype=np.int64)
        self._qpos = np.zeros((n, NQ))
        self._qvel = np.zeros((n, NQ - 1))
        self._fk = self.refs.fk(np.zeros(n, dtype=np.int64))  # FK of the current simulated poses

    def _make_sim(self):
        return BatchedHumanoidSim(self.n, nthread=self.config.nthread)

    def close(self) -> None:
        self.sim.close()

    def _start(self, which: np.ndarray) -> None:
        """Put the environments ``which`` (bool mask) at freshly sampled start frames."""
        idx = np.flatnonzero(which)
        if len(idx) == 0:
            return
        starts = self.refs.sample_starts(self.rng, len(idx))
        self.frame[idx], self.steps[idx] = starts, 0
        self._qpos[idx], self._qvel[idx] = self.refs.qpos[starts], self.refs.qvel[starts]
        start_fk = self.refs.fk(starts)
        if self.config.tip_fraction > 0:
            tipped = idx[self.rng.random(len(idx)) < self.config.tip_fraction]
            if len(tipped):
                self._qpos[tipped] = tip_pelvis(self._qpos[tipped],
                                                random_tilts(self.rng, len(tipped), self.config.tip_max_deg))
                start_fk = forward_kinematics(torch.as_tensor(self._qpos[idx]))
        self._fk[0][idx], self._fk[1][idx] = start_fk
        self._place(idx, starts)

    def _place(self, idx: np.ndarray, starts: np.ndarray) -> None:
        """Put the simulations ``idx`` in the reference state of the frames ``starts``."""
        state = self.sim.get_state()
        state[idx] = compose_state(self.sim.layout, self.sim.model, self._qpos[idx], self._qvel[idx])
        self.sim.set_state(state)

    def tracking_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """What a model-based controller (``kinpoly.uhc.expert``) needs: the simulated qpos (N, 76) and
        qvel (N, 75), the next reference frame (N, 76) and its velocity (N, 75) (the mean of the
        forward differences on either side of it)."""
        nxt = self.frame + 1
        return (self._qpos, self._qvel, self.refs.qpos[nxt],
                0.5 * (self.refs.qvel[self.frame] + self.refs.qvel[nxt]))

    def _observe(self) -> np.ndarray:
        nxt = self.frame + 1
        obs = observation(torch.as_tensor(self._qpos), torch.as_tensor(self._qvel),
                          torch.as_tensor(self.refs.qpos[nxt]), sim_fk=self._fk, target_fk=self.refs.fk(nxt))
        return obs.numpy()

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict]:
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._start(np.ones(self.n, dtype=bool))
        return self._observe(), {}

    def step(self, action: np.ndarray):
        """action (N, 75) -> obs (N, 640), reward (N,), terminated (N,), truncated (N,), info."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (self.n, ACT_DIM):
            raise KinpolyError(f"action must have shape ({self.n}, {ACT_DIM}), got {a.shape}")
        nxt = self.frame + 1
        target = self.refs.qpos[nxt]
        residual = a[:, NU:] * RESIDUAL_SCALE
        self._qpos, self._qvel = self.sim.step(target[:, 7:] + a[:, :NU], residual)
        bad = self.sim.diverged | ~np.all(np.isfinite(self._qpos), axis=1)
        qpos = torch.as_tensor(self._qpos)
        self._fk = forward_kinematics(qpos)
        target_fk = self.refs.fk(nxt)
        reward, terms = imitation_reward(qpos, torch.as_tensor(self._qvel), torch.as_tensor(target),
                                         torch.as_tensor(self.refs.qvel[nxt]), torch.as_tensor(residual),
                                         sim_fk=self._fk, target_fk=target_fk)
        self.frame, self.steps = nxt, self.steps + 1
        deviation = _mean_joint_distance(self._fk[0], target_fk[0])
        deviation[bad] = np.inf
        terminated = bad | (deviation > self.config.termination_m)
        clip_end = self.refs.clip_end[self.refs.clip_of_frame[self.frame]]
        truncated = ~terminated & ((self.frame + 1 >= clip_end) | (self.steps >= self.config.episode_len))
        done = terminated | truncated
        info = {"reward_terms": {k: v.numpy() for k, v in terms.items()}, "joint_deviation": deviation,
                "episode_steps": self.steps.copy()}
        if np.any(done):
            info["final_obs"] = self._observe_safe(done)
            self._start(done)
        obs = self._observe()
        reward = reward.numpy().copy()
        reward[bad] = 0.0
        return obs, reward, terminated, truncated, info

    def _observe_safe(self, done: np.ndarray) -> np.ndarray:
        """Observations of finished environments before their reset (zeros where the state is broken;
        the next reference frame is clamped to the clip's last frame)."""
        out = np.zeros((self.n, OBS_DIM))
        idx = np.flatnonzero(done & np.all(np.isfinite(self._qpos), axis=1))
        if len(idx):
            last = self.refs.clip_end[self.refs.clip_of_frame[self.frame[idx]]] - 1
            nxt = np.minimum(self.frame[idx] + 1, last)
            tidx = torch.as_tensor(idx)
            out[idx] = observation(torch.as_tensor(self._qpos[idx]), torch.as_tensor(self._qvel[idx]),
                                   torch.as_tensor(self.refs.qpos[nxt]),
                                   sim_fk=(self._fk[0][tidx], self._fk[1][tidx]),
                                   target_fk=self.refs.fk(nxt)).numpy()
        return out


class ImitationEnv(gym.Env):
    """One imitation environment with the Gymnasium API (a ``VecImitationEnv`` of size 1)."""

    metadata = {"render_modes": []}

    def __init__(self, clips: list[MotionClip], config: EnvConfig = EnvConfig(nthread=1)):
        self.vec = VecImitationEnv(clips, 1, config)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), dtype=np.float64)
        self.action_space = gym.spaces.Box(-np.inf, np.inf, (ACT_DIM,), dtype=np.float64)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, info = self.vec.reset(seed=seed)
        return obs[0], info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.vec.step(np.asarray(action, dtype=np.float64)[None])
        if terminated[0] or truncated[0]:
            obs = info["final_obs"]
        info = {"reward_terms": {k: float(v[0]) for k, v in info["reward_terms"].items()},
                "joint_deviation": float(info["joint_deviation"][0])}
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def close(self):
        self.vec.close()


gym.register(id="kinpoly/UHCImitation-v0", entry_point="kinpoly.uhc.env:ImitationEnv")
