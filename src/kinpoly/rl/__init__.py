"""Reinforcement learning shared by the UHC and the kinematic policy: networks (MCP, fixed-std Gaussian
policy, value net, running normalizer), PPO with GAE, and vectorized rollouts."""

from kinpoly.rl.networks import MLP, GaussianPolicy, MCPMean, MLPMean, RunningNorm, ValueNet
from kinpoly.rl.ppo import PPO, PPOConfig, compute_gae, ppo_losses
from kinpoly.rl.rollout import EnvState, collect

__all__ = ["MLP", "GaussianPolicy", "MCPMean", "MLPMean", "RunningNorm", "ValueNet", "PPO", "PPOConfig",
           "compute_gae", "ppo_losses", "EnvState", "collect"]
