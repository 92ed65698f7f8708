"""Rollouts of a policy in a vectorized environment given as two callables on numpy arrays.

The environment contract (N envs, auto-reset):

- ``reset_fn() -> obs`` (N, obs_dim): reset every env.
- ``env_step_fn(actions (N, act_dim)) -> (obs, reward, terminated, truncated, info)`` with obs
  (N, obs_dim), reward/terminated/truncated (N,). Envs whose episode ended are reset inside the step,
  so ``obs`` is already the first observation of the next episode there; ``info["final_obs"]``
  (N, obs_dim), when present, holds the last observation before that reset (read only where
  ``truncated``), so that time-limit truncation bootstraps from its value; ``info["reward_terms"]``, when
  present, maps term names to (N,) arrays (the parts the reward is made of), reported as their means.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import torch

from kinpoly.rl.networks import RunningNorm
from kinpoly.rl.ppo import compute_gae

StepFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]]


@dataclass
class EnvState:
    """What a rollout carries over to the next one: current obs and the running episode tallies."""

    obs: np.ndarray
    """(N, obs_dim) current observation."""
    episode_return: np.ndarray
    """(N,) undiscounted return of the unfinished episodes so far."""
    episode_length: np.ndarray
    """(N,) steps of the unfinished episodes so far."""


def _tensor(x: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x), dtype=torch.float32)


@torch.no_grad()
def collect(env_step_fn: StepFn, reset_fn: Callable[[], np.ndarray], policy, value_fn, n_steps: int,
            gamma: float = 0.95, gae_lambda: float = 0.95, state: EnvState | None = None,
            obs_norm: RunningNorm | None = None) -> tuple[dict[str, torch.Tensor], dict[str, float], EnvState]:
    """Run ``policy`` for ``n_steps`` steps in all N envs and compute GAE.

    ``state`` continues a previous rollout (``None``: call ``reset_fn``). ``obs_norm`` (optional) is
    updated with the collected observations after the rollout, so the behaviour policy is the same
    for every sample of the batch.

    Returns the PPO batch (see ``kinpoly.rl.ppo``; S = n_steps * N samples, time-major), stats
    (``mean_reward`` and ``reward_<term>`` per step; ``mean_episode_return``, ``mean_episode_length`` and
    ``episodes`` of the episodes that ended during this rollout, NaN when none did) and the state to
    continue from.
    """
    if state is None:
        obs = np.asarray(reset_fn())
        state = EnvState(obs, np.zeros(len(obs)), np.zeros(len(obs), dtype=np.int64))
    obs_buf, act_buf, logp_buf, val_buf, rew_buf, term_buf, trunc_buf, final_val_buf = ([] for _ in range(8))
    ended_returns, ended_lengths = [], []
    term_sums: dict[str, float] = {}
    obs = state.obs
    for _ in range(n_steps):
        obs_t = _tensor(obs)
        action, log_prob = policy.act(obs_t)
        value = value_fn(obs_t)
        next_obs, reward, terminated, truncated, info = env_step_fn(action.numpy())
        terminated, truncated = np.asarray(terminated, bool), np.asarray(truncated, bool)
        for name, term in info.get("reward_terms", {}).items():
            term_sums[name] = term_sums.get(name, 0.0) + float(np.sum(term))
        final_value = torch.zeros(len(obs))
        if "final_obs" in info and truncated.any():
            final_value[truncated] = value_fn(_tensor(info["final_obs"][truncated]))

        state.episode_return += reward
        state.episode_length += 1
        ended = terminated | truncated
        ended_returns += state.episode_return[ended].tolist()
        ended_lengths += state.episode_length[ended].tolist()
        state.episode_return[ended] = 0.0
        state.episode_length[ended] = 0

        obs_buf.append(obs_t)
        act_buf.append(action)
        logp_buf.append(log_prob)
        val_buf.append(value)
        rew_buf.append(_tensor(reward))
        term_buf.append(torch.as_tensor(terminated))
        trunc_buf.append(torch.as_tensor(truncated))
        final_val_buf.append(final_value)
        obs = np.asarray(next_obs)
    state.obs = obs

    values = torch.stack(val_buf)
    advantages, returns = compute_gae(torch.stack(rew_buf), values, torch.stack(term_buf), value_fn(_tensor(obs)),
                                      gamma, gae_lambda, torch.stack(trunc_buf), torch.stack(final_val_buf))
    obs_all = torch.cat(obs_buf)
    if obs_norm is not None:
        obs_norm.update(obs_all)
    batch = dict(obs=obs_all, actions=torch.cat(act_buf), log_probs=torch.cat(logp_buf), values=values.reshape(-1),
                 advantages=advantages.reshape(-1), returns=returns.reshape(-1))
    stats = dict(mean_reward=float(torch.stack(rew_buf).mean()),
                 mean_episode_return=float(np.mean(ended_returns)) if ended_returns else float("nan"),
                 mean_episode_length=float(np.mean(ended_lengths)) if ended_lengths else float("nan"),
                 episodes=float(len(ended_returns)),
                 **{f"reward_{name}": total / (n_steps * len(obs)) for name, total in term_sums.items()})
    return batch, stats, state
