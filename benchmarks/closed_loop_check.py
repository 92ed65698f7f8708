"""The trainers' closed-loop check (``kinpoly.kin.check``) of finished checkpoints, on more sequences.

``kinpoly kin train`` picks ``best.pt`` by this check on a handful of training sequences while it runs;
this script runs the same check afterwards on as many sequences as asked, for several checkpoints, so
one can see whether the check ranks checkpoints the way the test split does. Per checkpoint it prints
the fraction of sequences that succeed (S_inter), the mean MPJPE to the truth and the fail-safe resets
per sequence, and the seconds it took (``--retries``/``--retry-window``: the loop's retries, ours, to
choose their settings on training sequences; ``--sim-heading``: the simulation frame's heading, ours).
``--post``: the ``sl_post`` loop (pi_step reads its own poses;
for SL policies); default: the dynamics-regulated loop (pi_step reads the simulated pose).

Run: ``python benchmarks/closed_loop_check.py --data EGO_TRAIN [--sequences 48] [--post] [--uhc CKPT]
[--retries N [--retry-window W]] [--sim-heading DEG|none] CKPT ...`` (``--data``: a training split built from the shared data by ``kinpoly data synth``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from kinpoly.kin.check import check_sequences, closed_loop_check
from kinpoly.kin.supervised import load_policies
from kinpoly.scene.sequence import load_sequences
from kinpoly.sim.simulator import FALL_PELVIS_HEIGHT
from kinpoly.uhc.evaluate import load_controller

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoints", nargs="+", help="kinematic-policy checkpoints or run folders")
    p.add_argument("--data", required=True, help="folder of egocentric sequences (e.g. ego/train)")
    p.add_argument("--sequences", type=int, default=48, help="sequences of the check, spread over actions")
    p.add_argument("--post", action="store_true", help="the sl_post loop (for SL policies)")
    p.add_argument("--uhc", default=str(ROOT / "checkpoints" / "uhc" / "uhc_scene.pt"))
    p.add_argument("--failsafe", type=float, default=0.5, help="the fail-safe distance (m), as at test time")
    p.add_argument("--retries", type=int, default=0, help="the loop's retries (EstimateConfig.retries, ours)")
    p.add_argument("--retry-window", type=int, default=30, help="frames a retry goes back")
    p.add_argument("--sim-heading", default="none",
                   help="EstimateConfig.sim_heading (ours): degrees, or 'none' (the input's own frame, the default)")
    args = p.parse_args()
    torch.set_num_threads(1)
    heading = None if args.sim_heading.lower() == "none" else float(args.sim_heading)
    seqs = check_sequences(load_sequences(args.data), args.sequences)
    controller = load_controller(args.uhc)
    for ckpt in args.checkpoints:
        start = time.perf_counter()
        init, step, _ = load_policies(ckpt)
        row = closed_loop_check(init, step, controller, seqs, args.failsafe, FALL_PELVIS_HEIGHT,
                                regulated=not args.post, retries=args.retries, retry_window=args.retry_window,
                                sim_heading=heading)
        print(json.dumps({"checkpoint": ckpt, "loop": "sl_post" if args.post else "kin_poly", "sequences": len(seqs),
                          "retries": args.retries, "retry_window": args.retry_window, "sim_heading": heading,
                          **row, "seconds": round(time.perf_counter() - start, 1)}), flush=True)


if __name__ == "__main__":
    main()
