"""Avoid sequences (real walk-turn paths, an obstacle placed inside the bend) and loco sequences."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.skeleton import NQ
from kinpoly.motion.io import load_motion
from kinpoly.scene.objects import OBSTACLE_RADIUS
from kinpoly.sim.replay import kinematic_replay
from kinpoly.sim.simulator import HumanoidSim
from kinpoly.synth.avoid import body_clearance, find_bend, synth_avoid
from kinpoly.synth.common import SynthSkip
from kinpoly.synth.loco import synth_loco
from kinpoly.synth.mirror import mirror_clip

TURN_LEFT = "dataset-2_walk-turn-left_normal_006"
TURN_RIGHT = "dataset-2_walk-turn-right_masculine_001"


@pytest.fixture(scope="module")
def bandai(data_dir):
    cache = {}

    def get(name: str):
        if name not in cache:
            cache[name] = load_motion(data_dir / "bandai" / name.split("_")[0] / f"{name}.bvh")
        return cache[name]
    return get


@pytest.fixture(scope="module")
def left_seq(bandai):
    return synth_avoid(bandai(TURN_LEFT), np.random.default_rng(0))


def _mujoco_min_distance(seq) -> float:
    """Smallest MuJoCo geom distance between the humanoid and the obstacle over the sequence."""
    sim = HumanoidSim(objects=(seq.scene_object(),))
    model, data, layout = sim.model, sim.data, sim.layout
    body = np.flatnonzero(layout.geom_humanoid >= 0)
    obstacle = int(np.flatnonzero(layout.geom_object >= 0)[0])
    fromto = np.zeros(6)
    best = np.inf
    for q in seq.qpos:
        data.qpos[:NQ] = q
        mujoco.mj_kinematics(model, data)
        best = min(best, min(mujoco.mj_geomDistance(model, data, int(g), obstacle, 2.0, fromto) for g in body))
    return best


def test_obstacle_keeps_the_clearance_from_the_whole_body(left_seq):
    seq = left_seq
    assert seq.action == "avoid" and seq.object_class == "obstacle"
    np.testing.assert_allclose(seq.object_pose, seq.object_pose[:1].repeat(seq.num_frames, 0))  # static
    assert seq.object_size[0] == pytest.approx(OBSTACLE_RADIUS)
    clearance = seq.meta["checks"]["min_clearance_m"]
    assert 0.25 <= clearance <= 0.25 + 0.1 + 1e-3  # the asked clearance plus at most the slack
    # our horizontal geom distances agree with MuJoCo's exact ones
    assert _mujoco_min_distance(seq) == pytest.approx(clearance, abs=2e-3)
    assert body_clearance(seq.clip(), seq.object_pose[0, :2]).min() == pytest.approx(clearance, abs=1e-3)
    replay = kinematic_replay(seq.clip(), (seq.scene_object(),))
    assert not replay.object_contact["obstacle"].any()


def test_obstacle_is_inside_the_bend_and_the_target_is_the_real_end(left_seq):
    seq = left_seq
    bend = find_bend(seq.clip())
    assert bend.turn > 0  # a left turn
    centre = seq.object_pose[0, :2]
    assert np.dot(centre - bend.apex, bend.inward) > 0.5  # towards the inside, at a body's width or more
    # the obstacle lies between the path and the straight shortcut, which passes close by it
    chord_gap = seq.meta["checks"]["chord_gap_m"]
    assert chord_gap < bend.chord_distance
    assert chord_gap < 1.5
    assert seq.meta["end_pos"] == pytest.approx(seq.qpos[-1, :3].tolist())
    assert seq.meta["synthetic"] is True and seq.meta["turn_deg"] == pytest.approx(np.degrees(bend.turn), abs=0.01)


def test_avoid_motion_is_the_real_motion(bandai, left_seq):
    seq, clip = left_seq, bandai(TURN_LEFT)
    aug = seq.meta["augmentation"]
    assert aug["mirror"] is False
    # re-placed only: hinge angles and heights as captured
    np.testing.assert_allclose(seq.qpos[:, 7:], clip.qpos[:, 7:])
    np.testing.assert_allclose(seq.qpos[:, 2], clip.qpos[:, 2])
    yaw_change = rot.wrap_angle(rot.quat_yaw(seq.qpos[:, 3:7]) - rot.quat_yaw(clip.qpos[:, 3:7]) - aug["yaw"])
    np.testing.assert_allclose(yaw_change, 0.0, atol=1e-6)
    checks = seq.meta["checks"]
    assert checks["fs_mm"] == pytest.approx(checks["source_fs_mm"], abs=1e-6)
    assert checks["pt_mm"] <= checks["source_pt_mm"] + 1e-6
    assert checks["max_accel"] <= 1.05 * checks["source_max_accel"]


def test_mirrored_right_turn_becomes_a_left_turn_with_the_same_clearance(bandai):
    seq = synth_avoid(bandai(TURN_RIGHT), np.random.default_rng(4), clearance=0.3, mirror=True)
    assert seq.meta["turn_deg"] > 30 and seq.meta["augmentation"]["mirror"] is True
    checks = seq.meta["checks"]
    assert checks["min_clearance_m"] >= 0.3
    assert checks["max_accel"] <= 1.05 * checks["source_max_accel"]
    assert checks["fs_mm"] <= checks["source_fs_mm"] + 4.0 and checks["pt_mm"] <= checks["source_pt_mm"] + 1.5


def test_paths_without_a_usable_bend_are_skipped(bandai):
    with pytest.raises(SynthSkip, match="turns"):
        synth_avoid(bandai("dataset-2_walk_normal_001"), np.random.default_rng(0))
    with pytest.raises(SynthSkip, match="shorter than 4 s"):
        synth_avoid(bandai("dataset-2_walk-turn-left_active_008"), np.random.default_rng(0))


def test_loco_is_the_real_clip_without_an_object(bandai):
    clip = bandai("dataset-2_walk_normal_001")
    seq = synth_loco(clip, np.random.default_rng(0), yaw=0.0, offset=(0.0, 0.0))
    assert seq.action == "loco" and seq.object_class == "" and seq.object_pose is None
    np.testing.assert_allclose(seq.qpos, clip.qpos)
    assert seq.meta["synthetic"] is False
    checks = seq.meta["checks"]
    assert checks["fs_mm"] == checks["source_fs_mm"] and checks["pt_mm"] == checks["source_pt_mm"]
    mirrored = synth_loco(clip, np.random.default_rng(0), mirror=True)
    assert mirrored.meta["augmentation"]["mirror"] is True and mirrored.meta["augmentation"]["yaw"] != 0.0
    assert mirrored.meta["checks"]["max_accel"] <= 1.05 * mirrored.meta["checks"]["source_max_accel"]
    # a clip mirrored before (as the dataset builder does) is recorded as mirrored too, twice as not
    assert synth_loco(mirror_clip(clip), np.random.default_rng(0)).meta["augmentation"]["mirror"] is True
    assert synth_loco(mirror_clip(clip), np.random.default_rng(0), mirror=True).meta["augmentation"]["mirror"] is False
    with pytest.raises(SynthSkip, match="shorter than 4 s"):
        synth_loco(clip.trimmed(0, 100), np.random.default_rng(0))
