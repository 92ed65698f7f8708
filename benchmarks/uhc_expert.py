"""The model-based teacher (``kinpoly.uhc.expert``) and, optionally, a learned controller on the held-out
Bandai styles: success, MPJPE, E_acc, residual force, and frames/s on one thread.

Reads ``../shared/data/bandai`` (or ``--data``); the split is the training CLI's default (styles happy and
youthful held out). ``--clips N`` evaluates a fixed random subset (seed 0) instead of all 111;
``--checkpoint CKPT`` adds that controller's row on the same clips.

Run: ``python benchmarks/uhc_expert.py [--clips 30] [--checkpoint checkpoints/uhc/uhc_mcp.pt] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from kinpoly.motion.library import MotionLibrary
from kinpoly.uhc.evaluate import evaluate_clip, load_policy, summarize
from kinpoly.uhc.expert import ComputedTorqueExpert

DEFAULT_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "bandai"


def _row(name: str, controller, clips) -> dict:
    start = time.perf_counter()
    results = [evaluate_clip(controller, c) for c in clips]
    seconds = time.perf_counter() - start
    frames = sum(r.frames for r in results)
    return {"controller": name, **summarize(results), "frames_per_s": round(frames / seconds, 1),
            "median_residual_force": round(float(np.median([r.residual_force_mean for r in results])), 2)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=str(DEFAULT_DATA))
    parser.add_argument("--clips", type=int, default=None, help="a random subset of this many held-out clips")
    parser.add_argument("--checkpoint", default=None, help="also evaluate this controller")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    lib = MotionLibrary(args.data).index()
    _, test = lib.split("style", ["happy", "youthful"])
    if args.clips:
        test = [test[i] for i in sorted(np.random.default_rng(0).choice(len(test), args.clips, replace=False))]
    clips = [lib.load(e.path) for e in test]
    rows = [_row("expert", ComputedTorqueExpert(), clips)]
    if args.checkpoint:
        rows.append(_row(f"learned ({args.checkpoint})", load_policy(args.checkpoint), clips))
    if args.json:
        print(json.dumps({"clips": len(clips), "rows": rows}))
        return
    print(f"{len(clips)} held-out clips, {sum(c.num_frames for c in clips)} frames")
    keys = ["success_rate", "mpjpe_mm", "e_acc", "e_root", "residual_force_mean", "median_residual_force",
            "frames_per_s"]
    print("| controller | " + " | ".join(keys) + " |")
    for r in rows:
        print(f"| {r['controller']} | " + " | ".join(str(r[k]) for k in keys) + " |")


if __name__ == "__main__":
    main()
