"""What MuJoCo's constraint solver costs: raw physics speed and trajectories under Newton, PGS and CG.

The humanoid's model uses MuJoCo's default solver, Newton (``opt.solver = mjSOL_NEWTON``), with the
implicit-fast integrator at 450 Hz. The constraint problem is convex, so every solver that converges
finds the same contact forces; they differ in cost. This prints, per solver:

* physics steps/s of the raw loop (``sim_throughput.py``'s workload: per control step ``ctrl = target``
  then ``mj_step(nstep=15)``; episodes of 1 s standing and 1 s of random "walking" PD targets, after
  which the humanoid has usually fallen; one thread), median of ``--repeats``, and the ratio to Newton;
* physics steps/s while replaying real walks (below), where the humanoid stays on its feet: the regime
  of a controller tracking locomotion;
* how far its trajectories drift from Newton's: the same PD targets replayed open loop (no controller
  feedback) from the first frame of each ``--clips`` real walk (Bandai BVH from ``--data``), the maximum
  over frames and clips of the largest qpos difference (m or rad) after 1, 2 and 4 s.

A closed loop (a learned controller on top) amplifies any difference, so a small open-loop drift does
not mean the same evaluation numbers: a controller trained with one solver must be re-evaluated with
another before it is switched.

Run: ``python benchmarks/solver_choice.py [--data ../shared/data/bandai] [--clips 4] [--repeats 3]
[--json]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import mujoco
import numpy as np

from kinpoly.motion.io import load_motion
from kinpoly.sim import CONTROL_SUBSTEPS, HumanoidSim

from sim_throughput import STEPS_PER_EPISODE, make_targets, time_raw

ROOT = Path(__file__).resolve().parents[1]
SOLVERS = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "pgs": mujoco.mjtSolver.mjSOL_PGS,
           "cg": mujoco.mjtSolver.mjSOL_CG}
CHECK_SECONDS = (1, 2, 4)


def replay(solver, clip) -> tuple[np.ndarray, float]:
    """(T, 76) qpos of ``clip``'s own poses as PD targets, open loop, from its first frame, and the
    physics steps/s it ran at."""
    sim = HumanoidSim()
    sim.model.opt.solver = solver
    sim.reset(clip.qpos[0], clip.qvel()[0])
    out = [sim.qpos]
    t0 = time.perf_counter()
    for t in range(1, clip.num_frames):
        qpos, _ = sim.step(clip.qpos[t, 7:], np.zeros(6))
        out.append(qpos)
    return np.array(out), (clip.num_frames - 1) * CONTROL_SUBSTEPS / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "bandai"))
    ap.add_argument("--clips", type=int, default=4, help="real walks to replay (the first in name order)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=16, help="raw-loop episodes per timed run")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    model = HumanoidSim().model
    targets = make_targets(64)
    speed: dict[str, list[float]] = {k: [] for k in SOLVERS}
    for _ in range(args.repeats):  # solvers interleaved so that drift in the machine's load hits all alike
        for name, solver in SOLVERS.items():
            model.opt.solver = solver
            wall, _ = time_raw(model, targets, args.episodes)
            speed[name].append(args.episodes * STEPS_PER_EPISODE * CONTROL_SUBSTEPS / wall)
    model.opt.solver = SOLVERS["newton"]

    walks = sorted(p for p in Path(args.data).glob("dataset-*/*_walk_*.bvh"))[:args.clips]
    drift: dict[str, dict[str, float]] = {k: {} for k in SOLVERS if k != "newton"}
    walking: dict[str, list[float]] = {k: [] for k in SOLVERS}
    if walks:
        clips = [load_motion(p) for p in walks]
        runs = {name: [replay(solver, c) for c in clips] for name, solver in SOLVERS.items()}
        for name, results in runs.items():
            walking[name] = [rate for _, rate in results]
        for name in drift:
            for seconds in CHECK_SECONDS:
                frames = seconds * 30
                diffs = [np.abs(q[:frames] - ref[:frames]).max()
                         for c, (q, _), (ref, _) in zip(clips, runs[name], runs["newton"]) if c.num_frames >= frames]
                drift[name][f"{seconds}s"] = float(max(diffs)) if diffs else float("nan")

    newton = statistics.median(speed["newton"])
    newton_walking = statistics.median(walking["newton"]) if walks else float("nan")

    def row(name: str) -> dict:
        walk = statistics.median(walking[name]) if walks else float("nan")
        return {"physics_steps_per_s": statistics.median(speed[name]),
                "ratio_to_newton": statistics.median(speed[name]) / newton,
                "walking_physics_steps_per_s": walk, "walking_ratio_to_newton": walk / newton_walking,
                "max_qpos_difference_to_newton": drift.get(name)}

    result = {"repeats": args.repeats, "clips": [p.name for p in walks], "solvers": {k: row(k) for k in SOLVERS}}
    if args.json:
        print(json.dumps(result))
        return
    print(f"raw mj_step, one thread, median of {args.repeats}; open-loop PD replay of {len(walks)} real walks")
    after = ", ".join(f"{s} s" for s in CHECK_SECONDS)
    print(f"{'solver':8s} {'steps/s':>9s} {'ratio':>6s} {'walking':>9s} {'ratio':>6s}  "
          f"max |qpos - Newton's| after {after}")
    for name, r in result["solvers"].items():
        d = r["max_qpos_difference_to_newton"]
        cells = "-" if d is None else ", ".join(f"{d[f'{s}s']:.1e}" for s in CHECK_SECONDS)
        print(f"{name:8s} {r['physics_steps_per_s']:9.0f} {r['ratio_to_newton']:6.2f} "
              f"{r['walking_physics_steps_per_s']:9.0f} {r['walking_ratio_to_newton']:6.2f}  {cells}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
