"""Which foot is ahead: the gait phase of pi_init's first pose and of the closed loop's targets.

A walk estimated with the wrong foot ahead is a pose error of 150-180 mm MPJPE where the right phase gives
30-60 mm, so a few such sequences weigh on a split's MPJPE. Per frame, the truth's "foot ahead" is the
sign of (left ankle - right ankle) along its root's heading; frames where the truth's ankles are less than
15 cm apart along it (the legs passing) are left out. Two parts, per action of ``--data``:

* ``init``: pi_init's first pose on windows of its own input length starting at every 10th frame of
  every sequence: the share of windows with the truth's foot ahead (``phase_agree``; 0.5 is a coin), its
  root-relative MPJPE (mm) and root orientation error (deg), and the same at frame 0 only (the start
  test time uses; ``mpjpe0_mm``);
* ``loop`` (not for the sit-downs, whose walk is short): the shipped loop (``kinpoly estimate``'s defaults,
  the shipped per-scene controllers) once per sequence; per sequence the share of frames whose target has
  the truth's foot ahead; ``inverted``: sequences below 0.3 of it, ``mixed``: 0.3-0.7, and the targets'
  MPJPE of the sequences that agree (>= 0.7) and of those that do not.

Run: ``python benchmarks/gait_phase.py --data EGO/val [--kin CKPT] [--no-loop] [--json]``.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict

import numpy as np
import torch

from kinpoly.cli.main import shipped_controllers, shipped_policies
from kinpoly.estimate import estimate, estimate_sequence_inputs
from kinpoly.evaluation import evaluation_files, load_policy_set
from kinpoly.geometry.rotations import quat_angle_between
from kinpoly.humanoid.skeleton import MUJOCO_NAMES
from kinpoly.kin.supervised import SequenceBank
from kinpoly.metrics.pose import mpjpe_mm, pose_transforms
from kinpoly.motion.clip import MotionClip
from kinpoly.scene.objects import for_object_class
from kinpoly.scene.sequence import load_sequence
from kinpoly.uhc.evaluate import controller_for

APART_M = 0.15  # the truth's ankles at least this far apart along its heading for a frame to count
LEFT, RIGHT = MUJOCO_NAMES.index("L_Ankle"), MUJOCO_NAMES.index("R_Ankle")


def foot_ahead(qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T,) metres the left ankle is ahead of the right along the root's heading, and the joints (T, 24, 3)."""
    joints = MotionClip(qpos, fps=30).joint_positions()
    heading = pose_transforms(qpos)[:, :2, 0]  # the root's x axis, horizontal part
    heading /= np.linalg.norm(heading, axis=1, keepdims=True)
    return np.einsum("ti,ti->t", joints[:, LEFT, :2] - joints[:, RIGHT, :2], heading), joints


def agreement(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per counted frame (the truth's ankles APART_M apart), whether ``pred`` has the same foot ahead."""
    counted = np.abs(truth) > APART_M
    return (np.sign(pred) == np.sign(truth))[counted]


@torch.no_grad()
def init_rows(init, seq) -> dict:
    """pi_init's first poses on windows starting at every 10th frame of ``seq``."""
    k = min(init.frames, seq.num_frames)
    starts = list(range(0, seq.num_frames - k + 1, 10))
    w = SequenceBank([seq]).window([0] * len(starts), starts, k)
    pred = init.qpos(w.camera, w.object_input, w.object_static).double().numpy()
    truth = seq.qpos[starts]
    a_pred, j_pred = foot_ahead(pred)
    a_true, j_true = foot_ahead(truth)
    errors = [mpjpe_mm(j_pred[i:i + 1], j_true[i:i + 1]) for i in range(len(starts))]
    angles = quat_angle_between(torch.as_tensor(pred[:, 3:7]), torch.as_tensor(truth[:, 3:7])).numpy()
    return {"agree": list(agreement(a_pred, a_true)), "mpjpe": errors, "ang": list(np.degrees(angles)),
            "mpjpe0": [errors[0]]}


def loop_row(init, step, controller, seq) -> dict:
    result = estimate(init, step, controller_for(controller, seq.object_class), **estimate_sequence_inputs(seq))
    a_true, j_true = foot_ahead(seq.qpos)
    a_pred, j_pred = foot_ahead(result.kin_qpos)
    agree = agreement(a_pred, a_true)
    return {"sequence": seq.name, "agree": float(agree.mean()) if agree.size else float("nan"),
            "target_mpjpe_mm": mpjpe_mm(j_pred, j_true)}


def _mean(values) -> float | None:
    return float(np.mean(values)) if len(values) else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--kin", default=None, help="one kinematic policy for every scene (default: the shipped ones "
                    "per scene, as kinpoly eval)")
    ap.add_argument("--no-loop", action="store_true", help="pi_init only (no simulation)")
    ap.add_argument("--limit", type=int, default=None)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    policies = load_policy_set(args.kin or shipped_policies())
    controller = None if args.no_loop else shipped_controllers()
    pooled, loops = defaultdict(lambda: defaultdict(list)), defaultdict(list)
    for path in evaluation_files(args.data, args.limit):
        seq = load_sequence(path)
        init, step = for_object_class(policies, seq.object_class)
        for key, values in init_rows(init, seq).items():
            pooled[seq.action][key] += values
        if controller is not None and seq.action != "sit":
            loops[seq.action].append(loop_row(init, step, controller, seq))
    report = {"kin": args.kin or "shipped", "init": {}, "loop": {}}
    for action, p in sorted(pooled.items()):
        report["init"][action] = {"windows": len(p["mpjpe"]), "phase_agree": _mean(p["agree"]),
                                  "mpjpe_mm": _mean(p["mpjpe"]), "mpjpe0_mm": _mean(p["mpjpe0"]),
                                  "orientation_deg": _mean(p["ang"])}
    every = [r for rows in loops.values() for r in rows]
    for action, rows in sorted(loops.items()) + ([("all", every)] if every else []):
        agree = np.array([r["agree"] for r in rows])
        good = [r["target_mpjpe_mm"] for r in rows if r["agree"] >= 0.7]
        bad = [r["target_mpjpe_mm"] for r in rows if r["agree"] < 0.7]
        report["loop"][action] = {"sequences": len(rows), "phase_agree": float(np.nanmean(agree)),
                                  "inverted": int((agree < 0.3).sum()), "mixed": int(((agree >= 0.3) & (agree < 0.7)).sum()),
                                  "mpjpe_agreeing_mm": _mean(good), "mpjpe_other_mm": _mean(bad),
                                  "other": [r["sequence"] for r in rows if r["agree"] < 0.7]}
    if args.json:
        print(json.dumps(report))
        return
    print(f"{report['kin']} on {args.data}\n\npi_init's first pose (windows at every 10th frame):\n")
    print("| action | windows | same foot ahead | MPJPE mm | at frame 0 | root orientation deg |\n|---|---|---|---|---|---|")
    for action, e in report["init"].items():
        print(f"| {action} | {e['windows']} | {e['phase_agree']:.2f} | {e['mpjpe_mm']:.1f} | {e['mpjpe0_mm']:.1f} | "
              f"{e['orientation_deg']:.1f} |")
    if report["loop"]:
        print("\nthe loop's targets (one run per sequence):\n")
        print("| action | sequences | same foot ahead | inverted (< 0.3) | mixed | MPJPE mm, agreeing | the others |\n"
              "|---|---|---|---|---|---|---|")
        for action, e in report["loop"].items():
            other = "-" if e["mpjpe_other_mm"] is None else f"{e['mpjpe_other_mm']:.1f}"
            print(f"| {action} | {e['sequences']} | {e['phase_agree']:.2f} | {e['inverted']} | {e['mixed']} | "
                  f"{e['mpjpe_agreeing_mm']:.1f} | {other} |")


if __name__ == "__main__":
    main()
