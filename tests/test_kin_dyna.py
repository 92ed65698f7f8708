"""Dynamics-regulated training (kin/dyna.py): the reward terms, the environments' episodes, a short run
end to end (RL + SL and SL only), checkpoint, best.pt, resume, load_policies, the CLI."""

from __future__ import annotations

import json
from dataclasses import asdict, replace

import numpy as np
import pytest
import torch
from test_kin_context import make_sequence
from test_kin_supervised import TINY

from kinpoly.cli.main import main
from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.geometry.fast import quat_yaw
from kinpoly.estimate import EstimateConfig
from kinpoly.humanoid.fk import forward_kinematics
from kinpoly.kin.dyna import (REWARD_TERMS, DynaConfig, DynaEnvs, DynaRewardWeights, DynaTrainer, _Track,
                              dyna_config_from_dict, dyna_reward)
from kinpoly.kin.networks import build_policies
from kinpoly.kin.supervised import load_policies
from kinpoly.scene.camera import head_camera_pose
from kinpoly.scene.sequence import save_sequence
from kinpoly.sim.simulator import humanoid_weight_n
from kinpoly.uhc.expert import ComputedTorqueExpert

torch.set_num_threads(1)


def _config(**kw) -> DynaConfig:
    base = dict(num_envs=2, steps=4, iterations=2, validate_every=2, validate_sequences=1, sl_epochs=2,
                sl_minibatch=4, uhc="expert", network=TINY, seed=3, warmup_frames=5)
    base.update(kw)
    return DynaConfig(**base)


def _sequences():
    return [make_sequence(24, seed=0), make_sequence(20, seed=1, with_object=False)]


def _reward_inputs(seq, frames):
    q = torch.as_tensor(seq.qpos[frames])
    v = torch.as_tensor(seq.clip().qvel()[frames])
    cam = torch.as_tensor(head_camera_pose(seq.qpos[frames]))
    return q, v, forward_kinematics(q), cam


def test_every_reward_term_is_one_at_the_truth_and_drops_when_its_quantity_is_off():
    seq = make_sequence(10, seed=2, with_object=False)
    q, v, fk, cam = _reward_inputs(seq, np.arange(2, 6))
    total, terms = dyna_reward(q, v, fk, cam, q, v, fk, q, fk)
    assert tuple(terms) == REWARD_TERMS == ("hp", "hq", "jv_gt", "jr_gt", "jr_dyna", "jp_dyna", "jp_gt", "res")
    torch.testing.assert_close(total, torch.ones(4, dtype=total.dtype))  # the paper's weights; jp_gt's, res's are 0
    for value in terms.values():
        torch.testing.assert_close(value, torch.ones(4, dtype=value.dtype))

    cam_off = cam.clone()
    cam_off[:, 0] += 0.1  # the input camera 10 cm away: only hp drops, to exp(-45 * 0.01)
    _, t = dyna_reward(q, v, fk, cam_off, q, v, fk, q, fk)
    assert t["hp"].numpy() == pytest.approx(np.exp(-0.45)) and t["hq"].numpy() == pytest.approx(1.0)
    cam_off = cam.clone()
    cam_off[:, 3:] = rot.quat_mul(rot.axis_angle_to_quat(torch.tensor([0.0, 0.0, 0.2], dtype=q.dtype)), cam[:, 3:])
    assert dyna_reward(q, v, fk, cam_off, q, v, fk, q, fk)[1]["hq"].numpy() == pytest.approx(np.exp(-45 * 0.04))

    bent = q.clone()
    bent[:, 7] += 0.3  # the first hip bent by 0.3 rad in the kinematic target (the leg below it moves)
    _, t = dyna_reward(q, v, fk, cam, q, v, fk, bent, forward_kinematics(bent))
    assert (t["jr_dyna"] < 1).all() and (t["jp_dyna"] < 1).all()
    assert t["jr_gt"].numpy() == pytest.approx(1.0) and t["hp"].numpy() == pytest.approx(1.0)
    assert t["jp_gt"].numpy() == pytest.approx(1.0)
    total, t = dyna_reward(q, v, fk, cam, bent, v, forward_kinematics(bent), q, fk,  # ... or in the ground truth
                           DynaRewardWeights(jp_gt=0.5))
    assert (t["jr_gt"] < 1).all() and (t["jp_gt"] < 1).all() and t["jr_dyna"].numpy() == pytest.approx(1.0)
    # the world joint distance: the leg below the hip moved, the rest did not
    d2 = (forward_kinematics(bent)[0] - fk[0]).square().sum(-1).mean(-1)
    torch.testing.assert_close(t["jp_gt"], torch.exp(-50.0 * d2))
    expected = sum(w * t[k] for k, w in asdict(DynaRewardWeights(jp_gt=0.5)).items())
    torch.testing.assert_close(total, expected)
    faster = v + 1.0
    _, t = dyna_reward(q, v, fk, cam, q, faster, fk, q, fk)
    assert t["jv_gt"].numpy() == pytest.approx(np.exp(-0.005 * 75))

    # the residual root force: none costs nothing; the body's weight, or a torque of weight x 1 m, exp(-2)
    w = humanoid_weight_n()
    assert 600 < w < 900  # a person of 60-90 kg
    residual = torch.zeros(4, 6, dtype=q.dtype)
    residual[1, 2] = w
    residual[2, 4] = -w
    residual[3, :3] = w / np.sqrt(3.0) / 2  # half the weight, along a diagonal
    weights = DynaRewardWeights(res=0.3)
    total, t = dyna_reward(q, v, fk, cam, q, v, fk, q, fk, weights, residual=residual)
    np.testing.assert_allclose(t["res"].numpy(), [1.0, np.exp(-2), np.exp(-2), np.exp(-0.5)], rtol=1e-9)
    torch.testing.assert_close(total, 1.0 + 0.3 * t["res"])  # the paper's terms (all 1) plus res's share


def test_environments_start_in_the_ground_truth_and_end_episodes_on_drift():
    seqs = _sequences()
    _, step = build_policies(TINY)
    cfg = _config(num_envs=3, terminate_gt_m=0.5)
    envs = DynaEnvs([_Track(s) for s in seqs], step, ComputedTorqueExpert(), cfg, np.random.default_rng(0))
    for i in range(3):
        tr = envs.tracks[envs.track[i]]
        np.testing.assert_allclose(envs.sims[i].qpos[7:], tr.qpos[envs.t[i], 7:], atol=1e-9)
    assert envs.contexts().shape == (3, 107) and envs.hidden.shape == (3, TINY.step_hidden)
    # an untrained pi_step holds the pose: its mean action keeps the humanoid near the truth for a step
    c = envs.contexts()
    mean, h = step.mean(c, envs.hidden)
    out = envs.step(mean.detach(), h.detach())
    assert out["reward"].shape == (3,) and set(out["terms"]) == set(REWARD_TERMS)
    assert out["q_input"].shape == (3, 76) and out["gt_next"].shape == (3, 76) and out["object_next"].shape == (3, 7)
    # a target 1 m away (root at 30 m/s for a frame): the fail-safe condition ends every episode
    from kinpoly.kin.integrate import ROOT_LINVEL

    wild = torch.zeros(3, 144)
    wild[:, ROOT_LINVEL] = torch.tensor([30.0, 0.0, 0.0])
    out = envs.step(wild, envs.hidden)
    assert out["terminated"].all() and not out["truncated"].any()
    finished = envs.pop_finished()
    assert len(finished) == 3 and all(e["failed"] for e in finished) and envs.length.tolist() == [0, 0, 0]


def test_root_momentum_in_training_keeps_the_targets_root_with_the_simulated_body():
    from kinpoly.kin.integrate import ROOT_LINVEL

    _, step = build_policies(TINY)
    wild = torch.zeros(3, 144)
    wild[:, ROOT_LINVEL] = torch.tensor([30.0, 0.0, 0.0])  # 1 m in one frame, sideways of nothing else
    ended = {}
    for share in (0.0, 1.0):
        envs = DynaEnvs([_Track(s) for s in _sequences()], step, ComputedTorqueExpert(),
                        _config(num_envs=3, root_momentum=share), np.random.default_rng(0))
        ended[share] = envs.step(wild, envs.hidden)["terminated"]
    # the paper's target goes 1 m ahead and the fail-safe ends every episode; with all of the body's own
    # momentum kept the target's root stays with the simulated one
    assert ended[0.0].all() and not ended[1.0].any()
    assert dyna_config_from_dict(asdict(_config(root_momentum=0.5))).root_momentum == 0.5


def test_a_floor_contact_time_gives_the_training_environments_their_floor(tmp_path):
    import mujoco

    _, step = build_policies(TINY)
    for time in (None, 0.005):
        envs = DynaEnvs([_Track(s) for s in _sequences()], step, ComputedTorqueExpert(),
                        _config(num_envs=2, floor_contact_time=time), np.random.default_rng(0))
        for sim in envs.sims:
            floor = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
            assert sim.model.geom_solref[floor][0] == (0.02 if time is None else time)
    assert dyna_config_from_dict(asdict(_config(floor_contact_time=0.005))).floor_contact_time == 0.005
    envs = DynaEnvs([_Track(s) for s in _sequences()], step, ComputedTorqueExpert(),
                    _config(num_envs=2, contact_margin=0.004), np.random.default_rng(0))
    for sim in envs.sims:
        assert np.all(sim.model.geom_margin[sim.layout.geom_humanoid >= 0] == 0.004)
    assert all(e.config.body_margin == 0.004 for e in envs.experts)  # the teacher plans with that body
    assert dyna_config_from_dict(asdict(_config(contact_margin=0.004))).contact_margin == 0.004
    assert DynaConfig().contact_margin == EstimateConfig().contact_margin  # trained on the floor of test time
    old = asdict(_config())
    del old["contact_margin"]
    assert dyna_config_from_dict(old).contact_margin == 0.0  # a run from before the option: the model's contacts
    with pytest.raises(KinpolyError, match="floor_contact_time"):
        DynaTrainer(_sequences(), tmp_path / "run", _config(floor_contact_time=0.0), progress=False)
    assert not (tmp_path / "run").exists()  # refused before anything is written


def test_a_controller_per_kind_of_scene_drives_each_environment_and_the_residual_is_rewarded():
    from kinpoly.kin.context import DT
    from kinpoly.motion.clip import forward_differences
    from kinpoly.uhc.evaluate import control, policy_control
    from kinpoly.uhc.train import PolicyConfig, build_networks

    seqs = _sequences()  # a sit-down (chair) and a walk
    _, step = build_policies(TINY)
    learned = build_networks(PolicyConfig(kind="mlp", mlp_hidden=(16,), value_hidden=(16,)))[0]
    expert = ComputedTorqueExpert()
    envs = DynaEnvs([_Track(s) for s in seqs], step, {None: learned, "chair": expert},
                    _config(num_envs=6, reward_weights=DynaRewardWeights(res=0.3)), np.random.default_rng(1))
    chair = np.array([envs.tracks[k].seq.object_class == "chair" for k in envs.track])
    assert chair.any() and not chair.all()
    assert all((envs.experts[i] is not None) == chair[i] for i in range(6))  # the teacher plans with the chair
    # ... and within the training loop's residual limit
    assert all(envs.experts[i].config.residual_down == envs.cfg.residual_down == 0.0 for i in np.flatnonzero(chair))
    q, v = envs.qpos(), np.array([s.qvel for s in envs.sims])
    q_kin = q.copy()
    q_kin[:, 7:] += 0.05  # targets off the current pose
    kin_fk, sim_fk = forward_kinematics(torch.as_tensor(q_kin)), envs._sim_fk()
    pd, residual = envs._control(q, v, q_kin, sim_fk, kin_fk)
    alone_pd, alone_res = policy_control(learned, q, v, q_kin, sim_fk, kin_fk)
    np.testing.assert_allclose(pd[~chair], alone_pd[~chair], atol=1e-6)
    np.testing.assert_allclose(residual[~chair], alone_res[~chair], atol=1e-4)
    for i in np.flatnonzero(chair):
        vel = forward_differences(np.stack([envs.kin_prev[i], q_kin[i]]), DT)[0]
        want = control(envs.experts[i], q[i], v[i], q_kin[i], vel, scene_qpos=envs.sims[i].scene_qpos)
        np.testing.assert_allclose(pd[i], want[0], atol=1e-9)
        np.testing.assert_allclose(residual[i], want[1], atol=1e-9)
    # a step: the reward's res term is the residual each environment's controller applied
    mean, h = step.mean(envs.contexts(), envs.hidden)
    out = envs.step(mean.detach(), h.detach())
    assert (out["terms"]["res"] > 0).all() and (out["terms"]["res"] <= 1).all()
    assert (out["terms"]["res"] < 1).any()  # some controller pushed the root


def test_the_training_loop_limits_the_downward_residual_and_old_configs_keep_the_papers(applied_residuals):
    from kinpoly.uhc.train import PolicyConfig, build_networks

    applied = applied_residuals
    torch.manual_seed(3)
    learned = build_networks(PolicyConfig(kind="mlp", mlp_hidden=(16,), value_hidden=(16,)))[0]
    _, step = build_policies(TINY)
    z = {}
    for down in (None, 0.0):
        envs = DynaEnvs([_Track(s) for s in _sequences()], step, learned, _config(num_envs=4, residual_down=down),
                        np.random.default_rng(1))
        applied.clear()
        for _ in range(3):
            mean, h = step.mean(envs.contexts(), envs.hidden)
            envs.step(mean.detach(), h.detach())
        z[down] = np.array(applied)[:, 2]
    assert (z[None] < 0).any() and (z[0.0] >= 0).all()
    old = asdict(_config())
    del old["residual_down"]
    assert dyna_config_from_dict(old).residual_down is None  # a run from before the option: the paper's residual
    assert dyna_config_from_dict(asdict(_config(residual_down=0.0))).residual_down == 0.0


def test_a_short_run_executes_end_to_end_and_resumes(tmp_path):
    seqs = _sequences()
    run = tmp_path / "run"
    trainer = DynaTrainer(seqs, run, _config(), progress=False)
    before = {k: v.clone() for k, v in trainer.step_policy.state_dict().items()}
    history = trainer.train()
    assert [r["step"] for r in history] == [1, 2] and trainer.samples == 16
    for row in history:
        assert np.isfinite(row["reward"]) and np.isfinite(row["sl_loss"]) and "approx_kl" in row
        assert all(f"r_{k}" in row for k in REWARD_TERMS)
    assert "val_resets" in history[-1] and (run / "best.pt").is_file()
    assert any(not torch.equal(v, before[k]) for k, v in trainer.step_policy.state_dict().items())
    saved = json.loads((run / "config.json").read_text())
    assert dyna_config_from_dict(saved) == trainer.config
    init, step, cfg = load_policies(run)
    assert isinstance(cfg, DynaConfig) and not step.training
    torch.testing.assert_close(step.state_dict()["head.0.weight"], trainer.step_policy.state_dict()["head.0.weight"])

    resumed = DynaTrainer(seqs, run, resume=True, progress=False)
    assert resumed.iteration == 2 and resumed.samples == 16
    resumed.config.iterations = 3
    assert [r["step"] for r in resumed.train()] == [3]
    with pytest.raises(KinpolyError, match="already holds a run"):
        DynaTrainer(seqs, run, _config(), progress=False)


def test_the_weight_average_follows_pi_step_and_survives_a_resume(tmp_path):
    seqs, run = _sequences(), tmp_path / "run"
    trainer = DynaTrainer(seqs, run, _config(iterations=3, validate_every=0, weight_average=0.5), progress=False)
    params = lambda net: {k: v.detach().clone() for k, v in net.named_parameters()}
    expected = params(trainer.step_policy)  # the average starts at the starting weights
    for _ in range(2):
        trainer.train(iterations=1)
        expected = {k: 0.5 * v + 0.5 * params(trainer.step_policy)[k] for k, v in expected.items()}
    for k, v in params(trainer.average).items():
        torch.testing.assert_close(v, expected[k])
    assert any(not torch.equal(v, params(trainer.step_policy)[k]) for k, v in expected.items())
    _, step, cfg = load_policies(run / "average.pt")  # written with the checkpoint, loadable as a policy
    assert cfg.weight_average == 0.5
    torch.testing.assert_close(step.state_dict()["head.0.weight"], expected["head.0.weight"])
    resumed = DynaTrainer(seqs, run, resume=True, progress=False)
    for k, v in params(resumed.average).items():
        torch.testing.assert_close(v, expected[k])
    assert [r["step"] for r in resumed.train()] == [3]
    with pytest.raises(KinpolyError, match="weight_average must be in"):
        DynaTrainer(seqs, tmp_path / "bad", _config(weight_average=1.0), progress=False)
    assert not (tmp_path / "bad").exists()
    DynaTrainer(seqs, tmp_path / "plain", _config(iterations=1, validate_every=0), progress=False).train()
    assert not (tmp_path / "plain" / "average.pt").exists()


def test_no_sl_passes_trains_by_ppo_alone_and_nothing_to_train_is_refused(tmp_path):
    trainer = DynaTrainer(_sequences(), tmp_path / "run", _config(iterations=1, validate_every=0, sl_epochs=0),
                          progress=False)
    before = {k: v.clone() for k, v in trainer.step_policy.state_dict().items()}
    row = trainer.train()[0]
    assert "sl_loss" not in row and np.isfinite(row["reward"])
    moved = [k for k, v in trainer.step_policy.state_dict().items() if not torch.equal(v, before[k])]
    assert moved  # PPO moved pi_step
    with pytest.raises(KinpolyError, match="sl_epochs"):
        DynaTrainer(_sequences(), tmp_path / "none", _config(rl=False, sl_epochs=0), progress=False)
    with pytest.raises(KinpolyError, match="sl_epochs"):
        DynaTrainer(_sequences(), tmp_path / "neg", _config(sl_epochs=-1), progress=False)


def test_rollout_updates_add_alg1_steps_on_pi_step_only(tmp_path):
    trainer = DynaTrainer(_sequences(), tmp_path / "run", _config(iterations=1, validate_every=0, rollout_updates=2,
                                                                  rollout_batch=2, rollout_window=(10, 12)),
                          progress=False)
    init_before = {k: v.clone() for k, v in trainer.init_policy.state_dict().items()}
    row = trainer.train()[0]
    assert np.isfinite(row["rollout_loss"]) and row["rollout_loss"] > 0
    for k, v in trainer.init_policy.state_dict().items():
        assert torch.equal(v, init_before[k]), k


def test_without_rl_only_the_sl_update_runs(tmp_path):
    trainer = DynaTrainer(_sequences(), tmp_path / "run", _config(rl=False, iterations=1, validate_every=0),
                          progress=False)
    row = trainer.train()[0]
    assert "approx_kl" not in row and np.isfinite(row["sl_loss"])


def test_sim_heading_trains_on_the_sequences_turned_to_it(tmp_path):
    seqs = _sequences()
    trainer = DynaTrainer(seqs, tmp_path / "run", _config(iterations=1, validate_every=0, sim_heading=-5.0),
                          progress=False)
    for mine, theirs in zip(trainer.sequences, seqs):
        assert np.degrees(quat_yaw(mine.head_pose_input[0, 3:])) == pytest.approx(-5.0)
        np.testing.assert_allclose(mine.head_pose_input[0, :3], theirs.head_pose_input[0, :3])  # turned about it
        np.testing.assert_array_equal(mine.qpos[:, 7:], theirs.qpos[:, 7:])
    assert np.isfinite(trainer.train()[0]["sl_loss"])


def test_warm_start_takes_the_sl_networks(tmp_path):
    from kinpoly.kin.supervised import SLConfig, SupervisedTrainer

    sl = SupervisedTrainer(_sequences(), tmp_path / "sl", SLConfig(window_min=10, window_max=12, batch_size=2,
                                                                   iterations=1, network=TINY), progress=False)
    sl.train()
    cfg = _config(init=str(tmp_path / "sl"), network=replace(TINY, step_hidden=8), iterations=0)
    trainer = DynaTrainer(_sequences(), tmp_path / "dyna", cfg, progress=False)
    assert trainer.config.network == TINY  # sizes come from the warm start
    torch.testing.assert_close(trainer.step_policy.state_dict()["gru.weight_hh"], sl.step_policy.state_dict()["gru.weight_hh"])


def test_cli_trains_dyna_and_refuses_to_resume_the_wrong_kind(tmp_path, capsys):
    from kinpoly.kin.supervised import SLConfig, SupervisedTrainer

    data = tmp_path / "seqs"
    data.mkdir()
    for s in _sequences():
        save_sequence(s, data / f"{s.name}.npz")
    sl_run = tmp_path / "sl"
    SupervisedTrainer(_sequences(), sl_run, SLConfig(window_min=10, window_max=12, network=TINY),
                      progress=False).save()
    assert main(["kin", "train", "--mode", "dyna", "--data", str(data), "--run", str(sl_run), "--resume"]) == 2
    assert "holds a supervised run" in capsys.readouterr().err
    run = tmp_path / "dyna"
    DynaTrainer(_sequences(), run, _config(iterations=1, validate_every=0), progress=False).save()
    assert main(["kin", "train", "--mode", "dyna", "--data", str(data), "--run", str(run), "--resume", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["iteration"] == 1 and result["samples"] == 8
    fresh, val = tmp_path / "fresh", tmp_path / "val"
    held_out = make_sequence(22, seed=5)
    held_out.name = "held-out"
    save_sequence(held_out, val / "held-out.npz")
    assert main(["kin", "train", "--mode", "dyna", "--data", str(data), "--run", str(fresh), "--init",
                 str(sl_run / "checkpoint.pt"), "--uhc", "expert", "--iterations", "1", "--envs", "2",
                 "--check-sequences", "3", "--sl-correction", "0.5", "--threads", "1", "--check-data", str(val),
                 "--reward", "jp_gt=0.3", "--reward", "hp=0.1", "--uhc-for", "step_box=expert", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["iteration"] == 1
    again = DynaTrainer(_sequences(), fresh, resume=True, progress=False)
    resumed = again.config
    assert resumed.validate_sequences == 3 and resumed.sl_correction == 0.5
    assert resumed.reward_weights.jp_gt == 0.3 and resumed.reward_weights.hp == 0.1
    assert resumed.reward_weights.hq == 0.15  # the others stay the paper's
    assert resumed.uhc == "expert" and resumed.uhc_for == {"step_box": "expert"}
    assert resumed.check_data == str(val) and [s.name for s in again.validation] == ["held-out"]
    assert main(["kin", "train", "--mode", "dyna", "--data", str(data), "--run", str(tmp_path / "z"),
                 "--reward", "jp=1"]) == 2
    assert not (tmp_path / "z").exists()
    assert "--reward 'jp=1': expected NAME=WEIGHT with NAME one of hp, hq" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main(["kin", "train", "--mode", "dyna", "--data", str(data), "--run", str(tmp_path / "y"),
              "--sl-correction", "1.5"])
    assert exit_info.value.code == 2 and not (tmp_path / "y").exists()
    assert "--sl-correction: expected a number in [0, 1]" in capsys.readouterr().err
    assert main(["kin", "train", "--mode", "dyna", "--data", str(data), "--run", str(tmp_path / "x"),
                 "--uhc", str(tmp_path / "missing.pt")]) == 2
    assert "missing.pt: checkpoint not found" in capsys.readouterr().err


def test_config_round_trip():
    cfg = _config()
    assert dyna_config_from_dict(json.loads(json.dumps(asdict(cfg)))) == cfg
    with pytest.raises(KinpolyError, match="not a dynamics-regulated training config"):
        dyna_config_from_dict({"bogus": 1})


def test_ray_actors_collect_the_batches_and_training_runs(tmp_path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        trainer = DynaTrainer(_sequences(), tmp_path / "run", _config(iterations=1, validate_every=0, workers=2),
                              progress=False)
        row = trainer.train()[0]
        assert trainer.samples == 2 * 2 * 4 and np.isfinite(row["sl_loss"]) and np.isfinite(row["reward"])
        assert trainer.collector is None  # the actors are stopped when training ends
        resumed = DynaTrainer(_sequences(), tmp_path / "run", resume=True, progress=False, workers=1)
        resumed.config.iterations = 2
        resumed.train()
        assert resumed.samples == 16 + 8 and resumed.config.workers == 1
    finally:
        ray.shutdown()


def test_episodes_can_start_as_test_time_does_from_pi_init_at_rest():
    seqs = _sequences()
    _, step = build_policies(TINY)
    first = [s.qpos[0] + 0.01 for s in seqs]
    envs = DynaEnvs([_Track(s, q) for s, q in zip(seqs, first)], step, ComputedTorqueExpert(),
                    _config(num_envs=2, init_start_prob=1.0), np.random.default_rng(0))
    assert envs.t.tolist() == [0, 0]
    for i in range(2):
        np.testing.assert_allclose(envs.sims[i].qpos[7:], first[envs.track[i]][7:], atol=1e-9)
        assert np.abs(envs.sims[i].qvel).max() == 0.0 and envs.hidden[i].abs().max() == 0.0


def test_sl_target_is_the_truth_at_full_correction_and_its_own_motion_at_none():
    from kinpoly.kin.dyna import sl_target

    seq = make_sequence(12, seed=4, with_object=False)
    q = torch.as_tensor(seq.qpos)
    now, nxt = q[2:8], q[3:9]
    off = now.clone()
    off[:, :2] += 0.1  # the simulated pose 14 cm off the truth
    torch.testing.assert_close(sl_target(off, now, nxt, 1.0), nxt)
    torch.testing.assert_close(sl_target(now, now, nxt, 0.0), nxt)  # from the truth both agree
    moved = sl_target(off, now, nxt, 0.0)  # the truth's own step, from where the humanoid is
    torch.testing.assert_close(moved[:, :2] - off[:, :2], nxt[:, :2] - now[:, :2])
    part = sl_target(off, now, nxt, 0.25)
    torch.testing.assert_close(part[:, :2], moved[:, :2] + 0.25 * (nxt[:, :2] - moved[:, :2]))


def test_first_poses_are_placed_as_test_time_places_them(tmp_path):
    from kinpoly.humanoid.fk import lowest_point
    from kinpoly.scene.camera import place_start

    seqs = _sequences()
    raw = DynaTrainer(seqs, tmp_path / "a", _config(validate_every=0, start="pi_init"), progress=False)
    placed = DynaTrainer(seqs, tmp_path / "b", _config(validate_every=0, start="camera_floor"), progress=False)
    for seq, q, p in zip(seqs, raw._first_poses(), placed._first_poses()):
        np.testing.assert_allclose(p, place_start(q, seq.head_pose_input[0], "camera_floor"), atol=1e-6)
        assert abs(lowest_point(p)) < 1e-9
    with pytest.raises(KinpolyError, match="start"):
        DynaTrainer(seqs, tmp_path / "c", _config(start="floor"), progress=False)
