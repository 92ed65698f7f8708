"""Which way the controller's training clips face: a histogram of the root's heading over their frames.

The paper's controller observation has world-frame terms, so a learned controller tracks a motion best
at the headings its training clips had. ``EstimateConfig.sim_heading`` (ours) turns the estimator's
simulation frame so that the first camera frame heads one chosen way; this prints where that should be:
the share of training frames (every ``--every``-th frame of the train split ``kinpoly uhc distill``
uses: every Bandai style but ``happy`` and ``youthful``) per heading bin, the most common bin first.

Run: ``python benchmarks/clip_headings.py [--data ../shared/data/bandai] [--bins 36] [--every 10] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from kinpoly.geometry.fast import quat_yaw
from kinpoly.motion.library import MotionLibrary

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "bandai"))
    p.add_argument("--test", default="happy,youthful", help="held-out styles (not counted)")
    p.add_argument("--bins", type=int, default=36)
    p.add_argument("--every", type=int, default=10, help="count every k-th frame")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    if not Path(args.data).is_dir():
        raise SystemExit(f"{args.data}: not a folder (the shared Bandai data; see the README's Data section)")
    lib = MotionLibrary(args.data).index()
    train, _ = lib.split("style", args.test.split(","))
    yaws = np.degrees([quat_yaw(q) for e in train for q in lib.load(e.path).qpos[::args.every, 3:7]])
    counts, edges = np.histogram(yaws, bins=args.bins, range=(-180.0, 180.0))
    rows = [{"from_deg": round(float(a), 1), "to_deg": round(float(b), 1), "share": round(float(c) / len(yaws), 4)}
            for a, b, c in zip(edges[:-1], edges[1:], counts)]
    rows.sort(key=lambda r: -r["share"])
    # the circular mean of the frames in the most common bin
    top = rows[0]
    inside = np.radians(yaws[(yaws >= top["from_deg"]) & (yaws < top["to_deg"])])
    mode = math.degrees(math.atan2(np.sin(inside).mean(), np.cos(inside).mean()))
    out = {"clips": len(train), "frames": len(yaws), "mode_bin_mean_deg": round(mode, 2), "bins": rows}
    if args.json:
        print(json.dumps(out))
        return
    print(f"{out['clips']} clips, {out['frames']} frames; mean heading inside the most common bin: {mode:.1f} deg")
    for r in rows[:8]:
        print(f"  [{r['from_deg']:7.1f}, {r['to_deg']:7.1f}) deg  {100 * r['share']:5.1f}%")


if __name__ == "__main__":
    main()
