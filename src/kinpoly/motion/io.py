"""Read any supported motion file into a clip, and write clips, choosing the format by extension/keys.

Reading (``load_motion``):

* ``.bvh`` -> BVH parse + retarget (Bandai and CMU rigs detected by joint names);
* ``.npz`` -> by its keys: ``qpos`` (our own clip format), ``poses`` + ``trans`` (AMASS),
  ``world_pos`` + ``world_quat`` (world joint transforms, e.g. SAMP);
* ``.pkl`` -> the original Kin_poly release's qpos pickle.

Writing (``save_motion``): ``.npz`` -> AMASS-style (default) or our own clip npz (``fmt="clip"``) or
world joint transforms (``fmt="world_joints"``); ``.bvh`` -> our SMPL skeleton as BVH. Every writer is
atomic: on error no partial file is left at the destination.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.motion.amass import read_amass, write_amass
from kinpoly.motion.clip import DEFAULT_FPS, MotionClip
from kinpoly.motion.fileio import atomic_save_npz, load_npz
from kinpoly.motion.kinpoly_pkl import read_kinpoly_pkl
from kinpoly.motion.retarget import read_bvh_clip
from kinpoly.motion.smpl_bvh import write_smpl_bvh
from kinpoly.motion.world_joints import read_world_joints, write_world_joints

MOTION_SUFFIXES = (".bvh", ".npz", ".pkl")
CLIP_FORMAT_VERSION = 1


def load_motion(path: str | Path, fps: float = DEFAULT_FPS) -> MotionClip:
    """Load a motion file of any supported format as a clip at ``fps``."""
    path = Path(path)
    if not path.exists():
        raise KinpolyError("file not found", path)
    suffix = path.suffix.lower()
    if suffix == ".bvh":
        return read_bvh_clip(path, fps=fps)
    if suffix == ".pkl":
        return read_kinpoly_pkl(path, fps=fps)
    if suffix == ".npz":
        keys = set(load_npz(path))
        if "qpos" in keys:
            return read_clip_npz(path).resampled(fps)
        if {"poses", "trans"} <= keys:
            return read_amass(path, fps=fps)
        if {"world_pos", "world_quat"} <= keys:
            return read_world_joints(path, fps=fps)
        raise KinpolyError(f"unrecognised npz: expected 'qpos' (kinpoly clip), 'poses'+'trans' (AMASS) "
                           f"or 'world_pos'+'world_quat' (world joint transforms); found {sorted(keys)}", path)
    raise KinpolyError(f"unsupported motion format {suffix!r}; supported: {', '.join(MOTION_SUFFIXES)}", path)


def save_motion(clip: MotionClip, path: str | Path, fmt: str | None = None) -> None:
    """Write ``clip``: ``.bvh`` or ``.npz`` (``fmt`` = "amass" [default], "clip", "world_joints")."""
    path = Path(path)
    suffix = path.suffix.lower()
    if not np.all(np.isfinite(clip.qpos)):  # a clip edited after validation: never write an unreadable file
        raise KinpolyError("cannot write a clip with NaN or infinite qpos", path)
    if suffix == ".bvh":
        write_smpl_bvh(path, clip)
    elif suffix == ".npz":
        fmt = fmt or "amass"
        writers = {"amass": write_amass, "clip": write_clip_npz, "world_joints": write_world_joints}
        if fmt not in writers:
            raise KinpolyError(f"unknown npz format {fmt!r}; choose one of {sorted(writers)}", path)
        writers[fmt](path, clip)
    else:
        raise KinpolyError(f"cannot write {suffix!r}; choose .npz or .bvh", path)


def write_clip_npz(path: str | Path, clip: MotionClip) -> None:
    """Our own lossless clip format (also the motion library's cache)."""
    atomic_save_npz(path, qpos=clip.qpos, fps=np.float64(clip.fps), name=np.str_(clip.name),
                    source_format=np.str_(clip.source_format), source_path=np.str_(clip.source_path),
                    meta=np.str_(json.dumps(clip.meta)), kinpoly_clip_version=np.int64(CLIP_FORMAT_VERSION))


def read_clip_npz(path: str | Path) -> MotionClip:
    data = load_npz(path, required=("qpos",))
    try:
        meta = json.loads(str(data["meta"])) if "meta" in data else {}
    except json.JSONDecodeError as exc:
        raise KinpolyError(f"'meta' is not valid JSON ({exc})", path) from None
    clip = MotionClip(data["qpos"], fps=float(data.get("fps", DEFAULT_FPS)),
                      name=str(data.get("name", "")) or Path(path).stem,  # unnamed: the file name
                      source_format=str(data.get("source_format", "kinpoly")),
                      source_path=str(path), meta=meta)  # errors name the file being read
    clip.source_path = str(data.get("source_path", path))
    return clip
