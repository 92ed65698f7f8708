"""Input checks shared by the metric functions: every problem is a ``KinpolyError`` naming the argument."""

from __future__ import annotations

from typing import Any

import numpy as np

from kinpoly.errors import KinpolyError


def float_array(x: Any, name: str, ndim: int, last: int | None = None, min_frames: int = 1,
                shape: str | None = None) -> np.ndarray:
    """``x`` as a finite float64 array of ``ndim`` dims (last dim ``last`` if given, >= ``min_frames`` rows).

    ``shape`` is how the expected shape is written in the error message (default: built from the rest).
    """
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise KinpolyError(f"{name} must be a numeric array ({exc})") from None
    dims = ["T"] + ["J"] * max(ndim - 2, 0) + ([str(last) if last is not None else "N"] if ndim > 1 else [])
    want = shape or "(" + ", ".join(dims) + ("," if ndim == 1 else "") + ")"
    if a.ndim != ndim or (last is not None and a.shape[-1] != last):
        raise KinpolyError(f"{name} must have shape {want}, got {a.shape}")
    if a.shape[0] < min_frames:
        raise KinpolyError(f"{name} needs at least {min_frames} frame(s), got {a.shape[0]}")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise KinpolyError(f"{name} has NaN or infinite values (first at index {tuple(int(i) for i in bad)})")
    return a


def same_shape(a: np.ndarray, b: np.ndarray, name_a: str, name_b: str) -> None:
    if a.shape != b.shape:
        raise KinpolyError(f"{name_a} and {name_b} must have the same shape, got {a.shape} and {b.shape}")


def bool_frames(x: Any, name: str) -> np.ndarray:
    """``x`` as a (T,) bool array; numeric input must be 0/1 (T >= 1)."""
    a = np.asarray(x)
    if a.ndim != 1:
        raise KinpolyError(f"{name} must have shape (T,), got {a.shape}")
    if a.shape[0] < 1:
        raise KinpolyError(f"{name} needs at least 1 frame, got 0")
    if a.dtype == np.bool_:
        return a
    if not np.issubdtype(a.dtype, np.number):
        raise KinpolyError(f"{name} must be a bool array, got dtype {a.dtype}")
    if not np.all(np.isfinite(a)) or not np.all((a == 0) | (a == 1)):
        raise KinpolyError(f"{name} must be a bool array (or 0/1), got other values")
    return a.astype(bool)


def fell_flag(fell: Any) -> bool:
    """``fell`` as one bool; a (T,) per-frame array counts as a fall if any frame is True."""
    if isinstance(fell, (bool, np.bool_)):
        return bool(fell)
    a = np.asarray(fell)
    if a.ndim == 0 and (a.dtype == np.bool_ or (np.issubdtype(a.dtype, np.number) and a in (0, 1))):
        return bool(a)
    if a.ndim == 1 and a.shape[0] > 0:
        return bool(bool_frames(a, "fell").any())
    raise KinpolyError(f"fell must be a bool (or a (T,) bool array), got {fell!r}")


def positive(value: Any, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise KinpolyError(f"{name} must be a number, got {value!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise KinpolyError(f"{name} must be positive, got {value!r}")
    return v
