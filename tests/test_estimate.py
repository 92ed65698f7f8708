"""The closed loop of test time: streaming equals whole-sequence runs, the fail-safe, outputs, the CLI."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
import torch

from kinpoly.errors import KinpolyError
from kinpoly.estimate import (EstimateConfig, StreamingEstimator, YawFrame, estimate, estimate_sequence_inputs,
                              result_metrics)
from kinpoly.humanoid.fk import lowest_point
from kinpoly.scene.camera import head_camera_pose, place_start
from kinpoly.geometry.fast import quat_yaw
from kinpoly.kin.networks import NetworkConfig, build_policies
from kinpoly.motion.fileio import load_npz
from kinpoly.sim.simulator import DEFAULT_CONTACT_MARGIN
from kinpoly.uhc.expert import ComputedTorqueExpert

from test_kin_context import make_sequence

TINY = NetworkConfig(step_hidden=16, step_mlp=(16,), init_hidden=16, init_mlp=(16,), init_frames=5)


@pytest.fixture(scope="module")
def policies():
    torch.manual_seed(0)
    torch.set_num_threads(1)
    return build_policies(TINY)


def test_streaming_matches_the_whole_sequence_run(policies):
    seq = make_sequence(20, seed=0)
    inputs = estimate_sequence_inputs(seq)
    whole = estimate(*policies, ComputedTorqueExpert(), **inputs)
    stream = StreamingEstimator(*policies, ComputedTorqueExpert(), inputs["object_class"], inputs["object_size"])
    done = [stream.push(inputs["camera"][t], inputs["object_pose"][t]) for t in range(seq.num_frames)]
    # causal: nothing until pi_init has its 5 frames, then every frame up to the newest
    assert done[:4] == [0, 0, 0, 0] and done[4:] == list(range(5, 21))
    result = stream.finish()
    np.testing.assert_allclose(result.sim_qpos, whole.sim_qpos, atol=1e-9)
    np.testing.assert_allclose(result.kin_qpos, whole.kin_qpos, atol=1e-9)
    assert result.object_pose.shape == (20, 7) and result.object_contact.shape == (20, 24)


def test_failsafe_resets_to_the_kinematic_pose_and_counts(policies):
    seq = make_sequence(12, seed=1, with_object=False)
    always = estimate(*policies, ComputedTorqueExpert(), **estimate_sequence_inputs(seq),
                      config=EstimateConfig(failsafe_m=0.0))
    assert always.resets == list(range(1, 12))
    np.testing.assert_allclose(always.sim_qpos[1:], always.kin_qpos[1:], atol=1e-9)  # reset onto it
    never = estimate(*policies, ComputedTorqueExpert(), **estimate_sequence_inputs(seq),
                     config=EstimateConfig(failsafe_m=np.inf))
    assert never.resets == [] and not np.allclose(never.sim_qpos[1:], never.kin_qpos[1:])


def test_regulated_reads_the_simulated_pose_and_post_processing_does_not(policies):
    seq = make_sequence(12, seed=2, with_object=False)
    inputs = estimate_sequence_inputs(seq)
    post = estimate(*policies, ComputedTorqueExpert(), **inputs, config=EstimateConfig(regulated=False))
    regulated = estimate(*policies, ComputedTorqueExpert(), **inputs)
    np.testing.assert_allclose(post.kin_qpos[0], regulated.kin_qpos[0])  # the same pi_init
    assert not np.allclose(post.kin_qpos[2:], regulated.kin_qpos[2:])


def test_root_momentum_keeps_part_of_the_simulated_roots_velocity_in_the_target(policies):
    seq = make_sequence(12, seed=2, with_object=False)
    inputs = estimate_sequence_inputs(seq)
    assert EstimateConfig().root_momentum == 0.5  # ours, the default
    paper = estimate(*policies, ComputedTorqueExpert(), **inputs,
                     config=EstimateConfig(failsafe_m=np.inf, root_momentum=0.0))
    kept = estimate(*policies, ComputedTorqueExpert(), **inputs,
                    config=EstimateConfig(failsafe_m=np.inf, root_momentum=1.0))
    np.testing.assert_allclose(kept.kin_qpos[0], paper.kin_qpos[0])  # the same pi_init
    # the first target: pi_step read the same simulated start, so only the root's horizontal step
    # differs - with momentum 1 it is the simulated root's own velocity's (the start's, at rest: none)
    np.testing.assert_allclose(kept.kin_qpos[1, 2:], paper.kin_qpos[1, 2:])
    np.testing.assert_allclose(kept.kin_qpos[1, :2], kept.sim_qpos[0, :2], atol=1e-9)
    assert not np.allclose(kept.kin_qpos[1, :2], paper.kin_qpos[1, :2])
    post = EstimateConfig(regulated=False, root_momentum=1.0)  # post-processing reads no simulated state
    np.testing.assert_allclose(estimate(*policies, ComputedTorqueExpert(), **inputs, config=post).kin_qpos,
                               estimate(*policies, ComputedTorqueExpert(), **inputs,
                                        config=EstimateConfig(regulated=False)).kin_qpos)
    with pytest.raises(KinpolyError, match="root_momentum"):
        EstimateConfig(root_momentum=-0.1)


def test_result_saves_amass_style_and_metrics(policies, tmp_path):
    seq = make_sequence(15, seed=3)
    result = estimate(*policies, ComputedTorqueExpert(), **estimate_sequence_inputs(seq))
    result.save(tmp_path / "out.npz")
    data = load_npz(tmp_path / "out.npz")
    assert data["poses"].shape == (15, 72) and data["trans"].shape == (15, 3)
    assert data["kin_qpos"].shape == (15, 76) and float(data["mocap_framerate"]) == 30.0
    assert json.loads(str(data["meta"]))["resets"] == result.resets
    row = result_metrics(seq, result)
    assert row["action"] == seq.action and row["mpjpe_mm"] > 0 and isinstance(row["s_inter"], bool)


def test_the_residual_root_force_applied_each_frame_is_recorded_and_reported(policies, tmp_path, monkeypatch):
    import kinpoly.estimate as est

    applied = []

    def spy(*args):
        pd, residual = real(*args)
        applied.append(residual.copy())
        return pd, residual

    real = est.uhc_fast.control
    monkeypatch.setattr(est.uhc_fast, "control", spy)
    seq = make_sequence(15, seed=3)
    result = estimate(*policies, ComputedTorqueExpert(), **estimate_sequence_inputs(seq))
    from kinpoly.sim.simulator import limit_residual

    applied = limit_residual(np.array(applied), down=EstimateConfig().residual_down)  # what the loop applies
    assert result.resets == [] and len(applied) == 14  # one control step per frame after the first
    np.testing.assert_allclose(result.residual_force, np.r_[0.0, np.linalg.norm(applied[:, :3], axis=1)])
    np.testing.assert_allclose(result.residual_torque, np.r_[0.0, np.linalg.norm(applied[:, 3:], axis=1)])
    np.testing.assert_allclose(result.residual_vertical, np.r_[0.0, applied[:, 2]])
    row = result_metrics(seq, result)
    assert row["residual_force_n"] == pytest.approx(np.linalg.norm(applied[:, :3], axis=1).mean())
    assert row["residual_vertical_n"] == pytest.approx(applied[:, 2].mean())
    assert row["residual_force_n"] > 0 and row["residual_torque_nm"] > 0
    result.save(tmp_path / "out.npz")
    np.testing.assert_allclose(load_npz(tmp_path / "out.npz")["residual_force"], result.residual_force)
    np.testing.assert_allclose(load_npz(tmp_path / "out.npz")["residual_vertical"], result.residual_vertical)
    # no physics: nothing to report
    assert est.residual_metrics(est.kinematic_result(seq.qpos)) == {"residual_force_n": None, "residual_torque_nm": None,
                                                                    "residual_vertical_n": None}


def test_a_residual_cap_scales_the_force_and_torque_down_and_the_loop_applies_it(policies):
    from kinpoly.sim.simulator import limit_residual

    r = np.array([300.0, 0.0, 400.0, 0.0, 30.0, 40.0])  # 500 N, 50 N m
    np.testing.assert_allclose(limit_residual(r, 100.0), [60.0, 0.0, 80.0, 0.0, 30.0, 40.0])
    np.testing.assert_array_equal(limit_residual(r, 1000.0), r)
    np.testing.assert_array_equal(limit_residual(r), r)
    np.testing.assert_allclose(limit_residual(np.stack([r, 2 * r]), 100.0)[1], [60.0, 0.0, 80.0, 0.0, 60.0, 80.0])
    seq = make_sequence(12, seed=4, with_object=False)
    inputs = estimate_sequence_inputs(seq)
    controller = _untrained_controller()
    free = estimate(*policies, controller, **inputs, config=EstimateConfig(failsafe_m=np.inf, residual_down=None))
    cap = 0.5 * min(free.residual_force[1:].min(), free.residual_torque[1:].min())
    capped = estimate(*policies, controller, **inputs,
                      config=EstimateConfig(failsafe_m=np.inf, residual_cap=cap, residual_down=None))
    np.testing.assert_allclose(capped.residual_force[1:], cap)  # every step's force scaled down to the cap
    np.testing.assert_allclose(capped.residual_torque[1:], cap)
    assert not np.array_equal(capped.sim_qpos[2:], free.sim_qpos[2:])
    with pytest.raises(KinpolyError, match="residual_cap"):
        EstimateConfig(residual_cap=-1.0)


def _untrained_controller():
    from kinpoly.uhc.train import PolicyConfig, build_networks

    torch.manual_seed(2)  # an untrained controller (a small residual, in every direction)
    return build_networks(PolicyConfig(kind="mlp", mlp_hidden=(32, 32), value_hidden=(32, 32)))[0]


def test_the_residual_pushes_the_pelvis_down_by_at_most_residual_down(policies, applied_residuals):
    from kinpoly.sim.simulator import limit_residual

    r = np.array([[300.0, 0.0, -400.0, 0.0, 30.0, 40.0], [0.0, 10.0, 50.0, 1.0, 2.0, 3.0]])
    np.testing.assert_allclose(limit_residual(r, down=100.0), [[300.0, 0.0, -100.0, 0.0, 30.0, 40.0], r[1]])
    np.testing.assert_allclose(limit_residual(r, 100.0, 0.0)[0], [60.0, 0.0, 0.0, 0.0, 30.0, 40.0])  # cap, then floor
    applied = applied_residuals
    seq = make_sequence(12, seed=4, with_object=False)
    inputs = estimate_sequence_inputs(seq)
    controller = _untrained_controller()
    free = estimate(*policies, controller, **inputs, config=EstimateConfig(failsafe_m=np.inf, residual_down=None))
    free_z = np.array(applied)[:, 2]
    down = -0.5 * free_z.min()
    assert down > 0  # the free controller pushes down somewhere
    applied.clear()
    held = estimate(*policies, controller, **inputs, config=EstimateConfig(failsafe_m=np.inf, residual_down=down))
    z = np.array(applied)[:, 2]
    assert (z >= -down).all() and z.min() == pytest.approx(-down)  # limited in every step, and it bit
    assert not np.array_equal(held.sim_qpos[2:], free.sim_qpos[2:])
    with pytest.raises(KinpolyError, match="residual_down"):
        EstimateConfig(residual_down=-1.0)
    # the model-based teacher as the loop's controller plans within the loop's limit
    for down in (0.0, None):
        stream = StreamingEstimator(*policies, ComputedTorqueExpert(), config=EstimateConfig(residual_down=down))
        for t in range(6):
            stream.push(inputs["camera"][t])
        assert stream.controller.config.residual_down == down


def test_bad_inputs_are_clear_errors(policies):
    with pytest.raises(KinpolyError, match=r"\(T >= 2, 7\)"):
        estimate(*policies, ComputedTorqueExpert(), np.zeros((5, 6)))
    with pytest.raises(KinpolyError, match="needs its pose"):
        estimate(*policies, ComputedTorqueExpert(), make_sequence(6).head_pose_input, object_class="chair")
    stream = StreamingEstimator(*policies, ComputedTorqueExpert(), "push_box")
    with pytest.raises(KinpolyError, match="detected pose"):
        stream.push(np.r_[0, 0, 1.6, 1, 0, 0, 0])
    with pytest.raises(KinpolyError, match="no camera frames"):
        StreamingEstimator(*policies, ComputedTorqueExpert()).finish()


def _streamed(policies, config: EstimateConfig):
    """The streaming loop of a short sequence without an object under ``config``: the estimator, every camera
    frame pushed (its simulator kept), and the sequence's inputs."""
    seq = make_sequence(8, seed=4, with_object=False)
    inputs = estimate_sequence_inputs(seq)
    stream = StreamingEstimator(*policies, ComputedTorqueExpert(), config=config)
    for t in range(seq.num_frames):
        stream.push(inputs["camera"][t])
    return stream, inputs


def test_a_floor_contact_time_gives_the_loops_floor_its_own_contact(policies):
    hard, inputs = _streamed(policies, EstimateConfig(floor_contact_time=0.005))
    floor = mujoco.mj_name2id(hard.sim.model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    assert np.all(hard.sim.model.geom_solref[floor] == [0.005, 1.0]) and hard.sim.model.geom_priority[floor] == 1
    assert not np.allclose(hard.finish().sim_qpos, estimate(*policies, ComputedTorqueExpert(), **inputs).sim_qpos)
    for bad in (0.0, -0.01, 1.5, float("nan")):
        with pytest.raises(KinpolyError, match="floor_contact_time"):
            EstimateConfig(floor_contact_time=bad)


def test_a_contact_margin_is_the_loops(policies):
    raised, inputs = _streamed(policies, EstimateConfig(contact_margin=0.004))
    assert np.all(raised.sim.model.geom_margin[raised.sim.layout.geom_humanoid >= 0] == 0.004)
    assert raised.controller.config.body_margin == 0.004  # the teacher plans with the body it simulates
    assert EstimateConfig().contact_margin == DEFAULT_CONTACT_MARGIN > 0  # the loop's contacts by default
    assert not np.allclose(raised.finish().sim_qpos,
                           estimate(*policies, ComputedTorqueExpert(), **inputs,
                                    config=EstimateConfig(contact_margin=0.0)).sim_qpos)
    for bad in (-0.001, 0.5, float("nan")):
        with pytest.raises(KinpolyError, match="contact_margin"):
            EstimateConfig(contact_margin=bad)


def test_cli_estimate_on_a_sequence(policies, tmp_path, capsys):
    from kinpoly.cli.main import main
    from kinpoly.kin.supervised import SLConfig, SupervisedTrainer
    from kinpoly.scene.sequence import save_sequence

    seq = make_sequence(14, seed=4)
    save_sequence(seq, tmp_path / "seq.npz")
    trainer = SupervisedTrainer([seq], tmp_path / "kin", SLConfig(window_min=6, window_max=8, batch_size=1,
                                                                  iterations=1, network=TINY), progress=False)
    trainer.train()
    out = tmp_path / "res.npz"
    assert main(["estimate", "--sequence", str(tmp_path / "seq.npz"), "--out", str(out), "--kin",
                 str(tmp_path / "kin"), "--uhc", "expert", "--bvh", str(tmp_path / "res.bvh"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["frames"] == 14 and out.is_file() and (tmp_path / "res.bvh").is_file()
    assert {"s_inter", "mpjpe_mm", "e_root", "pt_mm", "fs_mm", "resets", "fps"} <= set(report)
    assert main(["estimate", "--out", str(out), "--kin", str(tmp_path / "kin")]) == 2  # no input given
    args = ["estimate", "--sequence", str(tmp_path / "seq.npz"), "--out", str(tmp_path / "r2.npz"), "--kin",
            str(tmp_path / "kin"), "--uhc", "expert", "--json"]
    capsys.readouterr()
    assert main(args + ["--retries", "2"]) == 0
    assert json.loads(capsys.readouterr().out)["retried"] >= 0
    assert json.loads(str(load_npz(tmp_path / "r2.npz")["meta"]))["retried"] is not None
    bad = [a if a != str(tmp_path / "r2.npz") else str(tmp_path / "r3.npz") for a in args]
    assert main(bad + ["--retries", "-1"]) == 2 and "retries must be >= 0" in capsys.readouterr().err
    assert not (tmp_path / "r3.npz").exists()
    assert main(args + ["--sim-heading", "-5"]) == 0 and json.loads(capsys.readouterr().out)["frames"] == 14
    assert main(args + ["--residual-cap", "10"]) == 0 and json.loads(capsys.readouterr().out)["residual_force_n"] <= 10
    assert main(bad + ["--residual-cap", "-1"]) == 2 and "residual_cap must be" in capsys.readouterr().err
    assert not (tmp_path / "r3.npz").exists()
    with pytest.raises(SystemExit) as exit_info:
        main(bad + ["--sim-heading", "north"])
    assert exit_info.value.code == 2 and "expected degrees or 'none'" in capsys.readouterr().err
    for down in ("0", "none"):
        assert main(args + ["--residual-down", down]) == 0 and json.loads(capsys.readouterr().out)["frames"] == 14
    with pytest.raises(SystemExit) as exit_info:
        main(bad + ["--residual-down", "-3"])
    assert exit_info.value.code == 2 and "expected a finite number of newtons" in capsys.readouterr().err
    assert not (tmp_path / "r3.npz").exists()
    absent = str(tmp_path / "absent.pt")  # a policy for the chair scenes (this one), and for another kind
    assert main(bad + ["--kin-for", f"chair={absent}"]) == 2 and "absent.pt" in capsys.readouterr().err
    assert not (tmp_path / "r3.npz").exists()
    assert main(args + ["--kin-for", f"step_box={absent}"]) == 0 and json.loads(capsys.readouterr().out)["frames"] == 14


def test_a_fall_resets_and_fails_s_inter(policies):
    seq = make_sequence(10, seed=5, with_object=False)
    # a "fall height" above the standing pelvis: every simulated frame counts as fallen
    result = estimate(*policies, ComputedTorqueExpert(), **estimate_sequence_inputs(seq),
                      config=EstimateConfig(failsafe_m=np.inf, fall_height=5.0))
    assert result.resets == list(range(1, 10))
    fallen = estimate(*policies, ComputedTorqueExpert(), **estimate_sequence_inputs(seq),
                      config=EstimateConfig(failsafe_m=np.inf, fall_height=-1.0))
    fallen.sim_qpos[5, 2] = 0.1  # as if the pelvis had hit the floor
    assert fallen.resets == [] and result_metrics(seq, fallen)["s_inter"] is False


def _falling_run(policies, **config):
    """A run whose pelvis drifts below a fall height set between its frames' heights: frames 0-4 pass,
    then the fail-safe fires (the retries' test bed; the model-based teacher never drifts far). It starts
    where the untrained pi_init puts the pose, as the paper does (from there the pelvis sinks)."""
    seq = make_sequence(12, seed=1, with_object=False)
    inputs = estimate_sequence_inputs(seq)
    config = dict(config, start="pi_init")
    free = estimate(*policies, ComputedTorqueExpert(), **inputs, config=EstimateConfig(failsafe_m=np.inf, start="pi_init"))
    height = 0.5 * (free.sim_qpos[4, 2] + free.sim_qpos[5, 2])
    assert np.all(np.diff(free.sim_qpos[:, 2]) < 0)  # the pelvis sinks slowly: frames 5.. are below
    return estimate(*policies, ComputedTorqueExpert(), **inputs,
                    config=EstimateConfig(failsafe_m=np.inf, fall_height=height, **config))


def test_retries_go_back_and_resimulate_exactly(policies):
    plain = _falling_run(policies)
    assert plain.resets and plain.resets[0] == 5 and plain.retried == []
    # without noise a retry replays the same frames bit for bit (simulator state, GRU state and the
    # recorded frames restored), so every failure comes back and resets as before
    again = _falling_run(policies, retries=2, retry_window=4, retry_noise=0.0)
    np.testing.assert_array_equal(again.sim_qpos, plain.sim_qpos)
    np.testing.assert_array_equal(again.kin_qpos, plain.kin_qpos)
    assert again.resets == plain.resets
    assert again.retried == [r for r in plain.resets for _ in range(2)]  # two retries per failure


def test_retries_with_noise_are_bounded_deterministic_and_streamed_with_a_lag(policies):
    noisy = _falling_run(policies, retries=3, retry_window=4, retry_noise=0.05)
    assert noisy.num_frames == 12 and noisy.retried and noisy.resets
    for frame in set(noisy.retried):  # at most 3 retries per failure before the reset
        assert noisy.retried.count(frame) <= 3
    plain = _falling_run(policies)
    assert not np.allclose(noisy.sim_qpos[2:6], plain.sim_qpos[2:6])  # the retried frames moved
    np.testing.assert_array_equal(noisy.sim_qpos, _falling_run(policies, retries=3, retry_window=4,
                                                                retry_noise=0.05).sim_qpos)
    seq = make_sequence(12, seed=1, with_object=False)
    inputs = estimate_sequence_inputs(seq)
    stream = StreamingEstimator(*policies, ComputedTorqueExpert(), config=EstimateConfig(retries=1, retry_window=3))
    done = [stream.push(cam) for cam in inputs["camera"]]
    # the newest 3 frames may still change: push reports the final ones
    assert done[4:] == [max(0, n - 3) for n in range(5, 13)] and stream.frames_done == 12
    assert stream.finish().num_frames == 12
    with pytest.raises(KinpolyError, match="retries"):
        EstimateConfig(retries=-1)
    with pytest.raises(KinpolyError, match="retry_window"):
        EstimateConfig(retries=1, retry_window=0)


def test_yaw_frame_turns_about_its_pivot_and_back():
    frame = YawFrame(np.pi / 2, (1.0, 2.0))
    pose = np.array([[2.0, 2.0, 0.5, 1.0, 0.0, 0.0, 0.0]])
    turned = frame.to_frame(pose)
    np.testing.assert_allclose(turned[0, :3], [1.0, 3.0, 0.5], atol=1e-12)  # +x from the pivot -> +y
    np.testing.assert_allclose(turned[0, 3:], [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)], atol=1e-12)
    qpos = make_sequence(6, seed=7, with_object=False).qpos
    np.testing.assert_allclose(frame.to_world(frame.to_frame(qpos)), qpos, atol=1e-12)
    np.testing.assert_array_equal(frame.to_frame(qpos)[:, 7:], qpos[:, 7:])  # hinges untouched


def test_sim_heading_simulates_in_the_turned_frame_and_returns_the_world(policies):
    seq = make_sequence(15, seed=3)
    inputs = estimate_sequence_inputs(seq)
    config = EstimateConfig(sim_heading=-30.0)
    base = estimate(*policies, ComputedTorqueExpert(), **inputs, config=config)
    # the same input turned by 1.2 rad about the world origin: the loop simulates the same thing, so the
    # result is the first one turned the same way
    world_turn = YawFrame(1.2, (0.0, 0.0))
    turned = dict(inputs, camera=world_turn.to_frame(inputs["camera"]),
                  object_pose=world_turn.to_frame(inputs["object_pose"]))
    out = estimate(*policies, ComputedTorqueExpert(), **turned, config=config)
    # (to float32 rounding, which the feet's contact with the floor from frame 0 amplifies to ~4e-6)
    for name in ("sim_qpos", "kin_qpos", "object_pose"):
        np.testing.assert_allclose(getattr(out, name), world_turn.to_frame(getattr(base, name)), atol=2e-5)
    # in the simulation's frame the first camera frame heads -30 degrees; the result is in the world
    stream = StreamingEstimator(*policies, ComputedTorqueExpert(), inputs["object_class"], inputs["object_size"],
                                config=config)
    for t in range(seq.num_frames):
        stream.push(inputs["camera"][t], inputs["object_pose"][t])
    assert np.degrees(quat_yaw(stream._camera[0][3:])) == pytest.approx(-30.0)
    result = stream.finish()
    np.testing.assert_allclose(result.sim_qpos, stream.to_world(stream.sim_qpos))
    np.testing.assert_allclose(result.sim_qpos, base.sim_qpos)
    plain = estimate(*policies, ComputedTorqueExpert(), **inputs)  # the paper's frame: close, not equal
    assert np.abs(plain.sim_qpos[:, :3] - base.sim_qpos[:, :3]).max() < 0.05
    with pytest.raises(KinpolyError, match="sim_heading"):
        EstimateConfig(sim_heading=float("nan"))


def test_start_placement_moves_the_first_pose_onto_the_camera_and_the_floor(policies):
    seq = make_sequence(12, seed=4)
    q, cam = seq.qpos[0], seq.head_pose[0]
    off = q.copy()
    off[:3] += [0.1, -0.2, 0.15]  # a first pose 15 cm in the air, beside the camera
    np.testing.assert_array_equal(place_start(off, cam, "pi_init"), off)
    np.testing.assert_allclose(place_start(off, cam, "camera"), q, atol=1e-12)  # the camera is on the head
    floor = place_start(off, cam, "camera_floor")
    np.testing.assert_allclose(floor[:2], q[:2], atol=1e-12)
    np.testing.assert_array_equal(floor[3:], q[3:])  # orientation and joints kept
    assert abs(lowest_point(floor)) < 1e-12
    # the closed loop starts there: its first frame's head camera at the first input camera
    inputs = estimate_sequence_inputs(seq)
    out = estimate(*policies, ComputedTorqueExpert(), **inputs, config=EstimateConfig(start="camera"))
    np.testing.assert_allclose(head_camera_pose(out.sim_qpos[:1])[0, :3], inputs["camera"][0, :3], atol=1e-9)
    np.testing.assert_array_equal(out.sim_qpos[0], out.kin_qpos[0])
    base = estimate(*policies, ComputedTorqueExpert(), **inputs)
    np.testing.assert_array_equal(base.sim_qpos[0, 3:], out.sim_qpos[0, 3:])
    with pytest.raises(KinpolyError, match="start"):
        EstimateConfig(start="floor")
    with pytest.raises(KinpolyError, match="placement"):
        place_start(q, cam, "floor")
