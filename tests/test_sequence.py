"""The egocentric sequence format (scene/sequence.py): round trip and malformed files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import random_qpos
from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.geometry.fast import YawFrame
from kinpoly.scene.camera import head_camera_pose
from kinpoly.scene.objects import OBJECT_SIZES
from kinpoly.scene.sequence import EgoSequence, load_sequence, save_sequence, sequence_files


def make(with_object: bool = True, frames: int = 12, seed: int = 0) -> EgoSequence:
    rng = np.random.default_rng(seed)
    qpos = random_qpos(rng, frames, hinge_max=0.3)
    head = head_camera_pose(qpos)
    noisy = head.copy()
    noisy[:, :3] += rng.normal(0, 0.01, (frames, 3))
    kw = {}
    if with_object:
        obj = np.zeros((frames, 7))
        obj[:, :2] = [1.0, 0.5]
        obj[:, 3:] = rot.quat_from_yaw(np.linspace(0, 0.3, frames))
        kw = dict(object_class="chair", object_pose=obj, object_pose_input=obj + [0.01, 0, 0, 0, 0, 0, 0])
    return EgoSequence(name="s1", action="sit" if with_object else "loco", qpos=qpos, head_pose=head,
                       head_pose_input=noisy, meta={"source": "test", "synthetic": True, "seed": seed}, **kw)


def fields(seq: EgoSequence) -> dict:
    """What a file holds for ``seq``, written the way save_sequence writes it."""
    empty = np.zeros((seq.num_frames, 0))
    return dict(format=np.str_("kinpoly-ego"), version=np.int64(1), name=np.str_(seq.name), qpos=seq.qpos,
                fps=np.float64(seq.fps), head_pose=seq.head_pose, head_pose_input=seq.head_pose_input,
                action=np.str_(seq.action), object_class=np.str_(seq.object_class), object_size=seq.object_size,
                object_pose=empty if seq.object_pose is None else seq.object_pose,
                object_pose_input=empty if seq.object_pose_input is None else seq.object_pose_input,
                meta=np.str_(json.dumps(seq.meta)))


def assert_equal_sequences(a: EgoSequence, b: EgoSequence):
    assert (a.name, a.action, a.object_class, a.fps, a.meta) == (b.name, b.action, b.object_class, b.fps, b.meta)
    for key in ("qpos", "head_pose", "head_pose_input", "object_size", "object_pose", "object_pose_input"):
        x, y = getattr(a, key), getattr(b, key)
        assert (x is None) == (y is None), key
        if x is not None:
            np.testing.assert_array_equal(x, y, err_msg=key)


@pytest.mark.parametrize("with_object", [True, False])
def test_round_trip(tmp_path, with_object):
    seq = make(with_object)
    save_sequence(seq, tmp_path / "a" / "s1.npz")
    back = load_sequence(tmp_path / "a" / "s1.npz")
    assert_equal_sequences(seq, back)
    assert back.path == str(tmp_path / "a" / "s1.npz")
    if with_object:
        np.testing.assert_array_equal(back.object_size, OBJECT_SIZES["chair"])
        assert back.scene_object(3).name == "chair"
    else:
        assert back.object_pose is None and back.object_size.shape == (0,) and back.scene_object() is None
    assert [p.name for p in sequence_files(tmp_path)] == ["s1.npz"]


def test_sequence_files_follow_linked_folders_once(tmp_path):
    save_sequence(make(True), tmp_path / "data" / "sit" / "s1.npz")
    (tmp_path / "data" / ".hidden.npz").write_bytes(b"")
    split = tmp_path / "split"
    split.mkdir()
    (split / "sit").symlink_to(tmp_path / "data" / "sit", target_is_directory=True)
    (split / "again").symlink_to(tmp_path / "data" / "sit", target_is_directory=True)  # the same folder twice
    (split / "sit" / "up").symlink_to(split, target_is_directory=True)  # a loop
    assert [p.relative_to(split).as_posix() for p in sequence_files(split)] in (["again/s1.npz"], ["sit/s1.npz"])
    assert [p.name for p in sequence_files(tmp_path / "data")] == ["s1.npz"]


def test_defaults_and_trim():
    seq = make(frames=10)
    plain = EgoSequence(name="x", action="sit", qpos=seq.qpos, head_pose=seq.head_pose, object_class="chair",
                        object_pose=seq.object_pose)
    np.testing.assert_array_equal(plain.head_pose_input, plain.head_pose)
    np.testing.assert_array_equal(plain.object_pose_input, plain.object_pose)
    cut = seq.trimmed(2, 7)
    assert cut.num_frames == 5 and cut.object_pose.shape == (5, 7)
    np.testing.assert_array_equal(cut.head_pose_input, seq.head_pose_input[2:7])
    with pytest.raises(KinpolyError, match="leaves no frames"):
        seq.trimmed(5, 5)


def test_turned_moves_truth_inputs_and_object_together():
    seq = make(frames=10)
    seq.meta["end_pos"] = seq.qpos[-1, :3].tolist()
    frame = YawFrame(0.7, (0.3, -0.2))
    out = seq.turned(frame)
    for name in ("qpos", "head_pose", "head_pose_input", "object_pose", "object_pose_input"):
        np.testing.assert_allclose(getattr(out, name), frame.to_frame(getattr(seq, name)))
    np.testing.assert_allclose(out.meta["end_pos"], out.qpos[-1, :3])
    # the camera keeps its place on the turned body: the head camera of the turned truth is the turned camera
    np.testing.assert_allclose(head_camera_pose(out.qpos)[:, :3], frame.to_frame(head_camera_pose(seq.qpos))[:, :3],
                               atol=1e-9)
    assert make(with_object=False).turned(frame).object_pose is None


def write(path, **arrays):
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def broken(seq, **changes) -> dict:
    out = fields(seq)
    for k, v in changes.items():
        if v is None:
            out.pop(k)
        else:
            out[k] = v
    return out


def with_value(key: str, index, value):
    """A change that sets ``seq.<key>[index] = value`` in a copy."""
    def change(seq):
        a = getattr(seq, key).copy()
        a[index] = value
        return {key: a}
    return change


@pytest.mark.parametrize("change, message", [
    (lambda s: dict(format=np.str_("kinpoly-motion")), "not a kinpoly egocentric sequence"),
    (lambda s: dict(version=np.int64(9)), "version 9 is newer"),
    (lambda s: dict(qpos=np.zeros((12, 70))), r"'qpos' must be \(T, 76\)"),
    (lambda s: dict(head_pose=np.zeros((11, 7))), r"'head_pose' must be \(12, 7\)"),
    (lambda s: dict(object_pose=np.zeros((12, 6))), r"'object_pose' must be \(12, 7\)"),
    (lambda s: dict(object_pose=None), "needs 'object_pose'"),
    (lambda s: dict(head_pose_input=np.full((12, 7), np.nan)), "'head_pose_input' has NaN"),
    (with_value("qpos", (3, 10), np.nan), "'qpos' has NaN"),
    (with_value("head_pose", (0, slice(3, 7)), 0.0), "'head_pose' has zero-length quaternions"),
    (lambda s: dict(action=np.str_("dance")), "unknown action 'dance'"),
    (lambda s: dict(object_class=np.str_("sofa")), "unknown object class 'sofa'"),
    (lambda s: dict(object_size=np.ones(2)), "'object_size' of a chair must be 4 numbers"),
    (lambda s: dict(fps=np.float64(0.0)), "'fps' must be positive"),
    (lambda s: dict(meta=np.str_("{not json")), "'meta' is not valid JSON"),
    (lambda s: dict(action=None), r"missing key\(s\) \['action'\]"),
])
def test_malformed_files_name_the_file(tmp_path, change, message):
    seq = make()
    path = tmp_path / "bad.npz"
    write(path, **broken(seq, **change(seq)))
    with pytest.raises(KinpolyError, match=message) as info:
        load_sequence(path)
    assert info.value.path == path and str(path) in str(info.value)


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(KinpolyError, match="file not found") as info:
        load_sequence(tmp_path / "nope.npz")
    assert info.value.path == tmp_path / "nope.npz"
    (tmp_path / "junk.npz").write_bytes(b"not a zip archive")
    with pytest.raises(KinpolyError, match="not a readable npz"):
        load_sequence(tmp_path / "junk.npz")
    with pytest.raises(KinpolyError, match="no such folder"):
        sequence_files(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(KinpolyError, match="no sequence files"):
        sequence_files(tmp_path / "empty")


def test_save_is_atomic(tmp_path):
    seq = make()
    save_sequence(seq, tmp_path / "s.npz")
    seq.meta["unserializable"] = object()
    with pytest.raises(TypeError):
        save_sequence(seq, tmp_path / "s.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.npz"]
    assert "unserializable" not in load_sequence(tmp_path / "s.npz").meta
