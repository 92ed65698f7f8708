"""Importer of the paper's MoCap dataset, on small fake files in its schema written by the tests."""

from __future__ import annotations

import json

import joblib
import numpy as np
import pytest
import yaml

from conftest import random_qpos
from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import forward_kinematics_np
from kinpoly.motion.amass import C_SMPL_TO_OURS as C
from kinpoly.motion.clip import MotionClip
from kinpoly.motion.kinpoly_pkl import original_qpos_to_ours
from kinpoly.scene.camera import HEAD, head_camera_pose
from kinpoly.scene.kinpoly_dataset import PIVOT_OFFSETS, convert_take, import_kinpoly_dataset
from kinpoly.scene.sequence import load_sequence

SIT, PUSH, LOCO, STEP = "sit-1213_take_05", "push-0101_take_01", "None-0202_take_02", "step-0303_take_03"
AVOID = "avoid-0404_take_04"
ONE_HOT = {"sit": 0, "push": 1, "avoid": 2, "step": 3}


def ours_to_original(qpos: np.ndarray) -> np.ndarray:
    """Inverse of ``original_qpos_to_ours``: root G = R_root C, joints z-y-x Euler of C^T L C."""
    quats = MotionClip(qpos).joint_quaternions()
    g = rot.quat_to_matrix(quats[:, 0]) @ C
    local = C.T @ rot.quat_to_matrix(quats[:, 1:]) @ C
    zyx = rot.matrix_to_euler(local, "zyx").reshape(len(qpos), -1)
    return np.concatenate([qpos[:, :3], rot.matrix_to_quat(g), zyx], axis=1)


def original_head(qpos: np.ndarray) -> np.ndarray:
    """The release's head_pose of our qpos: the Head body's position and its (SMPL-axes) quaternion."""
    pos, mats = forward_kinematics_np(qpos)
    return np.concatenate([pos[:, HEAD], rot.matrix_to_quat(mats[:, HEAD] @ C)], axis=1)


def object_track(frames: int, cls: str, rng) -> tuple[np.ndarray, np.ndarray]:
    """Our pivot poses of an upright object sliding a little, and the release's body poses of it."""
    ours = np.zeros((frames, 7))
    ours[:, :2] = rng.uniform(-1, 1, 2) + np.linspace(0, 0.2, frames)[:, None]
    ours[:, 3:] = rot.quat_from_yaw(np.linspace(0.3, 0.5, frames))
    orig = ours.copy()
    orig[:, :3] = ours[:, :3] - rot.quat_to_matrix(ours[:, 3:]) @ np.asarray(PIVOT_OFFSETS[cls])
    return ours, orig


def make_take(qpos: np.ndarray, action: str, rng, cls: str = "", extra_objects: int = 0) -> tuple[dict, np.ndarray]:
    t = len(qpos)
    hot = np.zeros((t, 4))
    if action in ONE_HOT:
        hot[:, ONE_HOT[action]] = 1.0
    ours_obj, obj = (object_track(t, cls, rng) if cls else (None, np.tile([0, 0, 0, 1, 0, 0, 0.0], (t, 1))))
    obj = np.concatenate([obj] + [np.tile([3.0, 3, 0.4, 1, 0, 0, 0], (t, 1))] * extra_objects, axis=1)
    take = {"qpos": ours_to_original(qpos), "qvel": np.zeros((t, 75)), "head_pose": original_head(qpos),
            "head_vels": np.zeros((t, 6)), "obj_pose": obj, "obj_head_relative_poses": np.zeros_like(obj),
            "action_one_hot": hot, "wbpos": np.zeros((t, 72)), "wbquat": np.zeros((t, 96)),
            "bquat": np.zeros((t, 96)), "of_files": [f"of/{i:05d}.npy" for i in range(t)]}
    return take, ours_obj


@pytest.fixture()
def dataset(tmp_path):
    """A pickle of five takes (sit, push with its table, locomotion, avoid, step in neither split) + meta."""
    rng = np.random.default_rng(0)
    truth, takes = {}, {}
    for name, action, cls, extra, frames in [(SIT, "sit", "chair", 0, 9), (PUSH, "push", "push_box", 1, 7),
                                             (LOCO, "none", "", 0, 8), (AVOID, "avoid", "obstacle", 0, 5),
                                             (STEP, "step", "step_box", 0, 6)]:
        qpos = random_qpos(rng, frames, hinge_max=0.4)
        takes[name], obj = make_take(qpos, action, rng, cls, extra)
        truth[name] = (qpos, obj)
    meta = {"capture": {"fps": 30}, "action_type": {SIT: "sit", PUSH: "push", LOCO: "none"},
            "train": [SIT, LOCO], "test": [PUSH, AVOID], "video_mocap_sync": {SIT: [3, 0, 9]},
            "object": {"sit": "chair"}, "offset_z": 0.0}
    pkl, yml = tmp_path / "mocap_annotations.p", tmp_path / "mocap_meta.yml"
    joblib.dump(takes, pkl)
    yml.write_text(yaml.safe_dump(meta))
    return pkl, yml, takes, meta, truth


def test_import_writes_splits_index_and_sequences(tmp_path, dataset):
    pkl, yml, _, _, truth = dataset
    out = tmp_path / "out"
    index = import_kinpoly_dataset(pkl, yml, out)
    assert (index["sequences"], index["train"], index["test"], index["unassigned"]) == (5, 3, 2, [STEP])
    assert json.loads((out / "index.json").read_text()) == index
    rows = {r["take"]: r for r in index["rows"]}
    assert {k: (r["action"], r["split"], r["frames"]) for k, r in rows.items()} == {
        SIT: ("sit", "train", 9), PUSH: ("push", "test", 7), LOCO: ("loco", "train", 8),
        AVOID: ("avoid", "test", 5), STEP: ("step", "train", 6)}
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*.npz")) == [
        f"test/{AVOID}.npz", f"test/{PUSH}.npz", f"train/{LOCO}.npz", f"train/{SIT}.npz", f"train/{STEP}.npz"]
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []

    for name, (qpos, obj) in truth.items():
        seq = load_sequence(out / rows[name]["file"])
        np.testing.assert_allclose(forward_kinematics_np(seq.qpos)[0], forward_kinematics_np(qpos)[0], atol=1e-9)
        np.testing.assert_allclose(seq.head_pose, head_camera_pose(seq.qpos), atol=1e-12)
        np.testing.assert_allclose(seq.head_pose_input, seq.head_pose, atol=1e-9)  # the file's own head pose
        assert seq.meta["head_pose_input"] == "the file's head_pose"
        assert seq.meta["source"] == f"{pkl}#{name}" and seq.synthetic is False
        assert seq.meta["split"] == rows[name]["split"]
        if obj is None:
            assert seq.object_class == "" and seq.object_pose is None
        else:
            np.testing.assert_allclose(seq.object_pose, obj, atol=1e-9)
            np.testing.assert_array_equal(seq.object_pose_input, seq.object_pose)
    assert load_sequence(out / rows[SIT]["file"]).meta["video_mocap_sync"] == [3, 0, 9]
    assert load_sequence(out / rows[PUSH]["file"]).object_class == "push_box"
    assert load_sequence(out / rows[AVOID]["file"]).object_class == "obstacle"


def test_the_releases_standing_clip(data_dir):
    path = data_dir / "kinpoly" / "standing_neutral.pkl"
    if not path.is_file():
        pytest.skip("kinpoly/standing_neutral.pkl not in the shared data")
    q_orig = np.repeat(np.asarray(joblib.load(path)["qpos"], dtype=np.float64)[None], 5, axis=0)
    ours = original_qpos_to_ours(q_orig)
    take = {"qpos": q_orig, "head_pose": original_head(ours)}
    seq = convert_take(f"None-{path.stem}", take, {}, path)
    cam = rot.quat_to_matrix(seq.head_pose[0, 3:])
    assert seq.action == "loco" and 1.4 < seq.head_pose[0, 2] < 1.7
    assert cam[2, 2] > 0.95  # the camera is upright
    np.testing.assert_allclose(seq.head_pose_input, seq.head_pose, atol=1e-9)


def test_capture_rate_is_resampled(tmp_path, dataset):
    pkl, yml, takes, meta, _ = dataset
    seq = convert_take(SIT, takes[SIT], {**meta, "capture": {"fps": 60}}, pkl)
    assert seq.num_frames == 5 and seq.fps == 30 and seq.meta["capture_fps"] == 60
    assert seq.object_pose.shape == (5, 7) and seq.head_pose_input.shape == (5, 7)
    np.testing.assert_allclose(seq.head_pose_input, seq.head_pose, atol=0.05)


def test_untrusted_head_pose_falls_back_to_the_ground_truth(dataset):
    pkl, _, takes, meta, _ = dataset
    take = dict(takes[LOCO])
    take["head_pose"] = take["head_pose"].copy()
    take["head_pose"][:, 2] += 0.3
    seq = convert_take(LOCO, take, meta, pkl)
    np.testing.assert_array_equal(seq.head_pose_input, seq.head_pose)
    assert "0.300 m" in seq.meta["head_pose_input"] and seq.meta["head_pose_file_diff_m"] == pytest.approx(0.3)


def rewrite(pkl, takes, name, **changes):
    take = dict(takes[name])
    for k, v in changes.items():
        if v is None:
            take.pop(k)
        else:
            take[k] = v
    joblib.dump({**takes, name: take}, pkl)


@pytest.mark.parametrize("name, changes, message", [
    (SIT, dict(qpos=None), r"take sit-1213_take_05: missing key\(s\) \['qpos'\]"),
    (SIT, dict(obj_pose=None), r"missing key\(s\) \['obj_pose'\]"),
    (SIT, dict(qpos=np.zeros((9, 70))), r"'qpos' must be \(T, 76\), got \(9, 70\)"),
    (SIT, dict(head_pose=np.zeros((8, 7))), r"'head_pose' must be \(9, 7\)"),
    (SIT, dict(head_pose=np.zeros((9, 7))), "'head_pose' has zero-length quaternions"),
    (PUSH, dict(obj_pose=np.ones((7, 10))), r"'obj_pose' must be \(T, 7 k\)"),
    (SIT, dict(qpos=np.full((9, 76), np.nan)), "'qpos' has NaN"),
    (SIT, dict(qpos="not an array"), "'qpos' is not a numeric array"),
    (SIT, dict(action_one_hot=np.tile([0, 1.0, 0, 0], (9, 1))), "action_type says sit, .*action_one_hot says push"),
])
def test_bad_takes_name_the_file_take_and_problem(tmp_path, dataset, name, changes, message):
    pkl, yml, takes, _, _ = dataset
    rewrite(pkl, takes, name, **changes)
    out = tmp_path / "out"
    with pytest.raises(KinpolyError, match=message) as info:
        import_kinpoly_dataset(pkl, yml, out)
    assert info.value.path == pkl
    assert not out.exists() and [p for p in tmp_path.iterdir() if p.name.startswith(".out")] == []


@pytest.mark.parametrize("change, message", [
    (lambda m: {**m, "test": [PUSH, AVOID, "push-9999_take_99"]}, r"1 take\(s\) of the meta are not in the pickle"),
    (lambda m: {**m, "test": [PUSH, SIT]}, "in both the train and the test list"),
    (lambda m: {**m, "action_type": {SIT: "dance"}}, "unknown action_type 'dance'"),
    (lambda m: {**m, "capture": {"fps": -1}}, "'capture: fps' must be a positive number"),
    (lambda m: {**m, "train": "sit-1213_take_05"}, "'train' must be a list"),
    (lambda m: [1, 2], "expected a mapping"),
])
def test_bad_meta(tmp_path, dataset, change, message):
    pkl, yml, _, meta, _ = dataset
    yml.write_text(yaml.safe_dump(change(meta)))
    with pytest.raises(KinpolyError, match=message):
        import_kinpoly_dataset(pkl, yml, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_unreadable_inputs(tmp_path, dataset):
    pkl, yml, _, _, _ = dataset
    (tmp_path / "junk.p").write_bytes(b"\x80\x04not a pickle")
    with pytest.raises(KinpolyError, match="not a readable pickle") as info:
        import_kinpoly_dataset(tmp_path / "junk.p", yml, tmp_path / "out")
    assert info.value.path == tmp_path / "junk.p"
    joblib.dump([1, 2, 3], tmp_path / "list.p")
    with pytest.raises(KinpolyError, match="expected a non-empty dict of takes"):
        import_kinpoly_dataset(tmp_path / "list.p", yml, tmp_path / "out")
    with pytest.raises(KinpolyError, match="file not found"):
        import_kinpoly_dataset(tmp_path / "none.p", yml, tmp_path / "out")
    (tmp_path / "bad.yml").write_text("train: [a, b\n")
    with pytest.raises(KinpolyError, match="not a readable YAML") as info:
        import_kinpoly_dataset(pkl, tmp_path / "bad.yml", tmp_path / "out")
    assert info.value.path == tmp_path / "bad.yml"


def test_existing_output_needs_overwrite(tmp_path, dataset):
    pkl, yml, _, _, _ = dataset
    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("keep me")
    with pytest.raises(KinpolyError, match="overwrite"):
        import_kinpoly_dataset(pkl, yml, out)
    assert (out / "old.txt").read_text() == "keep me"
    import_kinpoly_dataset(pkl, yml, out, overwrite=True)
    assert not (out / "old.txt").exists() and (out / "index.json").is_file()
