"""Networks shared by the UHC and the kinematic policy: MLP, running observation normalizer, fixed-std
Gaussian policy with an MCP or plain-MLP mean, and a value network.

Shapes: observations (B, obs_dim), actions (B, act_dim), values (B,).

Activation: SiLU by default. It is smooth (so PPO's small policy steps change the output smoothly,
unlike ReLU's dead units) and is what we use for every network here; pass ``activation=nn.ReLU`` (or
any ``nn.Module`` class) to compare.
"""

from __future__ import annotations

import math

import torch
from torch import nn

#: Gain applied to the initial weights of a policy's last layer: the mean starts near zero, i.e. the
#: UHC starts by tracking the reference pose exactly (its action is a residual to the target).
POLICY_OUTPUT_GAIN = 0.01


def MLP(in_dim: int, hidden: tuple[int, ...], out_dim: int, activation: type[nn.Module] = nn.SiLU) -> nn.Sequential:
    """Linear layers of widths ``in_dim -> *hidden -> out_dim`` with ``activation`` between them (none
    after the last)."""
    layers: list[nn.Module] = []
    widths = (in_dim, *hidden)
    for a, b in zip(widths[:-1], widths[1:]):
        layers += [nn.Linear(a, b), activation()]
    layers.append(nn.Linear(widths[-1], out_dim))
    return nn.Sequential(*layers)


class RunningNorm(nn.Module):
    """Normalizes inputs by a running mean and variance, clipped to ``±clip`` standard deviations.

    Statistics are merged batch by batch with the parallel (Chan et al.) form of Welford's algorithm, in
    float64 buffers, so they are saved in ``state_dict``. ``forward`` never changes them: call ``update``
    on new data (e.g. once per rollout), and ``freeze()`` to stop ``update`` for evaluation or fine-tuning.
    """

    def __init__(self, dim: int, clip: float = 5.0, eps: float = 1e-8):
        super().__init__()
        self.clip = clip
        self.eps = eps
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("frozen", torch.zeros((), dtype=torch.bool))

    def freeze(self, frozen: bool = True) -> None:
        self.frozen.fill_(frozen)

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge the statistics of ``x`` (..., dim) into the running ones (a no-op while frozen)."""
        if self.frozen:
            return
        x = x.reshape(-1, self.mean.shape[0]).to(torch.float64)
        n = x.shape[0]
        if n == 0:
            return
        batch_mean = x.mean(0)
        batch_var = x.var(0, unbiased=False)
        total = self.count + n
        delta = batch_mean - self.mean
        # Population variance of the union: M2_a + M2_b + delta^2 * n_a * n_b / n.
        m2 = self.var * self.count + batch_var * n + delta.square() * self.count * n / total
        self.mean += delta * n / total
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        std = torch.sqrt(self.var + self.eps).to(x.dtype)
        return ((x - self.mean.to(x.dtype)) / std).clamp(-self.clip, self.clip)


class MLPMean(nn.Module):
    """Policy mean from one MLP: the "UHC w/o MCP" variant."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...] = (1024, 512),
                 activation: type[nn.Module] = nn.SiLU):
        super().__init__()
        self.net = MLP(obs_dim, hidden, act_dim, activation)
        with torch.no_grad():
            self.net[-1].weight.mul_(POLICY_OUTPUT_GAIN)
            self.net[-1].bias.zero_()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


class MCPMean(nn.Module):
    """Multiplicative compositional policy mean, as in the released UHC: ``P`` primitive MLPs each
    propose a mean ``mu_p(s)``; a composer MLP gives softmax weights ``w(s)`` (B, P); the mean is
    ``sum_p w_p * mu_p``. (The std is the policy's shared fixed std, not a product of Gaussians.)

    The primitives are fused: layer ``k`` of all of them is one (P, in, out) weight applied with one
    batched matmul (``torch.baddbmm``), so the forward has no Python loop over primitives.
    ``primitive_weights[k]`` (P, in, out) and ``primitive_biases[k]`` (P, 1, out) hold layer ``k``;
    primitive ``p``'s layer is ``x @ W[p] + b[p]``.
    """

    def __init__(self, obs_dim: int, act_dim: int, n_primitives: int = 8,
                 primitive_hidden: tuple[int, ...] = (512, 256), composer_hidden: tuple[int, ...] = (300, 200),
                 activation: type[nn.Module] = nn.SiLU):
        super().__init__()
        self.n_primitives = n_primitives
        self.activation = activation()
        widths = (obs_dim, *primitive_hidden, act_dim)
        self.primitive_weights = nn.ParameterList()
        self.primitive_biases = nn.ParameterList()
        for k, (a, b) in enumerate(zip(widths[:-1], widths[1:])):
            # Same init as nn.Linear, per primitive: U(-1/sqrt(in), 1/sqrt(in)).
            bound = 1.0 / math.sqrt(a)
            weight = torch.empty(n_primitives, a, b).uniform_(-bound, bound)
            bias = torch.empty(n_primitives, 1, b).uniform_(-bound, bound)
            if k == len(widths) - 2:
                weight *= POLICY_OUTPUT_GAIN
                bias.zero_()
            self.primitive_weights.append(nn.Parameter(weight))
            self.primitive_biases.append(nn.Parameter(bias))
        self.composer = MLP(obs_dim, composer_hidden, n_primitives, activation)

    def primitive_means(self, obs: torch.Tensor) -> torch.Tensor:
        """Every primitive's mean, (P, B, act_dim)."""
        # The input is shared by all primitives: an expanded (stride-0) view, no copy. Measured faster
        # than one (B, in) @ (in, P*out) matmul, which must reorder the weights on every call.
        h = obs.unsqueeze(0).expand(self.n_primitives, -1, -1)
        for k, (w, b) in enumerate(zip(self.primitive_weights, self.primitive_biases)):
            h = torch.baddbmm(b, h if k == 0 else self.activation(h), w)
        return h

    def weights(self, obs: torch.Tensor) -> torch.Tensor:
        """The composer's softmax weights over primitives, (B, P)."""
        return torch.softmax(self.composer(obs), dim=-1)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.einsum("bp,pba->ba", self.weights(obs), self.primitive_means(obs))


class GaussianPolicy(nn.Module):
    """Diagonal Gaussian policy ``N(mean_net(norm(obs)), diag(std^2))`` with a FIXED std (a buffer, not
    a parameter: UHC 0.1, kinematic policy 0.04). ``obs_norm`` (optional) is applied to raw obs first;
    it may be the same module as the value network's."""

    def __init__(self, mean_net: nn.Module, act_dim: int, std: float = 0.1, obs_norm: RunningNorm | None = None):
        super().__init__()
        self.mean_net = mean_net
        self.obs_norm = obs_norm
        self.register_buffer("std", torch.full((act_dim,), float(std)))

    def mean(self, obs: torch.Tensor) -> torch.Tensor:
        return self.mean_net(obs if self.obs_norm is None else self.obs_norm(obs))

    def distribution(self, obs: torch.Tensor) -> torch.distributions.Normal:
        mean = self.mean(obs)
        return torch.distributions.Normal(mean, self.std.expand_as(mean))

    def act(self, obs: torch.Tensor, deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """An action (B, act_dim) (the mean when ``deterministic``) and its log-probability (B,)."""
        dist = self.distribution(obs)
        action = dist.mean if deterministic else dist.sample()
        return action, dist.log_prob(action).sum(-1)

    def log_prob(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Log-probability (B,) of ``action`` (B, act_dim)."""
        return self.distribution(obs).log_prob(action).sum(-1)

    def entropy(self) -> torch.Tensor:
        """Entropy of the action distribution (a scalar; the same for every state since std is fixed)."""
        return (0.5 * math.log(2 * math.pi * math.e) + torch.log(self.std)).sum()


class ValueNet(nn.Module):
    """State value ``V(norm(obs))``, (B,)."""

    def __init__(self, obs_dim: int, hidden: tuple[int, ...] = (512, 256), activation: type[nn.Module] = nn.SiLU,
                 obs_norm: RunningNorm | None = None):
        super().__init__()
        self.net = MLP(obs_dim, hidden, 1, activation)
        self.obs_norm = obs_norm

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs if self.obs_norm is None else self.obs_norm(obs)).squeeze(-1)
