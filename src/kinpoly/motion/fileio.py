"""Small file helpers shared by the readers and writers: checked npz loading and atomic writes."""

from __future__ import annotations

import os
import tempfile
import zipfile
import zlib
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from kinpoly.errors import KinpolyError


def load_npz(path: str | Path, required: tuple[str, ...] = ()) -> dict:
    """Load every array of an npz into a dict; a missing file, a broken archive or a missing key is a
    ``KinpolyError`` naming the file."""
    path = Path(path)
    if not path.is_file():
        raise KinpolyError("file not found", path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, zlib.error, ValueError, OSError, EOFError) as exc:
        raise KinpolyError(f"not a readable npz archive ({exc})", path) from None
    missing = [k for k in required if k not in data]
    if missing:
        raise KinpolyError(f"missing key(s) {missing}; found {sorted(data)}", path)
    return data


def load_joblib(path: str | Path):
    """A joblib pickle's object; a missing or unreadable file is a ``KinpolyError`` naming it."""
    path = Path(path)
    if not path.is_file():
        raise KinpolyError("file not found", path)
    try:
        import joblib

        return joblib.load(path)
    except Exception as exc:  # a corrupt or foreign pickle can raise almost anything
        raise KinpolyError(f"not a readable pickle ({type(exc).__name__}: {exc})", path) from None


def require_frames_and_finite(path: str | Path, **arrays: np.ndarray) -> None:
    """A motion's arrays (frames first) must have at least one frame and only finite values."""
    for key, arr in arrays.items():
        if arr.shape[0] == 0:
            raise KinpolyError("the motion has no frames", path)
        if not np.all(np.isfinite(arr)):
            raise KinpolyError(f"'{key}' has NaN or infinite values", path)


@contextmanager
def atomic_path(path: str | Path):
    """Yield a temporary path beside ``path``; on success it replaces ``path``, on error it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600 files; outputs get the usual mode
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_save_npz(path: str | Path, **arrays) -> None:
    """``np.savez`` that never leaves a partial file at ``path``."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
