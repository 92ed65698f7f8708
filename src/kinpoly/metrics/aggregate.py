"""Per-sequence metric rows and the paper's table rows (means over sequences), plus the registry."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.metrics._checks import float_array
from kinpoly.metrics.interaction import ACTIONS
from kinpoly.metrics.physics import foot_sliding_mm, penetration_mm
from kinpoly.metrics.pose import accel_error_mm, camera_error, mpjpe_mm, root_error

__all__ = ["METRICS", "SCALAR_KEYS", "sequence_metrics", "summary"]

METRICS: dict[str, Callable[..., float]] = {
    "e_root": root_error,
    "mpjpe_mm": mpjpe_mm,
    "e_acc": accel_error_mm,
    "fs_mm": foot_sliding_mm,
    "pt_mm": penetration_mm,
    "e_cam": camera_error,
}
"""Scalar metrics by row key: ``name -> function``; the key is the one used in the rows below."""

SCALAR_KEYS: tuple[str, ...] = tuple(METRICS)


def _check_action(action: Any) -> None:
    if action is not None and action not in ACTIONS:
        raise KinpolyError(f"unknown action {action!r}; expected one of {', '.join(ACTIONS)}")


def sequence_metrics(pred_qpos: np.ndarray | None, gt_qpos: np.ndarray | None,
                     pred_joints: np.ndarray | None, gt_joints: np.ndarray | None,
                     foot_pos: np.ndarray | None = None, depths: np.ndarray | None = None,
                     action: str | None = None, success: bool | None = None, *,
                     pred_cam: np.ndarray | None = None, gt_cam: np.ndarray | None = None) -> dict:
    """All metrics of one sequence as a row dict (the input of :func:`summary`).

    Keys: ``"e_root"`` (from the qpos pair), ``"mpjpe_mm"`` and ``"e_acc"`` (from the joint pair, (T, J, 3)
    m), ``"fs_mm"`` (from ``foot_pos`` of the *estimate*, (T, F, 3)), ``"pt_mm"`` (from ``depths``, (T,)),
    ``"e_cam"`` (from the camera pair, (T, 7)), ``"s_inter"`` (``success`` as a bool, computed by the
    caller with :func:`interaction_success`) and ``"action"``. A value is ``None`` where its inputs are
    ``None`` or too short (E_acc needs 3 frames, FS 2). Invalid inputs raise ``KinpolyError``.
    """
    _check_action(action)
    row: dict[str, Any] = {key: None for key in SCALAR_KEYS}
    if (pred_qpos is None) != (gt_qpos is None):
        raise KinpolyError("pred_qpos and gt_qpos must be given together")
    if (pred_joints is None) != (gt_joints is None):
        raise KinpolyError("pred_joints and gt_joints must be given together")
    if (pred_cam is None) != (gt_cam is None):
        raise KinpolyError("pred_cam and gt_cam must be given together")
    if pred_qpos is not None:
        row["e_root"] = root_error(pred_qpos, gt_qpos)
    if pred_joints is not None:
        row["mpjpe_mm"] = mpjpe_mm(pred_joints, gt_joints)
        if np.shape(pred_joints)[0] >= 3:
            row["e_acc"] = accel_error_mm(pred_joints, gt_joints)
    if foot_pos is not None:
        feet = float_array(foot_pos, "foot_pos", ndim=3, last=3, shape="(T, F, 3)")
        if feet.shape[0] >= 2:
            row["fs_mm"] = foot_sliding_mm(feet)
    if depths is not None:
        row["pt_mm"] = penetration_mm(depths)
    if pred_cam is not None:
        row["e_cam"] = camera_error(pred_cam, gt_cam)
    if success is not None:
        if not isinstance(success, (bool, np.bool_)):
            raise KinpolyError(f"success must be a bool or None, got {success!r}")
        success = bool(success)
    row["s_inter"] = success
    row["action"] = action
    return row


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def summary(rows: Sequence[Mapping[str, Any]]) -> dict:
    """The paper's table row over sequences.

    ``rows``: dicts as returned by :func:`sequence_metrics` (keys ``e_root``, ``mpjpe_mm``, ``e_acc``,
    ``fs_mm``, ``pt_mm``, ``e_cam``, ``s_inter``, ``action``; a missing key counts as ``None``).
    Returns a dict with, for each scalar metric, the mean over the sequences that have it (``None`` if
    none has); ``"s_inter"``: the fraction (0..1) of successful sequences among those with an
    ``s_inter``; ``"count"``: the number of rows; ``"per_action"``: ``{action: {"s_inter": fraction or
    None, "count": rows with that action}}`` for each action that occurs (rows without one are left out).
    Every metric is an unweighted mean over sequences (not over frames).
    """
    if isinstance(rows, Mapping) or not isinstance(rows, Sequence):
        raise KinpolyError(f"rows must be a list of dicts, got {type(rows).__name__}")
    values: dict[str, list[float]] = {key: [] for key in SCALAR_KEYS}
    successes: list[bool] = []
    per_action: dict[str, dict[str, list]] = {}
    for i, row in enumerate(rows):
        if not isinstance(row, Mapping):
            raise KinpolyError(f"row {i} must be a dict, got {type(row).__name__}")
        for key in SCALAR_KEYS:
            v = row.get(key)
            if v is None:
                continue
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise KinpolyError(f"row {i}: {key} must be a number or None, got {v!r}") from None
            if not math.isfinite(v):
                raise KinpolyError(f"row {i}: {key} is NaN or infinite")
            values[key].append(v)
        s = row.get("s_inter")
        if s is not None and not isinstance(s, (bool, np.bool_)):
            raise KinpolyError(f"row {i}: s_inter must be a bool or None, got {s!r}")
        action = row.get("action")
        _check_action(action)
        if s is not None:
            successes.append(bool(s))
        if action is not None:
            entry = per_action.setdefault(action, {"s": [], "n": []})
            entry["n"].append(i)
            if s is not None:
                entry["s"].append(bool(s))
    out: dict[str, Any] = {key: _mean(vals) for key, vals in values.items()}
    out["s_inter"] = _mean(successes)
    out["count"] = len(rows)
    out["per_action"] = {a: {"s_inter": _mean(e["s"]), "count": len(e["n"])} for a, e in per_action.items()}
    return out
