"""Speed of the causal closed loop of ``kinpoly estimate`` on one core, beside the physics alone.

For one egocentric sequence (default: the demo's, ``src/kinpoly/data/demo_avoid.npz``) it times
``kinpoly.estimate.estimate`` (pi_init, then per frame: T_AC -> pi_step -> T_finite -> controller
observation -> controller -> 15 physics substeps -> fail-safe check) and, for the same number of frames,
the physics alone (``HumanoidSim.step`` with the kinematic targets the loop produced, no networks).
torch and MuJoCo run on one thread. Medians of ``--repeats``; the paper's 50 FPS is printed beside.

Run: ``python benchmarks/estimate_fps.py [--sequence SEQ.npz] [--kin CKPT] [--uhc CKPT] [--repeats 3] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from kinpoly.estimate import estimate, estimate_sequence_inputs
from kinpoly.kin.supervised import load_policies
from kinpoly.scene.sequence import load_sequence
from kinpoly.sim.simulator import HumanoidSim
from kinpoly.uhc.evaluate import load_controller

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequence", default=str(ROOT / "src" / "kinpoly" / "data" / "demo_avoid.npz"))
    parser.add_argument("--kin", default=str(ROOT / "checkpoints" / "kin" / "kin_sl.pt"))
    parser.add_argument("--uhc", default=str(ROOT / "checkpoints" / "uhc" / "uhc_mcp.pt"))
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    seq = load_sequence(args.sequence)
    init, step, _ = load_policies(args.kin)
    controller = load_controller(args.uhc)
    loop, physics = [], []
    for _ in range(args.repeats):
        result = estimate(init, step, controller, **estimate_sequence_inputs(seq))
        loop.append(result.fps)
        sim = HumanoidSim(objects=() if not seq.object_class else (seq.scene_object(),))
        sim.reset(result.kin_qpos[0])
        start = time.perf_counter()
        for q in result.kin_qpos[1:]:
            sim.step(q[7:])
        physics.append((len(result.kin_qpos) - 1) / (time.perf_counter() - start))
    out = {"sequence": seq.name, "frames": seq.num_frames, "closed_loop_fps": round(float(np.median(loop)), 1),
           "physics_only_fps": round(float(np.median(physics)), 1), "paper_fps": 50,
           "controller": Path(args.uhc).name, "resets": len(result.resets)}
    if args.json:
        print(json.dumps(out))
        return
    for k, v in out.items():
        print(f"{k:>18}: {v}")


if __name__ == "__main__":
    main()
