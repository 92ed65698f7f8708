"""The residual the teacher asks for and the one the controller gives, on the same closed-loop states.

``loop_labels.LoopLabeller`` runs ``kinpoly estimate``'s closed loop (the shipped kinematic policy, the
controller ``--uhc`` acting with its mean action, the loop's residual limit ``--residual-down``, default
``estimate``'s) on the sequences of ``--data`` and labels every frame with the model-based teacher's action
for the same state and target, the teacher planning with ``--teacher-down`` (``ExpertConfig.residual_down``;
default ``none``: unconstrained, the labels every shipped controller before 2026-12-23 was distilled from).
Printed: per component of the residual root force (world frame, N; z up) the teacher's and the
controller's mean and median over the frames and their mean absolute difference, and the hinge PD
targets' mean absolute difference (rad).

Run: ``python benchmarks/teacher_labels.py --data EGO/train/loco [--uhc CKPT] [--teacher-down N|none]
[--residual-down N|none] [--frames 3000]``.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from kinpoly.cli.main import SHIPPED_KIN, SHIPPED_UHC, _newtons_or_none, _residual_down
from kinpoly.estimate import EstimateConfig
from kinpoly.loop_labels import NU, LoopLabeller
from kinpoly.scene.sequence import load_sequences
from kinpoly.uhc import fast as uhc_fast
from kinpoly.uhc.env import RESIDUAL_SCALE
from kinpoly.uhc.evaluate import load_policy
from kinpoly.uhc.expert import ExpertConfig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--uhc", default=str(SHIPPED_UHC))
    ap.add_argument("--kin", default=str(SHIPPED_KIN))
    ap.add_argument("--teacher-down", type=_newtons_or_none, default=None, help="newtons or 'none' (default)")
    ap.add_argument("--residual-down", type=_newtons_or_none, default=None, help="the loop's (default: estimate's)")
    ap.add_argument("--frames", type=int, default=3000)
    args = ap.parse_args()
    torch.set_num_threads(1)
    policy = load_policy(args.uhc)
    teacher = ExpertConfig(residual_down=None if args.teacher_down in (None, "none") else args.teacher_down)
    loop = EstimateConfig(residual_down=_residual_down(args))
    labeller = LoopLabeller(load_sequences(args.data), args.kin, teacher, noise=0.0, config=loop)
    obs, labels, stats = labeller.collect(policy, args.frames)
    mean = uhc_fast.controller_mean(policy)
    actions = np.array([mean(o) for o in obs], dtype=np.float64)
    print(f"{len(obs)} frames of {stats['loop_episodes']} episodes ({args.data}); controller {args.uhc}; teacher "
          f"residual_down {teacher.residual_down}, loop residual_down {loop.residual_down}")
    print("| residual force | teacher mean N | teacher median N | controller mean N | controller median N "
          "| mean abs difference N |")
    print("|---|---|---|---|---|---|")
    for k, name in enumerate("xyz"):
        t, c = labels[:, NU + k] * RESIDUAL_SCALE[k], actions[:, NU + k] * RESIDUAL_SCALE[k]
        print(f"| {name} | {t.mean():.0f} | {np.median(t):.0f} | {c.mean():.0f} | {np.median(c):.0f} | "
              f"{np.abs(t - c).mean():.0f} |")
    print(f"hinge PD targets: mean abs difference {np.abs(labels[:, :NU] - actions[:, :NU]).mean():.3f} rad")


if __name__ == "__main__":
    main()
