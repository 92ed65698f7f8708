"""Physical plausibility of the motion data itself: kinematic replay of every shared clip.

For each Bandai BVH and SAMP clip (retargeted onto our humanoid), replay it pose by pose (no dynamics) and
measure foot sliding (FS, mm) and penetration into the floor (PT, mm) with ``kinpoly.sim.replay``; print
the mean over clips per set and per Bandai content, and one JSON line. The paper reports FS 2.0 mm and
PT 7.2 mm for its own MoCap data.

Run: ``python benchmarks/replay_plausibility.py [--data ../shared/data] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from kinpoly.motion.io import load_motion
from kinpoly.metrics.plausibility import replay_plausibility

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def _content(path: Path) -> str:
    parts = path.stem.split("_")
    return parts[1] if len(parts) >= 4 else "?"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--json", action="store_true", help="print only the JSON line")
    args = ap.parse_args()
    if not args.data.is_dir():
        print(f"data folder {args.data} not found (pass --data)", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    sets = {"bandai": sorted((args.data / "bandai").rglob("*.bvh")),
            "samp": sorted((args.data / "samp").glob("*.npz"))}
    out: dict = {}
    start = time.perf_counter()
    for name, files in sets.items():
        fs, pt, frames = [], [], 0
        by_content = defaultdict(lambda: ([], []))
        for path in files:
            result = replay_plausibility(load_motion(path))
            fs.append(result["fs_mm"])
            pt.append(result["pt_mm"])
            frames += result["frames"]
            if name == "bandai":
                by_content[_content(path)][0].append(result["fs_mm"])
                by_content[_content(path)][1].append(result["pt_mm"])
        out[name] = {"clips": len(files), "frames": frames, "fs_mm": round(float(np.mean(fs)), 3),
                     "pt_mm": round(float(np.mean(pt)), 3), "fs_mm_median": round(float(np.median(fs)), 3)}
        if name == "bandai":
            out[name]["by_content"] = {c: {"clips": len(v[0]), "fs_mm": round(float(np.mean(v[0])), 3),
                                           "pt_mm": round(float(np.mean(v[1])), 3)}
                                       for c, v in sorted(by_content.items())}
    out["seconds"] = round(time.perf_counter() - start, 1)
    if not args.json:
        print("kinematic replay of the shared data (mean over clips; paper's MoCap: FS 2.0 mm, PT 7.2 mm)")
        print(f"{'set':<22} {'clips':>5} {'frames':>7} {'FS mm':>7} {'(median)':>8} {'PT mm':>7}")
        for name in sets:
            r = out[name]
            print(f"{name:<22} {r['clips']:>5} {r['frames']:>7} {r['fs_mm']:>7.2f} {r['fs_mm_median']:>8.2f} "
                  f"{r['pt_mm']:>7.2f}")
        for c, r in out["bandai"]["by_content"].items():
            print(f"  bandai {c:<15} {r['clips']:>5} {'':>7} {r['fs_mm']:>7.2f} {'':>8} {r['pt_mm']:>7.2f}")
        print(f"({out['seconds']} s)")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
