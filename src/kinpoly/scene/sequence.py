"""The egocentric sequence: what the estimator sees (a head-mounted camera, an object) and the truth.

One sequence per ``.npz`` file (our own format, ``format = "kinpoly-ego"``, ``version = 1``):

====================  ===========  ==================================================================
key                   shape        meaning
====================  ===========  ==================================================================
``qpos``              (T, 76)      ground-truth humanoid pose at ``fps`` (30 Hz), ``MotionClip`` layout
``fps``               ()           frames per second
``head_pose``         (T, 7)       ground-truth head-mounted camera: position (m, world) + quaternion
                                   wxyz of the camera frame (x forward, y left, z up: the head body's
                                   axes), at ``HEAD_CAMERA_OFFSET`` in the head body
``head_pose_input``   (T, 7)       the camera as a VIO/SLAM system would report it (= ``head_pose``
                                   for clean or real-camera sequences; noisy for synthetic ones)
``action``            ()           ``sit``, ``push``, ``step``, ``avoid`` or ``loco``
``object_class``      ()           ``chair``, ``push_box``, ``step_box``, ``obstacle``, or ``""`` (none)
``object_size``       (k,)         the class's size vector (``scene.objects.OBJECT_SIZES``), ``(0,)``
                                   when there is no object
``object_pose``       (T, 7)       the object's pivot pose per frame (position + quat wxyz), ``(T, 0)``
                                   when there is no object
``object_pose_input`` (T, 7)       the object as a detector reports it (noisy for synthetic ones)
``meta``              ()           JSON: ``source`` (source clip), ``synthetic`` (bool), ``seed``,
                                   and whatever the builder adds (augmentation, noise parameters, ...)
====================  ===========  ==================================================================

Everything is Z-up, metres, quaternions wxyz; the world is the ground-truth world (floor at z = 0).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.mjcf import SceneObject
from kinpoly.humanoid.skeleton import NQ
from kinpoly.motion.clip import DEFAULT_FPS, MotionClip
from kinpoly.motion.fileio import atomic_save_npz, load_npz
from kinpoly.scene.objects import OBJECT_SIZES, make_object

FORMAT = "kinpoly-ego"
VERSION = 1
ACTIONS = ("sit", "push", "step", "avoid", "loco")
#: the object class each action is about (loco: none)
ACTION_OBJECTS = {"sit": "chair", "push": "push_box", "step": "step_box", "avoid": "obstacle", "loco": ""}


def _pose_array(value, frames: int, name: str, where) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != (frames, 7):
        raise KinpolyError(f"'{name}' must be ({frames}, 7), got {a.shape}", where)
    if not np.all(np.isfinite(a)):
        raise KinpolyError(f"'{name}' has NaN or infinite values", where)
    n = np.linalg.norm(a[:, 3:], axis=1)
    if np.any(n < 1e-6):
        raise KinpolyError(f"'{name}' has zero-length quaternions", where)
    a = a.copy()
    a[:, 3:] = rot.quat_standardize(a[:, 3:] / n[:, None])
    return a


@dataclass
class EgoSequence:
    """One egocentric sequence (see the module doc for the fields); validated on construction."""

    name: str
    action: str
    qpos: np.ndarray
    head_pose: np.ndarray
    object_class: str = ""
    object_size: np.ndarray = field(default_factory=lambda: np.zeros(0))
    object_pose: np.ndarray | None = None
    head_pose_input: np.ndarray | None = None
    object_pose_input: np.ndarray | None = None
    fps: float = DEFAULT_FPS
    meta: dict = field(default_factory=dict)
    path: str = ""

    def __post_init__(self):
        where = self.path or None
        if self.action not in ACTIONS:
            raise KinpolyError(f"unknown action {self.action!r}; expected one of {', '.join(ACTIONS)}", where)
        q = np.asarray(self.qpos, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != NQ or q.shape[0] == 0:
            raise KinpolyError(f"'qpos' must be (T, {NQ}) with T >= 1, got {q.shape}", where)
        if not np.all(np.isfinite(q)):
            raise KinpolyError("'qpos' has NaN or infinite values", where)
        self.qpos = q
        t = q.shape[0]
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise KinpolyError(f"'fps' must be positive, got {self.fps}", where)
        self.fps = float(self.fps)
        self.head_pose = _pose_array(self.head_pose, t, "head_pose", where)
        self.head_pose_input = (self.head_pose.copy() if self.head_pose_input is None
                                else _pose_array(self.head_pose_input, t, "head_pose_input", where))
        if self.object_class:
            if self.object_class not in OBJECT_SIZES:
                raise KinpolyError(f"unknown object class {self.object_class!r}; known: "
                                   f"{', '.join(OBJECT_SIZES)}", where)
            size = np.asarray(self.object_size, dtype=np.float64).ravel()
            if size.size == 0:
                size = np.asarray(OBJECT_SIZES[self.object_class], dtype=np.float64)
            if size.shape != (len(OBJECT_SIZES[self.object_class]),) or not np.all(np.isfinite(size)):
                raise KinpolyError(f"'object_size' of a {self.object_class} must be "
                                   f"{len(OBJECT_SIZES[self.object_class])} numbers, got {size.shape}", where)
            self.object_size = size
            if self.object_pose is None:
                raise KinpolyError(f"a sequence with a {self.object_class} needs 'object_pose'", where)
            self.object_pose = _pose_array(self.object_pose, t, "object_pose", where)
            self.object_pose_input = (self.object_pose.copy() if self.object_pose_input is None
                                      else _pose_array(self.object_pose_input, t, "object_pose_input", where))
        else:
            self.object_size = np.zeros(0)
            self.object_pose = None
            self.object_pose_input = None
        self.meta = dict(self.meta)

    # -- facts ---------------------------------------------------------------------------------
    @property
    def num_frames(self) -> int:
        return int(self.qpos.shape[0])

    @property
    def duration_s(self) -> float:
        return self.num_frames / self.fps

    @property
    def synthetic(self) -> bool:
        return bool(self.meta.get("synthetic", False))

    def clip(self) -> MotionClip:
        """The ground-truth motion as a ``MotionClip``."""
        return MotionClip(self.qpos, fps=self.fps, name=self.name, source_format="kinpoly-ego",
                          source_path=self.path, meta={"action": self.action})

    def scene_object(self, frame: int = 0, name: str | None = None) -> SceneObject | None:
        """The object as a simulator ``SceneObject`` at ``frame``'s pose (None without an object)."""
        if not self.object_class:
            return None
        p = self.object_pose[frame]
        return make_object(self.object_class, pos=p[:3], quat=p[3:], name=name, size=self.object_size)

    def trimmed(self, start: int, stop: int) -> "EgoSequence":
        """Frames ``[start, stop)``."""
        first, last, _ = slice(start, stop).indices(self.num_frames)
        if last <= first:
            raise KinpolyError(f"trim [{start}, {stop}) leaves no frames of {self.num_frames}", self.path or None)
        cut = lambda a: None if a is None else a[first:last].copy()  # noqa: E731
        return replace(self, qpos=self.qpos[first:last].copy(), head_pose=cut(self.head_pose),
                       head_pose_input=cut(self.head_pose_input), object_pose=cut(self.object_pose),
                       object_pose_input=cut(self.object_pose_input))

    def turned(self, frame) -> "EgoSequence":
        """The whole sequence (truth, inputs, object, a recorded ``end_pos``) in ``frame`` (a
        ``geometry.fast.YawFrame``): the same motion and scene at another heading."""
        turn = lambda a: None if a is None else frame.to_frame(a)  # noqa: E731
        meta = dict(self.meta)
        if "end_pos" in meta:
            meta["end_pos"] = frame.to_frame(np.r_[np.asarray(meta["end_pos"], dtype=np.float64), 1.0, 0, 0, 0])[:3].tolist()
        return replace(self, qpos=frame.to_frame(self.qpos), head_pose=turn(self.head_pose),
                       head_pose_input=turn(self.head_pose_input), object_pose=turn(self.object_pose),
                       object_pose_input=turn(self.object_pose_input), meta=meta)

    def info(self) -> dict:
        return {"name": self.name, "action": self.action, "frames": self.num_frames, "fps": self.fps,
                "duration_s": round(self.duration_s, 3), "object_class": self.object_class,
                "synthetic": self.synthetic, "source": self.meta.get("source", "")}


def save_sequence(seq: EgoSequence, path: str | Path) -> None:
    """Write one sequence as ``.npz`` (atomically: no partial file on failure)."""
    t = seq.num_frames
    empty = np.zeros((t, 0))
    atomic_save_npz(
        path, format=np.str_(FORMAT), version=np.int64(VERSION), name=np.str_(seq.name),
        qpos=seq.qpos, fps=np.float64(seq.fps), head_pose=seq.head_pose, head_pose_input=seq.head_pose_input,
        action=np.str_(seq.action), object_class=np.str_(seq.object_class), object_size=seq.object_size,
        object_pose=empty if seq.object_pose is None else seq.object_pose,
        object_pose_input=empty if seq.object_pose_input is None else seq.object_pose_input,
        meta=np.str_(json.dumps(seq.meta)))


def load_sequence(path: str | Path) -> EgoSequence:
    """Read a sequence written by ``save_sequence``; a malformed file is a ``KinpolyError`` naming it."""
    data = load_npz(path, required=("format", "qpos", "head_pose", "action"))
    if str(data["format"]) != FORMAT:
        raise KinpolyError(f"not a kinpoly egocentric sequence (format {str(data['format'])!r})", path)
    version = int(data.get("version", VERSION))
    if version > VERSION:
        raise KinpolyError(f"sequence format version {version} is newer than this kinpoly reads ({VERSION})", path)
    try:
        meta = json.loads(str(data["meta"])) if "meta" in data else {}
    except json.JSONDecodeError as exc:
        raise KinpolyError(f"'meta' is not valid JSON ({exc})", path) from None
    cls = str(data.get("object_class", ""))
    obj = lambda key: data[key] if cls and key in data else None  # noqa: E731
    return EgoSequence(
        name=str(data.get("name", Path(path).stem)), action=str(data["action"]), qpos=data["qpos"],
        head_pose=data["head_pose"], head_pose_input=data.get("head_pose_input"), object_class=cls,
        object_size=data.get("object_size", np.zeros(0)), object_pose=obj("object_pose"),
        object_pose_input=obj("object_pose_input"), fps=float(data.get("fps", DEFAULT_FPS)), meta=meta,
        path=str(path))


def load_sequences(data) -> list[EgoSequence]:
    """The sequences of a folder or file (:func:`sequence_files`), or a given sequence list as a list."""
    if isinstance(data, (str, Path)):
        return [load_sequence(f) for f in sequence_files(data)]
    return list(data)


def sequence_files(folder: str | Path) -> list[Path]:
    """The sequence files of a folder (recursively, through linked folders too, each real folder once;
    sorted); an empty or missing folder is an error."""
    folder = Path(folder)
    if folder.is_file():
        return [folder]
    if not folder.is_dir():
        raise KinpolyError("no such folder", folder)
    files, seen = [], set()
    for root, dirs, names in os.walk(folder, followlinks=True):
        real = os.path.realpath(root)
        if real in seen:  # a link back up the tree, or a second link to the same folder
            dirs.clear()
            continue
        seen.add(real)
        files += [Path(root) / n for n in names if n.endswith(".npz") and not n.startswith(".")]
    files.sort()
    if not files:
        raise KinpolyError("no sequence files (*.npz) in the folder", folder)
    return files
