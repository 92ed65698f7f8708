"""Speed of the causal closed loop of ``kinpoly estimate`` on one core: the fast path (numpy mirrors,
the default), the torch reference path (``EstimateConfig(fast=False)``) and the physics alone.

For one egocentric sequence (default: the demo's, ``src/kinpoly/data/demo_avoid.npz``), with the
shipped policy and controller of its scene (as ``kinpoly estimate``; ``--kin`` / ``--uhc`` others), it times
``kinpoly.estimate.estimate`` (pi_init, then per frame: T_AC -> pi_step -> T_finite -> controller
observation -> controller -> 15 physics substeps -> fail-safe check) by both paths and, for the same
number of frames, the physics alone (``HumanoidSim.step`` with the kinematic targets the loop produced,
no networks). torch and MuJoCo run on one thread; the repeats alternate the paths so that a noisy
machine slows both alike. Medians of ``--repeats``; the ratio is fast / torch of the same run; the
paper's 50 FPS is printed beside, and frames per CPU second of the loop (``*_fps_cpu``: on a shared,
time-sliced core the wall clock also counts the other processes' slices). Pin it to one core on a
shared machine: ``taskset -c 1 python ...``.

``--breakdown`` adds, per path, the loop's CPU time per frame by stage (each stage's callables wrapped
in a timer for one extra run, which the timers slow by a few per cent; nested stages are indented and
included in their parent).

``--retries N`` also times the fast path with ``EstimateConfig(retries=N)`` (ours): the same loop plus a
snapshot of the simulator and GRU state per frame, and any retried frames.

Run: ``python benchmarks/estimate_fps.py [--sequence SEQ.npz] [--kin CKPT] [--uhc CKPT|expert]
[--repeats 3] [--breakdown] [--retries N] [--contact-margin M] [--json]`` (``--contact-margin``: the
humanoid's contact margin in the loop and in the physics-alone run, default the loop's,
``sim.simulator.DEFAULT_CONTACT_MARGIN``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time
from collections import defaultdict
from pathlib import Path
from unittest import mock

import numpy as np
import torch

import kinpoly.estimate as est
import kinpoly.uhc.evaluate as uhc_evaluate
from kinpoly.cli.main import SHIPPED_UHC, SHIPPED_UHC_FOR, shipped_policies
from kinpoly.estimate import EstimateConfig, StreamingEstimator, estimate_sequence_inputs, stream
from kinpoly.kin import fast as kin_fast
from kinpoly.kin.networks import StepPolicy
from kinpoly.kin.supervised import load_policies
from kinpoly.rl.fast import GaussianMean
from kinpoly.rl.networks import GaussianPolicy
from kinpoly.scene.objects import for_object_class
from kinpoly.scene.sequence import load_sequence
from kinpoly.sim.simulator import DEFAULT_CONTACT_MARGIN, HumanoidSim, contact_physics
from kinpoly.uhc import fast as uhc_fast
from kinpoly.uhc.evaluate import load_controller

ROOT = Path(__file__).resolve().parents[1]

#: (label, owner, attribute) of each timed stage per path; a label's leading spaces mark nesting
STAGES = {
    "fast": [
        ("T_AC (kin.fast.context)", kin_fast, "context"),
        ("pi_step (GRU + MLP)", kin_fast.StepPolicyMean, "__call__"),
        ("T_finite", kin_fast, "t_finite"),
        ("target velocity", kin_fast, "forward_difference"),
        ("target FK (mj_kinematics)", uhc_fast.BodyKinematics, "__call__"),
        ("controller", uhc_fast, "control"),
        ("  observation", uhc_fast, "observation"),
        ("  MCP forward", GaussianMean, "__call__"),
    ],
    "torch": [
        ("T_AC (kin.context.context)", est, "context"),
        ("pi_step (GRU + MLP)", StepPolicy, "mean"),
        ("T_finite", est, "t_finite"),
        ("target velocity", est, "forward_differences"),
        ("target FK (torch)", est, "forward_kinematics"),
        ("controller", est, "control"),
        ("  observation", uhc_evaluate, "observation"),
        ("  MCP forward", GaussianPolicy, "mean"),
    ],
}
COMMON = [
    ("sim body read-back (+ mj_fwdPosition)", HumanoidSim, "body_positions"),
    ("sim body read-back (+ mj_fwdPosition)", HumanoidSim, "body_quaternions"),
    ("physics (HumanoidSim.step)", HumanoidSim, "step"),
    ("fail-safe reset (HumanoidSim.reset)", HumanoidSim, "reset"),
    ("record (object pose, contacts)", est.StreamingEstimator, "_record"),
]


def run(init, step, controller, inputs: dict, fast: bool, retries: int = 0,
        margin: float = DEFAULT_CONTACT_MARGIN):
    """``estimate`` by one path: its result and the loop's CPU seconds (the estimator is built first,
    outside both clocks, as ``EstimateResult.seconds`` leaves it out)."""
    estimator = StreamingEstimator(init, step, controller, inputs["object_class"], inputs["object_size"],
                                   EstimateConfig(fast=fast, retries=retries, contact_margin=margin))
    cpu = time.process_time()
    result = stream(estimator, inputs["camera"], inputs["object_pose"])
    return result, time.process_time() - cpu


def physics_fps(seq, kin_qpos: np.ndarray, margin: float) -> tuple[float, float]:
    """Frames per wall and per CPU second of the physics alone, driven to the loop's kinematic poses, with the
    loop's contacts."""
    sim = HumanoidSim(objects=() if not seq.object_class else (seq.scene_object(),),
                      config=contact_physics(None, margin))
    sim.reset(kin_qpos[0])
    start, cpu = time.perf_counter(), time.process_time()
    for q in kin_qpos[1:]:
        sim.step(q[7:])
    frames = len(kin_qpos) - 1
    return frames / (time.perf_counter() - start), frames / (time.process_time() - cpu)


def breakdown(init, step, controller, inputs: dict, fast: bool, margin: float) -> dict[str, float]:
    """CPU ms per frame by stage (one run with every stage's callable wrapped in a CPU-time timer)."""
    totals: dict[str, float] = defaultdict(float)

    def timed(label, fn):
        def wrapper(*args, **kwargs):
            start = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                totals[label] += time.process_time() - start
        return wrapper

    with contextlib.ExitStack() as stack:
        for label, owner, name in STAGES["fast" if fast else "torch"] + COMMON:
            stack.enter_context(mock.patch.object(owner, name, timed(label, getattr(owner, name))))
        result, cpu_seconds = run(init, step, controller, inputs, fast, margin=margin)
    frames = result.num_frames
    out = {label: 1e3 * totals[label] / frames for label, _, _ in STAGES["fast" if fast else "torch"] + COMMON}
    top = sum(v for k, v in out.items() if not k.startswith(" "))
    out["other (loop glue, pi_init, model build)"] = 1e3 * cpu_seconds / frames - top
    out["total"] = 1e3 * cpu_seconds / frames
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequence", default=str(ROOT / "src" / "kinpoly" / "data" / "demo_avoid.npz"))
    parser.add_argument("--kin", default=None, help="the kinematic policy (default: the shipped one for the "
                        "sequence's scene, as kinpoly estimate)")
    parser.add_argument("--uhc", default=None, help="the controller (default: the shipped one for the scene)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--breakdown", action="store_true")
    parser.add_argument("--retries", type=int, default=0,
                        help="also time the fast path with EstimateConfig(retries=N) (ours; its per-frame "
                             "snapshots cost even when nothing fails)")
    parser.add_argument("--contact-margin", type=float, default=DEFAULT_CONTACT_MARGIN,
                        help="the humanoid's contact margin (m), as `kinpoly estimate --contact-margin` (default: "
                             "the loop's)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    seq = load_sequence(args.sequence)
    kin = args.kin or for_object_class(shipped_policies(), seq.object_class)
    uhc = args.uhc or for_object_class({None: SHIPPED_UHC, **SHIPPED_UHC_FOR}, seq.object_class)
    init, step, _ = load_policies(kin)
    controller = load_controller(uhc)
    inputs = estimate_sequence_inputs(seq)
    paths = ("fast", "torch") + (("fast_retries",) if args.retries else ())
    fps: dict[str, list[float]] = {name: [] for p in paths for name in (p, f"{p}_cpu")}
    fps.update(physics=[], physics_cpu=[])
    resets, retried = {}, {}
    for _ in range(args.repeats):
        for name in paths:
            result, cpu_seconds = run(init, step, controller, inputs, fast=name != "torch",
                                      retries=args.retries if name == "fast_retries" else 0,
                                      margin=args.contact_margin)
            fps[name].append(result.fps)
            fps[f"{name}_cpu"].append(result.num_frames / cpu_seconds)
            resets[name], retried[name] = len(result.resets), len(result.retried)
        wall, cpu = physics_fps(seq, result.kin_qpos, args.contact_margin)
        fps["physics"].append(wall)
        fps["physics_cpu"].append(cpu)
    med = {k: float(np.median(v)) for k, v in fps.items()}
    out = {"sequence": seq.name, "frames": seq.num_frames, "contact_margin": args.contact_margin,
           "kin": Path(kin).name, "controller": Path(uhc).name,
           "fast_fps": round(med["fast"], 1), "torch_fps": round(med["torch"], 1),
           "fast_over_torch": round(med["fast"] / med["torch"], 2), "physics_only_fps": round(med["physics"], 1),
           # frames per CPU second of the loop: what a shared, time-sliced core does not inflate
           "fast_fps_cpu": round(med["fast_cpu"], 1), "torch_fps_cpu": round(med["torch_cpu"], 1),
           "physics_only_fps_cpu": round(med["physics_cpu"], 1),
           "paper_fps": 50, "resets_fast": resets["fast"], "resets_torch": resets["torch"],
           "runs_fps": {k: [round(x, 1) for x in v] for k, v in fps.items()}}
    if args.retries:
        out.update(retries=args.retries, fast_retries_fps=round(med["fast_retries"], 1),
                   fast_retries_fps_cpu=round(med["fast_retries_cpu"], 1), resets_fast_retries=resets["fast_retries"],
                   retried_fast_retries=retried["fast_retries"])
    if args.breakdown:
        out["ms_per_frame"] = {name: {k: round(v, 3) for k, v in breakdown(
            init, step, controller, inputs, name == "fast", args.contact_margin).items()} for name in ("fast", "torch")}
    if args.json:
        print(json.dumps(out))
        return
    for k, v in out.items():
        if k != "ms_per_frame":
            print(f"{k:>18}: {v}")
    for name, stages in out.get("ms_per_frame", {}).items():
        print(f"\n{name} path, CPU ms per frame:")
        for k, v in stages.items():
            print(f"  {k:<42} {v:7.3f}")


if __name__ == "__main__":
    main()
