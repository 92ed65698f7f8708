"""Rollout collection on Ray actors: the scale-out path beside the in-process ``collect``.

Each ``RolloutWorker`` actor owns one vectorized environment of N envs (built by a picklable
``make_env(seed=...)`` with its own seed; actor ``w`` gets ``seed + w``, for the environment and for its
torch generator), a copy of the policy and value networks and one torch thread. Per iteration the
learner puts the networks' weights into Ray's object store once (the observation normalizer's
statistics travel with them: they are buffers of the ``RunningNorm`` both networks share), every actor
loads them and runs ``collect`` for ``n_steps`` steps, GAE included (GAE runs along each env's own time
axis, so computing it per actor is exact), and returns its batch as numpy arrays.

``RayCollector.collect`` interleaves the W batches env-wise into the time-major layout of one vectorized
env of W * N envs (env ``w * N + i`` is actor ``w``'s env ``i``), which is the batch PPO gets from the
in-process path, and only then updates the learner's normalizer with every observation, once. That is
what the in-process ``collect(..., obs_norm=norm)`` does after its rollout, so both paths feed the
normalizer the same samples in the same order; the actors never update their copy (it is overwritten by
the next weights), so every sample of a batch comes from the same behaviour policy.

Ray is optional (``pip install 'kinpoly[ray]'``): importing this module does not import it.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
import torch
from torch import nn

from kinpoly.errors import KinpolyError
from kinpoly.rl.networks import RunningNorm
from kinpoly.rl.rollout import collect

#: stats that are means over the episodes that ended (merged weighted by episode counts; the rest of
#: ``collect``'s stats except ``episodes`` are means over samples)
EPISODE_STATS = ("mean_episode_return", "mean_episode_length")


def import_ray():
    """``ray``, or a ``KinpolyError`` that says how to install it."""
    try:
        import ray
    except ImportError as exc:
        raise KinpolyError("Ray rollout workers (--workers / --ray-address) need Ray: "
                           "pip install 'kinpoly[ray]' (or pip install 'ray>=2.40')") from exc
    return ray


def start_ray(workers: int, address: str | None = None, cpus_per_worker: int = 1) -> tuple[Any, bool, int]:
    """Ray for ``workers`` actors: connected to ``address``, or a local Ray of ``workers * cpus_per_worker``
    CPUs started here; a Ray already initialized in this process is used as it is. Returns ``ray``,
    whether this call started it (the caller then shuts it down) and the number of actors (``workers``;
    0 with an address: one per ``cpus_per_worker`` CPUs of the cluster)."""
    ray = import_ray()
    if workers < 0 or (workers == 0 and address is None):
        raise KinpolyError(f"workers must be >= 1 (or 0 with a Ray address), got {workers}")
    owns = not ray.is_initialized()
    if owns:
        try:
            if address is None:
                ray.init(num_cpus=workers * cpus_per_worker, include_dashboard=False)
            else:
                ray.init(address=address)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise KinpolyError(f"cannot start or reach Ray at {address or 'a local instance'}: {exc}") from exc
    if workers == 0:
        workers = max(1, int(ray.cluster_resources().get("CPU", 1) // cpus_per_worker))
    return ray, owns, workers


class RolloutWorker:
    """One actor's state: an environment, network copies and the unfinished episodes (see the module
    docstring). ``make_env(seed=...)`` returns an env with ``reset() -> (obs, info)``, ``step`` as in
    ``kinpoly.rl.rollout`` and ``close()``."""

    def __init__(self, make_env: Callable[..., Any], networks: tuple[nn.Module, nn.Module], seed: int):
        torch.set_num_threads(1)
        torch.manual_seed(seed)
        self.env = make_env(seed=seed)
        self.policy, self.value = networks
        self.state = None

    def ready(self) -> bool:
        return True

    def collect(self, weights: dict[str, dict], n_steps: int, gamma: float, gae_lambda: float
                ) -> tuple[dict[str, np.ndarray], dict[str, float]]:
        self.policy.load_state_dict(weights["policy"])
        self.value.load_state_dict(weights["value"])
        batch, stats, self.state = collect(self.env.step, lambda: self.env.reset()[0], self.policy, self.value,
                                           n_steps, gamma, gae_lambda, self.state)
        return {k: v.numpy() for k, v in batch.items()}, stats

    def call(self, fn: Callable[..., Any], *args) -> Any:
        return fn(self.env, *args)

    def close(self) -> None:
        self.env.close()


def merge_batches(batches: list[dict[str, np.ndarray]], n_steps: int) -> dict[str, torch.Tensor]:
    """Per-actor time-major batches (n_steps * N_w, ...) -> one time-major batch (n_steps * sum N_w, ...)
    with actor ``w``'s envs after those of actors ``0..w-1`` at every step."""
    merged = {}
    for key in batches[0]:
        parts = [b[key].reshape(n_steps, -1, *b[key].shape[1:]) for b in batches]
        merged[key] = torch.from_numpy(np.concatenate(parts, axis=1).reshape(-1, *parts[0].shape[2:]))
    return merged


def merge_stats(stats: list[dict[str, float]], samples: list[int]) -> dict[str, float]:
    """``collect``'s stats of several actors -> the stats of their union (NaN episode means when no
    episode ended anywhere)."""
    episodes = np.array([s["episodes"] for s in stats])
    merged = {}
    for key in stats[0]:
        values = np.array([s[key] for s in stats])
        if key == "episodes":
            merged[key] = float(values.sum())
            continue
        weights = episodes if key in EPISODE_STATS else np.asarray(samples, dtype=np.float64)
        used = weights > 0
        merged[key] = float(np.average(values[used], weights=weights[used])) if used.any() else float("nan")
    return merged


class RayCollector:
    """W ``RolloutWorker`` actors and the learner's side of the exchange.

    ``address``: connect to that Ray cluster (``"auto"``, ``"ray://head:10001"``, ...; every node needs
    kinpoly installed); ``workers=0`` there means one actor per ``cpus_per_worker`` CPUs of the cluster.
    Without an address a local Ray of ``workers * cpus_per_worker`` CPUs is started (and stopped by
    ``close``). A Ray already initialized in this process is used as it is.
    """

    def __init__(self, make_env: Callable[..., Any], policy: nn.Module, value: nn.Module, workers: int,
                 seed: int = 0, address: str | None = None, cpus_per_worker: int = 1):
        self._ray, self._owns_ray, workers = start_ray(workers, address, cpus_per_worker)
        ray = self._ray
        self.workers = workers
        # The factory (with its clips) and the networks go into the object store once, not once per actor;
        # Ray hands each actor the stored values.
        make_env_ref, networks_ref = ray.put(make_env), ray.put((policy, value))
        actor = ray.remote(RolloutWorker).options(num_cpus=cpus_per_worker)
        self.actors = [actor.remote(make_env_ref, networks_ref, seed + w) for w in range(workers)]
        # Wait until every actor is built, so a failing one (no kinpoly on a node, a bad factory) fails here
        # and start-up does not count as collection time.
        ray.get([a.ready.remote() for a in self.actors])

    def collect(self, policy: nn.Module, value: nn.Module, n_steps: int, gamma: float = 0.95,
                gae_lambda: float = 0.95, obs_norm: RunningNorm | None = None
                ) -> tuple[dict[str, torch.Tensor], dict[str, float]]:
        """``n_steps`` steps in every actor's envs with the current ``policy`` and ``value`` weights: the
        merged PPO batch and stats, as ``kinpoly.rl.rollout.collect`` returns them for one env of all
        the actors' envs. ``obs_norm`` (the learner's) is updated with the batch's observations."""
        ray = self._ray
        weights = ray.put({"policy": policy.state_dict(), "value": value.state_dict()})
        results = ray.get([a.collect.remote(weights, n_steps, gamma, gae_lambda) for a in self.actors])
        batches = [b for b, _ in results]
        batch = merge_batches(batches, n_steps)
        if obs_norm is not None:
            obs_norm.update(batch["obs"])
        return batch, merge_stats([s for _, s in results], [len(b["obs"]) for b in batches])

    def call_envs(self, fn: Callable[..., Any], *args) -> list[Any]:
        """``fn(env, *args)`` on every actor's environment (e.g. new start-frame probabilities); the
        results in actor order."""
        return self._ray.get([a.call.remote(fn, *args) for a in self.actors])

    def close(self) -> None:
        ray = self._ray
        ray.get([a.close.remote() for a in self.actors])
        for a in self.actors:
            ray.kill(a)
        self.actors = []
        if self._owns_ray:
            ray.shutdown()
            self._owns_ray = False
