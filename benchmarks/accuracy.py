"""Numerical agreement of the foundation's conventions, printed as a table and one JSON line.

* forward kinematics (torch) vs ``mujoco.mj_kinematics`` on the generated model, random poses;
* AMASS npz write -> read round trip of real clips (qpos and joint positions);
* BVH (our SMPL skeleton) write -> read round trip of real clips (joint positions);
* the original release's qpos vs its own ``pose_aa`` (``standing_neutral.pkl``, frame 10).

Run: ``python benchmarks/accuracy.py [--data ../shared/data] [--poses 1000] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import joblib
import mujoco
import numpy as np
import torch

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import forward_kinematics
from kinpoly.humanoid.mjcf import build_model
from kinpoly.motion.amass import smpl_pose_to_qpos
from kinpoly.motion.clip import MotionClip
from kinpoly.motion.io import load_motion, save_motion
from kinpoly.motion.kinpoly_pkl import original_qpos_to_ours

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
CLIPS = ("amass/dmpl_sample.npz", "bandai/dataset-1/dataset-1_walk_normal_001.bvh",
         "bandai/dataset-2/dataset-2_run_active_001.bvh", "samp/chair_mo001.npz")


def fk_error(n: int, seed: int = 0) -> float:
    """Largest |FK position - mj_kinematics xpos| (m) over n random poses."""
    rng = np.random.default_rng(seed)
    q = np.concatenate([rng.uniform(-1, 1, (n, 3)), rng.normal(size=(n, 4)), rng.uniform(-np.pi, np.pi, (n, 69))], 1)
    q[:, 3:7] /= np.linalg.norm(q[:, 3:7], axis=1, keepdims=True)
    pos = forward_kinematics(torch.as_tensor(q))[0].numpy()
    model = build_model()
    data = mujoco.MjData(model)
    err = 0.0
    for i in range(n):
        data.qpos[:] = q[i]
        mujoco.mj_kinematics(model, data)
        err = max(err, float(np.abs(data.xpos[1:25] - pos[i]).max()))
    return err


def rotation_error(a: MotionClip, b: MotionClip) -> float:
    """Largest geodesic angle (rad) between the two clips' root/joint rotations."""
    return float(rot.quat_angle_between(a.joint_quaternions(), b.joint_quaternions()).max())


def round_trip(clip: MotionClip, suffix: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"clip{suffix}"
        save_motion(clip, path)
        back = load_motion(path)
    return {"joint_pos_m": float(np.abs(back.joint_positions() - clip.joint_positions()).max()),
            "rotation_rad": rotation_error(clip, back),
            "root_pos_m": float(np.abs(back.qpos[:, :3] - clip.qpos[:, :3]).max())}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--poses", type=int, default=1000)
    ap.add_argument("--json", action="store_true", help="print only the JSON line")
    args = ap.parse_args()
    if not args.data.is_dir():
        print(f"data folder {args.data} not found (pass --data)", file=sys.stderr)
        return 2
    out = {"fk_vs_mujoco_max_m": fk_error(args.poses), "poses": args.poses, "amass": {}, "bvh": {}}
    for rel in CLIPS:
        clip = load_motion(args.data / rel)
        out["amass"][rel] = round_trip(clip, ".npz")
        out["bvh"][rel] = round_trip(clip, ".bvh")
    pkl = joblib.load(args.data / "kinpoly" / "standing_neutral.pkl")
    ours = MotionClip(original_qpos_to_ours(np.asarray(pkl["qpos"])[None]))
    ref = MotionClip(smpl_pose_to_qpos(np.asarray(pkl["pose_aa"])[10:11].reshape(1, 24, 3), np.zeros((1, 3))))
    out["kinpoly_pkl_qpos_vs_pose_aa_rad"] = rotation_error(ours, ref)
    if not args.json:
        print(f"FK vs mj_kinematics, {args.poses} random poses: max {out['fk_vs_mujoco_max_m']:.2e} m")
        print(f"original qpos vs its pose_aa (frame 10): max rotation error "
              f"{out['kinpoly_pkl_qpos_vs_pose_aa_rad']:.2e} rad")
        print(f"{'round trip':<10} {'clip':<50} {'joint pos (m)':>14} {'rotation (rad)':>15}")
        for fmt in ("amass", "bvh"):
            for rel, r in out[fmt].items():
                print(f"{fmt:<10} {rel:<50} {r['joint_pos_m']:>14.2e} {r['rotation_rad']:>15.2e}")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
