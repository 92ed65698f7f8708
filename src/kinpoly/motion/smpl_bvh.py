"""Write clips as a BVH of our SMPL skeleton (Y-up, centimetres, the rest pose as the zero pose).

The written rig uses our body names, so ``load_motion`` reads it back through the ``smpl`` skeleton map
(its zero pose is our rest pose, so the retargeting calibration is the identity and the round trip is
exact up to the printed precision). Axes: BVH world = ``C^T`` our world (``C`` = Y-up to Z-up), so a
rotation ``R`` becomes ``C^T R C`` and a position ``p`` becomes ``100 C^T p``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.skeleton import BODIES, MUJOCO_NAMES, MUJOCO_PARENTS
from kinpoly.motion.bvh import BvhMotion, BvhSkeleton, write_bvh
from kinpoly.motion.clip import MotionClip
from kinpoly.motion.retarget import Y_UP_TO_Z_UP

CM = 100.0
_ROOT_CHANNELS = ["Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"]
_JOINT_CHANNELS = ["Zrotation", "Xrotation", "Yrotation"]
# End-site offsets (our axes, metres) that give the leaves a visible length in BVH viewers.
_END_SITES = {"L_Toe": (0.05, 0.0, 0.0), "R_Toe": (0.05, 0.0, 0.0), "Head": (0.0, 0.0, 0.1),
              "L_Hand": (0.0, 0.05, 0.0), "R_Hand": (0.0, -0.05, 0.0)}


def smpl_bvh_skeleton() -> BvhSkeleton:
    C = Y_UP_TO_Z_UP
    offsets = np.array([(0.0, 0.0, 0.0)] + [b.pos for b in BODIES[1:]]) @ C * CM
    return BvhSkeleton(
        names=list(MUJOCO_NAMES), parents=MUJOCO_PARENTS.copy(), offsets=offsets,
        channels=[list(_ROOT_CHANNELS)] + [list(_JOINT_CHANNELS) for _ in BODIES[1:]],
        end_sites={MUJOCO_NAMES.index(n): np.asarray(v) @ C * CM for n, v in _END_SITES.items()},
    )


def clip_to_bvh(clip: MotionClip) -> BvhMotion:
    C = Y_UP_TO_Z_UP
    local = rot.quat_to_matrix(clip.joint_quaternions())  # root world, joints local (our axes)
    return BvhMotion.from_local(smpl_bvh_skeleton(), C.T @ local @ C, clip.qpos[:, :3] @ C * CM,
                                frame_time=1.0 / clip.fps)


def write_smpl_bvh(path: str | Path, clip: MotionClip) -> None:
    write_bvh(path, clip_to_bvh(clip))
