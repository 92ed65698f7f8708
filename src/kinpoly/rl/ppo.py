"""Proximal policy optimization (Schulman et al. 2017) with GAE, shared by the UHC and the kinematic
policy. Losses (``ppo_losses``) and the optimizer loop (``PPO.update``) are separate; rollouts live in
``kinpoly.rl.rollout``.

A batch is a dict of flat tensors over samples S = T * N:
``obs`` (S, obs_dim), ``actions`` (S, act_dim), ``log_probs`` (S,) of the behaviour policy,
``values`` (S,) of the value net at collection, ``advantages`` (S,), ``returns`` (S,).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn


@dataclass
class PPOConfig:
    """PPO hyperparameters; defaults are the UHC paper's where it gives them.

    Policy and value nets have separate Adam optimizers (the paper uses different learning rates), so
    there is no value-loss coefficient: Adam is invariant to a constant scale of the loss. There is no
    entropy bonus either: the std is fixed, so the entropy does not depend on the parameters.
    """

    gamma: float = 0.95
    """Discount factor (paper)."""
    gae_lambda: float = 0.95
    """GAE lambda (our choice; the paper does not state it)."""
    clip_coef: float = 0.2
    """PPO ratio clipping epsilon (paper)."""
    policy_lr: float = 5e-5
    """Adam learning rate of the policy (paper; the kinematic policy uses 5e-4)."""
    value_lr: float = 3e-4
    """Adam learning rate of the value net (paper)."""
    batch_size: int = 50000
    """Samples collected per update (paper); rollout steps per env = batch_size // num_envs."""
    num_epochs: int = 10
    """Passes over each batch (our choice)."""
    minibatch_size: int = 2048
    """Samples per gradient step (our choice)."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip, applied to the policy and the value net separately."""
    clip_value_loss: bool = False
    """Clip the value update around the old values like the policy ratio. Off: plain MSE, as in the
    released UHC (Engstrom et al. 2020 found value clipping does not help)."""
    normalize_advantages: bool = True
    """Standardize advantages over the whole batch before the epochs."""
    target_kl: float | None = None
    """Stop the epochs early once a minibatch's approx-KL exceeds 1.5x this (None: run them all)."""


def compute_gae(rewards: torch.Tensor, values: torch.Tensor, terminated: torch.Tensor, last_value: torch.Tensor,
                gamma: float, lam: float, truncated: torch.Tensor | None = None,
                final_values: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalized advantage estimation over a rollout of T steps in N envs.

    Args:
        rewards, values: (T, N); ``values[t]`` = V(s_t).
        terminated: (T, N) bool; the episode reached a terminal state after step t (no bootstrap).
        last_value: (N,) V(s_T), the state after the last step (already reset where step T-1 ended).
        truncated: (T, N) bool or None; the episode was cut (time limit) after step t. The advantage
            chain is cut there as for termination, but the target bootstraps from ``final_values[t]``
            = V(s_{t+1}) of the state before the reset. Without ``final_values``, truncation is treated
            as termination (bootstrap 0: a simplification that biases values near the time limit).
    Returns:
        advantages (T, N) and returns = advantages + values (T, N), the value targets.
    """
    T = rewards.shape[0]
    ended = terminated.bool() if truncated is None else terminated.bool() | truncated.bool()
    advantages = torch.zeros_like(rewards)
    gae = torch.zeros_like(last_value)
    for t in reversed(range(T)):
        next_value = last_value if t == T - 1 else values[t + 1]
        next_value = torch.where(ended[t], torch.zeros_like(next_value), next_value)
        if truncated is not None and final_values is not None:
            cut = truncated[t].bool() & ~terminated[t].bool()
            next_value = torch.where(cut, final_values[t], next_value)
        delta = rewards[t] + gamma * next_value - values[t]
        gae = delta + gamma * lam * (~ended[t]) * gae
        advantages[t] = gae
    return advantages, advantages + values


def ppo_losses(policy: nn.Module, value_fn: nn.Module, batch: dict[str, torch.Tensor], clip_coef: float = 0.2,
               clip_value_loss: bool = False) -> dict[str, torch.Tensor]:
    """Clipped-surrogate policy loss and value loss on one (mini)batch, plus diagnostics.

    ``policy`` has ``log_prob(obs, actions)`` and ``entropy()`` (see ``GaussianPolicy``); ``value_fn(obs)``
    returns (S,). ``batch["advantages"]`` is used as given (normalize before).
    Returns ``policy_loss``, ``value_loss`` (differentiable) and ``approx_kl``, ``clip_fraction``,
    ``entropy`` (detached).
    """
    log_ratio = policy.log_prob(batch["obs"], batch["actions"]) - batch["log_probs"]
    ratio = log_ratio.exp()
    adv = batch["advantages"]
    policy_loss = -torch.min(ratio * adv, ratio.clamp(1 - clip_coef, 1 + clip_coef) * adv).mean()

    value = value_fn(batch["obs"])
    value_loss = (value - batch["returns"]).square()
    if clip_value_loss:
        clipped = batch["values"] + (value - batch["values"]).clamp(-clip_coef, clip_coef)
        value_loss = torch.max(value_loss, (clipped - batch["returns"]).square())
    value_loss = 0.5 * value_loss.mean()

    with torch.no_grad():
        # Low-variance unbiased estimator of KL(old || new) (Schulman, "Approximating KL divergence").
        approx_kl = ((ratio - 1) - log_ratio).mean()
        clip_fraction = ((ratio - 1).abs() > clip_coef).float().mean()
    return dict(policy_loss=policy_loss, value_loss=value_loss, approx_kl=approx_kl,
                clip_fraction=clip_fraction, entropy=policy.entropy().detach())


class PPO:
    """Optimizes ``policy`` and ``value_fn`` (no shared parameters) on collected batches."""

    def __init__(self, policy: nn.Module, value_fn: nn.Module, config: PPOConfig | None = None):
        self.policy = policy
        self.value_fn = value_fn
        self.config = config or PPOConfig()
        self.policy_optimizer = torch.optim.Adam(policy.parameters(), lr=self.config.policy_lr)
        self.value_optimizer = torch.optim.Adam(value_fn.parameters(), lr=self.config.value_lr)

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        """``num_epochs`` passes of shuffled minibatches over ``batch``; returns the losses and
        diagnostics averaged over all minibatch steps, plus the explained variance of the values at
        collection (how well the value net predicted these returns before the update)."""
        cfg = self.config
        batch = dict(batch)
        if cfg.normalize_advantages:
            adv = batch["advantages"]
            batch["advantages"] = (adv - adv.mean()) / (adv.std() + 1e-8)
        n = batch["obs"].shape[0]
        totals: dict[str, float] = {}
        steps = 0
        stopped = False
        for _ in range(cfg.num_epochs):
            if stopped:
                break
            for idx in torch.randperm(n).split(cfg.minibatch_size):
                losses = ppo_losses(self.policy, self.value_fn, {k: v[idx] for k, v in batch.items()},
                                    cfg.clip_coef, cfg.clip_value_loss)
                self.policy_optimizer.zero_grad()
                self.value_optimizer.zero_grad()
                (losses["policy_loss"] + losses["value_loss"]).backward()
                nn.utils.clip_grad_norm_(self.policy.parameters(), cfg.max_grad_norm)
                nn.utils.clip_grad_norm_(self.value_fn.parameters(), cfg.max_grad_norm)
                self.policy_optimizer.step()
                self.value_optimizer.step()
                for k, v in losses.items():
                    totals[k] = totals.get(k, 0.0) + float(v.detach())
                steps += 1
                if cfg.target_kl is not None and float(losses["approx_kl"]) > 1.5 * cfg.target_kl:
                    stopped = True
                    break
        stats = {k: v / steps for k, v in totals.items()}
        stats["minibatches"] = steps
        returns = batch["returns"]
        stats["explained_variance"] = float(1 - (returns - batch["values"]).var() / (returns.var() + 1e-8))
        return stats
