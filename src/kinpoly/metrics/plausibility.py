"""Metrics of motion *files*: the physical plausibility of one motion (kinematic replay) and the paper's
metrics of an estimate against ground truth.

This module sits above the simulator (it replays motions in it), so ``kinpoly.metrics`` does not import it;
use ``from kinpoly.metrics.plausibility import ...``.
"""

from __future__ import annotations

import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.metrics.aggregate import sequence_metrics
from kinpoly.metrics.interaction import avoid_success, loco_success
from kinpoly.metrics.physics import foot_sliding_mm, penetration_mm
from kinpoly.motion.clip import MotionClip
from kinpoly.sim.replay import kinematic_replay

#: a frame whose mean joint position deviates more than this from ground truth counts as a fall (m), the
#: controller's termination rule
FALL_DEVIATION_M = 0.5


def replay_plausibility(clip: MotionClip) -> dict:
    """``{"frames", "fs_mm", "pt_mm"}`` of a clip replayed kinematically (floor only)."""
    replay = kinematic_replay(clip)
    fs = foot_sliding_mm(replay.toe_pos) if replay.frames >= 2 else 0.0
    return {"frames": replay.frames, "fs_mm": round(fs, 4), "pt_mm": round(penetration_mm(replay.penetration), 4)}


def compare_motions(pred: MotionClip, gt: MotionClip, action: str | None = None) -> dict:
    """The paper's metrics of ``pred`` against ``gt`` (both at one frame rate; the common length is used).

    FS and PT are those of ``pred`` (kinematic replay). With ``action``, ``s_inter`` is judged where two
    motion files suffice: "loco" (no fall) and "avoid" (no fall, end within 50 cm of ground truth; the
    obstacle contact needs a simulated scene and is not checked here). A fall is a frame whose mean joint
    deviation from ground truth exceeds ``FALL_DEVIATION_M``.
    """
    if abs(pred.fps - gt.fps) > 1e-6:
        raise KinpolyError(f"frame rates differ: {pred.fps} vs {gt.fps} Hz")
    if action in ("sit", "push", "step"):
        raise KinpolyError(f"judging '{action}' needs the simulated object's state and contacts, which two "
                           "motion files do not hold; use --action loco/avoid or omit --action")
    n = min(pred.num_frames, gt.num_frames)
    pred, gt = pred.trimmed(0, n), gt.trimmed(0, n)
    pj, gj = pred.joint_positions(), gt.joint_positions()
    replay = kinematic_replay(pred)
    fell = bool(np.any(np.linalg.norm(pj - gj, axis=-1).mean(axis=1) > FALL_DEVIATION_M))
    success = None
    if action == "loco":
        success = loco_success(fell)
    elif action == "avoid":
        success = avoid_success(np.zeros(n, dtype=bool), pred.qpos[-1, :3], gt.qpos[-1, :3], fell)
    row = sequence_metrics(pred.qpos, gt.qpos, pj, gj, foot_pos=replay.toe_pos, depths=replay.penetration,
                           action=action, success=success)
    row = {k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()}
    return {"frames": n, **row, "fell": fell}

