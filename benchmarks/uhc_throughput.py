"""Controller training and evaluation speed on this machine, printed as a table and one JSON line.

* raw physics: ``BatchedHumanoidSim.step`` with zero actions (control steps/s = samples/s upper bound);
* environment stepping: ``VecImitationEnv.step`` (physics + 640-D observation + reward + resets);
* rollout collection: ``rl.rollout.collect`` with the paper's MCP policy (physics + observation + batched
  policy and value inference);
* with ``--workers W``: the same collection on W Ray actors of envs / W environments and threads / W
  physics threads each (``rl.ray_workers.RayCollector``: weights out, batches back, merged, normalizer
  updated), after one warm-up call;
* end to end: collection + one PPO update (10 epochs of 2048-sample minibatches) on the same batch;
* what the update costs: its floating-point operations per sample (counted by
  ``torch.utils.flop_counter.FlopCounterMode`` on a second update of the same batch: matrix products,
  forward and backward) and the rate it ran at, beside the rate of a plain fp32 matrix product of the
  update's commonest shape (a 2048-sample minibatch through a (640 -> 512) layer) on the same threads:
  the update's share of what this machine's matrix products reach;
* torch runs with ``--torch-threads`` (default: the physics threads, as ``kinpoly uhc train`` runs it:
  torch's default is every core, and physics and network alternate, never overlap);
* evaluation of one clip (``uhc.evaluate.evaluate_clip``), in frames/s and as a multiple of real time, by
  the torch modules (``uhc eval --torch``) and by the policy mean's numpy mirror (``uhc eval``'s default).

The original release's ~25 samples/s per thread is printed beside them. Medians of ``--repeats``.
Run: ``python benchmarks/uhc_throughput.py [--envs 64] [--steps 64] [--threads 2] [--repeats 3] [--workers W]
[--json]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from kinpoly.humanoid.fk import rest_qpos
from kinpoly.motion.clip import MotionClip
from kinpoly.motion.io import load_motion
from kinpoly.rl.ppo import PPO
from kinpoly.rl.rollout import collect
from kinpoly.sim.batched import BatchedHumanoidSim
from kinpoly.uhc.env import ACT_DIM, NU, EnvConfig, VecImitationEnv
from kinpoly.uhc.evaluate import evaluate_clip, load_policy
from kinpoly.uhc.fast import controller_mean
from kinpoly.uhc.train import PolicyConfig, build_networks

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
ORIGINAL_SAMPLES_PER_S_PER_THREAD = 25.0
SHIPPED = Path(__file__).resolve().parents[1] / "checkpoints" / "uhc" / "uhc_mcp.pt"


def _clip() -> MotionClip:
    path = DATA / "bandai" / "dataset-1" / "dataset-1_walk_normal_001.bvh"
    if path.is_file():
        return load_motion(path)
    q = np.repeat(rest_qpos()[None], 200, axis=0)  # no shared data: a standing clip
    return MotionClip(q)


def _median_rate(fn, count: int, repeats: int) -> float:
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        rates.append(count / (time.perf_counter() - t))
    return float(np.median(rates))


def _matmul_gflops(repeats: int, rows: int = 2048, inner: int = 640, cols: int = 512, count: int = 50) -> float:
    """Median GFLOP/s of fp32 ``(rows x inner) @ (inner x cols)`` products on torch's current threads."""
    a, b = torch.randn(rows, inner), torch.randn(inner, cols)
    for _ in range(5):
        a @ b

    def products():
        for _ in range(count):
            a @ b

    return _median_rate(products, 2.0 * rows * inner * cols * count, repeats) / 1e9


def _update_flops(ppo: PPO, batch: dict) -> int:
    """Floating-point operations of one PPO update on ``batch`` (its matrix products, forward and
    backward; the optimizer's elementwise work is not counted)."""
    counter = FlopCounterMode(display=False)
    with counter:
        ppo.update(batch)
    return int(counter.get_total_flops())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--steps", type=int, default=64, help="control steps per environment per measurement")
    ap.add_argument("--threads", type=int, default=2, help="physics threads")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, default=0, help="also time collection on this many Ray actors")
    ap.add_argument("--torch-threads", type=int, default=None,
                    help="torch threads of stepping, collection and update (default: the physics threads, as "
                         "`kinpoly uhc train` runs; evaluation always uses one core)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch_threads = args.torch_threads or args.threads
    torch.set_num_threads(torch_threads)
    clip = _clip()
    n, steps = args.envs, args.steps
    samples = n * steps

    sim = BatchedHumanoidSim(n, nthread=args.threads)
    q = np.repeat(clip.qpos[:1], n, axis=0)
    zero = np.zeros((n, NU))

    def raw():
        sim.reset(q)
        for _ in range(steps):
            sim.step(zero)

    raw_rate = _median_rate(raw, samples, args.repeats)
    sim.close()

    env = VecImitationEnv([clip], n, EnvConfig(nthread=args.threads))
    env.reset(seed=0)
    actions = np.zeros((n, ACT_DIM))

    def env_steps():
        for _ in range(steps):
            env.step(actions)

    env_rate = _median_rate(env_steps, samples, args.repeats)

    policy, value, norm = build_networks(PolicyConfig(kind="mcp"))
    ppo = PPO(policy, value)
    state = {"s": None, "batch": None}

    def rollout():
        state["batch"], _, state["s"] = collect(env.step, lambda: env.reset()[0], policy, value, steps,
                                                state=state["s"], obs_norm=norm)

    collect_rate = _median_rate(rollout, samples, args.repeats)
    ray_out = {}
    if args.workers:
        from kinpoly.rl.ray_workers import RayCollector, import_ray

        per_worker, threads = max(1, n // args.workers), max(1, args.threads // args.workers)
        collector = RayCollector(partial(VecImitationEnv, [clip], per_worker, EnvConfig(nthread=threads)), policy,
                                 value, args.workers, cpus_per_worker=threads)
        collector.collect(policy, value, 1, obs_norm=norm)  # first weights transfer and episode starts
        ray_rate = _median_rate(lambda: collector.collect(policy, value, steps, obs_norm=norm),
                                per_worker * args.workers * steps, args.repeats)
        collector.close()
        ray_out = {"ray_version": import_ray().__version__, "ray_workers": args.workers,
                   "ray_envs_per_worker": per_worker, "ray_physics_threads_per_worker": threads,
                   "ray_collect_samples_per_s": round(ray_rate, 1)}
    t = time.perf_counter()
    ppo.update(state["batch"])
    update_s = time.perf_counter() - t
    update_flops = _update_flops(ppo, state["batch"])
    matmul_rate = _matmul_gflops(args.repeats)
    update_rate = update_flops / update_s / 1e9
    torch.set_num_threads(1)  # evaluation of one clip on one core
    end_to_end = samples / (samples / collect_rate + update_s)
    env.close()

    # the shipped controller tracks the walk (an untrained one falls, and a fallen humanoid's contacts
    # make the physics slower); the same network either way
    shipped = SHIPPED.is_file()
    controller = load_policy(SHIPPED) if shipped else policy
    eval_fps = _median_rate(lambda: evaluate_clip(controller, clip), clip.num_frames, args.repeats)
    mean = controller_mean(controller)
    fast_fps = _median_rate(lambda: evaluate_clip(mean, clip), clip.num_frames, args.repeats)

    out = {"envs": n, "steps": steps, "physics_threads": args.threads, "torch_threads": torch_threads,
           "raw_physics_samples_per_s": round(raw_rate, 1), "env_samples_per_s": round(env_rate, 1),
           "env_to_raw_ratio": round(env_rate / raw_rate, 3), "collect_samples_per_s": round(collect_rate, 1),
           "ppo_update_s": round(update_s, 2), "ppo_update_ms_per_sample": round(1000 * update_s / samples, 3),
           "end_to_end_samples_per_s": round(end_to_end, 1),
           "ppo_update_mflop_per_sample": round(update_flops / samples / 1e6, 1),
           "ppo_update_gflop_per_s": round(update_rate, 1), "matmul_gflop_per_s": round(matmul_rate, 1),
           "ppo_update_share_of_matmul": round(update_rate / matmul_rate, 3), "eval_frames_per_s": round(eval_fps, 1),
           "eval_x_real_time": round(eval_fps / clip.fps, 1),
           "eval_controller": str(SHIPPED) if shipped else "untrained",
           "eval_fast_frames_per_s": round(fast_fps, 1), "eval_fast_x_real_time": round(fast_fps / clip.fps, 1),
           "original_samples_per_s_per_thread": ORIGINAL_SAMPLES_PER_S_PER_THREAD, **ray_out}
    if not args.json:
        print(f"UHC throughput: {n} envs x {steps} steps, physics threads {args.threads}, torch threads "
              f"{torch_threads} (1 in the evaluation), "
              f"MCP policy (8 x (512, 256) primitives), medians of {args.repeats}")
        for key in ("raw_physics_samples_per_s", "env_samples_per_s", "env_to_raw_ratio", "collect_samples_per_s",
                    "ppo_update_ms_per_sample", "ppo_update_mflop_per_sample", "ppo_update_gflop_per_s",
                    "matmul_gflop_per_s", "ppo_update_share_of_matmul", "end_to_end_samples_per_s", "eval_frames_per_s",
                    "eval_x_real_time", "eval_controller", "eval_fast_frames_per_s", "eval_fast_x_real_time",
                    "original_samples_per_s_per_thread", *ray_out):
            print(f"  {key:<36} {out[key]}")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
