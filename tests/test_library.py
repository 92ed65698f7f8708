"""MotionLibrary: indexing a folder of mixed formats, the conversion cache, and train/test splits."""

from __future__ import annotations

import json

import joblib
import numpy as np
import pytest

import kinpoly.motion.library as library_mod
from kinpoly.errors import KinpolyError
from kinpoly.motion.io import load_motion, save_motion
from kinpoly.motion.library import MotionLibrary

BANDAI = [  # (source, name in the library folder, how it is written)
    ("dataset-1/dataset-1_walk_happy_001.bvh", "dataset-1_walk_happy_001.bvh", None),
    ("dataset-1/dataset-1_bow_happy_001.bvh", "dataset-1_bow_happy_001.npz", "clip"),
    ("dataset-1/dataset-1_walk_angry_001.bvh", "dataset-1_walk_angry_001.npz", "amass"),
    ("dataset-1/dataset-1_run_happy_001.bvh", "sub/dataset-1_run_happy_001.bvh", None),
    ("dataset-2/dataset-2_walk_normal_002.bvh", "sub/dataset-2_walk_normal_002.npz", "clip"),
]


@pytest.fixture(scope="module")
def motion_dir(data_dir, tmp_path_factory):
    """A folder of converted real clips: SMPL BVH, clip npz, AMASS npz, world joints npz, a pickle, and
    one broken file."""
    root = tmp_path_factory.mktemp("motions")
    for src, dst, fmt in BANDAI:
        clip = load_motion(data_dir / "bandai" / src).trimmed(0, 60)
        (root / dst).parent.mkdir(parents=True, exist_ok=True)
        save_motion(clip, root / dst, fmt=fmt)
    sit = load_motion(data_dir / "samp" / "chair_mo001.npz").trimmed(0, 45)
    save_motion(sit, root / "sit" / "chair_mo001.npz", fmt="clip")  # keeps meta (the chair)
    save_motion(sit.trimmed(0, 20), root / "sit" / "joints.npz", fmt="world_joints")
    pkl = joblib.load(data_dir / "kinpoly" / "standing_neutral.pkl")
    joblib.dump({"qpos": pkl["qpos"], "pose_aa": pkl["pose_aa"][:40]}, root / "standing.pkl")
    (root / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n")
    (root / "notes.txt").write_text("not a motion")  # ignored: not a motion suffix
    (root / ".hidden").mkdir()
    save_motion(sit, root / ".hidden" / "skip.npz", fmt="clip")  # ignored: hidden folder
    return root


def test_index_summary_and_errors(motion_dir, tmp_path):
    lib = MotionLibrary(motion_dir, cache_dir=tmp_path / "cache").index()
    s = lib.summary()
    assert s["clips"] == 8 and s["errors"] == 1
    # A clip npz keeps the source format of the clip it holds; the others say how they were read.
    assert s["formats"] == ["amass", "bvh", "kinpoly_pkl", "world_joints"]
    assert s["frames"] == sum(e.frames for e in lib.entries) == 5 * 60 + 45 + 20 + 40
    assert s["duration_s"] == pytest.approx(s["frames"] / 30.0, abs=0.01)
    assert [e.path for e in lib.errors] == [str(motion_dir / "broken.bvh")]
    assert "broken.bvh" in lib.errors[0].error
    by_name = {e.name: e for e in lib.entries}
    assert set(by_name) == {"dataset-1_walk_happy_001", "dataset-1_bow_happy_001", "dataset-1_walk_angry_001",
                            "dataset-1_run_happy_001", "dataset-2_walk_normal_002", "chair_mo001", "joints", "standing"}
    walk = by_name["dataset-1_walk_happy_001"].attributes
    assert walk["dataset"] == "1" and walk["content"] == "walk" and walk["style"] == "happy"
    assert walk["take"] == "001" and walk["folder"] == "."
    assert by_name["dataset-1_run_happy_001"].attributes["folder"] == "sub"
    assert by_name["chair_mo001"].attributes["object_class"] == "chair"
    assert by_name["chair_mo001"].attributes["action"] == "sit"
    assert by_name["chair_mo001"].format == "world_joints"
    assert by_name["joints"].format == "world_joints" and by_name["joints"].attributes["folder"] == "sit"
    assert by_name["standing"].format == "kinpoly_pkl"
    assert all(e.fps == 30.0 for e in lib.entries)


def test_second_index_uses_the_cache(motion_dir, tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    first = MotionLibrary(motion_dir, cache_dir=cache).index()
    cached = sorted(cache.glob("*.npz"))
    assert len(cached) == 8  # one per readable clip; the broken one has none
    mtimes = {p: p.stat().st_mtime_ns for p in cached}
    calls = []

    def no_conversion(path, fps=30.0):
        calls.append(path.name)
        raise KinpolyError("conversion called although the clip is cached", path)

    monkeypatch.setattr(library_mod, "load_motion", no_conversion)
    second = MotionLibrary(motion_dir, cache_dir=cache).index()
    assert calls == ["broken.bvh"]  # only the file that has no cache entry is converted again
    assert [(e.name, e.frames, e.format) for e in second.entries] == [(e.name, e.frames, e.format)
                                                                       for e in first.entries]
    assert {p: p.stat().st_mtime_ns for p in cached} == mtimes
    # A cached clip is the converted clip.
    lib = MotionLibrary(motion_dir, cache_dir=cache)
    clip = lib.load(motion_dir / "dataset-1_bow_happy_001.npz")
    monkeypatch.undo()
    np.testing.assert_allclose(clip.qpos, load_motion(motion_dir / "dataset-1_bow_happy_001.npz").qpos)


def test_changed_file_is_converted_again(motion_dir, tmp_path, data_dir):
    root = tmp_path / "lib"
    root.mkdir()
    clip = load_motion(data_dir / "bandai" / BANDAI[0][0])
    save_motion(clip.trimmed(0, 30), root / "a.npz", fmt="clip")
    lib = MotionLibrary(root, cache_dir=tmp_path / "cache").index()
    assert lib.entries[0].frames == 30
    save_motion(clip.trimmed(0, 50), root / "a.npz", fmt="clip")
    assert MotionLibrary(root, cache_dir=tmp_path / "cache").index().entries[0].frames == 50


def test_corrupt_cache_entry_is_rebuilt(motion_dir, tmp_path):
    cache = tmp_path / "cache"
    MotionLibrary(motion_dir, cache_dir=cache).index()
    for p in cache.glob("*.npz"):
        p.write_bytes(b"garbage")
    lib = MotionLibrary(motion_dir, cache_dir=cache).index()
    assert lib.summary()["clips"] == 8 and lib.summary()["errors"] == 1


def test_split_by_style_explicit(motion_dir, tmp_path):
    lib = MotionLibrary(motion_dir, cache_dir=tmp_path / "cache").index()
    train, test = lib.split("style", ["happy"])
    assert sorted(e.name for e in test) == ["dataset-1_bow_happy_001", "dataset-1_run_happy_001",
                                            "dataset-1_walk_happy_001"]
    assert len(train) + len(test) == len(lib.entries)
    assert "happy" not in {e.get("style") for e in train}
    train2, test2 = lib.split("style", ["happy", "angry"])
    assert {e.get("style") for e in test2} == {"happy", "angry"}
    with pytest.raises(KinpolyError, match="sad"):
        lib.split("style", ["sad"])


def test_split_by_hash_fraction_is_deterministic_and_group_pure(motion_dir, tmp_path):
    lib = MotionLibrary(motion_dir, cache_dir=tmp_path / "cache").index()
    for by in ("style", "content", "name"):
        for frac in (0.0, 0.3, 0.5, 0.8, 1.0):
            train, test = lib.split(by, test_fraction=frac)
            again_train, again_test = lib.split(by, test_fraction=frac)
            assert [e.path for e in test] == [e.path for e in again_test]
            assert [e.path for e in train] == [e.path for e in again_train]
            assert len(train) + len(test) == len(lib.entries)
            assert not ({e.get(by) for e in train} & {e.get(by) for e in test}), (by, frac)
        assert lib.split(by, test_fraction=0.0)[1] == []
        assert lib.split(by, test_fraction=1.0)[0] == []
    # Growing the fraction only moves groups into the test side.
    small = {e.get("name") for e in lib.split("name", test_fraction=0.3)[1]}
    large = {e.get("name") for e in lib.split("name", test_fraction=0.8)[1]}
    assert small <= large
    # A fresh library on the same files splits the same way.
    other = MotionLibrary(motion_dir, cache_dir=tmp_path / "cache").index()
    assert [e.name for e in other.split("style", test_fraction=0.5)[1]] == \
        [e.name for e in lib.split("style", test_fraction=0.5)[1]]


def test_split_errors(motion_dir, tmp_path):
    lib = MotionLibrary(motion_dir, cache_dir=tmp_path / "cache")
    with pytest.raises(KinpolyError, match="empty"):
        lib.split("style")
    lib.index()
    with pytest.raises(KinpolyError, match="no clip has the attribute 'mood'"):
        lib.split("mood")
    with pytest.raises(KinpolyError):
        lib.split("style", test_fraction=1.5)
    with pytest.raises(KinpolyError, match="not a folder"):
        MotionLibrary(motion_dir / "missing", cache_dir=tmp_path / "cache")


def test_save_index_json(motion_dir, tmp_path):
    lib = MotionLibrary(motion_dir, cache_dir=tmp_path / "cache").index()
    out = tmp_path / "index.json"
    lib.save_index(out)
    data = json.loads(out.read_text())
    assert data["clips"] == 8 and len(data["entries"]) == 8 and len(data["failed"]) == 1
    assert data["failed"][0]["path"].endswith("broken.bvh")
