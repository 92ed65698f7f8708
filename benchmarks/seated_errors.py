"""Where a sit-down's pose error is: the seated frames against the standing ones, joint by joint.

For each sit-down of ``--data`` (a split built by ``kinpoly data synth``) a kinematic policy (``--kin``,
default the shipped ``kin_dyna_chair.pt``, the chair scenes' policy, ``cli.main.SHIPPED_KIN_FOR``) runs on
its own pose, no simulation (``kinpoly eval --methods kin_sl``'s kinematic replay), and each joint's
position in the root's own frame is compared with the truth's (the orientation of the root left out,
as ``benchmarks/loop_errors.py``'s ``local_mpjpe_mm``). A frame counts as seated where the truth's pelvis
is ``--drop`` metres (default 0.25) or more below its mean height over the first 10 frames. Prints, per
sequence, its frames, seated frames and the two means (mm); then over
all sit-downs each body's mean error, standing and seated, in MuJoCo body order. With ``--train DIR``
also the error of one constant pose on the same seated frames: the mean, joint by joint in the root's
frame, of the seated frames of DIR's sit-downs (what a camera trajectory tells of a seated body beyond
"seated", as a bound to compare the policy with), and the split's MPJPE if every sit-down's seated frames
were at the constant's error and every other frame exact (``mpjpe_floor_mm``: the mean over all the
split's sequences, each sit-down counting its seated fraction times that error, as ``kinpoly eval``
averages MPJPE over sequences).

Run: ``python benchmarks/seated_errors.py --data EGO/val [--kin CKPT] [--drop M] [--train EGO/train] [--json]``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from kinpoly.evaluation import evaluation_files, method_runner
from kinpoly.humanoid.skeleton import MUJOCO_NAMES
from kinpoly.motion.clip import MotionClip
from kinpoly.scene.sequence import load_sequence

from loop_errors import _local

KIN = Path(__file__).resolve().parents[1] / "checkpoints" / "kin" / "kin_dyna_chair.pt"  # the chair scenes' policy


def seated_mask(qpos: np.ndarray, drop: float) -> np.ndarray:
    """Frames (T,) where the pelvis is ``drop`` m or more below its mean height over the first 10."""
    return qpos[:, 2] < qpos[:10, 2].mean() - drop


def local_joints(qpos: np.ndarray) -> np.ndarray:
    """Joint positions (T, 24, 3) in each pose's own root frame."""
    return _local(qpos, MotionClip(qpos, fps=30).joint_positions())


def local_errors(pred: np.ndarray, truth_local: np.ndarray) -> np.ndarray:
    """Per-frame, per-body error (T, 24) in mm of ``pred``'s joints in its own root frame against
    ``truth_local`` (:func:`local_joints` of the truth)."""
    return np.linalg.norm(local_joints(pred) - truth_local, axis=-1) * 1000.0


def mean_seated_pose(data: str, drop: float) -> np.ndarray:
    """The mean (24, 3) over the seated frames of ``data``'s sit-downs of the joints in the root's frame."""
    frames = [local_joints(seq.qpos)[seated_mask(seq.qpos, drop)]
              for seq in map(load_sequence, evaluation_files(data)) if seq.action == "sit"]
    if not frames:
        raise SystemExit(f"error: {data}: no sit-down sequences")
    return np.concatenate(frames).mean(axis=0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--kin", default=str(KIN))
    ap.add_argument("--drop", type=float, default=0.25)
    ap.add_argument("--train", help="also a constant pose: the mean seated pose of this split's sit-downs")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    run = method_runner("kin_sl", args.kin)
    constant = None if args.train is None else mean_seated_pose(args.train, args.drop)
    rows, parts = [], {"standing": [], "seated": []}
    if constant is not None:
        parts["seated, a constant pose"] = []
    paths = evaluation_files(args.data)
    floor = []  # per sit-down: its seated fraction times the constant's error on its seated frames
    for path in paths:
        seq = load_sequence(path)
        if seq.action != "sit":
            continue
        truth_local = local_joints(seq.qpos)
        err = local_errors(run(seq).kin_qpos, truth_local)
        seated = seated_mask(seq.qpos, args.drop)
        parts["standing"].append(err[~seated])
        parts["seated"].append(err[seated])
        if constant is not None:
            const_err = np.linalg.norm(truth_local[seated] - constant, axis=-1) * 1000.0
            parts["seated, a constant pose"].append(const_err)
            floor.append(float(const_err.mean() * seated.mean()) if seated.any() else 0.0)
        rows.append({"sequence": seq.name, "frames": len(seated), "seated": int(seated.sum()),
                     "standing_mm": float(err[~seated].mean()) if (~seated).any() else None,
                     "seated_mm": float(err[seated].mean()) if seated.any() else None})
    if not rows:
        raise SystemExit(f"error: {args.data}: no sit-down sequences")
    bodies = {}
    for name, chunks in parts.items():
        frames = np.concatenate(chunks)
        bodies[name] = {"frames": len(frames), "mean_mm": float(frames.mean()) if len(frames) else None,
                        "per_body_mm": dict(zip(MUJOCO_NAMES, np.round(frames.mean(0), 1).tolist()))
                        if len(frames) else {}}
    mpjpe_floor = None if constant is None else sum(floor) / len(paths)
    if args.json:
        print(json.dumps({"data": args.data, "kin": args.kin, "drop_m": args.drop, "train": args.train,
                          "sequences": rows, "bodies": bodies, "mpjpe_floor_mm": mpjpe_floor}))
        return
    for r in rows:
        standing, seated = ("-" if v is None else f"{v:.0f}" for v in (r["standing_mm"], r["seated_mm"]))
        print(f"{r['sequence']:40s} frames {r['frames']:4d} seated {r['seated']:4d} "
              f"standing {standing} mm, seated {seated} mm")
    for name, b in bodies.items():
        mean = "-" if b["mean_mm"] is None else f"{b['mean_mm']:.1f}"
        print(f"{name}: {b['frames']} frames, mean {mean} mm")
        print("  " + ", ".join(f"{k} {v:.0f}" for k, v in b["per_body_mm"].items()))
    if mpjpe_floor is not None:
        print(f"the split's MPJPE with the seated frames at the constant's error and every other frame exact "
              f"({len(paths)} sequences): {mpjpe_floor:.1f} mm")


if __name__ == "__main__":
    main()
