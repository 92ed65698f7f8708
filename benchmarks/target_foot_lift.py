"""Would lifting the kinematic targets' swinging feet help the closed loop? (an experiment, not in the loop)

The loop's foot sliding (FS) is mostly swinging feet skimming the floor below FS's 33 mm threshold, and
the step-ups that fail mostly put a foot on the box without rising (`failure_modes.py`), the targets'
leading foot passing the box edge lower than the truth's. This script runs ``kinpoly eval``'s closed loop
(the shipped policy and per-scene controllers, ``--repeats`` runs per sequence as ``kinpoly eval
--repeats``) with one edit of every target pose pi_step gives: where a foot's toe moves faster than
``--speed`` m/s, the foot (its lowest geom point, ankle and toe bodies) is raised to ``--floor`` m above
the floor, and, in step-box scenes with ``--box`` > 0, to ``--box`` m above the box top while its toe
is about to pass over the box edge (the toe 0.1 s ahead over the box, toe and ankle not yet), and only in
targets whose pelvis is ``--min-pelvis`` m or more above the floor (default 0: every target); the lift
is solved by two damped Gauss-Newton steps on that leg's hip, knee flexion and ankle hinges (numerical
Jacobian of the ankle, toe and toe-side points). ``--floor 0 --box 0``: the loop as shipped.

Run: ``python benchmarks/target_foot_lift.py --data EGO12/val/step --box 0.05 [--floor 0.04] [--repeats 3]``;
it prints per action S_inter, E_root, MPJPE, FS, PT, resets, the residual force, the lifted frames per
sequence and the mean lift.
"""

from __future__ import annotations

import argparse
import collections
import json

import numpy as np
import torch

from kinpoly.cli.main import shipped_controllers, shipped_policies
from kinpoly.estimate import EstimateConfig, StreamingEstimator, estimate_sequence_inputs, result_metrics, stream
from kinpoly.evaluation import START_JITTER, evaluation_files, failure_cause, load_policy_set, repeat_config
from kinpoly.geometry.rotations import quat_to_matrix
from kinpoly.humanoid.fk import forward_kinematics_np, geom_lowest_z
from kinpoly.humanoid.hinges import hinge_axis_names
from kinpoly.humanoid.ik import foot_points, target_point
from kinpoly.humanoid.skeleton import MUJOCO_NAMES
from kinpoly.scene.objects import STEP_BOX_HALF, for_object_class
from kinpoly.scene.sequence import load_sequence
from kinpoly.uhc.evaluate import controller_for

FPS = 30.0
LOOK_AHEAD_S = 0.1
EDGE_MARGIN_M = 0.03  # the box footprint, grown by this
_HINGES = hinge_axis_names()


def _columns(side: str) -> list[int]:
    names = [f"{side}_Hip_x", f"{side}_Hip_y", f"{side}_Hip_z", f"{side}_Knee_y",
             f"{side}_Ankle_x", f"{side}_Ankle_y", f"{side}_Ankle_z"]
    return [7 + _HINGES.index(n) for n in names]


def _foot_points(pos: np.ndarray, mats: np.ndarray, side: str) -> np.ndarray:
    """(..., 9): the world positions of the three points that fix that foot (``humanoid.ik.foot_points``)."""
    points = [target_point(key) for key in foot_points(side)]
    return np.concatenate([pos[..., b, :] + mats[..., b, :, :] @ offset for b, offset in points], axis=-1)


def lift_foot(q: np.ndarray, side: str, lift: float, eps: float = 1e-4) -> np.ndarray:
    """``q`` (76,) with that leg's foot raised by ``lift`` m, orientation kept (two damped GN steps)."""
    cols = _columns(side)
    goal = _foot_points(*forward_kinematics_np(q), side) + np.tile([0.0, 0.0, lift], 3)
    x = q.copy()
    for _ in range(2):
        batch = np.repeat(x[None], len(cols) + 1, axis=0)
        batch[np.arange(1, len(cols) + 1), cols] += eps
        f = _foot_points(*forward_kinematics_np(batch), side)
        jac = (f[1:] - f[0]).T / eps  # (9, 7)
        x[cols] += jac.T @ np.linalg.solve(jac @ jac.T + 1e-3 * np.eye(9), goal - f[0])
    return x


class LiftedTargets(StreamingEstimator):
    """The shipped loop with the lift of the module docstring applied to every target pose."""

    def __init__(self, *args, floor: float = 0.0, box: float = 0.0, speed: float = 0.5, min_pelvis: float = 0.0,
                 **kwargs):
        super().__init__(*args, **kwargs)
        self.floor, self.box, self.speed, self.min_pelvis = floor, box, speed, min_pelvis
        self.lifts: list[float] = []

    def _surface(self, t: int, toe_xy, ankle_xy, velocity) -> tuple[float, float]:
        """(height, margin) of what the foot must clear: the box top while the toe is about to pass
        its edge, else the floor."""
        if self.object_class == "step_box" and self.box > 0:
            obj = self._object[t + 1]
            rot = quat_to_matrix(torch.as_tensor(obj[3:7])).numpy()[:2, :2]
            half = np.asarray(STEP_BOX_HALF)
            inside = [bool(np.all(np.abs(rot.T @ (p - obj[:2])) < half[:2] + EDGE_MARGIN_M))
                      for p in (toe_xy, ankle_xy, toe_xy + velocity * LOOK_AHEAD_S)]
            if inside[2] and not (inside[0] and inside[1]):
                return obj[2] + 2.0 * half[2], self.box
        return 0.0, self.floor

    def _next_target(self, t: int) -> np.ndarray:
        q = super()._next_target(t)
        if q[2] < self.min_pelvis:  # seated or crouching: no foot is swinging
            return q
        pos, mats = forward_kinematics_np(np.stack([self.kin_qpos[-1], q]))
        low = geom_lowest_z(pos, mats)
        for side in "LR":
            ankle, toe = MUJOCO_NAMES.index(f"{side}_Ankle"), MUJOCO_NAMES.index(f"{side}_Toe")
            velocity = (pos[1, toe, :2] - pos[0, toe, :2]) * FPS
            if np.linalg.norm(velocity) < self.speed:
                continue
            height, margin = self._surface(t, pos[1, toe, :2], pos[1, ankle, :2], velocity)
            lift = height + margin - min(low[1, ankle], low[1, toe])
            if margin > 0 and lift > 1e-3:
                q = lift_foot(q, side, lift)
                self.lifts.append(lift)
        return q


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="a folder of egocentric sequences (e.g. EGO12/val/step)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--floor", type=float, default=0.0, help="clearance (m) of a swinging foot over the floor")
    ap.add_argument("--box", type=float, default=0.0, help="clearance (m) over the step box's edge")
    ap.add_argument("--speed", type=float, default=0.5, help="toe speed (m/s) above which a foot swings")
    ap.add_argument("--min-pelvis", type=float, default=0.0,
                    help="lift only targets whose pelvis is at least this high (m; e.g. 0.75 leaves seated poses)")
    ap.add_argument("--floor-contact-time", type=float, default=None,
                    help="the floor's contact time constant (s), as `kinpoly eval --floor-contact-time`")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    policies = load_policy_set(shipped_policies())
    controllers = shipped_controllers()
    config = EstimateConfig(floor_contact_time=args.floor_contact_time)
    rows = []
    for path in evaluation_files(args.data):
        seq = load_sequence(path)
        inputs = estimate_sequence_inputs(seq)
        init, step = for_object_class(policies, seq.object_class)
        for repeat in range(args.repeats):
            est = LiftedTargets(init, step, controller_for(controllers, seq.object_class), inputs["object_class"],
                                inputs["object_size"], repeat_config(config, START_JITTER, repeat),
                                floor=args.floor, box=args.box, speed=args.speed, min_pelvis=args.min_pelvis)
            result = stream(est, inputs["camera"], inputs["object_pose"])
            m = result_metrics(seq, result)
            rows.append({"action": seq.action, **{k: m[k] for k in ("s_inter", "e_root", "mpjpe_mm", "fs_mm", "pt_mm",
                                                                   "resets", "residual_force_n")},
                         "lifted": len(est.lifts), "lift_mm": 1000 * float(np.mean(est.lifts)) if est.lifts else 0.0,
                         "cause": None if m["s_inter"] else failure_cause(seq, result)["cause"]})
    groups = collections.defaultdict(list)
    for r in rows:
        groups[r["action"]].append(r)
    table = {}
    for action, rs in sorted(groups.items()) + [("all", rows)]:
        mean = {k: float(np.mean([r[k] for r in rs])) for k in ("s_inter", "e_root", "mpjpe_mm", "fs_mm", "pt_mm",
                                                                "resets", "residual_force_n", "lifted", "lift_mm")}
        mean["failures"] = dict(collections.Counter(r["cause"] for r in rs if r["cause"]))
        table[action] = {"runs": len(rs), **mean}
    if args.json:
        print(json.dumps({"floor": args.floor, "box": args.box, "speed": args.speed, "min_pelvis": args.min_pelvis,
                          "floor_contact_time": args.floor_contact_time, "actions": table}))
        return
    print(f"floor {args.floor} m, box {args.box} m, speed {args.speed} m/s; {args.data}, {args.repeats} run(s) per sequence")
    print("| action | runs | S_inter | E_root | MPJPE mm | FS mm | PT mm | resets | residual N | lifted frames/seq | lift mm | failures |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for action, m in table.items():
        print(f"| {action} | {m['runs']} | {100 * m['s_inter']:.1f}% | {m['e_root']:.3f} | {m['mpjpe_mm']:.1f} | "
              f"{m['fs_mm']:.1f} | {m['pt_mm']:.1f} | {m['resets']:.2f} | {m['residual_force_n']:.0f} | "
              f"{m['lifted']:.0f} | {m['lift_mm']:.0f} | {m['failures'] or '-'} |")


if __name__ == "__main__":
    main()
