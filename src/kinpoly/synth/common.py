"""What every interaction synthesizer shares: the skip signal, building the sequence, and the checks.

A synthesizer is ``synth_<action>(clip, rng, **params) -> EgoSequence``: it edits one real retargeted
clip (``MotionClip`` at 30 Hz) into an egocentric sequence of one action, places the object, and records
its own checks in ``meta["checks"]``. It raises ``SynthSkip`` when a source clip cannot serve (too short,
no turn, ...); the dataset builder then moves on to the next clip.

This package sits above the simulator: the checks replay the result kinematically in a scene with the
object (``sim.replay``) to measure foot sliding (FS) and penetration (PT) as the paper does; an object
that moves (a pushed box) is put at each frame's pose for its frame.

Also shared: ``smootherstep`` (the blend weights of every edit), ``walk_path`` (where a walker is
heading, smoothed over the gait), ``geom_extent`` (how far the body reaches in a direction) and
``one_torch_thread`` (synthesis runs torch single-threaded, ``humanoid.ik``'s) and ``blend_poses`` (a
slerp from one motion into another).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.metrics.physics import foot_sliding_mm, penetration_mm
from kinpoly.humanoid.ik import hinge_limits, one_torch_thread  # noqa: F401 (one_torch_thread: re-exported)
from kinpoly.humanoid.skeleton import MUJOCO_NAMES
from kinpoly.motion.clip import MotionClip, qpos_from_quaternions
from kinpoly.scene.camera import head_camera_pose
from kinpoly.scene.sequence import ACTION_OBJECTS, EgoSequence
from kinpoly.sim.replay import kinematic_replay


class SynthSkip(KinpolyError):
    """This source clip cannot be made into a sequence of this action (the message says why)."""


def max_joint_accel(qpos: np.ndarray, fps: float = 30.0) -> float:
    """Largest joint acceleration (m/s^2) over frames and joints: second differences of FK positions."""
    pos = MotionClip(qpos, fps=fps).joint_positions()
    if len(pos) < 3:
        return 0.0
    acc = (pos[2:] - 2.0 * pos[1:-1] + pos[:-2]) * fps * fps
    return float(np.linalg.norm(acc, axis=-1).max())


def make_sequence(name: str, action: str, qpos: np.ndarray, source: MotionClip, object_size=None,
                  object_pose: np.ndarray | None = None, synthetic: bool = True, **meta) -> EgoSequence:
    """An ``EgoSequence`` of ``action`` with the camera from the head, the action's object class, and
    ``meta`` = ``{"source", "synthetic", **meta}``."""
    cls = ACTION_OBJECTS[action]
    if cls and object_pose is not None and np.asarray(object_pose).ndim == 1:
        object_pose = np.repeat(np.asarray(object_pose, dtype=np.float64)[None], len(qpos), axis=0)
    return EgoSequence(name=name, action=action, qpos=qpos, head_pose=head_camera_pose(qpos),
                       object_class=cls, object_size=np.zeros(0) if object_size is None else object_size,
                       object_pose=object_pose if cls else None, fps=source.fps,
                       meta={"source": source.source_path or source.name, "synthetic": bool(synthetic), **meta})


def physics_checks(seq: EgoSequence, source: MotionClip | None = None) -> dict:
    """Kinematic-replay checks of a sequence with its object (a free one at each frame's pose, a static one
    where it stands):
    ``{"fs_mm", "pt_mm", "max_accel", "source_max_accel", "source_fs_mm", "source_pt_mm"}``
    (the ``source_*`` entries only with ``source``)."""
    obj = seq.scene_object()
    replay = kinematic_replay(seq.clip(), () if obj is None else (obj,),
                              {obj.name: seq.object_pose} if obj is not None and obj.free else None)
    out = {"fs_mm": round(foot_sliding_mm(replay.toe_pos), 3), "pt_mm": round(penetration_mm(replay.penetration), 3),
           "max_accel": round(max_joint_accel(seq.qpos, seq.fps), 2)}
    if source is not None:
        src = kinematic_replay(source)
        out.update(source_fs_mm=round(foot_sliding_mm(src.toe_pos), 3),
                   source_pt_mm=round(penetration_mm(src.penetration), 3),
                   source_max_accel=round(max_joint_accel(source.qpos, source.fps), 2))
    return out


def smootherstep(u) -> np.ndarray:
    """Perlin's quintic ramp ``6u^5 - 15u^4 + 10u^3`` of ``u`` clipped to [0, 1]: 0 -> 1 with zero velocity
    and acceleration at both ends, so a blend weighted by it adds no acceleration jump."""
    u = np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0)
    return u * u * u * (u * (6.0 * u - 15.0) + 10.0)


@dataclass(frozen=True)
class WalkPath:
    """A walker's path with the gait's sway filtered out, per frame."""

    centre: np.ndarray  # (T, 2) smoothed root xy, world
    heading: np.ndarray  # (T,) direction of travel (rad about z, unwrapped)
    speed: np.ndarray  # (T,) horizontal speed of the smoothed root, m/s
    facing: np.ndarray  # (T,) smoothed root yaw (rad, unwrapped): where the pelvis faces

    def direction(self) -> np.ndarray:
        """(T, 2) unit vectors of ``heading``."""
        return np.stack([np.cos(self.heading), np.sin(self.heading)], axis=1)

    def facing_offset_deg(self) -> float:
        """How far (degrees, 0..180) the pelvis faces from the direction of travel, on average (a
        circular mean: about 0 walking forward, 180 walking backwards, 90 sideways)."""
        d = self.facing - self.heading
        return float(np.degrees(np.abs(np.arctan2(np.sin(d).mean(), np.cos(d).mean()))))


def walk_path(qpos: np.ndarray, fps: float, sigma_s: float = 0.4) -> WalkPath:
    """The smoothed path of the root of qpos (T, 76): a Gaussian filter of ``sigma_s`` seconds (about a
    stride) on the root's xy and yaw; the heading is the direction of the smoothed velocity."""
    q = np.asarray(qpos, dtype=np.float64)
    sigma = max(sigma_s * fps, 1e-6)
    centre = _smooth_trend(q[:, :2], sigma)
    vel = np.gradient(centre, axis=0) * fps if len(q) > 1 else np.zeros_like(centre)
    heading = np.unwrap(np.arctan2(vel[:, 1], vel[:, 0]))
    facing = _smooth_trend(np.unwrap(rot.quat_yaw(q[:, 3:7]))[:, None], sigma)[:, 0]
    return WalkPath(centre=centre, heading=heading, speed=np.linalg.norm(vel, axis=1), facing=facing)


def _smooth_trend(x: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian filter of x (T, D) over time that keeps a linear trend up to both ends: the signal is
    extended by point reflection about its end values (a clip cut mid-walk would otherwise seem to
    slow down at its ends)."""
    n = min(int(4.0 * sigma) + 1, len(x) - 1)
    if n < 1:
        return x.copy()
    padded = np.concatenate([2.0 * x[:1] - x[n:0:-1], x, 2.0 * x[-1:] - x[-2:-n - 2:-1]])
    return gaussian_filter1d(padded, sigma, axis=0, mode="nearest")[n:n + len(x)]


def blend_poses(a: np.ndarray, b: np.ndarray, w: np.ndarray, joints: Sequence[str] = ()) -> np.ndarray:
    """Poses (T, 76) from ``a`` (w = 0) to ``b`` (w = 1) by the weights ``w`` (T,): root position
    linearly, root and joint rotations by slerp (the shortest path of each joint, which Euler angles
    do not follow). The hinges of ``joints`` are kept inside the joint limits (a slerp between two poses
    inside the limits can leave them slightly)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)[:, None]
    qa, qb = MotionClip(a).joint_quaternions(), MotionClip(b).joint_quaternions()
    out = qpos_from_quaternions(a[:, :3] + w * (b[:, :3] - a[:, :3]), rot.quat_slerp(qa, qb, w))
    # three hinges reach each rotation twice, (a0, a1, a2) and (a0 + pi, pi - a1, a2 + pi); the
    # conversion returns |a1| <= pi/2, so keep whichever is nearer the angles' own blend (a shoulder
    # raised past 90 degrees must stay raised, not turn into its twin)
    ha, hb = a[:, 7:].reshape(len(a), -1, 3), b[:, 7:].reshape(len(b), -1, 3)
    near = ha + w[:, :, None] * rot.wrap_angle(hb - ha)
    one = out[:, 7:].reshape(len(a), -1, 3)
    twin = rot.wrap_angle(np.stack([one[..., 0] + np.pi, np.pi - one[..., 1], one[..., 2] + np.pi], axis=-1))
    dist = lambda h: np.abs(rot.wrap_angle(h - near)).sum(-1, keepdims=True)  # noqa: E731
    out[:, 7:] = np.where(dist(twin) < dist(one), twin, one).reshape(len(a), -1)
    for name in joints:
        k = 7 + 3 * (MUJOCO_NAMES.index(name) - 1)
        lim = hinge_limits(name)
        out[:, k:k + 3] = np.clip(out[:, k:k + 3], lim[:, 0], lim[:, 1])
    return out
