"""Where a static object is, from the detections so far: a causal, distance-weighted average.

An object detector errs more the farther the object is and errs alike on consecutive frames (the
detection model of ``scene.noise``); the object itself stays where it is until someone touches it. So
the best causal estimate of its pose after frames ``0..t`` is not the newest detection, nor the first
(taken farthest away), but a weighted average of all of them, each weighted by the inverse of its
expected variance: ``w_t = 1 / (1 + d_t / distance_scale)^2`` with ``d_t`` the camera-object distance
of frame ``t`` (a detection at ``distance_scale`` metres counts a quarter of one at the camera; an
infinite scale weights all alike, and on EGO12/val the loop does as well with that). The
closed loop (``estimate.EstimateConfig.object_placement``) puts the simulated object there until the
humanoid first touches it. On EGO12/val the first detection is 6.8-13.0 cm from the true position
(medians by action) and this average 3.0-5.6 cm when the wearer arrives (sit-downs, which start next
to the chair, gain least) (``benchmarks/object_placement.py``).

Positions average componentwise; orientations as the normalized weighted sum of the unit quaternions,
each flipped into the first one's hemisphere (for the few degrees detections scatter, the rotation
closest to their weighted mean).
"""

from __future__ import annotations

import numpy as np

from kinpoly.errors import KinpolyError

DISTANCE_SCALE = 2.0  # m: the distance at which a detection's error std doubles (scene.noise's default)

#: where the closed loop puts the simulated object (``estimate.EstimateConfig.object_placement``):
#: ``first``, its first detected pose, then only the physics moves it; ``average`` (ours), the
#: :class:`DetectionAverage` of the detections so far, updated every frame until a humanoid body first
#: touches the object
OBJECT_PLACEMENTS = ("first", "average")
DEFAULT_OBJECT_PLACEMENT = "average"

#: the object pose the kinematic policy reads each frame (``estimate.EstimateConfig.object_input``):
#: ``detection``, the frame's detection (the paper's input); ``average`` (ours), for the object classes
#: that stay where they are (:data:`STAYS_PUT`) the :class:`DetectionAverage` up to that frame, for the
#: others the detection (a pushed box moves: an average of where it was would lag behind it)
OBJECT_INPUTS = ("detection", "average")
DEFAULT_OBJECT_INPUT = "average"
STAYS_PUT = ("chair", "step_box", "obstacle")


def check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    """A clear error unless ``value`` (of the option ``name``) is one of ``choices``."""
    if value not in choices:
        raise KinpolyError(f"{name} must be one of {', '.join(choices)}, got {value!r}")


class DetectionAverage:
    """The running, distance-weighted average of one object's detected poses (module doc)."""

    def __init__(self, distance_scale: float = DISTANCE_SCALE):
        if not distance_scale > 0:
            raise KinpolyError(f"the detection average's distance scale must be positive (inf: uniform weights), "
                               f"got {distance_scale}")
        self.distance_scale = float(distance_scale)
        self._pos = np.zeros(3)
        self._quat = np.zeros(4)
        self._first_quat: np.ndarray | None = None
        self._weight = 0.0
        self.count = 0

    def add(self, detection: np.ndarray, camera: np.ndarray) -> None:
        """One frame's detected object pose (7,) and the camera pose (7,) it was seen from (position +
        wxyz quaternion, the same world)."""
        det = np.asarray(detection, dtype=np.float64).reshape(7)
        d = float(np.linalg.norm(det[:3] - np.asarray(camera, dtype=np.float64)[:3]))
        w = 1.0 / (1.0 + d / self.distance_scale) ** 2
        q = det[3:] / np.linalg.norm(det[3:])
        if self._first_quat is None:
            self._first_quat = q
        elif q @ self._first_quat < 0:
            q = -q
        self._pos += w * det[:3]
        self._quat += w * q
        self._weight += w
        self.count += 1

    @property
    def pose(self) -> np.ndarray:
        """The average pose (7,) of the detections added so far."""
        if not self.count:
            raise KinpolyError("no detection has been added")
        q = self._quat / np.linalg.norm(self._quat)
        return np.concatenate([self._pos / self._weight, q])


def running_average(detections: np.ndarray, cameras: np.ndarray, distance_scale: float = DISTANCE_SCALE) -> np.ndarray:
    """Frame t's :class:`DetectionAverage` of ``detections[:t + 1]`` (T, 7) seen from ``cameras`` (T, 7),
    for every frame (T, 7): where the closed loop places the object at frame t while it is untouched."""
    average, out = DetectionAverage(distance_scale), np.empty((len(detections), 7))
    for t, (det, cam) in enumerate(zip(np.asarray(detections, dtype=np.float64), np.asarray(cameras, dtype=np.float64))):
        average.add(det, cam)
        out[t] = average.pose
    return out


def averaged_detections(detections: np.ndarray, cameras: np.ndarray, object_class: str | None) -> np.ndarray:
    """The object poses (T, 7) the kinematic policy reads with ``object_input="average"``: for a class
    in :data:`STAYS_PUT` the :func:`running_average`, for any other class the detections themselves.
    (Training's inputs; the closed loop computes the same frame by frame.)"""
    if object_class not in STAYS_PUT:
        return np.array(detections, dtype=np.float64)
    return running_average(detections, cameras)
