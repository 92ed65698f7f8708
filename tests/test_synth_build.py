"""``kinpoly data synth``: every action from real clips, split by source clip, labelled, noisy inputs,
no partial dataset left behind."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from kinpoly.errors import KinpolyError
from kinpoly.motion.library import LibraryEntry
from kinpoly.scene.sequence import load_sequence
from kinpoly.synth import build
from kinpoly.synth.build import SynthConfig, build_dataset

SOURCES = [
    "samp/chair_mo001.npz", "samp/armchair.npz",
    "bandai/dataset-2/dataset-2_walk_normal_001.bvh", "bandai/dataset-2/dataset-2_walk_youthful_002.bvh",
    "bandai/dataset-2/dataset-2_walk-turn-left_normal_003.bvh",
    "bandai/dataset-2/dataset-2_walk-turn-right_youthful_004.bvh",
]


@pytest.fixture(scope="module")
def source(data_dir, tmp_path_factory):
    folder = tmp_path_factory.mktemp("source")
    for rel in SOURCES:
        (folder / rel.split("/")[-1]).symlink_to(data_dir / rel)
    return folder


@pytest.fixture(scope="module")
def built(source, tmp_path_factory):
    out = tmp_path_factory.mktemp("built") / "ego"
    cache = tmp_path_factory.mktemp("cache")
    index = build_dataset(source, out, SynthConfig(per_action=2, seed=3), progress=False, cache_dir=cache)
    return out, index, cache


def test_every_action_is_built_and_labelled(built):
    out, index, _ = built
    assert index["shortfall"] == {}, index["shortfall"]
    rows = index["rows"]
    assert sorted({r["action"] for r in rows}) == ["avoid", "loco", "push", "sit", "step"]
    assert all(sum(r["action"] == a for r in rows) == 2 for a in ("avoid", "loco", "push", "sit", "step"))
    assert json.loads((out / "index.json").read_text())["sequences"] == 10
    for r in rows:
        seq = load_sequence(out / r["file"])
        assert seq.action == r["action"] and seq.fps == 30.0
        # real motion for sit and loco; the object placement / motion edit is synthesized for the rest
        assert seq.synthetic == (seq.action in ("push", "step", "avoid"))
        assert Path(seq.meta["source"]).name in {rel.split("/")[-1] for rel in SOURCES}
        assert (seq.object_class == "") == (seq.action == "loco")
        # the estimator's camera carries the VIO noise model; the truth is the head camera
        assert 0 < np.abs(seq.head_pose_input[:, :3] - seq.head_pose[:, :3]).max() < 0.5
        assert seq.meta["input_noise"]["synthetic"] is True


def test_split_follows_the_source_clip(built):
    _, index, _ = built
    sides: dict = {}
    for r in index["rows"]:
        sides.setdefault(r["source"], set()).add(r["split"])
    assert all(len(s) == 1 for s in sides.values())
    youthful = [r for r in index["rows"] if "youthful" in r["source"]]
    assert youthful and all(r["split"] == "test" for r in youthful)


def test_same_seed_same_dataset_and_clean_inputs(source, built, tmp_path):
    out, index, cache = built
    cfg = SynthConfig(per_action=1, seed=3, actions=("loco", "avoid"), clean=True)
    again = build_dataset(source, tmp_path / "clean", cfg, progress=False, cache_dir=cache)
    for r in again["rows"]:
        seq = load_sequence(tmp_path / "clean" / r["file"])
        np.testing.assert_array_equal(seq.head_pose_input, seq.head_pose)
    twice = build_dataset(source, tmp_path / "clean2", cfg, progress=False, cache_dir=cache)
    a = load_sequence(tmp_path / "clean" / again["rows"][1]["file"])
    b = load_sequence(tmp_path / "clean2" / twice["rows"][1]["file"])
    np.testing.assert_array_equal(a.object_pose, b.object_pose)


def test_existing_output_and_failures_leave_no_partial_dataset(source, built, tmp_path, monkeypatch):
    out, _, cache = built
    with pytest.raises(KinpolyError, match="not empty"):
        build_dataset(source, out, SynthConfig(per_action=1), progress=False, cache_dir=cache)

    def broken(clip, rng):
        raise RuntimeError("synthesizer crashed")

    monkeypatch.setitem(build.SYNTHESIZERS, "avoid", broken)
    with pytest.raises(RuntimeError):
        build_dataset(source, tmp_path / "partial", SynthConfig(per_action=1, actions=("loco", "avoid")),
                      progress=False, cache_dir=cache)
    assert not any(tmp_path.iterdir()) or not (tmp_path / "partial").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".partial")]


def test_a_validation_split_comes_out_of_the_training_side_only(source, built, tmp_path):
    out, index, cache = built
    cfg = SynthConfig(per_action=2, seed=3, val_fraction=0.5)
    again = build_dataset(source, tmp_path / "val", cfg, progress=False, cache_dir=cache)
    before = {r["name"]: r for r in index["rows"]}
    assert sorted(before) == sorted(r["name"] for r in again["rows"])  # the same sequences ...
    for r in again["rows"]:
        old = before[r["name"]]
        if old["split"] == "test":  # ... the same test split, file for file
            assert r["split"] == "test" and r["file"] == old["file"]
            assert (tmp_path / "val" / r["file"]).read_bytes() == (out / old["file"]).read_bytes()
        else:  # the training side divided by the source clip's name
            name = Path(r["source"]).stem
            assert r["split"] == ("val" if build._hash_unit(f"val:{name}") < 0.5 else "train")
    assert {"train", "val"} <= {r["split"] for r in again["rows"]}
    assert (tmp_path / "val" / "val").is_dir()
    with pytest.raises(KinpolyError, match="val_fraction"):
        build_dataset(source, tmp_path / "bad", SynthConfig(val_fraction=1.0), progress=False, cache_dir=cache)


def test_validation_styles_go_whole_to_val_and_never_take_test_styles(tmp_path):
    def entry(name, style=""):
        return LibraryEntry(path=f"{name}.bvh", name=name, format="bvh", frames=90, fps=30.0, duration_s=3.0,
                            attributes={"style": style} if style else {})

    cfg = SynthConfig(val_styles=("proud", "sad"))
    clips = [entry(f"dataset-1_walk_{style}_{i:03d}", style) for style in ("proud", "sad", "angry", "happy")
             for i in range(1, 6)]
    splits = {e.name: build._split_of(e, cfg) for e in clips}
    assert all(splits[e.name] == "val" for e in clips if e.get("style") in ("proud", "sad"))
    assert all(splits[e.name] == "test" for e in clips if e.get("style") == "happy")
    assert all(splits[e.name] == "train" for e in clips if e.get("style") == "angry")  # val_fraction 0
    # clips without a style (SAMP, AMASS) are split by the name hashes as before
    samp = entry("armchair001")
    assert build._split_of(samp, cfg) == build._split_of(samp, SynthConfig())
    with pytest.raises(KinpolyError, match="happy"):
        build_dataset(tmp_path / "none", tmp_path / "out", SynthConfig(val_styles=("happy",)), progress=False)


def test_a_faster_build_plays_the_source_clips_faster(source, built, tmp_path):
    _, _, cache = built
    cfg = SynthConfig(per_action=1, seed=3, actions=("loco",), clean=True)
    normal = build_dataset(source, tmp_path / "x1", cfg, progress=False, cache_dir=cache)["rows"][0]
    fast = build_dataset(source, tmp_path / "x12", replace(cfg, speed=1.2), progress=False,
                         cache_dir=cache)["rows"][0]
    assert fast["name"] == normal["name"].replace("-v0", "-x1.2-v0") and fast["source"] == normal["source"]
    a, b = load_sequence(tmp_path / "x1" / normal["file"]), load_sequence(tmp_path / "x12" / fast["file"])
    assert b.fps == a.fps == 30.0 and b.meta["speed"] == 1.2 and a.meta["speed"] == 1.0
    # the same walk in 1/1.2 of the frames: the root covers the same path 1.2 times as fast
    assert abs(len(b.qpos) * 1.2 - len(a.qpos)) <= 2

    def speed(q):
        return np.median(np.linalg.norm(np.diff(q[:, :2], axis=0), axis=1))

    assert speed(b.qpos) / speed(a.qpos) == pytest.approx(1.2, rel=0.05)
    with pytest.raises(KinpolyError, match="speed"):
        build_dataset(source, tmp_path / "bad", replace(cfg, speed=3.0), progress=False, cache_dir=cache)
