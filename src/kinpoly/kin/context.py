"""The kinematic policy's inputs: ``c_t = T_AC(q_t, o_{t+1}, h_{t+1})`` for ``pi_step`` (paper Sec. 3.2)
and the per-frame scene features ``pi_init`` reads to estimate the first pose.

Batched over B (leading dim), torch, differentiable in the pose (the rollout backpropagates through
``c_t`` into the previous steps), no per-joint Python loops.

Frames
------
* **world**: Z-up, floor at z = 0, metres, quaternions wxyz.
* **agent-centric (heading) frame** of a pose ``q_t``: origin at its root (pelvis) position, axes the
  world axes turned about +Z by the root's heading ``psi = quat_yaw(q_root)``; orientation
  ``h = yaw_quat(q_root)``. A world vector ``v`` reads ``conj(h) v h`` in it, a world orientation ``q``
  reads ``conj(h) * q``. The same frame as the UHC's (``kinpoly.uhc.observation``).
* **scene frame** (``pi_init`` only, no pose exists yet): origin at the first input camera's floor
  point ``(x, y, 0)``, axes turned by that camera's heading.

Rotations of things that can face any way relative to the agent (object, camera) are given as 6D
(``geometry.rotations.matrix_to_6d``, continuous); the root's heading-free rotation is a w >= 0
quaternion like the UHC's (a heading-free human pelvis never comes near the 180 degrees where that sign
choice jumps).

``pi_step`` context terms (sizes sum to :data:`CONTEXT_DIM` = 107)
--------------------------------------------------------------------
======================  ====  ==========================================================================
name                    size  definition
======================  ====  ==========================================================================
root_height                1  root z (world; the floor is z = 0, so this is height above the floor)
root_rot_ac                4  ``r'^rot_t``: root quaternion with its heading removed, ``conj(h) * q_root``
joint_angles              69  ``j^rot_t``: the 69 hinge angles of ``q_t`` as in qpos
object_ac                 18  ``o'_{t+1}``: present flag (1), class one-hot (4, :data:`OBJECT_CLASSES`),
                              size vector zero-padded to 4 (4), NEXT object position relative to the
                              root in the heading frame (3), its orientation in the heading frame as 6D
                              (6); all zeros when the sequence has no object
camera_ac                  9  ``h'_{t+1}``: NEXT camera position relative to the root in the heading
                              frame (3), its orientation in the heading frame as 6D (6)
camera_velocity_ac         6  camera motion from t to t+1: linear velocity ``(p_{t+1} - p_t) / dt`` (3)
                              and world angular velocity ``axis_angle(q_{t+1} conj(q_t)) / dt`` (3),
                              both rotated into the heading frame (m/s, rad/s)
======================  ====  ==========================================================================

Our choices where the paper is silent: the root height (the UHC's ``q'_t`` carries it too; without it
a sequence without an object gives no cue to the floor); the object's size (the paper assumes a known
"rough size"; our chairs' seat heights range 0.24 - 0.55 m); the camera velocity (the paper's data
carries head velocities, ``head_vels``, and it is the "movement cue" that does not depend on where the
policy has drifted). The mode of interaction is the object class here (one class per action).

``pi_init`` frame features (sizes sum to :data:`INIT_CONTEXT_DIM` = 33), all in the scene frame
-------------------------------------------------------------------------------------------------
camera position (3), camera orientation 6D (6), camera velocity (6, the last frame repeats the one
before), object present/class/size (9), object position (3) and orientation 6D (6) (zeros without an
object).

Every term is invariant to rotating the whole scene about +Z and translating it horizontally; heights
are measured from the floor, so a vertical shift changes ``root_height`` (and the scene-frame z's) only.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.skeleton import NQ, NUM_JOINTS
from kinpoly.scene.objects import OBJECT_SIZES

__all__ = [
    "CONTEXT_DIM",
    "CONTEXT_TERMS",
    "DT",
    "INIT_CONTEXT_DIM",
    "OBJECT_CLASSES",
    "OBJECT_STATIC_DIM",
    "ContextInputs",
    "camera_ac",
    "camera_velocity",
    "camera_velocity_ac",
    "context",
    "context_slices",
    "init_context",
    "joint_angles",
    "object_ac",
    "object_static",
    "pose_in_frame",
    "prepare_context_inputs",
    "root_height",
    "root_rot_ac",
    "scene_frame",
]

#: the policy's time step (s): the paper's 30 Hz
DT = 1.0 / 30.0
#: object classes in one-hot order
OBJECT_CLASSES: tuple[str, ...] = ("chair", "push_box", "step_box", "obstacle")
assert set(OBJECT_CLASSES) == set(OBJECT_SIZES)
#: longest class size vector (the chair's 4 numbers); shorter ones are zero-padded
OBJECT_SIZE_DIM = max(len(s) for s in OBJECT_SIZES.values())
#: present flag + class one-hot + padded size
OBJECT_STATIC_DIM = 1 + len(OBJECT_CLASSES) + OBJECT_SIZE_DIM
CONTEXT_DIM = 107
INIT_CONTEXT_DIM = 33


def _check(x: torch.Tensor, shape: tuple, name: str) -> None:
    """``shape`` with -1 for any size; a mismatch is the caller's error."""
    if x.ndim != len(shape) or any(s != -1 and s != d for s, d in zip(shape, x.shape)):
        want = "(" + ", ".join("*" if s == -1 else str(s) for s in shape) + ")"
        raise KinpolyError(f"{name} must have shape {want}, got {tuple(x.shape)}")


def object_static(object_class: str, object_size=None) -> np.ndarray:
    """One sequence's fixed object facts (:data:`OBJECT_STATIC_DIM`,) float64: present flag, class
    one-hot over :data:`OBJECT_CLASSES`, the size vector zero-padded to 4; all zeros for ``""`` (none).
    ``object_size`` defaults to the class's ``OBJECT_SIZES``."""
    out = np.zeros(OBJECT_STATIC_DIM)
    if not object_class:
        return out
    if object_class not in OBJECT_CLASSES:
        raise KinpolyError(f"unknown object class {object_class!r}; known: {', '.join(OBJECT_CLASSES)}")
    size = np.asarray(OBJECT_SIZES[object_class] if object_size is None else object_size, dtype=np.float64).ravel()
    if size.shape != (len(OBJECT_SIZES[object_class]),):
        raise KinpolyError(f"a {object_class} size is {len(OBJECT_SIZES[object_class])} numbers, got {size.shape}")
    out[0] = 1.0
    out[1 + OBJECT_CLASSES.index(object_class)] = 1.0
    out[1 + len(OBJECT_CLASSES):1 + len(OBJECT_CLASSES) + size.size] = size
    return out


# ---------------------------------------------------------------------------
# frame helpers
# ---------------------------------------------------------------------------


def pose_in_frame(origin: torch.Tensor, heading: torch.Tensor, pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """World poses (..., 7) read in frames with origins (..., 3) and pure-yaw orientations (..., 4)
    (broadcasting): position ``conj(h) (p - origin) h`` (..., 3) and rotation matrix of
    ``conj(h) * q`` (..., 3, 3)."""
    pos = rot.quat_apply_inverse(heading, pose[..., :3] - origin)
    quat = rot.quat_mul(rot.quat_conjugate(heading), rot.quat_normalize(pose[..., 3:7]))
    return pos, rot.quat_to_matrix(quat)


def camera_velocity(camera: torch.Tensor, camera_next: torch.Tensor, dt: float = DT) -> torch.Tensor:
    """World camera velocity (..., 6) between consecutive poses (..., 7): linear ``(p' - p) / dt`` (3)
    and angular ``axis_angle(q' conj(q)) / dt`` (3, world axes)."""
    lin = (camera_next[..., :3] - camera[..., :3]) / dt
    ang = rot.quat_to_angular_velocity(rot.quat_normalize(camera[..., 3:7]),
                                       rot.quat_normalize(camera_next[..., 3:7]),
                                       torch.full(camera.shape[:-1], dt, dtype=camera.dtype, device=camera.device))
    return torch.cat([lin, ang], dim=-1)


def scene_frame(camera0: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The scene frame of first cameras (B, 7): origin (B, 3) at the camera's floor point and its
    heading (B, 4)."""
    origin = torch.cat([camera0[:, :2], torch.zeros_like(camera0[:, 2:3])], dim=-1)
    return origin, rot.yaw_quat(rot.quat_normalize(camera0[:, 3:7]))


# ---------------------------------------------------------------------------
# pi_step context terms
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ContextInputs:
    """What the context terms read, made by :func:`prepare_context_inputs`.

    ``qpos`` (B, 76) the current pose ``q_t`` (root quaternion normalized); ``camera`` and
    ``camera_next`` (B, 7) input camera poses at t and t+1; ``object_next`` (B, 7) input object pose at
    t+1 (any unit pose when absent); ``object_static`` (B, 9) from :func:`object_static`; ``heading``
    (B, 4) the root's pure-yaw quaternion ``h``; ``dt`` the frame time (s).
    """

    qpos: torch.Tensor
    camera: torch.Tensor
    camera_next: torch.Tensor
    object_next: torch.Tensor
    object_static: torch.Tensor
    heading: torch.Tensor
    dt: float


def prepare_context_inputs(qpos: torch.Tensor, camera: torch.Tensor, camera_next: torch.Tensor,
                           object_next: torch.Tensor, object_static: torch.Tensor, dt: float = DT) -> ContextInputs:
    """Check shapes, convert to ``qpos``'s dtype (numpy is accepted), normalize the root quaternion and
    compute the heading (see :class:`ContextInputs` for the arguments)."""
    qpos, camera, camera_next, object_next, object_static = (
        torch.as_tensor(x) for x in (qpos, camera, camera_next, object_next, object_static))
    _check(qpos, (-1, NQ), "qpos")
    b = qpos.shape[0]
    for x, name in ((camera, "camera"), (camera_next, "camera_next"), (object_next, "object_next")):
        _check(x, (b, 7), name)
    _check(object_static, (b, OBJECT_STATIC_DIM), "object_static")
    if not dt > 0:
        raise KinpolyError(f"dt must be positive, got {dt}")
    to = lambda x: x.to(qpos.dtype)  # noqa: E731
    qpos = torch.cat([qpos[:, :3], rot.quat_normalize(qpos[:, 3:7]), qpos[:, 7:]], dim=-1)
    return ContextInputs(qpos=qpos, camera=to(camera), camera_next=to(camera_next), object_next=to(object_next),
                         object_static=to(object_static), heading=rot.yaw_quat(qpos[:, 3:7]), dt=float(dt))


def root_height(x: ContextInputs) -> torch.Tensor:
    """Root height above the floor (B, 1): world z of the root."""
    return x.qpos[:, 2:3]


def root_rot_ac(x: ContextInputs) -> torch.Tensor:
    """``r'^rot_t`` (B, 4): root quaternion with its heading removed, ``conj(h) * q_root``, w >= 0."""
    return rot.quat_standardize(rot.quat_mul(rot.quat_conjugate(x.heading), x.qpos[:, 3:7]))


def joint_angles(x: ContextInputs) -> torch.Tensor:
    """``j^rot_t`` (B, 69): the hinge angles of ``q_t`` (rad, qpos order)."""
    return x.qpos[:, 7:]


def object_ac(x: ContextInputs) -> torch.Tensor:
    """``o'_{t+1}`` (B, 18): present flag, class one-hot, padded size (9, :func:`object_static`), then
    the NEXT object pose in the heading frame of ``q_t``: position relative to the root (3) and
    orientation 6D (6). Zero for sequences without an object (flag 0)."""
    pos, mat = pose_in_frame(x.qpos[:, :3], x.heading, x.object_next)
    present = x.object_static[:, :1]
    return torch.cat([x.object_static, present * pos, present * rot.matrix_to_6d(mat)], dim=-1)


def camera_ac(x: ContextInputs) -> torch.Tensor:
    """``h'_{t+1}`` (B, 9): the NEXT camera pose in the heading frame of ``q_t``: position relative to
    the root (3), orientation 6D (6)."""
    pos, mat = pose_in_frame(x.qpos[:, :3], x.heading, x.camera_next)
    return torch.cat([pos, rot.matrix_to_6d(mat)], dim=-1)


def camera_velocity_ac(x: ContextInputs) -> torch.Tensor:
    """Camera velocity from t to t+1 (B, 6): :func:`camera_velocity` with both 3-vectors rotated into
    the heading frame of ``q_t``."""
    vel = camera_velocity(x.camera, x.camera_next, x.dt).reshape(-1, 2, 3)
    return rot.quat_apply_inverse(x.heading[:, None, :], vel).reshape(-1, 6)


#: name -> (term function of :class:`ContextInputs`, size), in concatenation order
CONTEXT_TERMS: dict[str, tuple[Callable[[ContextInputs], torch.Tensor], int]] = {
    "root_height": (root_height, 1),
    "root_rot_ac": (root_rot_ac, 4),
    "joint_angles": (joint_angles, 3 * NUM_JOINTS),
    "object_ac": (object_ac, OBJECT_STATIC_DIM + 9),
    "camera_ac": (camera_ac, 9),
    "camera_velocity_ac": (camera_velocity_ac, 6),
}
assert sum(size for _, size in CONTEXT_TERMS.values()) == CONTEXT_DIM


def context_slices() -> dict[str, slice]:
    """name -> slice of that term in the :data:`CONTEXT_DIM` context."""
    out, start = {}, 0
    for name, (_, size) in CONTEXT_TERMS.items():
        out[name] = slice(start, start + size)
        start += size
    return out


def context(qpos: torch.Tensor, camera: torch.Tensor, camera_next: torch.Tensor, object_next: torch.Tensor,
            object_static: torch.Tensor, dt: float = DT) -> torch.Tensor:
    """``T_AC``: current pose (B, 76), input cameras at t and t+1 (B, 7), input object pose at t+1
    (B, 7), object facts (B, 9) -> context ``c_t`` (B, :data:`CONTEXT_DIM`), the terms of
    :data:`CONTEXT_TERMS` in order (dtype of ``qpos``)."""
    x = prepare_context_inputs(qpos, camera, camera_next, object_next, object_static, dt)
    return torch.cat([fn(x) for fn, _ in CONTEXT_TERMS.values()], dim=-1)


# ---------------------------------------------------------------------------
# pi_init frame features
# ---------------------------------------------------------------------------


def init_context(camera: torch.Tensor, object_pose: torch.Tensor, object_static: torch.Tensor,
                 dt: float = DT) -> torch.Tensor:
    """Per-frame scene features (B, K, :data:`INIT_CONTEXT_DIM`) of input cameras (B, K, 7), input
    object poses (B, K, 7) and object facts (B, 9), in the scene frame of the first camera (see the
    module docstring); K >= 2 frames. numpy is accepted."""
    camera, object_pose, object_static = (torch.as_tensor(x) for x in (camera, object_pose, object_static))
    _check(camera, (-1, -1, 7), "camera")
    b, k = camera.shape[:2]
    if k < 2:
        raise KinpolyError(f"pi_init needs at least 2 frames of camera input, got {k}")
    _check(object_pose, (b, k, 7), "object_pose")
    _check(object_static, (b, OBJECT_STATIC_DIM), "object_static")
    object_pose, object_static = object_pose.to(camera.dtype), object_static.to(camera.dtype)
    origin, heading = scene_frame(camera[:, 0])
    origin, heading = origin[:, None], heading[:, None]
    cam_pos, cam_mat = pose_in_frame(origin, heading, camera)
    vel = camera_velocity(camera[:, :-1], camera[:, 1:], dt)
    vel = torch.cat([vel, vel[:, -1:]], dim=1).reshape(b, k, 2, 3)
    vel = rot.quat_apply_inverse(heading[:, :, None], vel).reshape(b, k, 6)
    obj_pos, obj_mat = pose_in_frame(origin, heading, object_pose)
    present = object_static[:, None, :1]
    static = object_static[:, None].expand(b, k, OBJECT_STATIC_DIM)
    return torch.cat([cam_pos, rot.matrix_to_6d(cam_mat), vel, static, present * obj_pos,
                      present * rot.matrix_to_6d(obj_mat)], dim=-1)
