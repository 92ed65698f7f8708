"""Human-object interaction success, S_inter (Kin_poly appendix), one rule per action.

Each rule takes the per-frame arrays it needs (measured by the simulator layer: contacts as (T,) bool,
positions in metres, world Z-up) and ``fell``; a sequence in which the humanoid fell at any point is
unsuccessful whatever else happened. ``fell`` is a bool, or a (T,) bool array (a fall if any is True).
"""

from __future__ import annotations

import inspect
from typing import Any

import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.metrics._checks import bool_frames, fell_flag, float_array, positive

__all__ = [
    "ACTIONS",
    "avoid_success",
    "interaction_success",
    "loco_success",
    "push_success",
    "sit_success",
    "step_success",
]


def _same_length(arrays: dict[str, np.ndarray]) -> None:
    lengths = {name: a.shape[0] for name, a in arrays.items()}
    if len(set(lengths.values())) > 1:
        listed = ", ".join(f"{n}={t}" for n, t in lengths.items())
        raise KinpolyError(f"per-frame arrays must have the same number of frames, got {listed}")


def sit_success(pelvis_contact: np.ndarray, left_hip_contact: np.ndarray, right_hip_contact: np.ndarray,
                fell: Any) -> bool:
    """Sitting down: the pelvis touches the chair at some frame, or both hip bodies (the roots of the
    legs, ``L_Hip`` and ``R_Hip``) touch it at the same frame; and no fall.

    Shapes: three (T,) bool arrays, True where that body is in contact with the chair.
    """
    pelvis = bool_frames(pelvis_contact, "pelvis_contact")
    left = bool_frames(left_hip_contact, "left_hip_contact")
    right = bool_frames(right_hip_contact, "right_hip_contact")
    _same_length({"pelvis_contact": pelvis, "left_hip_contact": left, "right_hip_contact": right})
    if fell_flag(fell):
        return False
    return bool(np.any(pelvis | (left & right)))


def push_success(object_pos: np.ndarray, fell: Any, min_displacement: float = 0.10) -> bool:
    """Pushing a box: the box moved more than ``min_displacement`` (m, default 10 cm); and no fall.

    ``object_pos`` (T, 3), metres, the box's world position per frame. Moved = at some frame the full
    3-D distance from its position at frame 0 is strictly greater than ``min_displacement``.
    """
    p = float_array(object_pos, "object_pos", ndim=2, last=3, shape="(T, 3)")
    limit = positive(min_displacement, "min_displacement")
    if fell_flag(fell):
        return False
    return bool(np.linalg.norm(p - p[0], axis=1).max() > limit)


def step_success(root_z: np.ndarray, foot_on_box: np.ndarray, fell: Any, min_rise: float = 0.10) -> bool:
    """Stepping on a box: the root rose at least ``min_rise`` (m, default 10 cm) above its height at
    frame 0 at some frame, and a foot touched the box at some (possibly other) frame; and no fall.

    Shapes: ``root_z`` (T,) root height in metres (``qpos[:, 2]``), ``foot_on_box`` (T,) bool, True
    where either foot is in contact with the box.
    """
    z = float_array(root_z, "root_z", ndim=1, shape="(T,)")
    foot = bool_frames(foot_on_box, "foot_on_box")
    _same_length({"root_z": z, "foot_on_box": foot})
    rise = positive(min_rise, "min_rise")
    if fell_flag(fell):
        return False
    return bool((z - z[0]).max() >= rise and np.any(foot))


def avoid_success(obstacle_contact: np.ndarray, end_pos: np.ndarray, gt_end_pos: np.ndarray, fell: Any,
                  max_end_error: float = 0.5) -> bool:
    """Avoiding an obstacle: no contact with the obstacle at any frame, and the final root (or camera)
    position less than ``max_end_error`` (m, default 50 cm) from the ground-truth end, measured
    horizontally (xy; a z component, if given, is ignored); and no fall.

    Shapes: ``obstacle_contact`` (T,) bool; ``end_pos``, ``gt_end_pos`` (2,) or (3,) metres.
    """
    contact = bool_frames(obstacle_contact, "obstacle_contact")
    ends = []
    for name, value in (("end_pos", end_pos), ("gt_end_pos", gt_end_pos)):
        e = float_array(value, name, ndim=1, shape="(2,) or (3,)")
        if e.shape[0] not in (2, 3):
            raise KinpolyError(f"{name} must have shape (2,) or (3,), got {e.shape}")
        ends.append(e[:2])
    limit = positive(max_end_error, "max_end_error")
    if fell_flag(fell):
        return False
    return bool(not np.any(contact) and np.linalg.norm(ends[0] - ends[1]) < limit)


def loco_success(fell: Any) -> bool:
    """Locomotion (no object): successful unless the humanoid fell."""
    return not fell_flag(fell)


_RULES = {
    "sit": sit_success,
    "push": push_success,
    "step": step_success,
    "avoid": avoid_success,
    "loco": loco_success,
}
ACTIONS: tuple[str, ...] = tuple(_RULES)
"""The actions with a success rule: ``("sit", "push", "step", "avoid", "loco")``."""

_PARAMS = {action: set(inspect.signature(fn).parameters) for action, fn in _RULES.items()}
_ALL_PARAMS = set().union(*_PARAMS.values())


def interaction_success(action: str, **arrays: Any) -> bool:
    """S_inter of one sequence: dispatch to the rule of ``action`` (one of :data:`ACTIONS`).

    ``arrays`` are that rule's keyword arguments (``fell`` always). Arguments belonging only to other
    rules are ignored, so a caller may pass one superset of measurements for every action; a name that
    no rule takes, a missing argument or an unknown action raise ``KinpolyError``.
    """
    if action not in _RULES:
        raise KinpolyError(f"unknown action {action!r}; expected one of {', '.join(ACTIONS)}")
    unknown = sorted(set(arrays) - _ALL_PARAMS)
    if unknown:
        raise KinpolyError(f"unknown argument(s) for interaction_success: {', '.join(unknown)}")
    fn = _RULES[action]
    sig = inspect.signature(fn)
    missing = [n for n, p in sig.parameters.items() if p.default is inspect.Parameter.empty and n not in arrays]
    if missing:
        raise KinpolyError(f"action {action!r} needs {', '.join(missing)}")
    return fn(**{k: v for k, v in arrays.items() if k in _PARAMS[action]})
