"""Where the pose errors come from: E_root and MPJPE taken apart, per method.

For each sequence of ``--data`` (a split built by ``kinpoly data synth``) the shipped closed loop
(``kinpoly estimate``'s defaults: ``kin_dyna.pt``, or ``--kin``'s, and the shipped per-scene
controllers) runs once, and the kinematic methods ``kin_sl`` (``kin_sl.pt`` alone) and ``posereg`` are
run on the same inputs. Rows:
``kin_poly`` (the simulated motion), ``kin_poly targets`` (the kinematic poses the controller was given
in that loop), ``kin_sl`` and ``posereg``. Columns, means over frames and then sequences:

* ``e_root``: the paper's E_root (``metrics.pose.root_error``, the Frobenius norm of ``M Mhat^-1 - I``
  per frame), its rotation block ``e_root_rot`` (``||R Rhat^T - I||_F``) and translation block
  ``e_root_trans`` (``||p - R Rhat^T phat||``, which grows with the distance of the truth's pelvis from
  the world origin, ``origin_m``, horizontal, where the orientations differ), and the errors behind them:
  ``root_m`` the pelvis position error (m; ``root_dz_mm`` the mean height of the pelvis above the
  truth's, signed: a bias, not an error size), ``root_deg`` the pelvis orientation error (degrees;
  ``heading_deg`` about the vertical, ``tilt_deg`` the rest);
* ``head_m`` / ``head_deg``: the error of the head camera of the estimate against the true one: the
  input *is* a (noisy) head camera, so this is how far the body strays from what it was told;
  ``head_dz_mm`` its mean height above the true one (signed);
* ``mpjpe``: ``kinpoly eval``'s E_mpjpe (mm; root-relative, the root's orientation kept) and
  ``local``: the same with each frame's joints expressed in its own pelvis frame (the root's
  orientation error removed: the body's own pose), then ``local`` by group of joints: ``legs`` (hips to
  toes), ``spine`` (torso to head), ``arms`` (collars to hands).

Run: ``python benchmarks/error_breakdown.py --data EGO/val [--kin CKPT] [--limit N] [--json]``.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from kinpoly.cli.main import SHIPPED_BASELINES, SHIPPED_KIN, SHIPPED_UHC, SHIPPED_UHC_FOR
from kinpoly.evaluation import evaluation_files, method_runner
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import forward_kinematics_np
from kinpoly.humanoid.skeleton import MUJOCO_NAMES
from kinpoly.metrics.pose import mpjpe_mm, root_error
from kinpoly.scene.camera import head_camera_pose
from kinpoly.scene.sequence import load_sequence
from kinpoly.uhc.evaluate import load_controllers

GROUPS = {
    "legs": ("L_Hip", "R_Hip", "L_Knee", "R_Knee", "L_Ankle", "R_Ankle", "L_Toe", "R_Toe"),
    "spine": ("Torso", "Spine", "Chest", "Neck", "Head"),
    "arms": ("L_Thorax", "R_Thorax", "L_Shoulder", "R_Shoulder", "L_Elbow", "R_Elbow", "L_Wrist", "R_Wrist",
             "L_Hand", "R_Hand"),
}
COLUMNS = ("e_root", "e_root_rot", "e_root_trans", "origin_m", "root_m", "root_dz_mm", "root_deg", "heading_deg",
           "tilt_deg", "head_m", "head_dz_mm", "head_deg",
           "mpjpe", "local", "legs", "spine", "arms")


def _angles_deg(pred_q: np.ndarray, gt_q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame: the whole rotation error, its part about the vertical (heading) and the rest (tilt), deg."""
    err = rot.quat_mul(pred_q, rot.quat_conjugate(gt_q))
    whole = np.degrees(rot.quat_angle_between(pred_q, gt_q))
    fwd = rot.quat_apply(err, np.tile([1.0, 0.0, 0.0], (len(err), 1)))
    yaw = np.arctan2(fwd[:, 1], fwd[:, 0])
    yaw_q = np.stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2)], axis=1)
    tilt = np.degrees(rot.quat_angle_between(err, yaw_q))
    return whole, np.degrees(np.abs(yaw)), tilt


def _local_joints(qpos: np.ndarray) -> np.ndarray:
    """Joint positions (T, 24, 3) in each frame's pelvis frame."""
    pos, mats = forward_kinematics_np(qpos)
    return np.einsum("tji,tkj->tki", mats[:, 0], pos - pos[:, :1])


def breakdown(pred_qpos: np.ndarray, gt_qpos: np.ndarray) -> dict:
    """The columns of one estimate (T, 76) against its ground truth (T, 76)."""
    pos_p, _ = forward_kinematics_np(pred_qpos)
    pos_g, _ = forward_kinematics_np(gt_qpos)
    whole, heading, tilt = _angles_deg(pred_qpos[:, 3:7], gt_qpos[:, 3:7])
    cam_p, cam_g = head_camera_pose(pred_qpos), head_camera_pose(gt_qpos)
    local = np.linalg.norm(_local_joints(pred_qpos) - _local_joints(gt_qpos), axis=-1) * 1000
    r_err = rot.quat_to_matrix(rot.quat_mul(pred_qpos[:, 3:7], rot.quat_conjugate(gt_qpos[:, 3:7])))
    trans = pred_qpos[:, :3] - np.einsum("tij,tj->ti", r_err, gt_qpos[:, :3])
    row = {"e_root": root_error(pred_qpos, gt_qpos),
           "e_root_rot": float(np.mean(np.linalg.norm(r_err - np.eye(3), axis=(1, 2)))),
           "e_root_trans": float(np.mean(np.linalg.norm(trans, axis=1))),
           "origin_m": float(np.mean(np.linalg.norm(gt_qpos[:, :2], axis=1))),
           "root_m": float(np.mean(np.linalg.norm(pred_qpos[:, :3] - gt_qpos[:, :3], axis=1))),
           "root_dz_mm": float(np.mean(pred_qpos[:, 2] - gt_qpos[:, 2]) * 1000),
           "root_deg": float(np.mean(whole)), "heading_deg": float(np.mean(heading)),
           "tilt_deg": float(np.mean(tilt)),
           "head_m": float(np.mean(np.linalg.norm(cam_p[:, :3] - cam_g[:, :3], axis=1))),
           "head_dz_mm": float(np.mean(cam_p[:, 2] - cam_g[:, 2]) * 1000),
           "head_deg": float(np.mean(np.degrees(rot.quat_angle_between(cam_p[:, 3:], cam_g[:, 3:])))),
           "mpjpe": mpjpe_mm(pos_p, pos_g), "local": float(np.mean(local[:, 1:]))}
    for name, joints in GROUPS.items():
        row[name] = float(np.mean(local[:, [MUJOCO_NAMES.index(j) for j in joints]]))
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--kin", default=str(SHIPPED_KIN), help="the dynamics-regulated policy of the kin_poly rows")
    ap.add_argument("--limit", type=int)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    controllers = load_controllers(SHIPPED_UHC, {c: str(p) for c, p in SHIPPED_UHC_FOR.items()})
    runners = {"kin_poly": method_runner("kin_poly", args.kin, controllers),
               "kin_sl": method_runner("kin_sl", SHIPPED_KIN.with_name("kin_sl.pt")),
               "posereg": method_runner("posereg", SHIPPED_BASELINES / "posereg.pt")}
    rows = defaultdict(list)
    for path in evaluation_files(args.data, args.limit):
        seq = load_sequence(path)
        for name, run in runners.items():
            result = run(seq, 0)
            rows[name].append(breakdown(result.sim_qpos, seq.qpos))
            if name == "kin_poly":
                rows["kin_poly targets"].append(breakdown(result.kin_qpos, seq.qpos))
    report = {name: {c: float(np.mean([r[c] for r in rs])) for c in COLUMNS} for name, rs in rows.items()}
    report = {name: report[name] for name in ("kin_poly", "kin_poly targets", "kin_sl", "posereg")}
    if args.json:
        print(json.dumps({"data": str(Path(args.data)), "sequences": len(rows["kin_poly"]), "methods": report}))
        return
    print(f"{len(rows['kin_poly'])} sequences of {args.data}")
    print("| method | " + " | ".join(COLUMNS) + " |")
    print("|---" * (len(COLUMNS) + 1) + "|")
    for name, row in report.items():
        cells = (f"{row[c]:.3f}" if c.endswith("_m") or c.startswith("e_root") else f"{row[c]:.1f}" for c in COLUMNS)
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
