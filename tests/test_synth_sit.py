"""Mirroring / re-placement of a scene, and sit sequences from real SAMP captures with a fitted seat."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import rest_qpos
from kinpoly.humanoid.skeleton import MUJOCO_NAMES
from kinpoly.metrics.interaction import sit_success
from kinpoly.motion.clip import MotionClip
from kinpoly.motion.io import load_motion
from kinpoly.sim.replay import kinematic_replay
from kinpoly.synth.common import SynthSkip, max_joint_accel
from kinpoly.synth.mirror import (MIRROR, MIRROR_BODIES, mirror_clip, mirror_quat, placed_clip,
                                  skeleton_asymmetry, skeleton_chain_asymmetry)
from kinpoly.synth.sit import SitParams, cut_to_sit, synth_sit

LOWER_LEGS = [MUJOCO_NAMES.index(n) for n in ("L_Knee", "R_Knee", "L_Ankle", "R_Ankle", "L_Toe", "R_Toe")]
PELVIS, L_HIP, R_HIP = (MUJOCO_NAMES.index(n) for n in ("Pelvis", "L_Hip", "R_Hip"))


@pytest.fixture(scope="module")
def samp(data_dir):
    """Real SAMP captures by name (loaded once)."""
    cache = {}

    def get(name: str) -> MotionClip:
        if name not in cache:
            cache[name] = load_motion(data_dir / "samp" / f"{name}.npz")
        return cache[name]
    return get


@pytest.fixture(scope="module")
def chair_seq(samp):
    return synth_sit(samp("chair_mo001"), np.random.default_rng(0), yaw=0.0, offset=(0.0, 0.0))


# -- mirroring and re-placement --------------------------------------------------------------------


def test_mirror_twice_is_the_clip_and_mirrored_joints_are_the_reflected_twins(samp):
    clip = samp("chair_mo001").trimmed(300, 600)
    once, twice = mirror_clip(clip), mirror_clip(mirror_clip(clip))
    np.testing.assert_allclose(twice.qpos, clip.qpos, atol=1e-9)
    assert twice.meta["object_pos"] == pytest.approx(clip.meta["object_pos"], abs=1e-12)
    assert twice.meta["object_quat"] == pytest.approx(clip.meta["object_quat"], abs=1e-12)
    # the mean-shape skeleton is symmetric to ~1 cm per bone, so a mirrored pose's joints are the
    # reflected originals up to that, summed along a chain at most
    assert skeleton_asymmetry() < 0.015
    err = np.linalg.norm(once.joint_positions() - clip.joint_positions()[:, MIRROR_BODIES] @ MIRROR, axis=-1)
    assert err.max() <= skeleton_chain_asymmetry()
    assert err.max() < 0.02 and err.mean() < 0.01
    np.testing.assert_allclose(once.qpos[:, :3], clip.qpos[:, :3] * [1, -1, 1], atol=1e-12)
    assert once.meta["object_pos"] == pytest.approx(np.asarray(clip.meta["object_pos"]) * [1, -1, 1])
    assert once.meta["mirrored"] and not twice.meta["mirrored"]


def test_mirrored_rotation_of_a_yaw_is_the_opposite_yaw():
    q = rot.quat_from_yaw(np.array([0.7, -2.0]))
    np.testing.assert_allclose(rot.quat_yaw(mirror_quat(q)), [-0.7, 2.0], atol=1e-12)


def test_replacement_moves_the_person_and_the_furniture_together(samp):
    clip = samp("chair_mo001").trimmed(400, 500)
    moved = placed_clip(clip, yaw=1.1, offset=(0.5, -2.0))
    before = clip.joint_positions()[:, 0, :2] - np.asarray(clip.meta["object_pos"])[:2]
    after = moved.joint_positions()[:, 0, :2] - np.asarray(moved.meta["object_pos"])[:2]
    np.testing.assert_allclose(np.linalg.norm(after, axis=1), np.linalg.norm(before, axis=1), atol=1e-12)
    np.testing.assert_allclose(moved.qpos[:, 7:], clip.qpos[:, 7:])
    np.testing.assert_allclose(moved.qpos[:, 2], clip.qpos[:, 2])
    turned = (rot.quat_yaw(np.asarray(moved.meta["object_quat"]))
              - rot.quat_yaw(np.asarray(clip.meta["object_quat"])))
    assert rot.wrap_angle(np.array([turned - 1.1]))[0] == pytest.approx(0.0, abs=1e-9)


# -- sit ---------------------------------------------------------------------------------------------


def test_sit_sequence_is_the_real_motion_cut_to_the_sit(samp, chair_seq):
    clip = samp("chair_mo001")
    a, b = chair_seq.meta["source_frames"]
    np.testing.assert_allclose(chair_seq.qpos, clip.qpos[a:b], atol=1e-12)  # yaw 0, offset 0: as captured
    down, up = chair_seq.meta["sit_span"]
    start, stop = chair_seq.meta["sit_frames"]
    assert 0 < down < start < stop < up < chair_seq.num_frames
    assert down >= 30 and chair_seq.num_frames - up >= 30  # at least a second of walking each side
    assert 5.0 <= chair_seq.duration_s <= 20.0
    z = chair_seq.qpos[:, 2]
    assert z[start:stop].max() < z[:down].min() - 0.2  # seated well below standing height
    assert chair_seq.meta["synthetic"] is False and chair_seq.meta["object_fitted"] is True
    assert chair_seq.meta["augmentation"] == {"yaw": 0.0, "offset": [0.0, 0.0], "mirror": False}


def test_fitted_chair_carries_the_sitting_body(chair_seq):
    seq = chair_seq
    assert seq.action == "sit" and seq.object_class == "chair"
    np.testing.assert_allclose(seq.object_pose, seq.object_pose[:1].repeat(seq.num_frames, 0))
    hx, hy, hz, back = seq.object_size
    assert back > 0  # a chair gets a back
    assert 0.35 < 2 * hz < 0.5 and 0.1 < hx < 0.4 and 0.1 < hy < 0.4
    # the lowest seated point (a thigh) rests on the top or sinks into it by at most max_sink (and the
    # contact band's sink): the top is raised until the pelvis or both thighs touch it (S_inter's rule)
    params = SitParams()
    gap = seq.meta["checks"]["seat_contact_gap_mm"]
    assert -1000.0 * (params.max_sink + params.contact_sink) <= gap["min"] <= gap["median"] <= 20.0
    # the chair faces the way the sitter looks (+y of the chair frame)
    start, stop = seq.meta["sit_frames"]
    facing = np.angle(np.exp(1j * rot.quat_yaw(seq.qpos[start:stop, 3:7])).mean())
    chair_y = rot.quat_yaw(seq.object_pose[0, 3:]) + math.pi / 2
    assert abs(rot.wrap_angle(np.array([facing - chair_y]))[0]) < 1e-6
    # close to where the capture placed its chair (SAMP's pivot is the furniture's own origin)
    assert seq.meta["recorded_object_distance_m"] < 0.3


def test_kinematic_replay_sits_on_the_seat_and_nothing_else_touches_it(chair_seq):
    seq = chair_seq
    replay = kinematic_replay(seq.clip(), (seq.scene_object(),))
    touch = replay.object_contact["chair"]
    start, stop = seq.meta["sit_frames"]
    down, up = seq.meta["sit_span"]
    # a thigh rests on the seat in nearly every sitting frame, and the truth meets S_inter's rule (the
    # pelvis, or both thighs at once, touch it), as recorded; the seat was raised for that in a
    # part of the sitting frames (the thighs differ in height), and this capture needs the whole max_sink
    seated = touch[start:stop][:, [PELVIS, L_HIP, R_HIP]].any(axis=1)
    assert seated.mean() >= 0.9
    assert seq.meta["checks"]["replay_seat_touch_fraction"] == pytest.approx(seated.mean(), abs=1e-3)
    both = touch[start:stop, PELVIS] | (touch[start:stop, L_HIP] & touch[start:stop, R_HIP])
    assert sit_success(touch[:, PELVIS], touch[:, L_HIP], touch[:, R_HIP], fell=False)
    assert seq.meta["checks"]["replay_sit_success"] is True
    assert 0.1 <= both.mean() and seq.meta["checks"]["seat_rule_fraction"] >= 0.1
    # the seat is in the sitting frames only: the thigh sinks at most max_sink and the contact band
    params = SitParams()
    assert replay.penetration[start:stop].max() <= params.max_sink + params.contact_sink + 1e-3
    assert not touch[:, LOWER_LEGS].any()  # the legs hang in front of the seat
    assert not touch[:down].any() and not touch[up + 1:].any()  # walking in and away: no contact
    checks = seq.meta["checks"]
    assert checks["fs_mm"] == pytest.approx(checks["source_fs_mm"], abs=1e-6)
    assert checks["max_accel"] <= 1.05 * checks["source_max_accel"]


def test_table_edge_gets_no_back_and_mirrored_replaced_capture_gets_the_same_seat(samp):
    table = synth_sit(samp("table003"), np.random.default_rng(1))
    assert table.object_size[3] == 0.0 and table.meta["furniture_class"] == "table_edge"
    clip = samp("chair_mo001")
    plain = synth_sit(clip, np.random.default_rng(0), yaw=0.0, offset=(0.0, 0.0))
    moved = synth_sit(clip, np.random.default_rng(0), mirror=True, yaw=2.0, offset=(1.5, -0.5))
    assert moved.meta["augmentation"] == {"yaw": 2.0, "offset": [1.5, -0.5], "mirror": True}
    assert moved.meta["synthetic"] is False
    np.testing.assert_allclose(moved.object_size, plain.object_size, atol=0.03)  # asymmetry only
    # the seat sits where the mirrored, re-placed original seat would: reflect, rotate, shift
    c, s = math.cos(2.0), math.sin(2.0)
    expected = np.array([[c, -s], [s, c]]) @ (plain.object_pose[0, :2] * [1, -1]) + [1.5, -0.5]
    np.testing.assert_allclose(moved.object_pose[0, :2], expected, atol=0.03)
    checks = moved.meta["checks"]
    assert checks["replay_sit_success"] is True
    assert checks["max_accel"] <= 1.05 * checks["source_max_accel"]
    assert checks["fs_mm"] <= checks["source_fs_mm"] + 1.0
    assert max_joint_accel(moved.qpos) == pytest.approx(checks["max_accel"], abs=0.01)


def test_same_seed_same_sequence_and_random_placement(samp):
    clip = samp("table003")
    a, b = (synth_sit(clip, np.random.default_rng(7)) for _ in range(2))
    np.testing.assert_array_equal(a.qpos, b.qpos)
    assert a.meta["augmentation"]["yaw"] != 0.0


def test_unusable_sources_are_skipped_with_a_reason(samp):
    standing = MotionClip(np.repeat(rest_qpos()[None], 200, axis=0), name="standing")
    with pytest.raises(SynthSkip, match="no sit-down"):
        synth_sit(standing, np.random.default_rng(0))
    # on a high stool the feet rest on its rung, under the seat: a solid seat box cannot hold them
    with pytest.raises(SynthSkip, match="under the seated pelvis"):
        synth_sit(samp("highstool004"), np.random.default_rng(0))


def test_cut_keeps_walking_around_the_sit(samp):
    cut, span, (a, b) = cut_to_sit(samp("armchair"))
    assert span.down >= 30 and cut.num_frames - 1 - span.up >= 30
    assert b - a == cut.num_frames


def test_the_seat_top_rises_until_the_pelvis_or_both_thighs_touch_it_by_at_most_max_sink():
    from kinpoly.synth.sit import _RULE_DEPTH, _rule_top, _support, _SEATED_GROUP
    params = SitParams(rule_fraction=0.2, max_sink=0.025)
    # five sitting frames of three seated points: pelvis, left thigh, right thigh (lowest z over the seat)
    order = [int(np.flatnonzero(g)[0]) for g in _SEATED_GROUP]
    bottoms = np.full((5, len(_SEATED_GROUP[0])), np.inf)
    for t, (p, left, right) in enumerate([(0.50, 0.40, 0.41), (0.50, 0.40, 0.42), (0.50, 0.40, 0.43),
                                          (0.41, 0.40, 0.48), (0.50, 0.40, 0.44)]):
        bottoms[t, order] = p, left, right
    support = _support(bottoms)
    np.testing.assert_allclose(support, [0.41, 0.42, 0.43, 0.41, 0.44])  # the higher thigh, or the pelvis
    want = np.quantile(support, 0.2) + _RULE_DEPTH
    assert _rule_top(0.40, support, params) == pytest.approx(want)
    assert _rule_top(0.45, support, params) == 0.45  # already touched: not lowered
    assert _rule_top(0.38, support, params) == pytest.approx(0.38 + 0.025)  # at most max_sink higher
    assert _rule_top(0.40, np.full(5, np.inf), params) == 0.40  # neither over the seat: as fitted
