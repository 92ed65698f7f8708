"""Does the controller bring a turned or tipped root back? The ground truth as targets, a start rotated away.

For each walk (``loco``) of ``--data``, the estimator's loop (``estimate.StreamingEstimator``: the
controller, the physics and the fail-safe) runs with the ground-truth poses as its targets (no kinematic
policy), from the true first pose with its root rotated by ``--yaw`` degrees about the vertical or
``--pitch`` degrees about the pelvis's left axis (the whole body turned), and/or with the pelvis alone
tipped by ``--pelvis`` degrees about its left axis (the hips and the torso counter-rotated, every other
body's orientation kept: ``humanoid.perturb.tip_pelvis``, the state the closed loop gets into). It prints
the root orientation's error against the truth (the geodesic angle, degrees) at a few frames, the frame
from which it stays below ``--settle`` degrees for the next 10 frames, and the mean and largest error from
frame 20 on (a root that tips again after it came back). ``--yaw 0 --pitch 0`` is the unperturbed
reference.

Run: ``python benchmarks/recovery.py --data EGO/test [--yaw 20] [--pitch 0] [--pelvis 0] [--uhc CKPT|expert]
[--limit 12]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from kinpoly.estimate import EstimateConfig, StreamingEstimator, estimate_sequence_inputs, stream
from kinpoly.evaluation import evaluation_files
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.perturb import tip_pelvis
from kinpoly.kin.supervised import load_policies
from kinpoly.scene.sequence import load_sequence
from kinpoly.uhc.evaluate import load_controller

ROOT = Path(__file__).resolve().parents[1]
KIN = ROOT / "checkpoints" / "kin" / "kin_dyna.pt"  # only for the loop's structure: its poses are not used
UHC = ROOT / "checkpoints" / "uhc" / "uhc_scene.pt"
FRAMES = (0, 5, 10, 20, 40)
LATE = 20  # the error after the recovery: from this frame on


class TruthTargets(StreamingEstimator):
    """The loop with the ground truth ``truth`` (T, 76) as the targets, starting from its first pose with
    the root turned (a yaw on the left, a pitch about the pelvis's own axis on the right) and then the
    pelvis alone tipped about its left axis."""

    def __init__(self, truth: np.ndarray, yaw_deg: float, pitch_deg: float, pelvis_deg: float, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.truth = truth
        self.yaw, self.pitch, self.pelvis = np.radians(yaw_deg), np.radians(pitch_deg), np.radians(pelvis_deg)

    def _first_pose(self) -> np.ndarray:
        q = self.truth[0].copy()
        root = torch.as_tensor(q[3:7])
        yaw = torch.tensor([np.cos(self.yaw / 2), 0.0, 0.0, np.sin(self.yaw / 2)], dtype=torch.float64)
        pitch = torch.tensor([np.cos(self.pitch / 2), 0.0, np.sin(self.pitch / 2), 0.0], dtype=torch.float64)
        q[3:7] = rot.quat_mul(rot.quat_mul(yaw, root), pitch).numpy()
        return tip_pelvis(q[None], np.array([[0.0, self.pelvis, 0.0]]))[0] if self.pelvis else q

    def _next_target(self, t: int) -> np.ndarray:
        return self.truth[t + 1]


def root_angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Geodesic angle (degrees) between the root orientations of qpos a and b (T, 76)."""
    return np.degrees(rot.quat_angle_between(torch.as_tensor(a[:, 3:7]), torch.as_tensor(b[:, 3:7])).numpy())


def settle_frame(err: np.ndarray, limit: float, hold: int = 10) -> int | None:
    """First frame from which ``err`` stays below ``limit`` for ``hold`` frames (None if never)."""
    below = err < limit
    for t in range(len(err) - hold + 1):
        if below[t:t + hold].all():
            return t
    return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="a folder of egocentric sequences (its loco ones are used)")
    ap.add_argument("--yaw", type=float, default=20.0, help="start root turn about the vertical (degrees)")
    ap.add_argument("--pitch", type=float, default=0.0, help="start root tip about the pelvis's left axis (degrees)")
    ap.add_argument("--pelvis", type=float, default=0.0,
                    help="start with the pelvis alone tipped about its left axis (degrees)")
    ap.add_argument("--settle", type=float, default=5.0, help="an error below this (degrees) counts as recovered")
    ap.add_argument("--uhc", default=str(UHC), help="controller (default: the shipped uhc_scene.pt)")
    ap.add_argument("--limit", type=int, default=None, help="every k-th sequence of --data first")
    args = ap.parse_args()
    torch.set_num_threads(1)
    init, step, _ = load_policies(KIN)
    controller = load_controller(args.uhc)
    print(f"{args.uhc}: start turned {args.yaw} deg (yaw), tipped {args.pitch} deg (pitch), pelvis alone "
          f"tipped {args.pelvis} deg; ground-truth targets")
    print("| walk | resets | root angle error (deg) at frames " + ", ".join(map(str, FRAMES))
          + f" | below {args.settle} deg from frame | error from frame {LATE}: mean, max |")
    print("|---|---|---|---|---|")
    settled, late_mean, late_max = [], [], []
    for path in evaluation_files(args.data, args.limit):
        seq = load_sequence(path)
        if seq.action != "loco":
            continue
        inputs = estimate_sequence_inputs(seq)
        est = TruthTargets(seq.qpos, args.yaw, args.pitch, args.pelvis, init, step, controller, inputs["object_class"],
                           inputs["object_size"], EstimateConfig(start="pi_init"))
        result = stream(est, inputs["camera"], inputs["object_pose"])
        err = root_angle_deg(result.sim_qpos, seq.qpos)
        frame = settle_frame(err, args.settle)
        settled.append(np.inf if frame is None else frame)
        late_mean.append(float(err[LATE:].mean()))
        late_max.append(float(err[LATE:].max()))
        at = ", ".join(f"{err[t]:.1f}" for t in FRAMES if t < len(err))
        print(f"| {seq.name} | {len(result.resets)} | {at} | {'never' if frame is None else frame} | "
              f"{late_mean[-1]:.1f}, {late_max[-1]:.1f} |")
    if settled:
        print(f"median settle frame: {np.median(settled)} of {len(settled)} walks; from frame {LATE} the error's "
              f"median mean {np.median(late_mean):.1f} deg, median max {np.median(late_max):.1f} deg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
