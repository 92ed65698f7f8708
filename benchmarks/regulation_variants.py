"""What pi_step reads in the closed loop: the simulated pose (the paper), or it with a corrected pelvis.

The simulated pelvis tips far from the policy's targets (``loop_errors.py``), and each target is built
from it. This runs the shipped loop (``kinpoly estimate``'s defaults: the shipped policies and
controllers per scene; ``--kin`` / ``--uhc`` one for every scene) on every sequence of ``--data``, once
each, with pi_step (and T_finite) reading

* ``sim``: the simulated pose, as the paper (and ``estimate``) does;
* ``kin``: the simulated pose with the previous target's root orientation;
* ``tilt``: the simulated pose with the previous target's root tilt, turned to the simulated heading;
* ``smooth``: the simulated pose (as ``sim``), but the controller is given joint-angle targets smoothed
  causally, ``alpha`` times the previous target's plus ``1 - alpha`` times pi_step's (``--alpha``);

and prints S_inter, E_root, MPJPE, resets per sequence and S_inter per action.

Run: ``python benchmarks/regulation_variants.py --data EGO/train --mode sim|kin|tilt|smooth [--alpha A]
[--kin CKPT] [--uhc CKPT] [--limit N]`` (the numbers of 2026-12-18 in docs/RESULTS.md are the files of
then: that day's ``kin_dyna.pt`` with ``--uhc checkpoints/uhc/uhc_scene.pt``).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import torch

from kinpoly.cli.main import shipped_controllers, shipped_policies
from kinpoly.estimate import EstimateConfig, StreamingEstimator, estimate_sequence_inputs, result_metrics, stream
from kinpoly.evaluation import evaluation_files, load_policy_set
from kinpoly.geometry import rotations as rot
from kinpoly.scene.objects import for_object_class
from kinpoly.scene.sequence import load_sequence
from kinpoly.uhc.evaluate import controller_for


class CorrectedPelvis(StreamingEstimator):
    """The loop with pi_step reading the simulated pose whose root orientation is corrected (``mode``)."""

    mode = "sim"
    alpha = 0.0

    def _next_target(self, t: int) -> np.ndarray:
        if self.mode == "smooth":
            q = super()._next_target(t)
            q[7:] = self.alpha * self.kin_qpos[-1][7:] + (1.0 - self.alpha) * q[7:]
            return q
        if self.mode == "sim":
            return super()._next_target(t)
        sim, prev = self.sim.qpos, self.kin_qpos[-1]
        q = sim.copy()
        root = torch.as_tensor(prev[3:7])
        if self.mode == "tilt":  # turned about the vertical from the target's heading to the simulated one
            turn = rot.quat_yaw(torch.as_tensor(sim[3:7])) - rot.quat_yaw(root)
            root = rot.quat_mul(rot.quat_from_yaw(turn[None])[0], root)
        q[3:7] = root.numpy()
        return self._target_from(q, t)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="a folder of egocentric sequences (e.g. ego/train)")
    ap.add_argument("--mode", default="sim", choices=("sim", "kin", "tilt", "smooth"))
    ap.add_argument("--alpha", type=float, default=0.5, help="smooth: the previous target's weight")
    ap.add_argument("--kin", default=None, help="one kinematic policy for every scene (default: the shipped ones)")
    ap.add_argument("--uhc", default=None, help="one controller for every scene (default: the shipped ones)")
    ap.add_argument("--limit", type=int, default=None, help="every k-th sequence so that at most this many remain")
    args = ap.parse_args()
    torch.set_num_threads(1)
    policies = load_policy_set(args.kin or shipped_policies())
    controllers = shipped_controllers(args.uhc)
    rows = []
    for path in evaluation_files(args.data, args.limit):
        seq = load_sequence(path)
        inputs = estimate_sequence_inputs(seq)
        init, step = for_object_class(policies, seq.object_class)
        est = CorrectedPelvis(init, step, controller_for(controllers, seq.object_class), inputs["object_class"],
                              inputs["object_size"], EstimateConfig())
        est.mode, est.alpha = args.mode, args.alpha
        m = result_metrics(seq, stream(est, inputs["camera"], inputs["object_pose"]))
        rows.append({"action": seq.action, "s_inter": bool(m["s_inter"]), "e_root": m["e_root"],
                     "mpjpe_mm": m["mpjpe_mm"], "resets": m["resets"]})
    per_action = {a: round(100 * np.mean([r["s_inter"] for r in rows if r["action"] == a]))
                  for a in sorted({r["action"] for r in rows})}
    print(f"{args.mode}{f' (alpha {args.alpha})' if args.mode == 'smooth' else ''}: {len(rows)} sequences of {args.data}, one run each: S_inter "
          f"{100 * np.mean([r['s_inter'] for r in rows]):.1f}%, E_root {np.mean([r['e_root'] for r in rows]):.3f}, "
          f"MPJPE {np.mean([r['mpjpe_mm'] for r in rows]):.1f} mm, resets per sequence "
          f"{np.mean([r['resets'] for r in rows]):.2f}; per action {per_action}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
