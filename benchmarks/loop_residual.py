"""How much of the closed loop's motion the residual root force carries, and what the targets ask for.

For each sequence of ``--data`` (a split built by ``kinpoly data synth``), the shipped loop with one
controller for every scene (``kinpoly estimate --uhc-for none``'s defaults: the shipped policies per
scene, ``cli.main.shipped_policies``, and the shipped default controller, ``cli.main.SHIPPED_UHC``;
``--kin`` (one policy for every scene) / ``--uhc`` for others; ``--routed``:
the shipped per-scene controllers too, ``kinpoly estimate``'s default; ``--residual-cap N`` to cap the residual, ``--residual-down N|none`` to
limit how hard it may press the body down, default ``estimate``'s) runs once. Per action, the means over
sequences of:

* ``force_n`` / ``torque_nm``: the size of the residual root force and torque the controller applied per
  frame (``EstimateResult.residual_force`` / ``residual_torque``); ``weights``: the force over the
  humanoid's weight; ``vertical_n``: the force's vertical component (up positive; negative: it pressed
  the body down);
* ``sag_mm``: how far the simulated pelvis is below its kinematic target, ``target_t - sim_t`` in height
  (mm), frame by frame;
* ``ask_mps``: how much the target asks the root's velocity to change in one frame, ``|(target_{t+1} -
  sim_t) / dt - (sim_t - sim_{t-1}) / dt|`` (m/s): the target's root is placed from the simulated one, so
  this is the jump the policy asks of the body each 1/30 s step;
* ``sim_dv_mps``: the simulated root's own velocity change per frame (m/s), and ``truth_dv_mps`` the
  ground truth's: a walker's root changes its velocity by a few cm/s per frame;
* ``s_inter``: the share of sequences that met their interaction;

and, in a second table, where the foot sliding comes from (FS as ``metrics.physics.foot_sliding_mm``, on
the kinematic replay of each motion): ``fs_sim_mm`` of the simulated motion (``kinpoly eval``'s FS),
``fs_target_mm`` of the kinematic targets the controller was given, ``fs_truth_mm`` of the ground truth;
``fs_moving``: the share of the simulated FS from feet moving more than 1 cm per frame (a swing foot
skimming the floor below the 33 mm threshold, not a planted foot sliding); ``toe_*_mm``: the mean height
of the feet's lowest points.

Run: ``python benchmarks/loop_residual.py --data EGO/val [--kin CKPT] [--uhc CKPT] [--routed]
[--residual-cap N] [--residual-down N|none] [--limit N] [--json]``.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict

import numpy as np
import torch

from kinpoly.cli.main import SHIPPED_UHC, SHIPPED_UHC_FOR, _newtons_or_none, _residual_down, shipped_policies
from kinpoly.estimate import EstimateConfig, estimate, estimate_sequence_inputs, result_metrics
from kinpoly.evaluation import evaluation_files, load_policy_set
from kinpoly.kin.context import DT
from kinpoly.metrics.physics import foot_sliding_terms
from kinpoly.motion.clip import MotionClip
from kinpoly.scene.objects import for_object_class
from kinpoly.scene.sequence import load_sequence
from kinpoly.sim.replay import kinematic_replay
from kinpoly.sim.simulator import humanoid_weight_n
from kinpoly.uhc.evaluate import controller_for, load_controllers


def velocity_changes(root: np.ndarray) -> np.ndarray:
    """|v_t - v_{t-1}| (m/s) of root positions (T, 3) at 30 Hz, (T - 2,)."""
    v = np.diff(root, axis=0) / DT
    return np.linalg.norm(np.diff(v, axis=0), axis=1)


def feet(qpos: np.ndarray, fps: float) -> tuple[float, float, float]:
    """FS (mm) of a motion (T, 76) by kinematic replay, the share of it from feet moving more than 1 cm per
    frame, and the feet's mean lowest-point height (mm)."""
    toes = kinematic_replay(MotionClip(qpos, fps=fps)).toe_pos
    terms = foot_sliding_terms(toes)
    moving = np.linalg.norm(np.diff(toes[:, :, :2], axis=0), axis=-1) > 0.01
    fs = float(terms.sum(axis=1).mean())
    return 1000 * fs, float(terms[moving].sum() / terms.sum()) if fs > 0 else 0.0, float(1000 * toes[:, :, 2].mean())


def sequence_row(seq, result) -> dict:
    sim, kin = result.sim_qpos[:, :3], result.kin_qpos[:, :3]
    ask = (kin[2:] - sim[1:-1]) / DT - (sim[1:-1] - sim[:-2]) / DT  # kin[t + 1]: the target of the step from sim[t]
    metrics = result_metrics(seq, result)
    fs_sim, moving, toe_sim = feet(result.sim_qpos, seq.fps)
    fs_target, _, toe_target = feet(result.kin_qpos, seq.fps)
    fs_truth, _, toe_truth = feet(seq.qpos, seq.fps)
    return {"action": seq.action, "fs_sim_mm": fs_sim, "fs_target_mm": fs_target, "fs_truth_mm": fs_truth,
            "fs_moving": moving, "toe_sim_mm": toe_sim, "toe_target_mm": toe_target, "toe_truth_mm": toe_truth,
            "force_n": metrics["residual_force_n"], "torque_nm": metrics["residual_torque_nm"],
            "vertical_n": metrics["residual_vertical_n"],
            "sag_mm": float(1000 * np.mean(result.kin_qpos[1:, 2] - result.sim_qpos[1:, 2])),
            "ask_mps": float(np.linalg.norm(ask, axis=1).mean()), "sim_dv_mps": float(velocity_changes(sim).mean()),
            "truth_dv_mps": float(velocity_changes(seq.qpos[:, :3]).mean()), "s_inter": float(metrics["s_inter"])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--kin", default=None, help="one kinematic policy for every scene (default: the shipped ones "
                    "per scene, as kinpoly eval)")
    ap.add_argument("--uhc", default=str(SHIPPED_UHC))
    ap.add_argument("--routed", action="store_true", help="the shipped per-scene controllers too (estimate's default)")
    ap.add_argument("--residual-cap", type=float, default=None)
    ap.add_argument("--residual-down", type=_newtons_or_none, default=None, help="newtons or 'none' (default: estimate's)")
    ap.add_argument("--limit", type=int, default=None)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    policies = load_policy_set(args.kin or shipped_policies())
    controller = load_controllers(args.uhc, SHIPPED_UHC_FOR if args.routed else None)
    weight = humanoid_weight_n()
    down = _residual_down(args)
    config = EstimateConfig(residual_cap=args.residual_cap, residual_down=down)
    rows = []
    for path in evaluation_files(args.data, args.limit):
        seq = load_sequence(path)
        rows.append(sequence_row(seq, estimate(*for_object_class(policies, seq.object_class),
                                               controller_for(controller, seq.object_class),
                                               **estimate_sequence_inputs(seq), config=config)))
    groups = defaultdict(list)
    for row in rows:
        groups[row["action"]].append(row)
    groups["all"] = rows
    keys = ("force_n", "torque_nm", "vertical_n", "sag_mm", "ask_mps", "sim_dv_mps", "truth_dv_mps", "s_inter",
            "fs_sim_mm", "fs_target_mm", "fs_truth_mm", "fs_moving", "toe_sim_mm", "toe_target_mm", "toe_truth_mm")
    table = {a: {"sequences": len(g), **{k: float(np.mean([r[k] for r in g])) for k in keys}} for a, g in groups.items()}
    for entry in table.values():
        entry["weights"] = entry["force_n"] / weight
    if args.json:
        print(json.dumps({"weight_n": weight, "per_action": table}))
        return
    print(f"humanoid weight {weight:.0f} N; {args.kin} + {args.uhc}{' (routed)' if args.routed else ''}, residual cap "
          f"{args.residual_cap}, down {down}")
    _markdown(table, "sequences | force N (weights) | vertical N | torque N m | sim below target mm | target asks "
              "dv m/s | sim dv m/s | truth dv m/s | S_inter",
              lambda e: f"{e['sequences']} | {e['force_n']:.0f} ({e['weights']:.2f}) | {e['vertical_n']:.0f} | "
                        f"{e['torque_nm']:.0f} | {e['sag_mm']:.0f} | {e['ask_mps']:.2f} | {e['sim_dv_mps']:.2f} | "
                        f"{e['truth_dv_mps']:.3f} | {100 * e['s_inter']:.0f}%")
    print()
    _markdown(table, "FS sim mm | of it from moving feet | FS targets mm | FS truth mm | toe height sim / targets / "
              "truth mm",
              lambda e: f"{e['fs_sim_mm']:.1f} | {100 * e['fs_moving']:.0f}% | {e['fs_target_mm']:.1f} | "
                        f"{e['fs_truth_mm']:.1f} | {e['toe_sim_mm']:.0f} / {e['toe_target_mm']:.0f} / "
                        f"{e['toe_truth_mm']:.0f}")


def _markdown(table: dict, columns: str, cells) -> None:
    """One markdown row per action ("all" last): ``columns`` after the action, ``cells(entry)`` filling them."""
    print(f"| action | {columns} |")
    print("|---" * (columns.count("|") + 2) + "|")
    for action in sorted(table, key=lambda a: (a == "all", a)):
        print(f"| {action} | {cells(table[action])} |")

if __name__ == "__main__":
    main()
