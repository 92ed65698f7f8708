"""The original Kin_poly release's qpos pickles (joblib) <-> motion clips.

The original humanoid keeps SMPL's native (Y-up) body frames: its qpos is ``[root position, G_root
(SMPL global root orientation, wxyz), per body in MuJoCo order the intrinsic z-y-x Euler angles
(z, y, x) of the SMPL-native local rotation]`` (checked on ``standing_neutral.pkl``: its ``qpos`` equals
frame 10 of its ``pose_aa`` to 1e-6 under this reading). Ours rotates every body frame by ``C`` (Z-up, x
forward), so ``L_ours = C L C^T`` and ``R_root = G_root C^T``.

Accepted files: a dict with ``qpos`` (T, 76) or (76,), optionally ``pose_aa`` (T, 72, SMPL axis-angle);
when ``qpos`` is a single frame and ``pose_aa`` has more, the clip is ``pose_aa`` with the root held at
the ``qpos`` root position (the file has no per-frame translation; ``meta["root_translation"]`` says so).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.motion.fileio import load_joblib
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.skeleton import NQ, NUM_JOINTS
from kinpoly.motion.amass import C_SMPL_TO_OURS, PELVIS_REST, smpl_pose_to_qpos
from kinpoly.motion.clip import DEFAULT_FPS, MotionClip, qpos_from_quaternions


def original_qpos_to_ours(qpos: np.ndarray) -> np.ndarray:
    """Original-release qpos (T, 76) -> our qpos (T, 76) (same pose, our body frames and hinge order)."""
    C = C_SMPL_TO_OURS
    zyx = qpos[:, 7:].reshape(-1, NUM_JOINTS, 3)
    local = C @ rot.euler_to_matrix(zyx, "zyx") @ C.T
    root = rot.quat_to_matrix(rot.quat_normalize(qpos[:, 3:7])) @ C.T
    quats = rot.matrix_to_quat(np.concatenate([root[:, None], local], axis=1))
    return qpos_from_quaternions(qpos[:, :3], quats)


def read_kinpoly_pkl(path: str | Path, fps: float = DEFAULT_FPS) -> MotionClip:
    path = Path(path)
    data = load_joblib(path)
    if not isinstance(data, dict):
        raise KinpolyError(f"expected a dict, got {type(data).__name__}", path)
    if "qpos" not in data and data and all(isinstance(v, dict) and "qpos" in v for v in data.values()):
        raise KinpolyError(f"holds {len(data)} takes of the paper's dataset, not one clip; import it with "
                           "`kinpoly data import-kinpoly`", path)
    if "qpos" not in data:
        raise KinpolyError(f"missing key 'qpos'; found {sorted(map(str, data))}", path)
    q = np.atleast_2d(np.asarray(data["qpos"], dtype=np.float64))
    if q.ndim != 2 or q.shape[1] != NQ:
        raise KinpolyError(f"'qpos' must be (T, {NQ}) or ({NQ},), got {np.shape(data['qpos'])}", path)
    if not np.all(np.isfinite(q)):
        raise KinpolyError("'qpos' has NaN or infinite values", path)
    meta: dict = {}
    pose_aa = data.get("pose_aa")
    if q.shape[0] == 1 and pose_aa is not None and np.ndim(pose_aa) == 2 and len(pose_aa) > 1:
        aa = np.asarray(pose_aa, dtype=np.float64)
        if aa.shape[1] != 72 or not np.all(np.isfinite(aa)):
            raise KinpolyError(f"'pose_aa' must be finite (T, 72), got {aa.shape}", path)
        trans = np.repeat(q[:, :3] - PELVIS_REST, len(aa), axis=0)
        qpos = smpl_pose_to_qpos(aa.reshape(-1, 24, 3), trans)
        meta["root_translation"] = "constant: the file has no per-frame translation"
    else:
        qpos = original_qpos_to_ours(q)
    src_fps = float(data.get("fps", DEFAULT_FPS))
    clip = MotionClip(qpos, fps=src_fps, name=path.stem, source_format="kinpoly_pkl",
                      source_path=str(path), meta=meta)
    return clip.resampled(fps)
