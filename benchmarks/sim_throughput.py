"""Simulator throughput: raw MuJoCo vs our single-env and batched (``mujoco.rollout``) control steps.

Usage::

    python benchmarks/sim_throughput.py [--repeats 3] [--env-episodes 32] [--sizes 16,64] [--threads 1,2] [--json]

Workload (the same for every mode): episodes of 60 control steps (2 s) of the humanoid alone on the floor,
contacts active, no residual force: reset to the standing rest pose, 30 control steps holding it, then 30
of "walking-ish" random PD targets (rest pose + per-episode random sinusoids on the hips, knees, ankles and
shoulders at 1-2 Hz + noise), generated once from a fixed seed (a pool of 64 target sequences).

Modes, median of ``--repeats`` timed runs each, the modes interleaved within each repeat so that drift in
the machine's load hits all of them alike (torch threads = 1):

* ``raw mj_step`` - the baseline: one ``MjData``, per control step ``data.ctrl[:] = target`` then
  ``mujoco.mj_step(model, data, nstep=15)``; the least Python the workload allows. Reported as
  physics steps/s.
* ``raw mj_step, one C call`` - for reference: ``mj_step(model, data, nstep=900)`` from rest with fixed
  targets (no Python at all for 2 s of simulation; the humanoid falls, a different contact load).
* ``HumanoidSim.step`` - our single environment (15 physics steps per control step).
* ``BatchedHumanoidSim.step`` - N environments per call, ``nthread`` threads; its physics steps/s per
  thread over raw's is the ratio the issue bounds (>= 0.8).

Prints a table, then one JSON line with every number (``--json``: the JSON line only).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import mujoco
import numpy as np
import torch

from kinpoly.humanoid.fk import rest_qpos
from kinpoly.humanoid.hinges import hinge_axis_names
from kinpoly.sim import CONTROL_SUBSTEPS, BatchedHumanoidSim, HumanoidSim
from kinpoly.sim.simulator import STATE_SPEC, compose_state, make_layout

STEPS_PER_EPISODE = 60
STAND_STEPS = 30
POOL = 64


def make_targets(n: int, seed: int = 0) -> np.ndarray:
    """(n, 60, 69) PD target sequences: 1 s standing still, then 1 s of random sinusoidal 'walking'."""
    rng = np.random.default_rng(seed)
    rest = rest_qpos()[7:]
    names = hinge_axis_names()
    moving = [i for i, nm in enumerate(names)
              if nm.split("_")[1] in ("Hip", "Knee", "Ankle", "Shoulder") and nm.endswith(("_y", "_z"))]
    t = np.arange(STEPS_PER_EPISODE - STAND_STEPS) / 30.0
    out = np.tile(rest, (n, STEPS_PER_EPISODE, 1))
    for e in range(n):
        freq = rng.uniform(1.0, 2.0)
        amp = rng.uniform(0.1, 0.5, size=len(moving))
        phase = rng.uniform(0, 2 * np.pi, size=len(moving))
        wave = amp * np.sin(2 * np.pi * freq * t[:, None] + phase)
        out[e, STAND_STEPS:, moving] += wave.T
        out[e, STAND_STEPS:] += rng.normal(0.0, 0.05, size=(len(t), len(rest)))
    return out


def time_raw(model, targets: np.ndarray, episodes: int) -> tuple[float, float]:
    """(wall, CPU) seconds for ``episodes`` episodes of the raw loop (the others alike)."""
    data = mujoco.MjData(model)
    state0 = compose_state_single(model)
    t0, c0 = time.perf_counter(), time.process_time()
    for e in range(episodes):
        seq = targets[e % len(targets)]
        mujoco.mj_resetData(model, data)
        mujoco.mj_setState(model, data, state0, STATE_SPEC)
        for k in range(STEPS_PER_EPISODE):
            data.ctrl[:] = seq[k]
            mujoco.mj_step(model, data, CONTROL_SUBSTEPS)
    return time.perf_counter() - t0, time.process_time() - c0


def time_raw_c(model, target: np.ndarray, episodes: int) -> tuple[float, float]:
    data = mujoco.MjData(model)
    state0 = compose_state_single(model)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(episodes):
        mujoco.mj_resetData(model, data)
        mujoco.mj_setState(model, data, state0, STATE_SPEC)
        data.ctrl[:] = target
        mujoco.mj_step(model, data, STEPS_PER_EPISODE * CONTROL_SUBSTEPS)
    return time.perf_counter() - t0, time.process_time() - c0


_STATE0: dict[int, np.ndarray] = {}


def compose_state_single(model) -> np.ndarray:
    key = id(model)
    if key not in _STATE0:
        _STATE0[key] = compose_state(make_layout(model, ()), model, rest_qpos()[None], None)[0]
    return _STATE0[key]


def time_single(sim: HumanoidSim, targets: np.ndarray, episodes: int) -> tuple[float, float]:
    q0 = rest_qpos()
    t0, c0 = time.perf_counter(), time.process_time()
    for e in range(episodes):
        seq = targets[e % len(targets)]
        sim.reset(q0)
        for k in range(STEPS_PER_EPISODE):
            sim.step(seq[k])
    return time.perf_counter() - t0, time.process_time() - c0


def time_batched(sim: BatchedHumanoidSim, targets: np.ndarray, episodes: int) -> tuple[float, float]:
    n = sim.n
    q0 = np.tile(rest_qpos(), (n, 1))
    t0, c0 = time.perf_counter(), time.process_time()
    for e in range(episodes):
        idx = (np.arange(n) + e * n) % len(targets)
        seq = np.ascontiguousarray(targets[idx].transpose(1, 0, 2))  # (60, n, 69)
        sim.reset(q0)
        for k in range(STEPS_PER_EPISODE):
            sim.step(seq[k])
    return time.perf_counter() - t0, time.process_time() - c0


def run(repeats: int, env_episodes: int, sizes: list[int], threads: list[int]) -> dict:
    """Time every mode once per repeat, modes interleaved (so drift in machine load hits all alike)."""
    torch.set_num_threads(1)
    targets = make_targets(POOL)
    single = HumanoidSim()
    model = single.model
    phys_per_ep = STEPS_PER_EPISODE * CONTROL_SUBSTEPS
    eps_single = max(env_episodes // 2, 1)

    def batched(n: int, nt: int) -> float:
        with BatchedHumanoidSim(n, nthread=nt) as sim:
            time_batched(sim, targets, 1)  # warm-up: pool start, first touches
            return time_batched(sim, targets, max(env_episodes // n, 1))  # (wall, cpu)

    modes = [("raw", lambda: time_raw(model, targets, eps_single)),
             ("raw_c", lambda: time_raw_c(model, targets[0, 0], eps_single)),
             ("single", lambda: time_single(single, targets, eps_single))]
    modes += [(f"n{n}_t{nt}", (lambda n=n, nt=nt: batched(n, nt))) for n in sizes for nt in threads]
    warm_until = time.perf_counter() + 2.0  # global warm-up, 2 s (CPU clocks, caches, allocator)
    while time.perf_counter() < warm_until:
        time_raw(model, targets, 2)
        time_single(single, targets, 2)
    times: dict[str, list[float]] = {k: [] for k, _ in modes}
    cpu: dict[str, list[float]] = {k: [] for k, _ in modes}
    for _ in range(repeats):
        for k, fn in modes:
            wall, cpu_s = fn()
            times[k].append(wall)
            cpu[k].append(cpu_s)  # CPU time of all threads of this process
    med = {k: statistics.median(v) for k, v in times.items()}
    # CPU seconds per wall second of the timed part: steps per CPU-second = steps/s / cpu_share
    cpu_share = {k: statistics.median(c / w for c, w in zip(cpu[k], times[k])) for k in times}

    res: dict = {"repeats": repeats, "cpu_count": os.cpu_count(), "mujoco": mujoco.__version__,
                 "torch_threads": torch.get_num_threads(), "control_substeps": CONTROL_SUBSTEPS,
                 "steps_per_episode": STEPS_PER_EPISODE, "rows": []}
    raw = eps_single * phys_per_ep / med["raw"]
    raw_c = eps_single * phys_per_ep / med["raw_c"]
    cs = eps_single * STEPS_PER_EPISODE / med["single"]
    res.update(raw_mj_step_per_s=raw, raw_c_one_call_mj_step_per_s=raw_c, single_control_steps_per_s=cs,
               single_ratio=cs * CONTROL_SUBSTEPS / raw, batched={})
    raw_cpu = raw / cpu_share["raw"]  # physics steps per CPU-second
    res["raw_mj_step_per_cpu_s"] = raw_cpu
    res["rows"].append({"mode": "raw mj_step (ctrl + mj_step nstep=15)", "n": 1, "nthread": 1,
                        "physics_steps_per_s": raw, "control_steps_per_s": raw / CONTROL_SUBSTEPS,
                        "per_thread_ratio": 1.0, "per_cpu_s_ratio": 1.0})
    res["rows"].append({"mode": "raw mj_step, one C call (nstep=900, fixed targets)", "n": 1, "nthread": 1,
                        "physics_steps_per_s": raw_c, "control_steps_per_s": raw_c / CONTROL_SUBSTEPS,
                        "per_thread_ratio": raw_c / raw,
                        "per_cpu_s_ratio": raw_c / cpu_share["raw_c"] / raw_cpu})
    res["rows"].append({"mode": "HumanoidSim.step", "n": 1, "nthread": 1,
                        "physics_steps_per_s": cs * CONTROL_SUBSTEPS, "control_steps_per_s": cs,
                        "per_thread_ratio": res["single_ratio"],
                        "per_cpu_s_ratio": cs * CONTROL_SUBSTEPS / cpu_share["single"] / raw_cpu})
    for n in sizes:
        for nt in threads:
            cs = max(env_episodes // n, 1) * n * STEPS_PER_EPISODE / med[f"n{n}_t{nt}"]
            key = f"n{n}_t{nt}"
            ratio = cs * CONTROL_SUBSTEPS / nt / raw
            cpu_ratio = cs * CONTROL_SUBSTEPS / cpu_share[key] / raw_cpu
            res["batched"][key] = {"control_steps_per_s": cs, "per_thread_ratio": ratio,
                                   "ratio_to_raw": cs * CONTROL_SUBSTEPS / raw, "per_cpu_s_ratio": cpu_ratio}
            res["rows"].append({"mode": "BatchedHumanoidSim.step", "n": n, "nthread": nt,
                                "physics_steps_per_s": cs * CONTROL_SUBSTEPS, "control_steps_per_s": cs,
                                "per_thread_ratio": ratio, "per_cpu_s_ratio": cpu_ratio})
    ratios = [v["per_thread_ratio"] for v in res["batched"].values()]
    res["min_batched_per_thread_ratio"] = min(ratios) if ratios else None
    res["times_s"] = times
    res["cpu_s"] = cpu
    return res


def print_report(res: dict) -> None:
    print(f"simulator throughput: median of {res['repeats']} repeats, mujoco {res['mujoco']}, "
          f"{res['cpu_count']} CPUs, torch threads {res['torch_threads']}; one control step = "
          f"{res['control_substeps']} physics steps at 450 Hz")
    head = ["mode", "N", "threads", "physics steps/s", "control steps/s", "per thread / raw",
            "per CPU-s / raw"]
    rows = [[r["mode"], str(r["n"]), str(r["nthread"]), f"{r['physics_steps_per_s']:,.0f}",
             f"{r['control_steps_per_s']:,.0f}", f"{r['per_thread_ratio']:.3f}", f"{r['per_cpu_s_ratio']:.3f}"]
            for r in res["rows"]]
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    line = lambda cells: "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths)) + " |"  # noqa: E731
    print(line(head))
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for r in rows:
        print(line(r))
    print(f"single-env ratio to raw: {res['single_ratio']:.3f}; lowest batched per-thread ratio: "
          f"{res['min_batched_per_thread_ratio']:.3f} (the issue requires >= 0.8)")
    print("(per thread / raw = physics steps/s / threads / raw's; per CPU-s / raw = physics steps per CPU-second of"
          " this process over raw's - insensitive to other processes sharing the cores)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--env-episodes", type=int, default=32,
                    help="environment-episodes per timed run (batched: this / N calls; single and raw: half)")
    ap.add_argument("--sizes", default="16,64")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--json", action="store_true", help="print only the JSON line")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    res = run(args.repeats, args.env_episodes, [int(x) for x in args.sizes.split(",") if x],
              [int(x) for x in args.threads.split(",") if x])
    res["wall_s"] = time.perf_counter() - t0
    if not args.json:
        print_report(res)
        print(f"(benchmark wall time {res['wall_s']:.1f} s)")
    print(json.dumps(res, separators=(",", ":")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
