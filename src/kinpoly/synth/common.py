"""What every interaction synthesizer shares: the skip signal, building the sequence, and the checks.

A synthesizer is ``synth_<action>(clip, rng, **params) -> EgoSequence``: it edits one real retargeted
clip (``MotionClip`` at 30 Hz) into an egocentric sequence of one action, places the object, and records
its own checks in ``meta["checks"]``. It raises ``SynthSkip`` when a source clip cannot serve (too short,
no turn, ...); the dataset builder then moves on to the next clip.

This package sits above the simulator: the checks replay the result kinematically in a scene with the
object (``sim.replay``) to measure foot sliding (FS) and penetration (PT) as the paper does.
"""

from __future__ import annotations

import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.metrics.physics import foot_sliding_mm, penetration_mm
from kinpoly.motion.clip import MotionClip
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
    """Kinematic-replay checks of a sequence with its object at its first-frame pose:
    ``{"fs_mm", "pt_mm", "max_accel", "source_max_accel", "source_fs_mm", "source_pt_mm"}``
    (the ``source_*`` entries only with ``source``)."""
    objects = () if seq.scene_object() is None else (seq.scene_object(),)
    replay = kinematic_replay(seq.clip(), objects)
    out = {"fs_mm": round(foot_sliding_mm(replay.toe_pos), 3), "pt_mm": round(penetration_mm(replay.penetration), 3),
           "max_accel": round(max_joint_accel(seq.qpos, seq.fps), 2)}
    if source is not None:
        src = kinematic_replay(source)
        out.update(source_fs_mm=round(foot_sliding_mm(src.toe_pos), 3),
                   source_pt_mm=round(penetration_mm(src.penetration), 3),
                   source_max_accel=round(max_joint_accel(source.qpos, source.fps), 2))
    return out
