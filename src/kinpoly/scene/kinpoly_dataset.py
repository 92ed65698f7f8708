"""Importer for the paper's own MoCap dataset (not distributed with kinpoly: users who have it convert it).

The original release keeps the dataset as two files: a joblib pickle (``features/mocap_annotations.p``),
``{take_name: {...}}``, and a meta YAML (``meta/mocap_meta.yml``). ``import_kinpoly_dataset`` writes
one ``EgoSequence`` file per take, under ``train/`` or ``test/``, plus ``index.json``.

What we read of a take (facts from the public KlabCMU/KinPoly code: its data loader, its humanoid
environments and its MuJoCo scene ``humanoid_smpl_neutral_mesh_all_step.xml``):

================  ==========  ========================================================================
key               shape       use
================  ==========  ========================================================================
``qpos``          (T, 76)     the pose in the original's convention; ``motion.kinpoly_pkl.
                              original_qpos_to_ours`` converts it
``head_pose``     (T, 7)      the original model's ``Head`` body: world position + quaternion wxyz
                              (MuJoCo ``xpos`` / ``xquat``) -> ``head_pose_input`` (below)
``obj_pose``      (T, 7 k)    the action's object(s) as free-joint poses (position + quaternion wxyz)
                              side by side; the first block is the object acted on (push takes also
                              carry the table) -> ``object_pose`` (below); unused for locomotion
``action_one_hot``  (T, 4)    optional; order sit, push, avoid, step, all zero for locomotion; checked
                              against the action
================  ==========  ========================================================================

The other keys (``qvel``, ``head_vels``, ``obj_head_relative_poses``, ``wbpos``, ``wbquat``, ``bquat``,
``of_files``, ...) are derived from these or point at image features, and are not read. The meta YAML
keys used: ``train`` / ``test`` (take lists), ``action_type`` (take -> ``sit`` / ``push`` / ``avoid`` /
``step`` / ``none``), ``capture: {fps}`` (defaults to 30 when absent) and ``video_mocap_sync`` (take ->
``[image offset, first frame, last frame]``, kept in the sequence's meta). A take's action comes from
``action_type``, from its name's prefix (``sit-1213_take_05``; ``None-...`` is locomotion) and from
``action_one_hot``, whichever are present; they must agree.

Conversions to our conventions (the same Z-up world with the floor at z = 0 in both):

* **Pose**: ``original_qpos_to_ours``; resampled to ``fps`` when the capture rate differs.
* **Head camera**: ``head_pose`` = ``head_camera_pose(qpos)`` of the converted pose, as for every
  sequence. The file's own head pose is kept as ``head_pose_input``: the original's body frames are
  SMPL's (Y-up) ones, so our head axes are ``R_head_orig @ C^T`` (``C = amass.C_SMPL_TO_OURS``), and the
  camera sits at ``HEAD_CAMERA_OFFSET`` in them. The two agree to about 0.1 mm when the file is
  consistent (the original's head joint is ours); when they disagree by more than 5 cm or 10 degrees the
  file's head pose is not trusted, ``head_pose_input`` = ``head_pose`` and the meta says why.
* **Object**: the original's object bodies have their origin above the object with the geoms hanging
  below it; ours stand on a floor pivot. Their axes agree (the chair's back is on its -y side in both),
  so the pivot is the origin moved by a fixed offset in the object frame (``PIVOT_OFFSETS``: the
  bottom centre of the release's geoms). ``object_size`` is our class default (``OBJECT_SIZES``);
  ``object_pose_input`` = ``object_pose`` (MoCap objects are exact). The avoid takes' object is the
  release's cylinder ("Can", radius 0.279 m, 0.69 m tall); ours is the ``obstacle`` class.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.motion.fileio import load_joblib
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.mjcf import HEAD_CAMERA_OFFSET
from kinpoly.humanoid.skeleton import NQ
from kinpoly.motion.amass import C_SMPL_TO_OURS
from kinpoly.motion.clip import DEFAULT_FPS, MotionClip
from kinpoly.motion.kinpoly_pkl import original_qpos_to_ours
from kinpoly.scene.camera import head_camera_pose
from kinpoly.scene.sequence import ACTION_OBJECTS, EgoSequence, save_sequence
from kinpoly.scene.trajectory_io import interpolate_poses

DATASET = "kinpoly-mocap"
#: the release's ``action_one_hot`` order (its environments' action names)
ONE_HOT_ACTIONS = ("sit", "push", "avoid", "step")
#: the release's action names (meta ``action_type``, take-name prefix; lower case) -> ours
ACTION_NAMES = {"sit": "sit", "push": "push", "avoid": "avoid", "step": "step", "none": "loco"}
#: our object class -> our floor pivot in the release's object frame (m): the bottom centre of its geoms
#: (chair seat box centre z -0.18, half-height 0.2; box -0.1 / 0.12; step box -0.2 / 0.17;
#: the avoid cylinder centre (-0.031, 0.004, -0.345), half-height 0.345)
PIVOT_OFFSETS = {"chair": (0.0, 0.0, -0.38), "push_box": (0.0, 0.0, -0.22), "step_box": (0.0, 0.0, -0.37),
                 "obstacle": (-0.031, 0.004, -0.69)}
#: largest disagreement between the file's head pose and the one of its qpos still trusted
HEAD_POSE_TOLERANCE_M = 0.05
HEAD_POSE_TOLERANCE_DEG = 10.0


def load_takes(pkl_path: str | Path) -> dict:
    """The dataset pickle: ``{take_name: {key: array}}`` (a ``KinpolyError`` naming the file otherwise)."""
    path = Path(pkl_path)
    data = load_joblib(path)
    if not isinstance(data, dict) or not data:
        raise KinpolyError(f"expected a non-empty dict of takes, got {type(data).__name__}", path)
    bad = [str(k) for k, v in data.items() if not isinstance(v, dict)]
    if bad:
        raise KinpolyError(f"take(s) {bad[:5]} are not dicts of arrays: not the Kin_poly MoCap pickle", path)
    return data


def load_meta(meta_path: str | Path) -> dict:
    """The meta YAML, checked: ``train`` / ``test`` lists, ``action_type`` / ``video_mocap_sync`` maps,
    ``capture.fps`` positive."""
    import yaml

    path = Path(meta_path)
    if not path.is_file():
        raise KinpolyError("file not found", path)
    try:
        meta = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise KinpolyError(f"not a readable YAML file ({exc})", path) from None
    if not isinstance(meta, dict):
        raise KinpolyError(f"expected a mapping at the top, got {type(meta).__name__}", path)
    for key in ("train", "test"):
        if not isinstance(meta.get(key, []), list):
            raise KinpolyError(f"'{key}' must be a list of take names", path)
    for key in ("action_type", "video_mocap_sync"):
        if not isinstance(meta.get(key, {}), dict):
            raise KinpolyError(f"'{key}' must map take names to values", path)
    capture = meta.get("capture") or {}
    if not isinstance(capture, dict):
        raise KinpolyError("'capture' must be a mapping (with 'fps')", path)
    fps = capture.get("fps", DEFAULT_FPS)
    if not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0:
        raise KinpolyError(f"'capture: fps' must be a positive number, got {fps!r}", path)
    return meta


def _array(take: dict, key: str, width: int | None, frames: int | None, where: str, path: Path) -> np.ndarray:
    try:
        a = np.asarray(take[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise KinpolyError(f"take {where}: '{key}' is not a numeric array", path) from None
    if a.ndim != 2 or (width is not None and a.shape[1] != width) or (frames is not None and len(a) != frames):
        want = f"({frames if frames is not None else 'T'}, {width if width is not None else 'k'})"
        raise KinpolyError(f"take {where}: '{key}' must be {want}, got {a.shape}", path)
    if not len(a):
        raise KinpolyError(f"take {where}: '{key}' has no frames", path)
    if not np.all(np.isfinite(a)):
        raise KinpolyError(f"take {where}: '{key}' has NaN or infinite values", path)
    return a


def _quats(a: np.ndarray, key: str, where: str, path: Path) -> np.ndarray:
    n = np.linalg.norm(a, axis=1, keepdims=True)
    if np.any(n < 1e-9):
        raise KinpolyError(f"take {where}: '{key}' has zero-length quaternions", path)
    return rot.quat_standardize(a / n)


def take_action(name: str, take: dict, meta: dict, path: Path) -> str:
    """Our action of a take: from the meta's ``action_type``, the name prefix and ``action_one_hot``
    (whichever exist; they must agree)."""
    found = {}
    declared = (meta.get("action_type") or {}).get(name)
    if declared is not None:
        if str(declared).lower() not in ACTION_NAMES:
            raise KinpolyError(f"take {name}: unknown action_type {declared!r}; expected one of "
                               f"{', '.join(ACTION_NAMES)}", path)
        found["action_type"] = ACTION_NAMES[str(declared).lower()]
    prefix = name.split("-", 1)[0].lower()
    if prefix in ACTION_NAMES:
        found["take name"] = ACTION_NAMES[prefix]
    if "action_one_hot" in take:
        hot = _array(take, "action_one_hot", len(ONE_HOT_ACTIONS), None, name, path)[0]
        found["action_one_hot"] = ONE_HOT_ACTIONS[int(np.argmax(hot))] if hot.max() > 0.5 else "loco"
    if not found:
        raise KinpolyError(f"take {name}: cannot tell its action (no action_type in the meta, no "
                           "action_one_hot, and the name does not start with sit-/push-/avoid-/step-/None-)", path)
    if len(set(found.values())) > 1:
        raise KinpolyError(f"take {name}: its action sources disagree: "
                           + ", ".join(f"{k} says {v}" for k, v in found.items()), path)
    return next(iter(found.values()))


def _resample_poses(poses: np.ndarray, src_fps: float, frames: int, fps: float) -> np.ndarray:
    return interpolate_poses(np.arange(len(poses)) / src_fps, poses, np.arange(frames) / fps)


def convert_take(name: str, take: dict, meta: dict, pkl_path: str | Path, fps: float = DEFAULT_FPS) -> EgoSequence:
    """One take of the pickle -> an ``EgoSequence`` in our conventions at ``fps`` (module doc)."""
    path = Path(pkl_path)
    missing = [k for k in ("qpos", "head_pose") if k not in take]
    action = take_action(name, take, meta, path) if not missing else None
    cls = ACTION_OBJECTS.get(action, "")
    if cls and "obj_pose" not in take:
        missing.append("obj_pose")
    if missing:
        raise KinpolyError(f"take {name}: missing key(s) {missing}; found {sorted(map(str, take))}", path)
    q_orig = _array(take, "qpos", NQ, None, name, path)
    frames = len(q_orig)
    q_orig[:, 3:7] = _quats(q_orig[:, 3:7], "qpos root quaternion", name, path)
    head_orig = _array(take, "head_pose", 7, frames, name, path)
    head_orig[:, 3:] = _quats(head_orig[:, 3:], "head_pose", name, path)
    src_fps = float((meta.get("capture") or {}).get("fps", DEFAULT_FPS))

    clip = MotionClip(original_qpos_to_ours(q_orig), fps=src_fps, name=name).resampled(fps)
    r_head = rot.quat_to_matrix(head_orig[:, 3:]) @ C_SMPL_TO_OURS.T
    cam_file = np.concatenate([head_orig[:, :3] + r_head @ np.asarray(HEAD_CAMERA_OFFSET),
                               rot.quat_standardize(rot.matrix_to_quat(r_head))], axis=1)
    cam_file = _resample_poses(cam_file, src_fps, clip.num_frames, fps)
    head = head_camera_pose(clip.qpos)
    diff_m = float(np.linalg.norm(cam_file[:, :3] - head[:, :3], axis=1).max())
    diff_deg = float(np.degrees(rot.quat_angle_between(cam_file[:, 3:], head[:, 3:])).max())
    trusted = diff_m <= HEAD_POSE_TOLERANCE_M and diff_deg <= HEAD_POSE_TOLERANCE_DEG
    info = {"head_pose_input": "the file's head_pose" if trusted else
            f"ground truth: the file's head_pose is {diff_m:.3f} m / {diff_deg:.1f} deg away from its qpos",
            "head_pose_file_diff_m": round(diff_m, 6), "head_pose_file_diff_deg": round(diff_deg, 4)}

    obj = None
    if cls:
        blocks = _array(take, "obj_pose", None, frames, name, path)
        if blocks.shape[1] % 7:
            raise KinpolyError(f"take {name}: 'obj_pose' must be (T, 7 k) (poses side by side), "
                               f"got {blocks.shape}", path)
        first = blocks[:, :7].copy()
        first[:, 3:] = _quats(first[:, 3:], "obj_pose", name, path)
        pivot = first[:, :3] + rot.quat_to_matrix(first[:, 3:]) @ np.asarray(PIVOT_OFFSETS[cls])
        obj = _resample_poses(np.concatenate([pivot, first[:, 3:]], axis=1), src_fps, clip.num_frames, fps)

    sync = (meta.get("video_mocap_sync") or {}).get(name)
    return EgoSequence(
        name=name, action=action, qpos=clip.qpos, head_pose=head, head_pose_input=cam_file if trusted else None,
        object_class=cls, object_pose=obj, fps=fps,
        meta={"source": f"{path}#{name}", "synthetic": False, "dataset": DATASET, "take": name,
              "capture_fps": src_fps, **({"video_mocap_sync": sync} if sync is not None else {}), **info})


def _file_name(take: str) -> str:
    return re.sub(r"[^\w.-]", "_", take) + ".npz"


def import_kinpoly_dataset(pkl_path: str | Path, meta_yaml_path: str | Path, out_dir: str | Path,
                           fps: float = DEFAULT_FPS, overwrite: bool = False) -> dict:
    """Convert the dataset: ``out_dir/{train,test}/<take>.npz`` by the meta's split (takes in neither
    list go to train and are listed as ``unassigned``) and ``out_dir/index.json``; returns the index.

    Nothing is left behind on error: the files are written into a temporary folder beside ``out_dir``
    that replaces it at the end. An existing non-empty ``out_dir`` needs ``overwrite``.
    """
    pkl_path, meta_path, out = Path(pkl_path), Path(meta_yaml_path), Path(out_dir)
    if not (math.isfinite(fps) and fps > 0):
        raise KinpolyError(f"fps must be positive, got {fps}")
    meta = load_meta(meta_path)
    takes = load_takes(pkl_path)
    train, test = [str(t) for t in meta.get("train", [])], [str(t) for t in meta.get("test", [])]
    both = sorted(set(train) & set(test))
    if both:
        raise KinpolyError(f"take(s) {both[:5]} are in both the train and the test list", meta_path)
    absent = [t for t in train + test if t not in takes]
    if absent:
        raise KinpolyError(f"{len(absent)} take(s) of the meta are not in the pickle {pkl_path}: {absent[:5]}",
                           meta_path)
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not overwrite:
        raise KinpolyError("output folder exists and is not empty (pass overwrite=True / --overwrite to "
                           "replace it)", out)
    split_of = {**{t: "train" for t in train}, **{t: "test" for t in test}}
    unassigned = sorted(str(t) for t in takes if str(t) not in split_of)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    rows = []
    try:
        for name in sorted(takes, key=str):
            seq = convert_take(str(name), takes[name], meta, pkl_path, fps=fps)
            split = split_of.get(seq.name, "train")
            seq.meta["split"] = split
            rel = Path(split) / _file_name(seq.name)
            save_sequence(seq, tmp / rel)
            rows.append({"file": str(rel), "take": seq.name, "split": split, **seq.info(),
                         "head_pose_input": seq.meta["head_pose_input"]})
        index = {"dataset": DATASET, "source": str(pkl_path), "meta": str(meta_path), "out": str(out),
                 "fps": float(fps), "sequences": len(rows), "train": sum(r["split"] == "train" for r in rows),
                 "test": sum(r["split"] == "test" for r in rows), "frames": sum(r["frames"] for r in rows),
                 "unassigned": unassigned, "rows": rows}
        (tmp / "index.json").write_text(json.dumps(index, indent=1))
        if out.is_dir():
            shutil.rmtree(out)
        elif out.exists():
            out.unlink()
        tmp.rename(out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return index
