"""Dataset statistics of egocentric sequences, as the paper's appendix tabulates its MoCap data.

Walking speed of a sequence = its mean horizontal camera speed: the head camera's xy path, smoothed with
a 0.5 s moving average (head bob and sway are not walking), divided by the duration. Per action: the
number of sequences and the mean / min / max / std of their speeds (m/s), and how many are synthetic.
"""

from __future__ import annotations

import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.scene.sequence import ACTIONS, EgoSequence

SMOOTH_S = 0.5


def walking_speed(seq: EgoSequence) -> float:
    """Mean horizontal speed (m/s) of the ground-truth camera over the sequence (module doc)."""
    xy = seq.head_pose[:, :2]
    k = max(1, int(round(SMOOTH_S * seq.fps)))
    if len(xy) > k:
        kernel = np.ones(k) / k
        xy = np.stack([np.convolve(xy[:, i], kernel, mode="valid") for i in range(2)], axis=1)
    path = np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()
    return float(path / max(seq.duration_s, 1e-9))


def dataset_stats(sequences: list[EgoSequence]) -> dict:
    """``{"per_action": {action: {"count", "speed_mean", "speed_min", "speed_max", "speed_std",
    "synthetic", "duration_mean_s"}}, "sequences": N}`` over the actions present (paper's order)."""
    if not sequences:
        raise KinpolyError("no sequences to summarize")
    per_action = {}
    for action in ACTIONS:
        group = [s for s in sequences if s.action == action]
        if not group:
            continue
        v = np.array([walking_speed(s) for s in group])
        per_action[action] = {
            "count": len(group), "speed_mean": round(float(v.mean()), 3), "speed_min": round(float(v.min()), 3),
            "speed_max": round(float(v.max()), 3), "speed_std": round(float(v.std()), 3),
            "synthetic": int(sum(s.synthetic for s in group)),
            "duration_mean_s": round(float(np.mean([s.duration_s for s in group])), 2)}
    return {"sequences": len(sequences), "per_action": per_action}


def object_centred_camera_paths(seq: EgoSequence) -> np.ndarray:
    """(T, 2) camera xy in the object's frame (the object at the origin, its yaw removed); sequences
    without an object are centred on their first camera position and its heading."""
    if seq.object_pose is not None:
        origin, quat = seq.object_pose[0, :3], seq.object_pose[0, 3:]
    else:
        origin, quat = seq.head_pose[0, :3], seq.head_pose[0, 3:]
    r = rot.quat_to_matrix(quat)
    yaw = np.arctan2(r[1, 0], r[0, 0])
    c, s = np.cos(-yaw), np.sin(-yaw)
    d = seq.head_pose[:, :2] - origin[:2]
    return np.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]], axis=1)
