"""What the swing-foot clearance of retargeting (``kinpoly.motion.clearance``) does to the dynamics.

Each Bandai locomotion clip is retargeted twice, without the clearance edit (``clearance=0``, the
retargeting before 2026-12-18) and with the default, and the model-based teacher (``uhc/expert.py``)
imitates both from the first frame. It prints, per version, the clips tracked to the end, the mean and
median over clips of the mean residual root force (the "hand of god" a reference needs), and the mean
MPJPE; and how far the edit moved the clips (frames edited, largest lift).

Run: ``python benchmarks/swing_clearance.py [--data ../shared/data/bandai] [--every 6] [--json]``
(every 6th locomotion clip of both datasets, sorted by path: 49 clips).
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

from kinpoly.motion.bvh import read_bvh
from kinpoly.motion.clearance import SWING_CLEARANCE_M
from kinpoly.motion.retarget import retarget_bvh
from kinpoly.uhc.evaluate import evaluate_clip, load_controller

ROOT = Path(__file__).resolve().parents[1]
LOCOMOTION = re.compile(r"_(walk|run|dash)")  # as benchmarks/uhc_validation.py


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "bandai"))
    p.add_argument("--every", type=int, default=6, help="every k-th locomotion clip")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    files = [f for f in sorted(Path(args.data).glob("dataset-*/*.bvh")) if LOCOMOTION.search(f.stem)][::args.every]
    if not files:
        raise SystemExit(f"{args.data}: no Bandai locomotion clips (dataset-*/*_walk*_*.bvh)")
    teacher = load_controller("expert")
    rows = []
    for f in files:
        motion = read_bvh(f)
        row = {"clip": f.stem, "frames": 0}
        for tag, margin in (("before", 0.0), ("after", SWING_CLEARANCE_M)):
            clip = retarget_bvh(motion, path=f, clearance=margin)
            r = evaluate_clip(teacher, clip)
            row[tag] = {"tracked": r.success, "residual_force_mean": round(r.residual_force_mean, 1),
                        "mpjpe_mm": round(r.mpjpe_mm, 1)}
            if margin > 0:
                row["edit"], row["frames"] = clip.meta["swing_clearance"], clip.num_frames
        rows.append(row)
        if not args.json:
            b, a = row["before"], row["after"]
            print(f"{f.stem:45s} residual {b['residual_force_mean']:6.1f} -> {a['residual_force_mean']:6.1f} N  "
                  f"MPJPE {b['mpjpe_mm']:5.1f} -> {a['mpjpe_mm']:5.1f} mm  lift {row['edit']['max_lift_mm']} mm", flush=True)
    summary = {}
    for tag in ("before", "after"):
        force = np.array([r[tag]["residual_force_mean"] for r in rows])
        summary[tag] = {"clips": len(rows), "tracked": int(sum(r[tag]["tracked"] for r in rows)),
                        "residual_force_mean": round(float(force.mean()), 1),
                        "residual_force_median": round(float(np.median(force)), 1),
                        "mpjpe_mm": round(float(np.mean([r[tag]["mpjpe_mm"] for r in rows])), 1)}
    summary["edited_frames_fraction"] = round(sum(r["edit"]["frames"] for r in rows) / sum(r["frames"] for r in rows), 3)
    if args.json:
        print(json.dumps({"rows": rows, "summary": summary}))
    else:
        for tag in ("before", "after"):
            s = summary[tag]
            print(f"{tag:6s}: tracked {s['tracked']}/{s['clips']}, residual root force mean {s['residual_force_mean']} N "
                  f"(median {s['residual_force_median']}), MPJPE {s['mpjpe_mm']} mm")
        print(f"frames edited: {summary['edited_frames_fraction']:.1%}")


if __name__ == "__main__":
    main()
