"""numpy mirrors of the inference side of :mod:`kinpoly.rl.networks` for one input vector at a time:
``RunningNorm.forward``, ``MLP``, ``MCPMean``, ``GaussianPolicy.mean`` and ``nn.GRUCell``.

Each is built once from a torch module (the weights are copied out, in the module's dtype: float32 for
every shipped network) and then maps a 1-D array to a 1-D array with plain matmuls. They are snapshots:
rebuild one after the module's weights or normalizer statistics change. The torch modules stay the
reference and what is trained; ``tests/test_fastpath.py`` pins each mirror to its module.

Single-vector matmuls here are memory-bound (the MCP's 8 primitives are 15 MB of float32 weights read
per call), so the mirrors also cut what is read: the composer's first layer is fused with the
primitives' into one matmul, and the primitives' last layer and the composer's weighting are one
matmul over the weighted hidden units, ``sum_p w_p (h_p W_p + b_p) = [w_p h_p]_p [W_p]_p + w b``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.special import expit
from torch import nn

from kinpoly.errors import KinpolyError
from kinpoly.rl.networks import GaussianPolicy, MCPMean, MLPMean, RunningNorm

__all__ = ["ACTIVATIONS", "GRUCell", "GaussianMean", "MCP", "MLP", "Norm", "activation"]

Array = np.ndarray


def _silu(x: Array) -> Array:
    return x * expit(x)


def _relu(x: Array) -> Array:
    return np.maximum(x, 0)


#: torch activation module class -> its numpy function
ACTIVATIONS: dict[type[nn.Module], Callable[[Array], Array]] = {nn.SiLU: _silu, nn.ReLU: _relu, nn.Tanh: np.tanh}


def activation(module: nn.Module) -> Callable[[Array], Array]:
    """The numpy function of an activation module; a KinpolyError for one without a mirror."""
    fn = ACTIVATIONS.get(type(module))
    if fn is None:
        raise KinpolyError(f"no numpy fast path for the activation {type(module).__name__}; known: "
                           f"{', '.join(a.__name__ for a in ACTIVATIONS)} (or run the torch path: "
                           "EstimateConfig(fast=False))")
    return fn


def _array(t) -> Array:
    return t.detach().cpu().numpy().copy()


class Norm:
    """``RunningNorm.forward`` with its statistics at build time: ``clip((x - mean) / sqrt(var + eps))``,
    the mean and std cast to the input dtype as the module does (so float32 results are bit-identical).
    ``None`` builds the identity."""

    def __init__(self, norm: RunningNorm | None, dtype=np.float32):
        self.identity = norm is None
        if not self.identity:
            self.mean = _array(norm.mean).astype(dtype)
            self.std = np.sqrt(_array(norm.var) + norm.eps).astype(dtype)
            self.clip = float(norm.clip)

    def __call__(self, x: Array) -> Array:
        if self.identity:
            return x
        return np.clip((x - self.mean) / self.std, -self.clip, self.clip)


def _layers(seq: nn.Sequential) -> list:
    """An ``MLP``'s modules as numpy steps: ``(W (in, out), b)`` per Linear, a function per activation."""
    out = []
    for m in seq:
        out.append((np.ascontiguousarray(_array(m.weight).T), _array(m.bias)) if isinstance(m, nn.Linear)
                   else activation(m))
    return out


def _run(layers: list, x: Array) -> Array:
    for layer in layers:
        x = x @ layer[0] + layer[1] if isinstance(layer, tuple) else layer(x)
    return x


class MLP:
    """``rl.networks.MLP`` (an ``nn.Sequential`` of Linear and activation modules): (in,) -> (out,)."""

    def __init__(self, seq: nn.Sequential):
        self.layers = _layers(seq)

    def __call__(self, x: Array) -> Array:
        return _run(self.layers, x)


def _softmax(x: Array) -> Array:
    e = np.exp(x - x.max())
    return e / e.sum()


class MCP:
    """``MCPMean``: ``sum_p softmax(composer(x))_p mu_p(x)`` (in,) -> (act,), with the fused layers of
    the module docstring."""

    def __init__(self, mcp: MCPMean):
        self.act = activation(mcp.activation)
        weights = [w.detach().cpu().numpy() for w in mcp.primitive_weights]  # (P, in, out) each, views
        biases = [_array(b)[:, 0] for b in mcp.primitive_biases]  # (P, out) each
        p, n_in, h0 = weights[0].shape
        composer = _layers(mcp.composer)
        comp_w, comp_b = composer[0]
        self.split = p * h0
        stacked = weights[0].transpose(1, 0, 2).reshape(n_in, -1)  # (in, P * h0), primitive-major
        self.first_w = np.concatenate([stacked, comp_w], 1)
        self.first_b = np.concatenate([biases[0].ravel(), comp_b])
        self.composer_rest = composer[1:]
        self.p = p
        self.middle = [(w.copy(), b) for w, b in zip(weights[1:-1], biases[1:-1])]
        self.single_layer = len(weights) == 1
        if not self.single_layer:
            self.last_w = weights[-1].reshape(-1, weights[-1].shape[-1]).copy()  # (P * h, act)
            self.last_b = biases[-1]

    def __call__(self, x: Array) -> Array:
        y = x @ self.first_w + self.first_b
        w = _softmax(_run(self.composer_rest, y[self.split:]))
        h = y[:self.split].reshape(self.p, -1)
        if self.single_layer:
            return w @ h
        for wk, bk in self.middle:
            h = np.matmul(self.act(h)[:, None, :], wk)[:, 0] + bk
        return (w[:, None] * self.act(h)).ravel() @ self.last_w + w @ self.last_b


class GaussianMean:
    """``GaussianPolicy.mean``: the normalizer, then the MCP or MLP mean network: obs (in,) -> (act,)."""

    def __init__(self, policy: GaussianPolicy):
        net = policy.mean_net
        if isinstance(net, MCPMean):
            self.net = MCP(net)
        elif isinstance(net, MLPMean):
            self.net = MLP(net.net)
        else:
            raise KinpolyError(f"no numpy fast path for a {type(net).__name__} policy mean (MCPMean and "
                               "MLPMean have one); run the torch path: EstimateConfig(fast=False)")
        self.dtype = next(net.parameters()).detach().numpy().dtype
        self.norm = Norm(policy.obs_norm, self.dtype)

    def __call__(self, obs: Array) -> Array:
        return self.net(self.norm(np.asarray(obs, dtype=self.dtype)))


class GRUCell:
    """``nn.GRUCell`` (gates r, z, n in torch's order): ``(x (in,), h (H,)) -> h' (H,)``."""

    def __init__(self, cell: nn.GRUCell):
        self.hidden = cell.hidden_size
        self.w_ih = np.ascontiguousarray(_array(cell.weight_ih).T)
        self.w_hh = np.ascontiguousarray(_array(cell.weight_hh).T)
        zeros = np.zeros(3 * self.hidden, dtype=self.w_ih.dtype)
        self.b_ih = zeros if cell.bias_ih is None else _array(cell.bias_ih)
        self.b_hh = zeros if cell.bias_hh is None else _array(cell.bias_hh)

    def __call__(self, x: Array, h: Array) -> Array:
        n = self.hidden
        gi = x @ self.w_ih + self.b_ih
        gh = h @ self.w_hh + self.b_hh
        rz = expit(gi[:2 * n] + gh[:2 * n])
        new = np.tanh(gi[2 * n:] + rz[:n] * gh[2 * n:])
        return (h - new) * rz[n:] + new  # (1 - z) n + z h, in torch's order
