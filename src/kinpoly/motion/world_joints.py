"""World-space joint transforms (positions + orientations per SMPL joint) <-> motion clips.

The form many capture and retargeting tools export, and the one ``shared/data/samp/*.npz`` uses:
``world_pos (T, 24, 3)``, ``world_quat (T, 24, 4)`` (wxyz, each joint's world orientation, identity = the
rest pose with bone vectors ``rest_offsets``), SMPL joint order, Z-up, metres, ``fps``; optionally
``joint_names``, ``valid_range``, ``action`` and the placement of one object (``object_class``,
``object_name``, ``object_pos``, ``object_quat``).

Retargeting to the mean-shape humanoid keeps every joint's local rotation (``parent^T child``; the
subject's rest frames are world-aligned like ours) and scales the root path by the ratio of leg lengths.
The object's placement is scaled about the origin by the same factor (so the seat stays where the
scaled pelvis meets it) and kept in ``clip.meta``; the clip is ground-aligned.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import forward_kinematics_np
from kinpoly.humanoid.skeleton import (BODIES, MUJOCO_TO_SMPL, SMPL_NAMES, SMPL_PARENTS,
                                       SMPL_TO_MUJOCO, SMPLX_NAMES)
from kinpoly.motion.clip import DEFAULT_FPS, MotionClip, qpos_from_world_rotations
from kinpoly.motion.fileio import atomic_save_npz, load_npz, require_frames_and_finite

_LEG = ("L_Hip", "L_Knee", "L_Ankle", "R_Hip", "R_Knee", "R_Ankle")


def leg_length(offsets_smpl: np.ndarray) -> float:
    """Mean thigh + shank length from rest offsets (24, 3) in SMPL order."""
    n = [SMPL_NAMES.index(k) for k in _LEG]
    legs = [np.linalg.norm(offsets_smpl[n[i + 1]]) + np.linalg.norm(offsets_smpl[n[i + 2]]) for i in (0, 3)]
    return float(np.mean(legs))


def humanoid_rest_offsets_smpl() -> np.ndarray:
    """Our mean-shape rest offsets (24, 3) in SMPL order."""
    return np.array([b.pos for b in BODIES])[MUJOCO_TO_SMPL]


def read_world_joints(path: str | Path, fps: float = DEFAULT_FPS) -> MotionClip:
    data = load_npz(path, required=("world_pos", "world_quat"))
    pos, quat = np.asarray(data["world_pos"], np.float64), np.asarray(data["world_quat"], np.float64)
    if pos.ndim != 3 or pos.shape[1:] != (24, 3):
        raise KinpolyError(f"'world_pos' must be (T, 24, 3), got {pos.shape}", path)
    if quat.shape != pos.shape[:2] + (4,):
        raise KinpolyError(f"'world_quat' must be ({pos.shape[0]}, 24, 4), got {quat.shape}", path)
    require_frames_and_finite(path, world_pos=pos, world_quat=quat)
    if np.any(np.linalg.norm(quat, axis=-1) < 1e-6):
        raise KinpolyError("'world_quat' has zero-length quaternions", path)
    if "joint_names" in data:
        names = [str(n) for n in data["joint_names"]]
        if names not in (list(SMPLX_NAMES), list(SMPL_NAMES)):
            raise KinpolyError(f"unknown skeleton: joint_names must be the 24 SMPL joints in SMPL order, "
                               f"got {names[:4]}...", path)
    if "parents" in data and not np.array_equal(np.asarray(data["parents"]), SMPL_PARENTS):
        raise KinpolyError("unknown skeleton: 'parents' differ from the SMPL kinematic tree", path)
    src_fps = float(data["fps"]) if "fps" in data else DEFAULT_FPS
    scale = 1.0
    if "rest_offsets" in data:
        scale = leg_length(humanoid_rest_offsets_smpl()) / leg_length(np.asarray(data["rest_offsets"]))
    world_rot = rot.quat_to_matrix(rot.quat_normalize(quat))[:, SMPL_TO_MUJOCO]
    qpos = qpos_from_world_rotations(pos[:, 0] * scale, world_rot)
    meta = json.loads(str(data["kinpoly_meta"])) if "kinpoly_meta" in data else {}
    meta["retarget_scale"] = scale  # the scale this read applied
    if "valid_range" in data:
        meta["valid_range"] = [int(v) for v in np.asarray(data["valid_range"]).ravel()[:2]]
    for key in ("action", "object_class", "object_name", "source"):
        if key in data:
            meta[key] = str(data[key])
    if "object_pos" in data:
        meta["object_pos"] = (np.asarray(data["object_pos"], np.float64) * [scale, scale, 1.0]).tolist()
        meta["object_pos_captured"] = np.asarray(data["object_pos"], np.float64).tolist()
    if "object_quat" in data:
        meta["object_quat"] = rot.quat_standardize(np.asarray(data["object_quat"], np.float64)).tolist()
    clip = MotionClip(qpos, fps=src_fps, name=Path(path).stem, source_format="world_joints",
                      source_path=str(path), meta=meta)
    return clip.resampled(fps).ground_aligned()


def write_world_joints(path: str | Path, clip: MotionClip) -> None:
    """Write a clip's world joint transforms (SMPL order, our mean-shape rest offsets) as npz, with the
    clip's ``meta`` as JSON in ``kinpoly_meta`` (so a sit clip keeps its furniture placement)."""
    pos, mats = forward_kinematics_np(clip.qpos)
    quat = rot.matrix_to_quat(mats)[:, MUJOCO_TO_SMPL]
    atomic_save_npz(path, joint_names=np.array(SMPLX_NAMES), parents=SMPL_PARENTS,
                    world_pos=pos[:, MUJOCO_TO_SMPL], world_quat=quat,
                    rest_offsets=humanoid_rest_offsets_smpl(), fps=np.float64(clip.fps),
                    kinpoly_meta=np.str_(json.dumps(clip.meta)))

