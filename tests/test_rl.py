"""Tests of kinpoly.rl: networks, GAE, PPO losses, and a short PPO run on a toy vectorized task."""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch
from torch import nn

from kinpoly.rl import (PPO, GaussianPolicy, MCPMean, MLPMean, PPOConfig, RunningNorm, ValueNet, collect,
                        compute_gae, ppo_losses)

torch.set_num_threads(1)


def mcp_loop_reference(mcp: MCPMean, obs: torch.Tensor) -> torch.Tensor:
    """The slow, obvious MCP mean: each primitive as its own MLP, then the weighted sum."""
    weights = torch.softmax(mcp.composer(obs), dim=-1)
    mean = torch.zeros(obs.shape[0], mcp.primitive_weights[-1].shape[-1])
    for p in range(mcp.n_primitives):
        h = obs
        for k, (w, b) in enumerate(zip(mcp.primitive_weights, mcp.primitive_biases)):
            h = h @ w[p] + b[p, 0]
            if k < len(mcp.primitive_weights) - 1:
                h = nn.functional.silu(h)
        mean += weights[:, p : p + 1] * h
    return mean


def _mcp(obs_dim=20, act_dim=6) -> MCPMean:
    torch.manual_seed(0)
    mcp = MCPMean(obs_dim, act_dim, n_primitives=8, primitive_hidden=(32, 16), composer_hidden=(24, 12))
    with torch.no_grad():  # undo the small output init so the primitives differ visibly
        mcp.primitive_weights[-1].normal_()
        mcp.primitive_biases[-1].normal_()
    return mcp


def test_fused_mcp_equals_loop_reference():
    mcp = _mcp()
    obs = torch.randn(33, 20)
    fused = mcp(obs)
    assert fused.shape == (33, 6)
    torch.testing.assert_close(fused, mcp_loop_reference(mcp, obs), atol=1e-5, rtol=1e-5)
    # One batch of one: the shape edge case the controller hits at test time.
    torch.testing.assert_close(mcp(obs[:1]), mcp_loop_reference(mcp, obs[:1]), atol=1e-5, rtol=1e-5)


def test_fused_mcp_gradients_equal_loop_reference():
    mcp = _mcp()
    obs = torch.randn(9, 20)
    grads_fused = torch.autograd.grad(mcp(obs).square().sum(), list(mcp.parameters()))
    grads_loop = torch.autograd.grad(mcp_loop_reference(mcp, obs).square().sum(), list(mcp.parameters()))
    for a, b in zip(grads_fused, grads_loop):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)


def test_mcp_weights_sum_to_one_and_default_sizes():
    mcp = _mcp()
    w = mcp.weights(torch.randn(17, 20))
    assert w.shape == (17, 8) and (w >= 0).all()
    torch.testing.assert_close(w.sum(-1), torch.ones(17))
    full = MCPMean(640, 75)
    assert [tuple(w.shape) for w in full.primitive_weights] == [(8, 640, 512), (8, 512, 256), (8, 256, 75)]
    assert [m.out_features for m in full.composer if isinstance(m, nn.Linear)] == [300, 200, 8]


def test_gaussian_policy_log_prob_matches_torch_normal_and_std_is_fixed():
    torch.manual_seed(1)
    policy = GaussianPolicy(MLPMean(5, 3, hidden=(16,)), act_dim=3, std=0.1)
    obs, action = torch.randn(7, 5), torch.randn(7, 3)
    expected = torch.distributions.Normal(policy.mean(obs), 0.1).log_prob(action).sum(-1)
    torch.testing.assert_close(policy.log_prob(obs, action), expected)
    a, logp = policy.act(obs)
    torch.testing.assert_close(logp, policy.log_prob(obs, a))
    a_det, _ = policy.act(obs, deterministic=True)
    torch.testing.assert_close(a_det, policy.mean(obs))
    torch.testing.assert_close(policy.entropy(), torch.distributions.Normal(0.0, torch.full((3,), 0.1)).entropy().sum())
    assert all(p is not policy.std for p in policy.parameters())
    assert "std" in dict(policy.named_buffers()) and not any("std" in n for n, _ in policy.named_parameters())


def test_running_norm_matches_numpy_and_survives_state_dict():
    rng = np.random.default_rng(0)
    norm = RunningNorm(4)
    batches = [rng.normal(3.0, 2.0, size=(n, 4)) for n in (1, 10, 37, 5)]
    for b in batches:
        norm.update(torch.as_tensor(b, dtype=torch.float32))
    data = np.concatenate(batches)
    np.testing.assert_allclose(norm.mean.numpy(), data.mean(0), rtol=1e-6)
    np.testing.assert_allclose(norm.var.numpy(), data.var(0), rtol=1e-5)
    assert norm.count.item() == len(data)

    x = torch.as_tensor(rng.normal(3.0, 2.0, size=(6, 4)), dtype=torch.float32)
    expected = np.clip((x.numpy() - data.mean(0)) / np.sqrt(data.var(0) + 1e-8), -5, 5)
    np.testing.assert_allclose(norm(x).numpy(), expected, rtol=1e-5, atol=1e-6)
    assert norm(torch.full((1, 4), 1e6)).max().item() == 5.0

    loaded = RunningNorm(4)
    loaded.load_state_dict(norm.state_dict())
    torch.testing.assert_close(loaded(x), norm(x))
    loaded.freeze()
    loaded.update(torch.randn(100, 4) * 50)
    torch.testing.assert_close(loaded(x), norm(x))
    refrozen = RunningNorm(4)
    refrozen.load_state_dict(loaded.state_dict())
    assert bool(refrozen.frozen)


def test_gae_hand_computed_with_termination_and_truncation():
    # gamma 0.9, lambda 0.8; one env; the episode terminates after step 1.
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    values = torch.tensor([[0.5], [1.0], [1.5]])
    terminated = torch.tensor([[False], [True], [False]])
    last_value = torch.tensor([2.0])
    adv, ret = compute_gae(rewards, values, terminated, last_value, gamma=0.9, lam=0.8)
    # t=2: 3 + 0.9*2.0 - 1.5 = 3.3
    # t=1: 2 + 0 - 1.0 = 1.0 (terminal: no bootstrap, chain cut)
    # t=0: (1 + 0.9*1.0 - 0.5) + 0.9*0.8*1.0 = 1.4 + 0.72 = 2.12
    torch.testing.assert_close(adv, torch.tensor([[2.12], [1.0], [3.3]]))
    torch.testing.assert_close(ret, torch.tensor([[2.62], [2.0], [4.8]]))

    # Truncated instead after step 1, with V(final obs) = 4: bootstrap from it, still cut the chain.
    truncated, final_values = terminated.clone(), torch.tensor([[0.0], [4.0], [0.0]])
    adv, _ = compute_gae(rewards, values, torch.zeros_like(terminated), last_value, 0.9, 0.8, truncated, final_values)
    # t=1: 2 + 0.9*4 - 1 = 4.6; t=0: 1.4 + 0.72*4.6 = 4.712
    torch.testing.assert_close(adv, torch.tensor([[4.712], [4.6], [3.3]]))
    # Without final values, truncation is treated as termination.
    adv, _ = compute_gae(rewards, values, torch.zeros_like(terminated), last_value, 0.9, 0.8, truncated)
    torch.testing.assert_close(adv, torch.tensor([[2.12], [1.0], [3.3]]))


def test_ppo_losses_at_old_policy():
    torch.manual_seed(2)
    policy = GaussianPolicy(MCPMean(6, 2, primitive_hidden=(8,), composer_hidden=(8,)), act_dim=2, std=0.3)
    value_fn = ValueNet(6, hidden=(8,))
    obs = torch.randn(50, 6)
    with torch.no_grad():
        actions, log_probs = policy.act(obs)
        values = value_fn(obs)
    batch = dict(obs=obs, actions=actions, log_probs=log_probs, values=values,
                 advantages=torch.randn(50), returns=torch.randn(50))
    out = ppo_losses(policy, value_fn, batch, clip_coef=0.2)
    assert out["clip_fraction"].item() == 0.0
    assert abs(out["approx_kl"].item()) < 1e-6
    # At ratio 1 the surrogate is -mean(advantages).
    torch.testing.assert_close(out["policy_loss"], -batch["advantages"].mean())
    torch.testing.assert_close(out["value_loss"], 0.5 * (values - batch["returns"]).square().mean())
    out["policy_loss"].backward()
    assert all(p.grad is not None for p in policy.parameters())


class ReachTarget:
    """Toy vectorized task: obs = a target x in [-1, 1]^2 (new every step), the action should be x,
    reward = -|a - x|^2; episodes last 1-5 steps and end by termination or (odd lengths) truncation."""

    def __init__(self, n_envs: int, seed: int = 0):
        self.rng = np.random.default_rng(seed)
        self.n = n_envs

    def reset(self) -> np.ndarray:
        self.remaining = self.rng.integers(1, 6, size=self.n)
        self.length = self.remaining.copy()
        self.target = self.rng.uniform(-1, 1, size=(self.n, 2))
        return self.target.copy()

    def step(self, actions: np.ndarray):
        reward = -np.square(actions - self.target).sum(-1)
        self.remaining -= 1
        ended = self.remaining == 0
        truncated = ended & (self.length % 2 == 1)
        terminated = ended & ~truncated
        self.target = self.rng.uniform(-1, 1, size=(self.n, 2))
        final_obs = self.target.copy()
        new_len = self.rng.integers(1, 6, size=self.n)
        self.remaining[ended] = new_len[ended]
        self.length[ended] = new_len[ended]
        return self.target.copy(), reward, terminated, truncated, {"final_obs": final_obs}


def _deterministic_reward(policy: GaussianPolicy) -> float:
    x = torch.rand(2000, 2, generator=torch.Generator().manual_seed(9)) * 2 - 1
    with torch.no_grad():
        return float(-(policy.act(x, deterministic=True)[0] - x).square().sum(-1).mean())


def test_ppo_learns_toy_reach_task():
    torch.manual_seed(0)
    env = ReachTarget(n_envs=64)
    norm = RunningNorm(2)
    policy = GaussianPolicy(MLPMean(2, 2, hidden=(64, 64)), act_dim=2, std=0.3, obs_norm=norm)
    value_fn = ValueNet(2, hidden=(64, 64), obs_norm=norm)
    cfg = PPOConfig(policy_lr=3e-3, value_lr=3e-3, num_epochs=4, minibatch_size=256, batch_size=1024)
    ppo = PPO(policy, value_fn, cfg)
    n_steps = cfg.batch_size // env.n

    start = time.perf_counter()
    before = _deterministic_reward(policy)
    state, history = None, []
    for _ in range(40):
        batch, stats, state = collect(env.step, env.reset, policy, value_fn, n_steps, cfg.gamma, cfg.gae_lambda,
                                      state, obs_norm=norm)
        assert batch["obs"].shape == (cfg.batch_size, 2) and batch["advantages"].shape == (cfg.batch_size,)
        train_stats = ppo.update(batch)
        history.append(stats["mean_reward"])
    after = _deterministic_reward(policy)
    elapsed = time.perf_counter() - start

    assert before < -0.6, before
    assert after > -0.05, after
    assert history[0] < -0.6 and np.mean(history[-5:]) > -0.25, history  # std 0.3 alone costs 0.18
    assert 1.0 <= stats["mean_episode_length"] <= 5.0
    assert np.isfinite(train_stats["approx_kl"]) and 0.0 <= train_stats["clip_fraction"] <= 1.0
    assert elapsed < 60.0, elapsed  # about 10 s alone; only a pathological slowdown fails (shared CI cores)


def test_ppo_stops_its_epochs_at_the_kl_target():
    torch.manual_seed(0)
    env = ReachTarget(n_envs=64)
    policy = GaussianPolicy(MLPMean(2, 2, hidden=(16,)), act_dim=2, std=0.05)
    value_fn = ValueNet(2, hidden=(16,))
    batch, _, _ = collect(env.step, env.reset, policy, value_fn, 8, 0.95, 0.95, None)
    state = {k: v.clone() for k, v in policy.state_dict().items()}
    full = PPO(policy, value_fn, PPOConfig(policy_lr=1e-2, num_epochs=4, minibatch_size=64)).update(batch)
    assert full["minibatches"] == 4 * 8
    policy.load_state_dict(state)
    stopped = PPO(policy, value_fn, PPOConfig(policy_lr=1e-2, num_epochs=4, minibatch_size=64,
                                              target_kl=1e-6)).update(batch)
    assert stopped["minibatches"] < 4 and stopped["approx_kl"] > 0


@pytest.mark.parametrize("activation", [nn.SiLU, nn.ReLU])
def test_networks_shapes(activation):
    obs = torch.randn(4, 10)
    assert MLPMean(10, 3, hidden=(8, 8), activation=activation)(obs).shape == (4, 3)
    assert MCPMean(10, 3, primitive_hidden=(8,), composer_hidden=(8,), activation=activation)(obs).shape == (4, 3)
    assert ValueNet(10, hidden=(8,), activation=activation)(obs).shape == (4,)
