"""Where the closed loop puts the object and what pose its policy reads: the detections' average
(``scene.tracking``), the simulator's ``place_object``, and push's rule counted from the first touch."""

from __future__ import annotations

import numpy as np
import pytest

from kinpoly.errors import KinpolyError
from kinpoly.estimate import EstimateConfig, StreamingEstimator, estimate, estimate_sequence_inputs
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import rest_qpos
from kinpoly.kin.dyna import _Track
from kinpoly.scene.objects import chair, obstacle
from kinpoly.scene.tracking import DetectionAverage, averaged_detections
from kinpoly.sim.simulator import HumanoidSim
from kinpoly.uhc.expert import ComputedTorqueExpert
from kinpoly.uhc.validate import interaction_outcome, moved_since_touch

from test_estimate import TINY, policies  # noqa: F401  (the tiny untrained policies, a fixture)
from test_kin_context import make_sequence


def _pose(x, y, yaw_deg=0.0, flip=False):
    q = np.asarray(rot.quat_from_yaw(np.array([np.radians(yaw_deg)])), dtype=np.float64).reshape(4)
    return np.concatenate([[x, y, 0.0], -q if flip else q])


def test_the_average_weights_each_detection_by_its_distance_and_ignores_quaternion_sign():
    avg = DetectionAverage()
    with pytest.raises(KinpolyError, match="no detection"):
        avg.pose
    avg.add(_pose(1.0, 0.0, 10.0), _pose(0.0, 0.0))  # 1 m away: weight 1 / 1.5^2
    avg.add(_pose(1.2, 0.0, -10.0, flip=True), _pose(-2.0, 0.0))  # 3.2 m away: weight 1 / 2.6^2
    w1, w2 = 1 / 1.5 ** 2, 1 / 2.6 ** 2
    np.testing.assert_allclose(avg.pose[:3], [(w1 * 1.0 + w2 * 1.2) / (w1 + w2), 0.0, 0.0])
    yaw = float(np.degrees(rot.quat_yaw(avg.pose[None, 3:]))[0])
    assert 0.0 < yaw < 10.0 * (w1 - w2) / (w1 + w2) + 0.1  # nearer the nearer detection's +10 degrees
    same = DetectionAverage()  # two detections from the same distance: their plain mean, whatever the signs
    same.add(_pose(0.0, 1.0, 20.0), _pose(0.0, 0.0))
    same.add(_pose(0.0, 1.1, -20.0, flip=True), _pose(0.0, 0.1))
    np.testing.assert_allclose(same.pose, _pose(0.0, 1.05), atol=1e-12)
    uniform = DetectionAverage(float("inf"))  # all detections alike
    uniform.add(_pose(1.0, 0.0), _pose(0.0, 0.0))
    uniform.add(_pose(1.2, 0.0), _pose(-2.0, 0.0))
    np.testing.assert_allclose(uniform.pose, _pose(1.1, 0.0), atol=1e-12)
    with pytest.raises(KinpolyError, match="distance scale"):
        DetectionAverage(0.0)
    with pytest.raises(KinpolyError, match="distance scale"):
        EstimateConfig(object_distance_scale=float("nan"))


def test_averaged_detections_per_frame_for_objects_that_stay_put_only():
    rng = np.random.default_rng(0)
    det = np.array([_pose(2.0 + rng.normal(0, 0.05), rng.normal(0, 0.05), rng.normal(0, 5)) for _ in range(6)])
    cams = np.array([_pose(0.3 * t, 0.0) for t in range(6)])
    out = averaged_detections(det, cams, "chair")
    for t in range(6):
        avg = DetectionAverage()
        for k in range(t + 1):
            avg.add(det[k], cams[k])
        np.testing.assert_allclose(out[t], avg.pose)
    np.testing.assert_array_equal(averaged_detections(det, cams, "push_box"), det)  # a pushed box moves


def test_place_object_moves_a_free_object_at_rest_and_a_static_one_in_the_model():
    sim = HumanoidSim(objects=(chair(pos=(3.0, 0.0, 0.0)),))
    sim.data.qvel[-6:] = 1.0
    sim.place_object(0, _pose(2.5, 1.0, 30.0))
    np.testing.assert_allclose(sim.object_positions()[0], [2.5, 1.0, 0.0])
    np.testing.assert_allclose(sim.object_quaternions()[0], _pose(0, 0, 30.0)[3:], atol=1e-12)
    assert np.all(sim.data.qvel[-6:] == 0.0) and sim.object_displacement()["chair"] == 0.0
    post = HumanoidSim(objects=(obstacle(pos=(3.0, 0.0, 0.0)),))
    post.reset(rest_qpos())
    assert not post.contacts().objects["obstacle"].any()
    post.place_object(0, _pose(*rest_qpos()[:2]))  # onto the standing humanoid
    np.testing.assert_allclose(post.object_positions()[0][:2], rest_qpos()[:2])
    assert post.contacts().objects["obstacle"].any()


def _noisy_chair(frames=20, seed=0):
    seq = make_sequence(frames, seed=0)
    rng = np.random.default_rng(seed)
    seq.object_pose_input = seq.object_pose_input.copy()
    seq.object_pose_input[:, :2] += rng.normal(0.0, 0.05, (frames, 2))
    return seq


def test_the_simulated_object_follows_the_average_until_touched_or_stays_at_the_first_detection(policies):
    seq = _noisy_chair()
    inputs = estimate_sequence_inputs(seq)
    expected = averaged_detections(inputs["object_pose"], inputs["camera"], "chair")
    out = estimate(*policies, ComputedTorqueExpert(), **inputs)
    assert not out.object_contact.any()  # 2 m ahead: never reached in 20 frames
    start = TINY.init_frames - 1  # the start uses pi_init's frames
    # (to the sub-millimetre the chair settles onto the floor in the step after each placement)
    np.testing.assert_allclose(out.object_pose[:start + 1], np.tile(expected[start], (start + 1, 1)), atol=1e-3)
    np.testing.assert_allclose(out.object_pose[start:], expected[start:], atol=1e-3)
    assert np.abs(np.diff(expected[start:, :2], axis=0)).max() > 5e-3  # (it did move)
    first = estimate(*policies, ComputedTorqueExpert(), **inputs, config=EstimateConfig(object_placement="first"))
    np.testing.assert_allclose(first.object_pose, np.tile(inputs["object_pose"][0], (20, 1)), atol=1e-3)
    with pytest.raises(KinpolyError, match="object_placement"):
        EstimateConfig(object_placement="last")
    with pytest.raises(KinpolyError, match="object_input"):
        EstimateConfig(object_input="truth")


def test_a_touched_object_is_left_to_the_physics(policies):
    seq = make_sequence(16, seed=1)
    seq.object_class, seq.object_size = "obstacle", np.array([0.25, 0.9])
    det = np.tile(_pose(*seq.qpos[0, :2]), (16, 1))  # on the walker from the start: touched at once
    det[10:, 0] += 3.0  # then reported 3 m away
    seq.object_pose = seq.object_pose_input = det
    out = estimate(*policies, ComputedTorqueExpert(), **estimate_sequence_inputs(seq))
    assert out.object_contact[0].any()
    np.testing.assert_allclose(out.object_pose, np.tile(det[0], (16, 1)), atol=1e-6)
    seq.object_pose = seq.object_pose_input = det + [5.0, 0, 0, 0, 0, 0, 0]  # never touched: it follows
    away = estimate(*policies, ComputedTorqueExpert(), **estimate_sequence_inputs(seq))
    assert not away.object_contact.any() and away.object_pose[-1, 0] > det[-1, 0] + 5.0 - 3.0 + 0.5


def test_the_policy_reads_the_average_of_an_object_that_stays_put_and_a_boxs_detections(policies):
    seq = _noisy_chair(12, seed=2)
    inputs = estimate_sequence_inputs(seq)
    average = averaged_detections(inputs["object_pose"], inputs["camera"], "chair")
    reads = {}
    for cls, config in (("chair", EstimateConfig()), ("push_box", EstimateConfig()),
                        ("chair", EstimateConfig(object_input="detection"))):
        est = StreamingEstimator(*policies, ComputedTorqueExpert(), cls, None if cls == "push_box" else inputs["object_size"],
                                 config=config)
        for t in range(12):
            est.push(inputs["camera"][t], inputs["object_pose"][t])
        reads[cls, config.object_input] = np.array([est._object_input(t) for t in range(TINY.init_frames, 12)])
    np.testing.assert_allclose(reads["chair", "average"], average[TINY.init_frames:])
    np.testing.assert_allclose(reads["push_box", "average"], inputs["object_pose"][TINY.init_frames:])
    np.testing.assert_allclose(reads["chair", "detection"], inputs["object_pose"][TINY.init_frames:])
    # training reads the same with DynaConfig.object_input = "average"
    np.testing.assert_allclose(_Track(seq, None, "average").object_input,
                               averaged_detections(seq.object_pose_input, seq.head_pose_input, "chair"))
    np.testing.assert_array_equal(_Track(seq, None).object_input, seq.object_pose_input)


def test_training_places_the_object_at_the_average_until_touched(policies):
    from kinpoly.kin.dyna import DynaConfig, DynaEnvs

    seq = _noisy_chair(24, seed=3)
    average = averaged_detections(seq.object_pose_input, seq.head_pose_input, "chair")
    truth = _Track(seq)  # the paper's: the simulated chair at the truth
    assert truth.placement is None and truth.objects(5)[0].pos == pytest.approx(seq.object_pose[5, :3])
    far = _Track(seq, None, "detection", "average")
    near = _Track(seq, None, "detection", "average")
    near.placement = near.placement.copy()
    near.placement[:, :2] = seq.qpos[:, :2]  # "detected" under the walker: touched in the first step
    cfg = DynaConfig(num_envs=2, network=TINY, uhc="expert", warmup_frames=2, object_placement="average")
    for track, touched in ((far, False), (near, True)):
        envs = DynaEnvs([track], policies[1], ComputedTorqueExpert(), cfg, np.random.default_rng(0))
        for _ in range(3):
            mean, h = policies[1].mean(envs.contexts(), envs.hidden)
            envs.step(mean, h)
            for i in range(2):
                if envs.length[i] == 0:  # just restarted: placed at its start frame's average
                    assert not envs.touched[i]
                    continue
                assert envs.touched[i] == touched
                if not touched:  # 2 m ahead, never reached: it follows the average
                    np.testing.assert_allclose(envs.sims[i].object_positions()[0, :2], average[envs.t[i], :2],
                                               atol=2e-3)
    assert np.abs(np.diff(average[:, :2], axis=0)).max() > 5e-3  # (the average does move)


def test_push_counts_the_boxs_motion_from_the_first_touch():
    pos = np.zeros((10, 3))
    pos[:5, 0] = np.linspace(0.0, 0.2, 5)  # the loop's placement moved it 20 cm before anyone touched it
    pos[5:, 0] = 0.2
    touch = np.zeros((10, 24), dtype=bool)
    touch[6, 18] = True
    np.testing.assert_array_equal(moved_since_touch(pos, touch), pos[6:])
    np.testing.assert_array_equal(moved_since_touch(pos, np.zeros_like(touch)), pos[-1:])
    seq = make_sequence(10, seed=0)
    seq.action = "push"
    ok, moved = interaction_outcome(seq, seq.qpos, pos, touch, fell=False)
    assert not ok and moved == 0.0
    pos[8:, 0] = 0.35  # pushed 15 cm after the touch
    ok, moved = interaction_outcome(seq, seq.qpos, pos, touch, fell=False)
    assert ok and moved == pytest.approx(0.15)


def test_the_cli_rejects_an_unknown_placement_or_input_before_writing(tmp_path, capsys):
    from pathlib import Path

    from kinpoly.cli.main import main

    demo = Path(__file__).resolve().parents[1] / "src" / "kinpoly" / "data" / "demo_avoid.npz"
    out = tmp_path / "x.npz"
    assert main(["estimate", "--sequence", str(demo), "--out", str(out), "--object-placement", "last"]) == 2
    assert main(["estimate", "--sequence", str(demo), "--out", str(out), "--object-input", "truth"]) == 2
    err = capsys.readouterr().err
    assert "object_placement must be one of first, average" in err and "object_input must be one of" in err
    assert not out.exists()
    run = tmp_path / "run"
    assert main(["kin", "train", "--mode", "dyna", "--data", str(tmp_path), "--run", str(run), "--init",
                 str(demo.parents[3] / "checkpoints" / "kin" / "kin_dyna.pt"), "--object-placement", "first"]) == 2
    assert "object_placement must be one of truth, average" in capsys.readouterr().err
    assert not run.exists()
