"""How well the controller tracks each method's *kinematic* estimate, open loop (no feedback to the policy).

The closed loop (``kinpoly.estimate``) can only be as good as the controller's tracking of the kinematic
policy's targets. This isolates that: for each test sequence without a movable object (loco, avoid; the
obstacle is simulated), each source motion - the ground truth, the SL kinematic policy's own rollout
(``kin_sl``) and PoseReg's per-frame estimate - is given to the controller as a reference clip
(``uhc.evaluate.evaluate_clip``). Per source it prints the medians over sequences of: the source's MPJPE
against the ground truth, the controller's tracking error of the source (MPJPE, mm), the simulated
root's orientation error against the source (degrees), the simulated root's rotation per frame (degrees;
the ground truth turns ~2 per frame), the success rate, and the source's lowest body point per frame
(10th and 90th percentile, mm: the ground truth's stays within a couple of cm of the floor).

Run: ``python benchmarks/trackability.py [--data EGO_TEST] [--uhc CKPT] [--sl NAME=CKPT ...] [--limit N]
[--json]`` (``--data``: a test split built from the shared data by ``kinpoly data synth``; ``--sl``: more
supervised kinematic policies as sources, e.g. a run folder).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from kinpoly.evaluation import method_runner
from kinpoly.geometry import rotations as rot
from kinpoly.metrics import mpjpe_mm
from kinpoly.motion.clip import MotionClip
from kinpoly.scene.sequence import load_sequence, sequence_files
from kinpoly.uhc.evaluate import evaluate_clip, load_controller
from kinpoly.uhc.fast import controller_mean

ROOT = Path(__file__).resolve().parents[1]
SOURCES = {"kin_sl": ROOT / "checkpoints" / "kin" / "kin_sl.pt", "posereg": ROOT / "checkpoints" / "baselines" / "posereg.pt"}


def _root_angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-frame angle (degrees) between the root orientations of two qpos arrays (T, 76)."""
    return np.degrees(rot.quat_angle_between(a[:, 3:7], b[:, 3:7]))


def _summary(rows: list[dict]) -> dict:
    """Medians over sequences (the success rate: the mean)."""
    return {key: round(float(np.mean([r[key] for r in rows])), 2) if key == "success"
            else round(float(np.median([r[key] for r in rows])), 1) for key in rows[0]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="a folder of egocentric test sequences (e.g. ego/test)")
    ap.add_argument("--uhc", default=str(ROOT / "checkpoints" / "uhc" / "uhc_scene.pt"))
    ap.add_argument("--sl", action="append", default=[], metavar="NAME=CKPT",
                    help="one more source: a supervised kinematic policy (checkpoint or run folder)")
    ap.add_argument("--limit", type=int, default=None, help="at most this many sequences")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    controller = controller_mean(load_controller(args.uhc))
    runners = {name: method_runner(name, path) for name, path in SOURCES.items()}
    for item in args.sl:
        name, _, path = item.partition("=")
        if not path or name in runners or name == "ground_truth":
            ap.error(f"--sl {item!r}: expected a new NAME=CKPT")
        runners[name] = method_runner("kin_sl", path)
    seqs = [s for s in map(load_sequence, sequence_files(args.data)) if s.action in ("loco", "avoid")][:args.limit]
    rows: dict[str, list[dict]] = {"ground_truth": [], **{name: [] for name in runners}}
    for seq in seqs:
        gt_joints = seq.clip().joint_positions()
        sources = {"ground_truth": seq.qpos, **{name: run(seq).sim_qpos for name, run in runners.items()}}
        obj = seq.scene_object()
        for name, qpos in sources.items():
            ref = MotionClip(qpos, fps=seq.fps)
            result = evaluate_clip(controller, ref, objects=() if obj is None else (obj,))
            sim = result.simulated.qpos
            low = ref.lowest_z() * 1000.0  # mm
            rows[name].append({"source_mpjpe_mm": mpjpe_mm(ref.joint_positions(), gt_joints),
                               "tracking_mpjpe_mm": result.mpjpe_mm,
                               "root_angle_deg": float(_root_angle_deg(sim, qpos).mean()),
                               "root_turn_per_frame_deg": float(_root_angle_deg(sim[1:], sim[:-1]).mean()),
                               "success": float(result.success),
                               "lowest_p10_mm": float(np.percentile(low, 10)), "lowest_p90_mm": float(np.percentile(low, 90))})
    out = {"sequences": len(seqs), "controller": args.uhc, "sources": {name: _summary(rs) for name, rs in rows.items()}}
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"controller {args.uhc} tracking each source open loop, {len(seqs)} loco/avoid sequences "
          "(medians; success: mean)")
    keys = list(next(iter(out["sources"].values())))
    print("| source | " + " | ".join(keys) + " |")
    print("|---|" + "---|" * len(keys))
    for name, row in out["sources"].items():
        print(f"| {name} | " + " | ".join(str(row[k]) for k in keys) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
