"""Kinematic replay (contacts, penetration, toes) and the file-level metrics built on it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kinpoly.cli.main import main
from kinpoly.errors import KinpolyError
from kinpoly.humanoid.fk import rest_qpos
from kinpoly.humanoid.skeleton import MUJOCO_NAMES
from kinpoly.metrics.plausibility import compare_motions, replay_plausibility
from kinpoly.motion.clip import MotionClip
from kinpoly.motion.io import save_motion
from kinpoly.sim.replay import kinematic_replay, toe_positions


def _standing(frames: int = 10, sink: float = 0.0, slide_per_frame: float = 0.0) -> MotionClip:
    q = np.repeat(rest_qpos()[None], frames, axis=0)
    q[:, 2] -= sink
    q[:, 0] += slide_per_frame * np.arange(frames)
    return MotionClip(q)


def test_standing_on_the_floor_touches_it_with_the_feet_only():
    replay = kinematic_replay(_standing(sink=0.002))
    feet = [MUJOCO_NAMES.index(n) for n in ("L_Ankle", "R_Ankle")]
    assert replay.floor_contact[:, feet].all()
    assert not replay.floor_contact[:, MUJOCO_NAMES.index("Head")].any()
    np.testing.assert_allclose(replay.penetration, 0.002, atol=1e-6)


def test_sunk_pose_penetrates_by_the_sink_depth_and_floating_one_not_at_all():
    assert replay_plausibility(_standing(sink=0.01))["pt_mm"] == pytest.approx(10.0, abs=1e-3)
    assert replay_plausibility(_standing(sink=-0.05))["pt_mm"] == 0.0


def test_sliding_feet_on_the_floor_give_the_slide_as_fs():
    # both toes sliding 5 mm per frame at their rest heights h (a few mm, under H = 33 mm):
    # FS = sum over the two feet of 5 mm * (2 - 2^(h/H))
    clip = _standing(slide_per_frame=0.005)
    h = toe_positions(clip)[0, :, 2]
    assert np.all((h > -1e-9) & (h < 0.01))
    h = np.maximum(h, 0.0)
    expected = float(np.sum(5.0 * (2.0 - 2.0 ** (h / 0.033))))
    assert replay_plausibility(clip)["fs_mm"] == pytest.approx(expected, abs=1e-3)
    assert replay_plausibility(_standing())["fs_mm"] == pytest.approx(0.0, abs=1e-9)


def test_compare_identical_motions_is_zero_error():
    clip = _standing(12, slide_per_frame=0.01)
    row = compare_motions(clip, clip, action="loco")
    assert row["e_root"] == pytest.approx(0.0, abs=1e-9) and row["mpjpe_mm"] == pytest.approx(0.0, abs=1e-9)
    assert row["e_acc"] == pytest.approx(0.0, abs=1e-9)
    assert row["s_inter"] is True and row["fell"] is False
    with pytest.raises(KinpolyError, match="simulated object"):
        compare_motions(clip, clip, action="push")


def test_cli_sim_replay_and_metrics(capsys, tmp_path):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    save_motion(_standing(12), a)
    save_motion(_standing(12).translated([0.3, 0.0, 0.0]), b)
    assert main(["sim", "replay", str(a), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == {"frames": 12, "fs_mm": 0.0, "pt_mm": 0.0}
    assert main(["metrics", str(b), str(a), "--json", "--action", "avoid"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["mpjpe_mm"] == pytest.approx(0.0, abs=1e-6)  # root-relative: a pure shift is no pose error
    assert row["e_root"] == pytest.approx(0.3, abs=1e-9)  # ||I - M Mhat^-1||_F of a 0.3 m shift
    assert row["s_inter"] is True  # ends 30 cm from the ground truth end: within 50 cm
    assert main(["sim", "replay", str(tmp_path / "missing.npz")]) == 2
    assert "missing.npz" in capsys.readouterr().err


def test_cli_metrics_plots(capsys, tmp_path):
    a = tmp_path / "a.npz"
    save_motion(_standing(12, slide_per_frame=0.01), a)
    assert main(["metrics", str(a), str(a), "--json", "--plots", str(tmp_path / "plots")]) == 0
    row = json.loads(capsys.readouterr().out)
    names = sorted(p.rsplit("/", 1)[-1] for p in row["plots"])
    assert names == ["contacts.png", "joint_error.png", "root_paths.png"]
    assert all((tmp_path / "plots" / n).stat().st_size > 5000 for n in names)


def test_replay_puts_a_moving_object_at_each_frames_pose():
    from kinpoly.scene.objects import obstacle, push_box

    clip = _standing(4)
    box = push_box(pos=(0.0, 0.0, 0.3))  # around the standing legs: they penetrate it
    poses = np.tile([0.0, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0], (4, 1))
    poses[2:, 0] = 3.0  # pushed 3 m away from frame 2 on
    still = kinematic_replay(clip, (box,))
    moved = kinematic_replay(clip, (box,), {box.name: poses})
    assert np.all(still.penetration > 0.05)
    np.testing.assert_allclose(moved.penetration[:2], still.penetration[:2])
    assert np.all(moved.penetration[2:] < 0.005)  # the feet on the floor only
    assert not moved.object_contact[box.name][2:].any()
    with pytest.raises(KinpolyError, match=r"shape \(4, 7\)"):
        kinematic_replay(clip, (box,), {box.name: poses[:3]})
    # a static object (welded to the world) moves too: the post around the legs, then 3 m away
    post = obstacle()
    post_poses = np.tile([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], (4, 1))
    post_poses[2:, 0] = 3.0
    placed = kinematic_replay(clip, (post,), {post.name: post_poses})
    assert placed.object_contact[post.name][:2].any(axis=1).all()
    assert not placed.object_contact[post.name][2:].any()
