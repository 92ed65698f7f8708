"""The motion clip: a humanoid trajectory as the paper's 76-d qpos, usually at 30 Hz.

``qpos[t] = [root position (3, world, m), root quaternion (4, wxyz, world, w >= 0), 23 x 3 hinge angles
(rad, MuJoCo body order, each body's three hinges in its ``humanoid.hinges.HINGE_ORDERS`` order)]``.
Velocities follow MuJoCo's free-joint convention: ``qvel[t] = [root linear velocity (3, world), root
angular velocity (3, root's local frame), 69 hinge velocities]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import forward_kinematics_np, geom_lowest_z
from kinpoly.humanoid.hinges import hinge_to_quat, matrix_to_hinge, quat_to_hinge
from kinpoly.humanoid.skeleton import FOOT_INDICES, MUJOCO_PARENTS, NQ, NUM_JOINTS

DEFAULT_FPS = 30.0
def forward_differences(qpos: np.ndarray, dt: float) -> np.ndarray:
    """(T - 1, 75) velocities that move each pose of ``qpos`` (T, 76) to the next in ``dt``: root linear
    velocity (world), root angular velocity (in the root's frame, as MuJoCo's free joint), hinge rates."""
    q = qpos
    lin = (q[1:, :3] - q[:-1, :3]) / dt
    ang = rot.quat_to_angular_velocity(q[:-1, 3:7], q[1:, 3:7], dt, frame="local")
    hinge = rot.wrap_angle(q[1:, 7:] - q[:-1, 7:]) / dt
    return np.concatenate([lin, ang, hinge], axis=1)


@dataclass
class MotionClip:
    """A humanoid motion: qpos (T, 76) sampled at ``fps``, plus where it came from.

    ``meta`` carries source-specific facts that travel with the clip (e.g. the furniture's class and
    placement of a SAMP sit clip, the style and content of a Bandai clip, the retargeting scale).
    """

    qpos: np.ndarray
    fps: float = DEFAULT_FPS
    name: str = ""
    source_format: str = "kinpoly"
    source_path: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        q = np.array(self.qpos, dtype=np.float64)  # a copy: the caller's array is never modified
        where = self.source_path or None
        if q.ndim != 2 or q.shape[1] != NQ:
            raise KinpolyError(f"qpos must have shape (T, {NQ}), got {q.shape}", where)
        if q.shape[0] == 0:
            raise KinpolyError("the motion has no frames", where)
        if not np.all(np.isfinite(q)):
            bad = int(np.argwhere(~np.isfinite(q))[0, 0])
            raise KinpolyError(f"qpos has NaN or infinite values (first at frame {bad})", where)
        norms = np.linalg.norm(q[:, 3:7], axis=1)
        if np.any(norms < 1e-6):
            raise KinpolyError("root quaternion of zero length", where)
        if np.any(np.abs(norms - 1.0) > 1e-12):  # leave unit quaternions bit-identical
            q[:, 3:7] /= norms[:, None]
        q[:, 3:7] = rot.quat_standardize(q[:, 3:7])
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise KinpolyError(f"frame rate must be positive, got {self.fps}", where)
        self.qpos = q
        self.fps = float(self.fps)
        self.meta = dict(self.meta)  # clips made by replace() must not share one meta dict

    # -- basic facts -------------------------------------------------------------------------
    @property
    def num_frames(self) -> int:
        return int(self.qpos.shape[0])

    @property
    def duration_s(self) -> float:
        return self.num_frames / self.fps

    @property
    def dt(self) -> float:
        return 1.0 / self.fps

    def info(self) -> dict:
        return {"frames": self.num_frames, "fps": self.fps, "duration_s": round(self.duration_s, 4),
                "source_format": self.source_format}

    # -- derived quantities ------------------------------------------------------------------
    def qvel(self) -> np.ndarray:
        """(T, 75) velocities by forward finite differences; the last frame repeats the previous one."""
        if self.num_frames == 1:
            return np.zeros((1, NQ - 1))
        v = forward_differences(self.qpos, self.dt)
        return np.concatenate([v, v[-1:]], axis=0)

    def body_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """World body positions (T, 24, 3) and rotation matrices (T, 24, 3, 3), MuJoCo order."""
        return forward_kinematics_np(self.qpos)

    def joint_positions(self) -> np.ndarray:
        """World joint positions (T, 24, 3), MuJoCo body order."""
        return self.body_transforms()[0]

    def foot_lowest_z(self, frames: slice = slice(None)) -> np.ndarray:
        """(T,) lowest z over the ankle and toe geoms (of ``frames`` only, if given)."""
        pos, mats = forward_kinematics_np(self.qpos[frames])
        return geom_lowest_z(pos, mats)[:, FOOT_INDICES].min(axis=1)

    def lowest_z(self) -> np.ndarray:
        """(T,) lowest z over all geoms of the humanoid."""
        pos, mats = self.body_transforms()
        return geom_lowest_z(pos, mats).min(axis=1)

    # -- editing (each returns a new clip) ---------------------------------------------------
    def ground_aligned(self, window_s: float = 1.0) -> "MotionClip":
        """Shift the whole clip vertically so the lowest foot/toe geom touches z = 0 at the start.

        "The start" is the first ``window_s`` seconds, not the first frame, so a clip that begins
        mid-stride (both feet briefly off the floor) is not pushed into the floor.
        """
        q = self.qpos.copy()
        q[:, 2] -= self.foot_lowest_z(slice(0, max(1, int(round(window_s * self.fps))))).min()
        return replace(self, qpos=q)

    def trimmed(self, start: int = 0, stop: int | None = None) -> "MotionClip":
        """Frames ``[start, stop)`` (a ``valid_range`` in meta is moved along)."""
        first, last, _ = slice(start, stop).indices(self.num_frames)
        if last <= first:
            raise KinpolyError(f"trim [{start}, {stop}) leaves no frames of {self.num_frames}",
                               self.source_path or None)
        clip = replace(self, qpos=self.qpos[first:last].copy())
        if "valid_range" in self.meta:
            lo, hi = self.meta["valid_range"]
            clip.meta["valid_range"] = [min(max(lo - first, 0), last - first), min(max(hi - first, 0), last - first)]
        return clip

    def resampled(self, fps: float = DEFAULT_FPS) -> "MotionClip":
        """Resample to ``fps``: root position linearly, root and joint rotations by quaternion slerp."""
        if abs(fps - self.fps) < 1e-4 * fps:  # e.g. BVH "Frame Time: 0.0333333" is 30 Hz
            return replace(self, fps=float(fps))
        n_out = max(1, int(np.floor((self.num_frames - 1) * fps / self.fps + 1e-6)) + 1)
        t = np.arange(n_out) * (self.fps / fps)
        i0 = np.minimum(np.floor(t).astype(int), self.num_frames - 1)
        i1 = np.minimum(i0 + 1, self.num_frames - 1)
        w = (t - i0)[:, None]
        q = self.qpos
        quats = self.joint_quaternions()
        blend = rot.quat_slerp(quats[i0], quats[i1], w)
        root_pos = q[i0, :3] * (1 - w) + q[i1, :3] * w
        return replace(self, qpos=qpos_from_quaternions(root_pos, blend), fps=float(fps))

    def joint_quaternions(self) -> np.ndarray:
        """(T, 24, 4): the root's world quaternion, then each joint's local rotation as a quaternion."""
        local = hinge_to_quat(self.qpos[:, 7:].reshape(-1, NUM_JOINTS, 3))
        return np.concatenate([self.qpos[:, None, 3:7], local], axis=1)

    def rotated(self, yaw: float) -> "MotionClip":
        """The clip rotated by ``yaw`` (rad) about the world z axis through the origin, with the recorded
        object placement (if any); hinge angles are unchanged."""
        qz = rot.quat_from_yaw(np.array([float(yaw)]))[0]
        rz = rot.quat_to_matrix(qz)
        q = self.qpos.copy()
        q[:, :3] = q[:, :3] @ rz.T
        q[:, 3:7] = rot.quat_standardize(rot.quat_mul(qz[None], q[:, 3:7]))
        clip = replace(self, qpos=q)
        if "object_pos" in self.meta:
            clip.meta["object_pos"] = (rz @ np.asarray(self.meta["object_pos"], dtype=np.float64)).tolist()
        if "object_quat" in self.meta:
            clip.meta["object_quat"] = rot.quat_standardize(
                rot.quat_mul(qz, np.asarray(self.meta["object_quat"], dtype=np.float64))).tolist()
        return clip

    def translated(self, offset) -> "MotionClip":
        """The clip moved by ``offset`` (3,), with the recorded object placement (if any)."""
        offset = np.asarray(offset, dtype=np.float64)
        q = self.qpos.copy()
        q[:, :3] += offset
        clip = replace(self, qpos=q)
        if "object_pos" in self.meta:
            clip.meta["object_pos"] = (np.asarray(self.meta["object_pos"]) + offset).tolist()
        return clip

    @staticmethod
    def concatenate(clips: list["MotionClip"], continuous: bool = False) -> "MotionClip":
        """Join clips of one frame rate; ``continuous`` shifts each clip horizontally to start where the
        previous one ended."""
        if not clips:
            raise KinpolyError("nothing to concatenate")
        fps = {c.fps for c in clips}
        if len(fps) > 1:
            raise KinpolyError(f"cannot concatenate clips of different frame rates {sorted(fps)}")
        parts = [clips[0].qpos]
        for c in clips[1:]:
            q = c.qpos.copy()
            if continuous:
                q[:, :2] += parts[-1][-1, :2] - q[0, :2]
            parts.append(q)
        first = clips[0]
        return replace(first, qpos=np.concatenate(parts), name="+".join(c.name for c in clips))


def qpos_from_quaternions(root_pos: np.ndarray, quats: np.ndarray) -> np.ndarray:
    """Inverse of ``joint_quaternions``: root position (T, 3) and (T, 24, 4) -> qpos (T, 76)."""
    hinge = quat_to_hinge(quats[:, 1:])
    return np.concatenate([root_pos, quats[:, 0], hinge.reshape(len(root_pos), -1)], axis=1)


def qpos_from_world_rotations(root_pos: np.ndarray, world_rot: np.ndarray) -> np.ndarray:
    """Root position (T, 3) and world body rotations (T, 24, 3, 3) in MuJoCo order -> qpos (T, 76)."""
    parents = world_rot[:, MUJOCO_PARENTS[1:]]
    local = np.swapaxes(parents, -1, -2) @ world_rot[:, 1:]
    hinge = matrix_to_hinge(local)
    root_quat = rot.matrix_to_quat(world_rot[:, 0])
    return np.concatenate([root_pos, root_quat, hinge.reshape(len(root_pos), -1)], axis=1)

