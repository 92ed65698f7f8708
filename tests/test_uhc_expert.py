"""The model-based teacher tracks motion with contact forces carrying the body, and DAgger distils it."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
import torch

from kinpoly.errors import KinpolyError
from kinpoly.humanoid.mjcf import GeomSpec, SceneObject, default_model
from kinpoly.motion.io import load_motion
from kinpoly.uhc.distill import DistillConfig, Distiller, ReplayBuffer, distill_config_from_dict, failure_weights
from kinpoly.uhc.env import EnvConfig
from kinpoly.uhc.evaluate import evaluate_clip, load_policy
from kinpoly.uhc.expert import ComputedTorqueExpert, ExpertConfig
from kinpoly.uhc.train import PolicyConfig, export_weights

from conftest import bandai_files
from test_uhc_env import _swaying_clip


def test_standing_weight_is_carried_by_the_feet_not_the_residual():
    clip = _swaying_clip(10, amplitude=0.0)
    q, v = clip.qpos[:2], np.zeros((2, 75))
    action = ComputedTorqueExpert().action(q[:1], v[:1], q[1:], v[1:])
    weight = float(np.sum(default_model().body_mass[1:25])) * 9.81
    assert action.shape == (1, 75)
    assert np.linalg.norm(action[0, 69:72]) < 0.1 * weight  # the planned foot contacts take the rest


def test_the_plan_with_residual_down_buys_no_friction_by_pressing_the_body_down():
    clip = _swaying_clip(2, amplitude=0.0)
    q, v = clip.qpos[:1], np.zeros((1, 75))
    ahead = q.copy()
    ahead[0, 0] += 0.02  # the target 2 cm ahead: a horizontal push only friction (or the residual) gives
    free = ComputedTorqueExpert().action(q, v, ahead, v)[0, 69:]
    assert free[2] < -100.0  # unconstrained, the feet are loaded beyond the weight and the residual presses
    for down in (0.0, 50.0):
        held = ComputedTorqueExpert(ExpertConfig(residual_down=down)).action(q, v, ahead, v)[0, 69:]
        assert held[2] == pytest.approx(-down, abs=0.5)  # the limit binds ...
        assert held[0] > free[0] + 50.0  # ... and the residual gives more of the push instead
    # where the unconstrained plan does not press down, the limit changes nothing
    np.testing.assert_allclose(ComputedTorqueExpert(ExpertConfig(residual_down=0.0)).action(q, v, q, v),
                               ComputedTorqueExpert().action(q, v, q, v), atol=1e-6)
    with pytest.raises(KinpolyError, match="residual_down"):
        ExpertConfig(residual_down=-1.0)


def _planned_supports(box_mass: float | None) -> int:
    """Support contacts the teacher plans for a standing humanoid whose right hand is inside a free box
    of ``box_mass`` kg held off the floor (None: no box)."""
    q = _swaying_clip(2, amplitude=0.0).qpos[0]
    probe = ComputedTorqueExpert()
    probe.data.qpos[:76] = q
    mujoco.mj_kinematics(probe.model, probe.data)
    hand = probe.data.xpos[probe.model.body("R_Hand").id].copy()
    boxes = () if box_mass is None else (SceneObject("box", (GeomSpec("box", (0.1, 0.1, 0.1)),), pos=tuple(hand),
                                                     mass=box_mass, free=True),)
    expert = ComputedTorqueExpert(objects=boxes)
    expert.data.qpos[:76] = q
    if boxes:
        expert.data.qpos[76:83] = [*hand, 1.0, 0.0, 0.0, 0.0]
    mujoco.mj_forward(expert.model, expert.data)
    columns = expert._contact_columns()
    return 0 if columns is None else columns.shape[1] // 4


def test_the_plan_counts_contacts_within_the_simulated_bodys_margin():
    # a body whose contacts start 6 mm out (HumanoidConfig.contact_margin) is carried from 6 mm up: planned
    # without that margin its feet 12 mm up are no support and the residual carries the weight; with it they are
    clip = _swaying_clip(2, amplitude=0.0)
    q, v = clip.qpos[:1].copy(), np.zeros((1, 75))
    q[0, 2] += 0.012  # beyond the planning's own 2 x 5 mm (MuJoCo adds a pair's margins), within 10 + 6
    weight = float(np.sum(default_model().body_mass[1:25])) * 9.81
    plain = ComputedTorqueExpert()
    aware = plain.planning((), None, body_margin=0.006)
    assert plain.planning((), None) is plain and aware.config.body_margin == 0.006
    humanoid = aware._geom_humanoid
    np.testing.assert_allclose(aware.model.geom_margin[humanoid], 0.011)
    np.testing.assert_allclose(aware.model.geom_margin[~humanoid], 0.005)  # the floor's and the objects'
    assert plain.action(q, v, q, v)[0, 71] > 0.8 * weight
    assert abs(aware.action(q, v, q, v)[0, 71]) < 0.1 * weight
    with pytest.raises(KinpolyError, match="body_margin"):
        ExpertConfig(body_margin=-0.001)


def test_a_light_free_object_is_pushed_not_leaned_on():
    # the 1 kg push box is no support of the force planning (expert.py's docstring); a 40 kg box is
    feet = _planned_supports(None)
    assert feet > 0
    assert _planned_supports(1.0) == feet
    assert _planned_supports(40.0) > feet


def test_expert_tracks_a_swaying_stand():
    result = evaluate_clip(ComputedTorqueExpert(), _swaying_clip(90))
    assert result.success and result.mpjpe_mm < 20.0 and result.residual_force_mean < 50.0
    assert result.residual_force.shape == (89, 3)  # one world-frame force per control step
    assert result.residual_force_mean == pytest.approx(np.linalg.norm(result.residual_force, axis=1).mean())
    assert result.residual_vertical_mean == pytest.approx(result.residual_force[:, 2].mean())
    assert result.row()["residual_vertical_mean"] == round(result.residual_vertical_mean, 2)
    assert result.ref_fs_mm == 0.0 and result.fs_mm < 3.0  # the planted feet stay planted


def test_expert_tracks_a_real_walk(data_dir):
    walk = next(f for f in bandai_files(data_dir) if "walk_happy_001" in f.name)
    result = evaluate_clip(ComputedTorqueExpert(), load_motion(walk))
    # measured: 100% of the 111 held-out clips, MPJPE 10.3 mm (benchmarks/uhc_expert.py)
    assert result.success and result.mpjpe_mm < 30.0 and result.e_acc < 10.0  # this clip: 21.5 mm, 7.5


def test_expert_rejects_bad_shapes():
    with pytest.raises(KinpolyError, match="expert inputs"):
        ComputedTorqueExpert().action(np.zeros((2, 76)), np.zeros((2, 75)), np.zeros((1, 76)), np.zeros((2, 75)))


def _tiny(iterations: int) -> DistillConfig:
    return DistillConfig(n_envs=4, steps_per_iteration=6, iterations=iterations, expert_decay_iterations=2,
                         validation_clips=1,
                         buffer_size=200, batch_size=16, updates_per_iteration=4, seed=1,
                         env=EnvConfig(episode_len=30, nthread=1),
                         policy=PolicyConfig(kind="mlp", mlp_hidden=(32, 32), value_hidden=(32, 32)))


def test_beta_and_learning_rate_schedules_and_config_round_trip():
    cfg = _tiny(5)
    assert [cfg.beta(i) for i in range(4)] == [1.0, 0.5, 0.0, 0.0]
    lr = dataclasses.replace(cfg, lr=1.0, lr_decay_iterations=10, lr_final_fraction=0.1)
    assert [round(lr.learning_rate(i), 6) for i in (0, 5, 10, 20)] == [1.0, 0.55, 0.1, 0.1]
    assert distill_config_from_dict(dataclasses.asdict(cfg)) == cfg


def test_validation_clips_take_half_from_the_fastest_quarter():
    from kinpoly.motion.clip import MotionClip
    from kinpoly.uhc.distill import validation_clips

    clips = []
    for i in range(8):  # clip i walks at 0.1 * i m/s
        q = np.zeros((10, 76))
        q[:, 3] = 1.0
        q[:, 2] = 0.9
        q[:, 0] = 0.1 * i * np.arange(10) / 30.0
        clips.append(MotionClip(q, name=f"c{i}"))
    picked = validation_clips(clips, 4, 0.5, seed=0)
    names = {c.name for c in picked}
    assert len(picked) == 4 and len(names) == 4
    assert {"c6", "c7"} <= names  # the fastest quarter (2 of 8 clips), both
    assert validation_clips(clips, 4, 0.5, seed=0) == picked  # a fixed choice
    assert {c.name for c in validation_clips(clips, 3, 0.0, seed=1)}.isdisjoint({"c6", "c7"})


def test_turned_copies_face_other_ways_with_the_same_hinges():
    from kinpoly.uhc.distill import turned_copies

    clips = [_swaying_clip(10), _swaying_clip(12, amplitude=0.1)]
    copies = turned_copies(clips, 2, seed=0)
    assert [c.num_frames for c in copies] == [10, 12, 10, 12]
    yaws = []
    for copy, clip in zip(copies, clips * 2):
        np.testing.assert_array_equal(copy.qpos[:, 7:], clip.qpos[:, 7:])
        np.testing.assert_allclose(copy.qpos[:, 2], clip.qpos[:, 2])
        yaws.append(2.0 * np.arctan2(copy.qpos[0, 6], copy.qpos[0, 3]))  # the sway clip starts facing +x
    assert len({round(y, 6) for y in yaws}) == 4  # each copy its own heading
    assert [c.qpos.tolist() for c in turned_copies(clips, 2, seed=0)] == [c.qpos.tolist() for c in copies]


def test_replay_buffer_wraps_around():
    buf = ReplayBuffer(5)
    buf.add(np.ones((3, 640)), np.ones((3, 75)))
    buf.add(2 * np.ones((4, 640)), 2 * np.ones((4, 75)))
    assert buf.filled == 5 and buf.head == 2
    assert np.sum(buf.obs[:, 0] == 2) == 4 and np.sum(buf.obs[:, 0] == 1) == 1


def test_distill_fits_the_expert_checkpoints_and_resumes(tmp_path):
    torch.set_num_threads(1)
    clips = [_swaying_clip(40)]
    run = tmp_path / "run"
    first = Distiller(clips, run, _tiny(4), progress=False)
    history = first.train(iterations=2)
    assert [h["iteration"] for h in history] == [1, 2] and history[0]["beta"] == 1.0
    assert all(np.isfinite(h["bc_loss"]) for h in history)
    # more updates on the same labels lower the imitation loss
    before = first.fit()
    for _ in range(30):
        after = first.fit()
    assert after < 0.5 * before
    first.save()
    saved = {k: v.clone() for k, v in first.policy.state_dict().items()}
    first.close()

    with pytest.raises(KinpolyError, match="--resume"):
        Distiller(clips, run, _tiny(4), progress=False)
    resumed = Distiller(clips, run, resume=True, progress=False)
    assert resumed.iteration == 2 and resumed.config == _tiny(4)
    for k, v in resumed.policy.state_dict().items():
        assert torch.equal(v, saved[k])
    assert [h["iteration"] for h in resumed.train()] == [3, 4]
    resumed.close()
    # the checkpoint is read by the controller's evaluation as any UHC checkpoint
    policy = load_policy(run)
    result = evaluate_clip(policy, _swaying_clip(20))
    assert result.frames == 20


def test_cli_distill_resume_names_a_run_folder_without_a_checkpoint_before_it_reads_the_data(tmp_path, capsys):
    from kinpoly.cli.main import main

    (tmp_path / "run").mkdir()
    assert main(["uhc", "distill", "--data", str(tmp_path / "no data"), "--run", str(tmp_path / "run"),
                 "--resume"]) == 2
    err = capsys.readouterr().err
    assert "no checkpoint.pt to resume from" in err and str(tmp_path / "run") in err


def test_cli_distill_resume_and_eval_with_the_expert(tmp_path, capsys):
    import json

    from kinpoly.cli.main import main
    from kinpoly.motion.io import save_motion

    torch.set_num_threads(1)
    folder = tmp_path / "data"
    save_motion(_swaying_clip(40), folder / "dataset-1_sway_normal_001.npz", fmt="clip")
    save_motion(_swaying_clip(30, amplitude=0.1), folder / "dataset-1_sway_happy_001.npz", fmt="clip")
    common = ["uhc", "distill", "--data", str(folder), "--run", str(tmp_path / "run"), "--cache",
              str(tmp_path / "cache"), "--test", "happy", "--json"]
    assert main(common + ["--iterations", "1", "--envs", "2", "--threads", "1", "--policy", "mlp",
                          "--action-noise", "0.05", "--heading-copies", "1", "--mirror",
                          "--weight-average", "0.9", "--hard-fraction", "0.5", "--residual-down", "20"]) == 0
    first = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert first["iteration"] == 1 and first["train_clips"] == 1 and first["test_clips"] == 1
    saved = json.loads((tmp_path / "run" / "config.json").read_text())["distill"]
    assert saved["action_noise"] == 0.05 and saved["heading_copies"] == 1
    assert saved["expert"]["residual_down"] == 20.0  # the teacher plans within the limit
    assert saved["hard_fraction"] == 0.5
    assert saved["mirror"] and saved["weight_average"] == 0.9 and (tmp_path / "run" / "average.pt").is_file()
    assert main(common + ["--resume", "--iterations", "2"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["iteration"] == 2
    for checkpoint in (str(tmp_path / "run"), "expert"):
        assert main(["uhc", "eval", "--checkpoint", checkpoint, "--data", str(folder / "dataset-1_sway_happy_001.npz"),
                     "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["clips"] == 1 and out["per_clip"][0]["frames"] == 30
        # the default is the policy mean's numpy mirror; --torch the torch modules: the same tracking to rounding
        assert main(["uhc", "eval", "--checkpoint", checkpoint, "--data", str(folder / "dataset-1_sway_happy_001.npz"),
                     "--torch", "--json"]) == 0
        modules = json.loads(capsys.readouterr().out)
        assert modules["success_rate"] == out["success_rate"] and abs(modules["mpjpe_mm"] - out["mpjpe_mm"]) < 0.5
    assert main(["uhc", "eval", "--checkpoint", "expert", "--data", str(folder / "dataset-1_sway_happy_001.npz"),
                 "--torch", "--fast"]) == 2
    assert out["success_rate"] == 1.0 and out["mpjpe_mm"] < 20.0  # the expert's row
    # --headings: each clip again, turned about the vertical
    assert main(["uhc", "eval", "--checkpoint", "expert", "--data", str(folder / "dataset-1_sway_happy_001.npz"),
                 "--headings", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["clips"] == 2 and out["headings"] == 2 and out["success_rate"] == 1.0
    names = [r["clip"] for r in out["per_clip"]]
    assert names[1] == names[0] + "@yaw180"


def test_distill_run_has_a_training_curve(tmp_path):
    from kinpoly.viz.plots import plot_training_curve

    torch.set_num_threads(1)
    run = tmp_path / "run"
    d = Distiller([_swaying_clip(30)], run, dataclasses.replace(_tiny(2), validate_every=1), progress=False)
    history = d.train()
    d.close()
    assert "val_success_rate" in history[0] and (run / "best.pt").is_file()
    assert load_policy(run / "best.pt") is not None and d.best["iteration"] in (1, 2)
    out = plot_training_curve(run, tmp_path / "curve.png")
    assert out.stat().st_size > 1000


def test_ppo_fine_tuning_starts_from_a_distilled_checkpoint(tmp_path):
    from kinpoly.uhc.train import Trainer

    from test_uhc_train import _tiny_config

    torch.set_num_threads(1)
    clips = [_swaying_clip(30)]
    d = Distiller(clips, tmp_path / "dagger", _tiny(1), progress=False)
    d.train()
    d.close()
    saved = torch.load(tmp_path / "dagger" / "checkpoint.pt", weights_only=False)
    ppo = Trainer(clips, tmp_path / "ppo", _tiny_config(2), progress=False, init=tmp_path / "dagger" / "checkpoint.pt")
    for k, v in ppo.policy.state_dict().items():
        assert torch.equal(v, saved["policy"][k])
    assert [h["iteration"] for h in ppo.train()] == [2]  # continues the count of the distilled run
    ppo.close()


def test_resuming_with_another_check_set_forgets_the_old_best(tmp_path):
    torch.set_num_threads(1)
    run = tmp_path / "run"
    d = Distiller([_swaying_clip(30)], run, dataclasses.replace(_tiny(2), validate_every=1), progress=False)
    d.train()
    d.close()
    assert d.best["check"] == [c.name for c in d.validation]
    same = Distiller([_swaying_clip(30)], run, resume=True, progress=False)
    assert same.best == d.best
    same.close()
    other = _swaying_clip(30, amplitude=0.1)
    other.name = "another_clip"
    with pytest.warns(UserWarning, match="check set differs"):
        changed = Distiller([other], run, resume=True, progress=False)
    assert changed.best is None
    changed.close()


def test_distill_mirrors_clips_and_keeps_a_resumable_weight_average(tmp_path):
    torch.set_num_threads(1)
    clips = [_swaying_clip(40)]
    run = tmp_path / "run"
    cfg = dataclasses.replace(_tiny(3), mirror=True, weight_average=0.5)
    d = Distiller(clips, run, cfg, progress=False)
    assert len(d.env.refs.clips) == 2 and d.env.refs.clips[1].meta.get("mirrored")  # the clip and its mirror
    start = {k: v.clone() for k, v in d.policy.named_parameters()}
    d.train(iterations=1)
    d.save()
    trained = dict(d.policy.named_parameters())
    for k, v in d.average.named_parameters():  # one step: half way from the start to the trained weights
        torch.testing.assert_close(v, 0.5 * (start[k] + trained[k]))
    assert any(not torch.equal(start[k], trained[k]) for k in start)
    torch.testing.assert_close(d.average.obs_norm.mean, d.policy.obs_norm.mean)  # the normaliser is copied
    averaged = load_policy(run / "average.pt")  # read as any UHC checkpoint, and exported as one
    for k, v in averaged.state_dict().items():
        torch.testing.assert_close(v, d.average.state_dict()[k].to(v.dtype))
    exported = load_policy(export_weights(run / "average.pt", tmp_path / "average_fp16.pt"))
    torch.testing.assert_close(exported.mean(torch.zeros(1, 640)), averaged.mean(torch.zeros(1, 640)),
                               atol=1e-2, rtol=1e-2)
    d.close()
    resumed = Distiller(clips, run, resume=True, progress=False)
    assert resumed.config.mirror and resumed.config.weight_average == 0.5
    for k, v in resumed.average.state_dict().items():
        assert torch.equal(v, d.average.state_dict()[k])
    resumed.close()
    with pytest.raises(KinpolyError, match="weight_average"):
        Distiller(clips, tmp_path / "bad", dataclasses.replace(cfg, weight_average=1.0), progress=False)


def test_failure_weights_point_at_the_frames_before_a_failure_within_its_clip():
    from kinpoly.uhc.env import ReferenceMotions

    refs = ReferenceMotions([_swaying_clip(40), _swaying_clip(30)])
    base = np.full(len(refs.start_frames), 1.0 / len(refs.start_frames))
    failures = np.zeros(len(refs.qpos))
    assert np.array_equal(failure_weights(refs, failures, base, 10), base)  # no failure: the base weights
    failures[45] = 2.0  # frame 5 of the second clip (it starts at frame 40)
    p = failure_weights(refs, failures, base, 10)
    reach = (refs.start_frames >= 40) & (refs.start_frames < 45)  # within its clip, before the failure
    assert np.all(p[reach] > 0) and np.all(p[~reach] == 0) and p.sum() == pytest.approx(1.0)
    skewed = base.copy()
    skewed[reach.nonzero()[0][0]] *= 3.0
    q = failure_weights(refs, failures, skewed / skewed.sum(), 10)
    assert q[reach][0] == pytest.approx(3.0 * q[reach][1])  # proportional to the base weights


def test_distill_counts_student_failures_and_draws_starts_before_them(tmp_path):
    torch.set_num_threads(1)
    clips = [_swaying_clip(40), _swaying_clip(30)]
    # no teacher share and a tight termination: the untrained student's episodes end early
    cfg = dataclasses.replace(_tiny(2), expert_decay_iterations=0, hard_fraction=0.5, hard_decay=0.5,
                              env=EnvConfig(episode_len=30, termination_m=0.01, nthread=1))
    d = Distiller(clips, tmp_path / "run", cfg, progress=False)
    d.train(iterations=1)
    failures = d.failures[0].copy()
    assert failures.sum() > 0
    hard = failure_weights(d.env.refs, failures, d.base_probabilities[0], cfg.hard_window)
    np.testing.assert_allclose(d.env.refs.probabilities, 0.5 * d.base_probabilities[0] + 0.5 * hard)
    assert not np.allclose(d.env.refs.probabilities, d.base_probabilities[0])
    d.save()
    d.close()
    resumed = Distiller(clips, tmp_path / "run", resume=True, progress=False)
    np.testing.assert_allclose(resumed.failures[0], failures, rtol=1e-6)  # saved in the checkpoint
    np.testing.assert_allclose(resumed.env.refs.probabilities, d.env.refs.probabilities, rtol=1e-5)
    resumed.close()
    with pytest.raises(KinpolyError, match="hard_fraction"):
        Distiller(clips, tmp_path / "bad", dataclasses.replace(cfg, hard_fraction=1.5), progress=False)
