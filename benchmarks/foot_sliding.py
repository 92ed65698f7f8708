"""Why a simulated walk slides its feet more than its reference (FS, ``metrics.foot_sliding_mm``).

For each clip: a controller (default: the model-based teacher) imitates it from its first frame, and for
the reference and the simulated motion it prints FS, the fraction of frame pairs whose feet count as
planted (the larger toe height of the two frames under 1 cm), the median lowest-toe height, the deepest
toe below the floor, and the share of FS from frame pairs where the foot moves more than 1 cm (lift-off
and landing rather than a planted foot creeping).

Run: ``python benchmarks/foot_sliding.py [CLIP ...] [--checkpoint CKPT|expert] [--json]`` (default clip:
a held-out Bandai walk under ``../shared/data/bandai``).

With ``--sequences DIR`` (no simulation): where the ground truth of a split's egocentric sequences puts its
standing feet, per action: over the frames where a foot's toe moves less than 1 cm, the median height of
that foot's lowest point (its ankle and toe geoms) and the share of those frames where it is more than
1 cm above the floor, with the truth's FS (a foot that hovers while it stands is weighed less by FS's
``2 - 2^(h/H)``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from kinpoly.evaluation import evaluation_files
from kinpoly.humanoid.fk import geom_lowest_z
from kinpoly.humanoid.skeleton import MUJOCO_NAMES
from kinpoly.metrics.physics import foot_sliding_mm, foot_sliding_terms
from kinpoly.motion.io import load_motion
from kinpoly.scene.sequence import load_sequence
from kinpoly.sim.replay import TOES, toe_positions
from kinpoly.uhc.evaluate import evaluate_clip, load_controller

ANKLES = (MUJOCO_NAMES.index("L_Ankle"), MUJOCO_NAMES.index("R_Ankle"))

DEFAULT_CLIP = (Path(__file__).resolve().parents[1].parent / "shared" / "data" / "bandai" / "dataset-1"
                / "dataset-1_walk_happy_001.bvh")


def _feet(clip) -> dict:
    p = toe_positions(clip)
    d = np.linalg.norm(p[1:, :, :2] - p[:-1, :, :2], axis=-1)
    h = np.maximum(np.maximum(p[1:, :, 2], p[:-1, :, 2]), 0.0)
    contribution = foot_sliding_terms(p)
    return {"fs_mm": round(foot_sliding_mm(p), 2), "planted_fraction": round(float((h < 0.01).mean()), 3),
            "median_toe_height_mm": round(float(np.median(p[..., 2])) * 1000, 1),
            "lowest_toe_mm": round(float(p[..., 2].min()) * 1000, 1),
            "fs_share_moving_over_1cm": round(float(contribution[d > 0.01].sum() / max(contribution.sum(), 1e-12)), 3)}


def _standing_feet(clip) -> tuple[np.ndarray, float]:
    """The lowest-point heights (m) of the feet over the frames where their toe moves under 1 cm, and FS."""
    pos, mats = clip.body_transforms()
    low = geom_lowest_z(pos, mats)
    foot = np.minimum(low[:, ANKLES], low[:, TOES])[1:]
    still = np.linalg.norm(pos[1:, TOES, :2] - pos[:-1, TOES, :2], axis=-1) < 0.01
    return foot[still], foot_sliding_mm(toe_positions(clip))


def standing_feet(data: str) -> dict:
    """Per action of the split ``data``: the truth's standing-foot heights (see the module docstring)."""
    heights, fs = {}, {}
    for path in evaluation_files(data):
        seq = load_sequence(path)
        h, f = _standing_feet(seq.clip())
        heights.setdefault(seq.action, []).append(h)
        fs.setdefault(seq.action, []).append(f)
    rows = {}
    for action in sorted(heights):
        h = np.concatenate(heights[action])
        rows[action] = {"sequences": len(fs[action]), "standing_foot_median_mm": round(float(np.median(h)) * 1000, 1),
                        "standing_over_1cm": round(float((h > 0.01).mean()), 3),
                        "truth_fs_mm": round(float(np.mean(fs[action])), 2)}
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("clips", nargs="*", default=[str(DEFAULT_CLIP)])
    ap.add_argument("--checkpoint", default="expert", help="controller checkpoint or 'expert' (default)")
    ap.add_argument("--sequences", help="instead: the standing feet of this split's ground truth, per action")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.sequences:
        rows = standing_feet(args.sequences)
        if args.json:
            print(json.dumps({"sequences": args.sequences, "actions": rows}))
        else:
            for action, r in rows.items():
                print(f"{action}: " + ", ".join(f"{k} {v}" for k, v in r.items()))
        return
    torch.set_num_threads(1)
    controller = load_controller(args.checkpoint)
    rows = []
    for path in args.clips:
        if not Path(path).is_file():
            raise SystemExit(f"{path}: no such clip (the shared data folder is absent?)")
        clip = load_motion(path)
        result = evaluate_clip(controller, clip)
        rows.append({"clip": Path(path).name, "success": result.success, "mpjpe_mm": round(result.mpjpe_mm, 1),
                     "reference": _feet(clip), "simulated": _feet(result.simulated)})
    if args.json:
        print(json.dumps({"controller": args.checkpoint, "clips": rows}))
        return
    for r in rows:
        print(f"{r['clip']}: success {r['success']}, MPJPE {r['mpjpe_mm']} mm")
        for side in ("reference", "simulated"):
            print(f"  {side:9s} " + ", ".join(f"{k} {v}" for k, v in r[side].items()))


if __name__ == "__main__":
    main()
