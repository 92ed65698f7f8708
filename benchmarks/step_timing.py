"""When the closed loop's step-ups rise, against when the truth's do and when the sequence ends.

The step rule of S_inter asks the simulated root to rise 10 cm above its first height (and a foot on the
box) before the sequence ends. For every step-up sequence of ``--data`` the shipped Kin_poly loop (as
``kinpoly eval`` runs it: the shipped policy and per-scene controllers) runs ``--repeats`` times, and each
run gives: the frame the truth's root first stands 10 cm up, the frame the simulated one does (None:
never), the simulated rise at the last frame and how fast it still climbed over the last 0.1 s. The
summary: the loop's lag behind the truth over the runs that rose, the sequences' slack (frames after the
truth rose), and the runs that never rose with how many of them were still climbing at the end.

Run: ``python benchmarks/step_timing.py --data EGO/val/step [--checkpoint CKPT] [--repeats 3] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import torch

from kinpoly.cli.main import shipped_controllers, shipped_policies
from kinpoly.evaluation import RISING_SPEED, end_climb, evaluation_files, method_runner, rise_frame
from kinpoly.scene.sequence import load_sequence


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="a folder of egocentric sequences; its step-ups are used")
    ap.add_argument("--checkpoint", default=None, help="one kinematic policy for every scene (default: the shipped "
                    "ones, as kinpoly eval)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    run = method_runner("kin_poly", args.checkpoint or shipped_policies(), shipped_controllers(None))
    rows = []
    for path in evaluation_files(args.data, None):
        seq = load_sequence(path)
        if seq.action != "step":
            continue
        truth = rise_frame(seq.qpos[:, 2])
        for repeat in range(args.repeats):
            sim = run(seq, repeat).sim_qpos[:, 2]
            rows.append({"sequence": seq.name, "repeat": repeat, "frames": seq.num_frames, "truth_rose": truth,
                         "sim_rose": rise_frame(sim), "rise_at_end_m": round(float(sim[-1] - sim[0]), 3),
                         "rising_m_per_s": round(end_climb(sim, seq.fps), 3)})
    if not rows:
        print(f"{args.data}: no step-up sequences", file=sys.stderr)
        return 2
    risen = [r for r in rows if r["sim_rose"] is not None and r["truth_rose"] is not None]
    never = [r for r in rows if r["sim_rose"] is None]
    lag = [r["sim_rose"] - r["truth_rose"] for r in risen]
    slack = [r["frames"] - r["truth_rose"] for r in rows if r["truth_rose"] is not None]
    summary = {"runs": len(rows), "rose": len(risen), "never_rose": len(never),
               "never_rose_still_climbing": sum(r["rising_m_per_s"] > RISING_SPEED for r in never),
               "lag_frames_median": float(np.median(lag)) if lag else None,
               "lag_frames_p90": round(float(np.percentile(lag, 90)), 1) if lag else None,
               "slack_frames_median": float(np.median(slack)), "slack_frames_min": int(min(slack)),
               "slack_frames_max": int(max(slack)),
               "never_rose_rise_at_end_m_median": round(float(np.median([r["rise_at_end_m"] for r in never])), 3) if never else None}
    if args.json:
        print(json.dumps({"summary": summary, "rows": rows}))
        return 0
    print(f"kin_poly on the step-ups of {args.data}: {len(rows)} runs ({args.repeats} per sequence)")
    print(f"the loop's 10-cm rise after the truth's (runs that rose, {len(risen)}): median {summary['lag_frames_median']} "
          f"frames, 90th percentile {summary['lag_frames_p90']}")
    print(f"frames each sequence runs on after the truth rose: median {summary['slack_frames_median']} "
          f"(min {summary['slack_frames_min']}, max {summary['slack_frames_max']})")
    print(f"never rose: {len(never)}, of them still climbing at the end (> {RISING_SPEED} m/s): "
          f"{summary['never_rose_still_climbing']}, median rise at the end "
          f"{summary['never_rose_rise_at_end_m_median']} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
