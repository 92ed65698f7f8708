"""How far from the true object the closed loop's object placements are (``scene.tracking``).

For each sequence with an object in ``--data`` (a split built by ``kinpoly data synth``: detections
with the noise model's errors, which grow with distance), the horizontal distance (cm) from the true
object position to:

* ``first``: the first detection (``EstimateConfig(object_placement="first")``);
* ``average at start``: the distance-weighted average of the first ``K`` detections (where the loop
  starts: ``pi_init``'s frames, ``--init-frames``, 30 by default);
* ``average on arrival`` / ``latest on arrival``: that average, and the newest detection alone, at the
  frame the wearer arrives - the truth's pelvis first within ``--near`` m (horizontally) of the object,
  never before the start; the loop keeps placing the object there until first touched.

Medians per action over sequences. Run: ``python benchmarks/object_placement.py --data EGO/val
[--near 0.8] [--init-frames 30] [--distance-scale 2] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from kinpoly.scene.sequence import load_sequence, sequence_files
from kinpoly.scene.tracking import DISTANCE_SCALE, running_average

COLUMNS = ("first", "average at start", "average on arrival", "latest on arrival")


def placement_errors(seq, near: float, init_frames: int, distance_scale: float) -> dict:
    """The four distances (cm) of one sequence (module doc) and the arrival frame."""
    det, truth, cam = seq.object_pose_input, seq.object_pose, seq.head_pose_input
    average = running_average(det, cam, distance_scale)
    start = min(init_frames, seq.num_frames) - 1
    close = np.flatnonzero(np.linalg.norm(seq.qpos[:, :2] - truth[:, :2], axis=1) < near)
    arrive = max(start, int(close[0]) if len(close) else seq.num_frames - 1)
    err = lambda est, t: 100.0 * float(np.linalg.norm(est[:2] - truth[t, :2]))  # noqa: E731
    return {"first": err(det[0], 0), "average at start": err(average[start], start),
            "average on arrival": err(average[arrive], arrive), "latest on arrival": err(det[arrive], arrive),
            "arrival_frame": arrive}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="a folder of egocentric sequences (e.g. ego/val)")
    ap.add_argument("--near", type=float, default=0.8, help="arrival: the truth's pelvis this close (m)")
    ap.add_argument("--init-frames", type=int, default=30, help="the frames pi_init reads before the start")
    ap.add_argument("--distance-scale", type=float, default=DISTANCE_SCALE,
                    help="the average's distance weights, as estimate --object-distance-scale (inf: uniform)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows: dict[str, list[dict]] = {}
    for path in sequence_files(args.data):
        seq = load_sequence(path)
        if seq.object_class:
            rows.setdefault(seq.action, []).append(placement_errors(seq, args.near, args.init_frames, args.distance_scale))
    out = {action: {"sequences": len(r), **{c: round(float(np.median([x[c] for x in r])), 1) for c in COLUMNS},
                    "arrival_frame": int(np.median([x["arrival_frame"] for x in r]))}
           for action, r in sorted(rows.items())}
    if args.json:
        json.dump(out, sys.stdout, indent=1)
        print()
        return 0
    print(f"median horizontal distance (cm) from the true object, {args.data}")
    print("| action | sequences | " + " | ".join(COLUMNS) + " | arrival frame |")
    print("|---" * (len(COLUMNS) + 3) + "|")
    for action, r in out.items():
        print(f"| {action} | {r['sequences']} | " + " | ".join(f"{r[c]:.1f}" for c in COLUMNS)
              + f" | {r['arrival_frame']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
