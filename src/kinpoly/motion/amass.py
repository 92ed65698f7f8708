"""AMASS ``.npz`` (SMPL-H ``poses`` 156 or SMPL ``poses`` 72) <-> motion clips on our humanoid.

AMASS stores per-frame axis-angle rotations of the SMPL joints in SMPL's native Y-up body convention,
the root orientation already taking that body into AMASS's Z-up world, and ``trans``. Our humanoid's
rest frames are Z-up (x forward, y left), related to SMPL's native axes by the fixed rotation
``C`` (``v_ours = C v_smpl``). Then, for every joint, our world rotation is ``G C^T`` (G: SMPL global
rotation), so local rotations are ``C L C^T`` and the root is ``G_root C^T``. The world pelvis position
is ``trans + J0`` with J0 the mean-shape rest pelvis (body shape is dropped, as in the paper).
SMPL-H's two hand joints are replaced by fingers; our L_Hand/R_Hand are then zero.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.skeleton import BODIES, MUJOCO_PARENTS, MUJOCO_TO_SMPL, NUM_BODIES, SMPL_TO_MUJOCO
from kinpoly.motion.clip import DEFAULT_FPS, MotionClip, qpos_from_world_rotations
from kinpoly.motion.fileio import atomic_save_npz, load_npz, require_frames_and_finite

#: v_ours = C @ v_smpl_native (x_ours = z_smpl, y_ours = x_smpl, z_ours = y_smpl).
C_SMPL_TO_OURS = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
#: SMPL mean-shape rest pelvis joint J0 (added to ``trans`` by SMPL).
PELVIS_REST = np.array(BODIES[0].pos)


def smpl_pose_to_qpos(poses_aa: np.ndarray, trans: np.ndarray) -> np.ndarray:
    """SMPL axis-angle poses (T, 24, 3) in SMPL joint order and ``trans`` (T, 3) -> qpos (T, 76)."""
    smpl = rot.axis_angle_to_matrix(poses_aa)  # (T, 24, 3, 3), SMPL order, SMPL native axes
    local = C_SMPL_TO_OURS @ smpl @ C_SMPL_TO_OURS.T  # joints: C L C^T
    local[:, 0] = smpl[:, 0] @ C_SMPL_TO_OURS.T  # root: G C^T
    local = local[:, SMPL_TO_MUJOCO]
    world = _chain(local)
    return qpos_from_world_rotations(trans + PELVIS_REST, world)


def qpos_to_smpl_pose(qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of ``smpl_pose_to_qpos``: qpos (T, 76) -> axis-angle (T, 24, 3) SMPL order, trans (T, 3)."""
    mats = rot.quat_to_matrix(MotionClip(qpos).joint_quaternions())  # root world, joints local
    smpl = C_SMPL_TO_OURS.T @ mats @ C_SMPL_TO_OURS  # joints: L = C^T L_ours C
    smpl[:, 0] = mats[:, 0] @ C_SMPL_TO_OURS  # root: G = R_root C
    return rot.matrix_to_axis_angle(smpl[:, MUJOCO_TO_SMPL]), qpos[:, :3] - PELVIS_REST


def _text(value) -> str:
    value = np.asarray(value).item()
    return value.decode() if isinstance(value, bytes) else str(value)


def _chain(local: np.ndarray) -> np.ndarray:
    """Local rotations (T, 24, 3, 3), MuJoCo order, root world -> world rotations."""
    world = np.empty_like(local)
    world[:, 0] = local[:, 0]
    for k in range(1, NUM_BODIES):
        world[:, k] = world[:, MUJOCO_PARENTS[k]] @ local[:, k]
    return world


def read_amass(path: str | Path, fps: float = DEFAULT_FPS) -> MotionClip:
    """Read an AMASS npz into a clip resampled to ``fps`` (SMPL-H 156 or SMPL 72 ``poses``)."""
    data = load_npz(path, required=("poses", "trans"))
    poses, trans = np.asarray(data["poses"], dtype=np.float64), np.asarray(data["trans"], dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] not in (72, 156, 165):
        raise KinpolyError(f"'poses' must be (T, 72) SMPL or (T, 156) SMPL-H, got {poses.shape}", path)
    if trans.shape != (poses.shape[0], 3):
        raise KinpolyError(f"'trans' must be ({poses.shape[0]}, 3), got {trans.shape}", path)
    require_frames_and_finite(path, poses=poses, trans=trans)
    src_fps = float(data.get("mocap_framerate", data.get("mocap_frame_rate", 0.0)))
    if not src_fps > 0:
        raise KinpolyError("missing or non-positive 'mocap_framerate'", path)
    meta = {"surface_model": "smplh" if poses.shape[1] != 72 else "smpl",
            "gender": _text(data.get("gender", "neutral"))}
    if "kinpoly_meta" in data:
        try:
            meta.update(json.loads(str(data["kinpoly_meta"])))
        except json.JSONDecodeError as exc:
            raise KinpolyError(f"'kinpoly_meta' is not valid JSON ({exc})", path) from None
    aa = np.zeros((poses.shape[0], 24, 3))
    n_body = 24 if poses.shape[1] == 72 else 22
    aa[:, :n_body] = poses[:, : 3 * n_body].reshape(-1, n_body, 3)
    clip = MotionClip(smpl_pose_to_qpos(aa, trans), fps=src_fps, name=Path(path).stem,
                      source_format="amass", source_path=str(path), meta=meta)
    return clip.resampled(fps)


def write_amass(path: str | Path, clip: MotionClip) -> None:
    """Write ``clip`` as an AMASS-style npz: SMPL ``poses`` (T, 72), ``trans``, ``mocap_framerate``,
    zero ``betas`` (mean shape), ``gender`` "neutral", plus ``kinpoly_meta`` (JSON of ``clip.meta``, e.g.
    the furniture placement of a sit clip), which other tools ignore. Readable by ``read_amass``."""
    aa, trans = qpos_to_smpl_pose(clip.qpos)
    atomic_save_npz(path, poses=aa.reshape(len(aa), 72), trans=trans,
                    mocap_framerate=np.float64(clip.fps), betas=np.zeros(10), gender=np.str_("neutral"),
                    surface_model_type=np.str_("smpl"), kinpoly_meta=np.str_(json.dumps(clip.meta)))
