"""Where the closed loop's root and pose errors come from: heading against position.

For each sequence of ``--data`` (a split built by ``kinpoly data synth``), the shipped loop (``kinpoly
estimate``'s defaults: the shipped policies and controllers per scene, or ``--checkpoint``'s policy for
every scene) runs once, and the simulated motion and the policy's kinematic
targets are compared with the ground truth. Per sequence, then the means over sequences, of:

* ``heading_deg``: the root's heading (yaw) error against the truth, simulated and targets (degrees; the
  yaw of the pelvis's forward axis, which a pitched pelvis distorts);
* ``root_angle_deg``: the whole root orientation's error (the geodesic angle, degrees);
* ``tilt_deg``: the error of the pelvis's tilt from the vertical (the angle of its up axis from world up);
* ``lead_deg``: how far each target's heading is from the simulated root it was built from, one frame
  earlier (the turn the policy asks the controller for in one 1/30 s step);
* ``xy_m``: the root's horizontal position error (m);
* ``origin_m``: the truth root's horizontal distance from the world origin (m). The paper's 4x4
  E_root multiplies a heading error by roughly this distance (``metrics.pose.root_error``);
* ``e_root``: E_root itself, simulated and targets;
* ``mpjpe_mm`` and ``local_mpjpe_mm``: the root-relative joint error, with the root's orientation kept
  (the paper's) and removed (each pose in its own root frame): the difference is the root's share;
* ``tracking_mpjpe_mm`` and ``tracking_hinge_deg``: the simulated pose against the target it was given
  (MPJPE, and the mean error of the 69 joint angles): how closely the controller follows the policy;
* ``e_root_rot`` and ``e_root_trans``: E_root's two blocks, ``||R Rhat^T - I||_F`` and ``||p - R Rhat^T
  phat||`` (the second is where the distance from the origin multiplies an orientation error);
* ``dz_mm`` and ``head_dz_mm``: how far the pelvis and the head camera are above the truth's on average
  (signed, mm: a bias, where the input camera itself has none), ``head_m`` the head camera's position error;
* ``legs_mm``, ``spine_mm``, ``arms_mm``: ``local_mpjpe_mm`` of the hips to the toes, the torso to the head
  and the collars to the hands.

With ``--baselines`` the kinematic methods ``kin_sl`` (``kin_sl.pt`` alone) and ``posereg`` are scored on
the same inputs as two more columns (their measures that need a loop are left out).

``--trace NAME`` also prints, every other frame of the sequence NAME, the pelvis's and the chest's tilt
(simulated, truth, targets), the root orientation's error of the simulated pose and of the targets, and
both hips' flexion angles (simulated, truth, targets).

The loop simulates each scene with the shipped controllers (``kinpoly estimate``'s default: per-scene
ones, ``cli.main.SHIPPED_UHC_FOR``) unless ``--uhc`` names one for every scene.

Run: ``python benchmarks/loop_errors.py --data EGO/test [--checkpoint CKPT] [--uhc CKPT] [--baselines] [--limit N]
[--trace NAME] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from kinpoly.cli.main import SHIPPED_BASELINES, shipped_controllers, shipped_policies
from kinpoly.evaluation import evaluation_files, method_runner
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import forward_kinematics_np
from kinpoly.humanoid.skeleton import MUJOCO_NAMES
from kinpoly.metrics import mpjpe_mm, root_error
from kinpoly.motion.clip import MotionClip
from kinpoly.scene.camera import head_camera_pose
from kinpoly.scene.sequence import load_sequence

ROOT = Path(__file__).resolve().parents[1]
KIN_SL = ROOT / "checkpoints" / "kin" / "kin_sl.pt"
GROUPS = {
    "legs": ("L_Hip", "R_Hip", "L_Knee", "R_Knee", "L_Ankle", "R_Ankle", "L_Toe", "R_Toe"),
    "spine": ("Torso", "Spine", "Chest", "Neck", "Head"),
    "arms": ("L_Thorax", "R_Thorax", "L_Shoulder", "R_Shoulder", "L_Elbow", "R_Elbow", "L_Wrist", "R_Wrist",
             "L_Hand", "R_Hand"),
}
MEASURES = ("heading_deg", "root_angle_deg", "tilt_deg", "xy_m", "dz_mm", "head_m", "head_dz_mm", "e_root",
            "e_root_rot", "e_root_trans", "mpjpe_mm", "local_mpjpe_mm", "legs_mm", "spine_mm", "arms_mm")


def _yaw(qpos: np.ndarray) -> np.ndarray:
    return rot.quat_yaw(torch.as_tensor(qpos[:, 3:7])).numpy()


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|a - b| wrapped to [0, 180] degrees, for angles in radians."""
    return np.degrees(np.abs((a - b + np.pi) % (2 * np.pi) - np.pi))


def _root_angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Geodesic angle (degrees) between the root orientations of qpos a and b (T, 76)."""
    return np.degrees(rot.quat_angle_between(torch.as_tensor(a[:, 3:7]), torch.as_tensor(b[:, 3:7])).numpy())


def _tilt_deg(qpos: np.ndarray, body: int = 0) -> np.ndarray:
    """Angle (degrees) of a body's up axis (default the pelvis's) from world up, per frame."""
    up_z = forward_kinematics_np(qpos)[1][:, body, 2, 2]  # world z of the body's z axis
    return np.degrees(np.arccos(np.clip(up_z, -1.0, 1.0)))


def _local(qpos: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """Joint positions (T, J, 3) relative to the root, in the root's own frame."""
    j = torch.as_tensor(joints)
    root = torch.as_tensor(qpos[:, None, 3:7]).expand(-1, j.shape[1], -1)
    return rot.quat_apply_inverse(root, j - j[:, :1]).numpy()


def truth_terms(gt: np.ndarray, gt_joints: np.ndarray) -> dict:
    """What :func:`pose_row` needs of the truth, computed once per sequence."""
    return {"qpos": gt, "joints": gt_joints, "root_rot": forward_kinematics_np(gt)[1][:, 0],
            "camera": head_camera_pose(gt), "local": _local(gt, gt_joints)}


def pose_row(qpos: np.ndarray, joints: np.ndarray, truth: dict) -> dict:
    """The measures of one motion (qpos (T, 76), joint positions (T, 24, 3)) against the truth's
    (:func:`truth_terms`)."""
    gt, gt_joints, gt_cam = truth["qpos"], truth["joints"], truth["camera"]
    r_err = forward_kinematics_np(qpos)[1][:, 0] @ np.swapaxes(truth["root_rot"], 1, 2)
    trans = qpos[:, :3] - np.einsum("tij,tj->ti", r_err, gt[:, :3])
    cam = head_camera_pose(qpos)
    local = np.linalg.norm(_local(qpos, joints) - truth["local"], axis=-1) * 1000.0
    row = {"heading_deg": float(_angle_deg(_yaw(qpos), _yaw(gt)).mean()),
           "root_angle_deg": float(_root_angle_deg(qpos, gt).mean()),
           "tilt_deg": float(np.abs(_tilt_deg(qpos) - _tilt_deg(gt)).mean()),
           "xy_m": float(np.linalg.norm(qpos[:, :2] - gt[:, :2], axis=-1).mean()),
           "dz_mm": float(np.mean(qpos[:, 2] - gt[:, 2]) * 1000.0),
           "head_m": float(np.linalg.norm(cam[:, :3] - gt_cam[:, :3], axis=-1).mean()),
           "head_dz_mm": float(np.mean(cam[:, 2] - gt_cam[:, 2]) * 1000.0),
           "e_root": root_error(qpos, gt),
           "e_root_rot": float(np.linalg.norm(r_err - np.eye(3), axis=(1, 2)).mean()),
           "e_root_trans": float(np.linalg.norm(trans, axis=-1).mean()),
           "mpjpe_mm": mpjpe_mm(joints, gt_joints), "local_mpjpe_mm": float(local.mean())}
    for name, bodies in GROUPS.items():
        row[f"{name}_mm"] = float(local[:, [MUJOCO_NAMES.index(b) for b in bodies]].mean())
    return row


def sequence_row(seq, result, baselines: dict | None = None) -> dict:
    """The loop's measures of one run (``sim_*``, ``target_*`` and the loop's own), and ``<name>_*`` of each
    kinematic baseline's result in ``baselines`` (name -> EstimateResult)."""
    gt, sim, kin = seq.qpos, result.sim_qpos, result.kin_qpos
    gt_joints = seq.clip().joint_positions()
    joints = {name: MotionClip(q, fps=seq.fps).joint_positions() for name, q in (("sim", sim), ("target", kin))}
    row = {"resets": len(result.resets), "origin_m": float(np.linalg.norm(gt[:, :2], axis=-1).mean()),
           "lead_deg": float(_angle_deg(_yaw(kin[1:]), _yaw(sim[:-1])).mean()),
           # how far the controller is from what it was asked: the simulated pose against its own target
           "tracking_mpjpe_mm": mpjpe_mm(joints["sim"], joints["target"]),
           "tracking_hinge_deg": float(_angle_deg(sim[:, 7:], kin[:, 7:]).mean())}
    motions = {"sim": (sim, joints["sim"]), "target": (kin, joints["target"])}
    for name, other in (baselines or {}).items():
        motions[name] = (other.sim_qpos, MotionClip(other.sim_qpos, fps=seq.fps).joint_positions())
    truth = truth_terms(gt, gt_joints)
    for name, (q, j) in motions.items():
        row.update({f"{name}_{k}": v for k, v in pose_row(q, j, truth).items()})
    return row


def trace(seq, result) -> None:
    """Every other frame of one run: the pelvis's tilt, the root orientation's error and the hips' flexion
    angles (degrees)."""
    gt, sim, kin = seq.qpos, result.sim_qpos, result.kin_qpos
    tilt = {name: _tilt_deg(q) for name, q in (("sim", sim), ("truth", gt), ("targets", kin))}
    err = {"sim": _root_angle_deg(sim, gt), "targets": _root_angle_deg(kin, gt)}
    hips = [7 + 3 * (MUJOCO_NAMES.index(n) - 1) for n in ("L_Hip", "R_Hip")]  # each hip's first hinge: flexion
    chest = MUJOCO_NAMES.index("Chest")
    flex = {name: np.degrees(q[:, hips]) for name, q in (("sim", sim), ("truth", gt), ("targets", kin))}
    chest_tilt = {name: _tilt_deg(q, chest) for name, q in (("sim", sim), ("truth", gt), ("targets", kin))}
    names = ("sim", "truth", "targets")
    print(f"{seq.name}: frame, pelvis and chest tilt from the vertical, root orientation error (sim / targets), "
          "left and right hip flexion, degrees (sim / truth / targets unless marked)")
    for t in range(0, len(gt), 2):
        hip = "   ".join(" / ".join(f"{flex[k][t, side]:6.1f}" for k in names) for side in (0, 1))
        print(f"  {t:4d}  pelvis {' / '.join(f'{tilt[k][t]:5.1f}' for k in names)}"
              f"   chest {' / '.join(f'{chest_tilt[k][t]:5.1f}' for k in names)}"
              f"   error {err['sim'][t]:5.1f} / {err['targets'][t]:5.1f}   hips {hip}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="a folder of egocentric sequences (e.g. ego/test)")
    ap.add_argument("--checkpoint", default=None, help="one kinematic policy for every scene (default: the shipped "
                    "ones, the chair scenes with their own, as kinpoly eval)")
    ap.add_argument("--uhc", default=None, help="one controller for every scene (default: the shipped ones, per scene)")
    ap.add_argument("--baselines", action="store_true", help="also score kin_sl and posereg on the same inputs")
    ap.add_argument("--limit", type=int, default=None, help="every k-th sequence so that at most this many remain")
    ap.add_argument("--trace", default=None, help="a sequence name: print its per-frame tilt and root error")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    paths = {None: args.checkpoint} if args.checkpoint else shipped_policies()
    loop = method_runner("kin_poly", paths, shipped_controllers(args.uhc))  # estimate's defaults, repeat 0
    baselines = {"kin_sl": method_runner("kin_sl", KIN_SL),
                 "posereg": method_runner("posereg", SHIPPED_BASELINES / "posereg.pt")} if args.baselines else {}
    rows = []
    for path in evaluation_files(args.data, args.limit):
        seq = load_sequence(path)
        result = loop(seq, 0)
        others = {name: run(seq, 0) for name, run in baselines.items()}
        rows.append({"sequence": seq.name, "action": seq.action, **sequence_row(seq, result, others)})
        if seq.name == args.trace:
            trace(seq, result)
    keys = [k for k in rows[0] if k not in ("sequence", "action")]
    mean = {k: round(float(np.mean([r[k] for r in rows])), 3) for k in keys}
    if args.json:
        files = {str(cls): str(path) for cls, path in paths.items()}
        print(json.dumps({"checkpoint": files, "sequences": len(rows), "mean": mean, "rows": rows}))
        return 0
    print(f"{args.checkpoint or 'the shipped policies'}: {len(rows)} sequences of {args.data}, one run each "
          "(means)")
    columns = ("sim", "target", *baselines)
    print("| measure | simulated | targets |" + "".join(f" {name} |" for name in baselines))
    print("|---" * (len(columns) + 1) + "|")
    for k in MEASURES:
        print(f"| {k} | " + " | ".join(str(mean[f"{c}_{k}"]) for c in columns) + " |")
    print(f"lead of the targets' heading over the simulated root: {mean['lead_deg']} deg; truth's distance "
          f"from the origin: {mean['origin_m']} m; resets per sequence: {mean['resets']}; the simulated pose "
          f"against its own targets: MPJPE {mean['tracking_mpjpe_mm']} mm, joint angles {mean['tracking_hinge_deg']} deg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
