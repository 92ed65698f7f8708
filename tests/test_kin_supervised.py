"""Supervised learning of the kinematic policy (kin/supervised.py): each L_SL term, the Alg. 1 rollout,
windows, a short training run that lowers the loss, checkpoint and resume, the run folder."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from test_kin_context import make_sequence

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.kin.networks import NetworkConfig, build_policies
from kinpoly.kin.supervised import (LOSS_TERMS, LossWeights, SequenceBank, SLConfig, SupervisedTrainer,
                                    config_from_dict, estimate_sequence, export_policies, first_frame_loss,
                                    fit_normalizers,
                                    load_policies, rollout,
                                    rotation_error_sq, supervised_loss, window_loss)
from kinpoly.scene.sequence import EgoSequence, load_sequence, save_sequence, sequence_files

torch.set_num_threads(1)
EGO = Path("/work/ego_v1")
TINY = NetworkConfig(step_hidden=32, step_mlp=(32,), init_hidden=16, init_mlp=(16,), init_frames=6)


def _tiny_config(iterations: int, **kw) -> SLConfig:
    return SLConfig(window_min=10, window_max=14, batch_size=3, iterations=iterations, lr=3e-3, seed=5,
                    network=TINY, **kw)


def _sequences() -> list[EgoSequence]:
    return [make_sequence(24, seed=0), make_sequence(20, seed=1, with_object=False)]


# ---------------------------------------------------------------------------
# L_SL
# ---------------------------------------------------------------------------


def _loss_batch():
    seqs = _sequences()
    bank = SequenceBank(seqs, dtype=torch.float64)
    w = bank.window([0, 1], [0, 0], 20)
    present = w.object_present[:, None].expand(-1, 20)
    return w, present


def test_rotation_error_is_the_squared_angle_for_small_angles():
    axis = torch.tensor([0.3, -0.5, 0.8], dtype=torch.float64)
    axis = axis / axis.norm()
    for angle in (0.0, 1e-3, 0.1, 1.0, 3.0):
        r = rot.axis_angle_to_matrix(axis * angle)
        err = rotation_error_sq(torch.eye(3, dtype=torch.float64), r).item()
        assert err == pytest.approx(2 * (1 - np.cos(angle)), abs=1e-12)
    assert rotation_error_sq(torch.eye(3), rot.axis_angle_to_matrix(torch.tensor([0.0, 0.0, 0.01]))).item() == \
        pytest.approx(1e-4, rel=1e-3)


def test_each_term_is_zero_at_the_truth_and_positive_when_its_quantity_is_off():
    w, present = _loss_batch()
    true = w.qpos
    total, terms = supervised_loss(true, true, w.object_true, present)
    assert list(terms) == list(LOSS_TERMS) == ["root_rot", "root_pos", "object_rot", "object_pos", "joint_rot",
                                                "joint_pos", "foot_pos", "foot_sink"]
    assert total.item() == pytest.approx(0.0, abs=1e-12)
    assert all(v.item() == pytest.approx(0.0, abs=1e-12) for v in terms.values())

    def off(edit):
        q = true.clone()
        edit(q)
        return {k: v.item() for k, v in supervised_loss(q, true, w.object_true, present)[1].items()}

    def turn_root(q, axis):
        q[..., 3:7] = rot.quat_mul(rot.axis_angle_to_quat(torch.tensor(axis, dtype=q.dtype)), q[..., 3:7])

    shifted = off(lambda q: q[..., 0].add_(0.1))  # root moved sideways: root_pos and the object's position
    assert shifted["root_pos"] == pytest.approx(0.01) and shifted["object_pos"] == pytest.approx(0.01)
    assert shifted["root_rot"] == shifted["joint_rot"] == shifted["object_rot"] == 0.0
    assert shifted["joint_pos"] == pytest.approx(0.0, abs=1e-12)  # root-relative
    assert shifted["foot_pos"] == pytest.approx(4 * 0.01)  # world: four foot bodies 0.1 m off
    assert shifted["foot_sink"] == 0.0  # sideways is not down
    sunk, lifted = off(lambda q: q[..., 2].sub_(0.05)), off(lambda q: q[..., 2].add_(0.05))
    assert sunk["foot_sink"] == pytest.approx(4 * 0.0025) and sunk["foot_pos"] == pytest.approx(4 * 0.0025)
    assert lifted["foot_sink"] == 0.0 and lifted["foot_pos"] == pytest.approx(4 * 0.0025)  # one-sided
    tilted = off(lambda q: turn_root(q, [0.1, 0.0, 0.0]))  # a tilt: the heading (object terms) stays
    assert tilted["root_rot"] > 0 and tilted["joint_pos"] > 0
    assert tilted["object_rot"] == pytest.approx(0.0, abs=1e-6) and tilted["root_pos"] == 0.0
    yawed = off(lambda q: turn_root(q, [0.0, 0.0, 0.2]))  # a turn: the object is seen elsewhere
    assert yawed["root_rot"] > 0 and yawed["object_rot"] > 0 and yawed["object_pos"] > 0
    bent = off(lambda q: q[..., 7 + 3 * 2].add_(0.3))  # one left-ankle hinge
    assert bent["joint_rot"] == pytest.approx(2 * (1 - np.cos(0.3)), rel=1e-9) and bent["joint_pos"] > 0
    assert bent["root_rot"] == bent["root_pos"] == bent["object_rot"] == bent["object_pos"] == 0.0
    assert bent["foot_pos"] > 0  # the toe moved
    arm = off(lambda q: q[..., 7 + 3 * 15].add_(0.3))  # the left elbow: the feet stay
    assert arm["joint_pos"] > 0 and arm["foot_pos"] == pytest.approx(0.0, abs=1e-12)


def test_object_terms_count_only_frames_with_an_object_and_weights_apply():
    w, present = _loss_batch()
    q = w.qpos.clone()
    q[..., 1] += 0.2
    _, terms = supervised_loss(q, w.qpos, w.object_true, present)
    assert terms["object_pos"].item() == pytest.approx(0.04)  # mean over the 20 object frames, not 40
    none = torch.zeros_like(present)
    _, terms = supervised_loss(q, w.qpos, w.object_true, none)
    assert terms["object_pos"].item() == 0.0 and terms["object_rot"].item() == 0.0
    total, terms = supervised_loss(q, w.qpos, w.object_true, present,
                                   LossWeights(root_pos=2.0, object_pos=0.0, joint_pos=0.0))
    assert total.item() == pytest.approx(2.0 * terms["root_pos"].item())
    assert terms["foot_pos"].item() > 0
    total, terms = supervised_loss(q, w.qpos, w.object_true, present)  # by default the paper's six terms
    assert total.item() == pytest.approx(sum(v.item() for k, v in terms.items() if not k.startswith("foot")))
    total_f, _ = supervised_loss(q, w.qpos, w.object_true, present, LossWeights(foot_pos=2.0))
    assert total_f.item() == pytest.approx(total.item() + 2.0 * terms["foot_pos"].item())
    with pytest.raises(KinpolyError, match="same shape"):
        supervised_loss(q[:, :5], w.qpos, w.object_true, present)
    with pytest.raises(KinpolyError, match="object_pose must be"):
        supervised_loss(q, w.qpos, w.object_true[:, :5], present)


# ---------------------------------------------------------------------------
# data and rollout
# ---------------------------------------------------------------------------


def test_windows_use_the_inputs_and_keep_the_truth():
    seqs = _sequences()
    bank = SequenceBank(seqs)
    w = bank.window([0, 1], [3, 0], 10)
    assert w.qpos.shape == (2, 10, 76) and w.camera.shape == w.object_input.shape == (2, 10, 7)
    np.testing.assert_allclose(w.camera[0].numpy(), seqs[0].head_pose_input[3:13], atol=1e-6)
    np.testing.assert_allclose(w.object_input[0].numpy(), seqs[0].object_pose_input[3:13], atol=1e-6)
    np.testing.assert_allclose(w.object_true[0].numpy(), seqs[0].object_pose[3:13], atol=1e-6)
    np.testing.assert_array_equal(w.object_present.numpy(), [1.0, 0.0])
    np.testing.assert_array_equal(w.object_input[1].numpy(), np.tile([0, 0, 0, 1.0, 0, 0, 0], (10, 1)))
    rng = np.random.default_rng(0)
    s = bank.sample(rng, 8, 22)  # only the 24-frame sequence is long enough
    assert s.qpos.shape == (8, 22, 76) and torch.all(s.object_present == 1.0)
    with pytest.raises(KinpolyError, match="no sequence has 30 frames"):
        bank.sample(rng, 2, 30)
    with pytest.raises(KinpolyError, match="outside sequence"):
        bank.window([1], [15], 10)
    with pytest.raises(KinpolyError, match="at 60 fps"):
        SequenceBank([replace(seqs[0], fps=60.0)])


def test_rollout_feeds_its_own_poses_back_and_is_differentiable():
    torch.manual_seed(0)
    init, step = build_policies(TINY)
    bank = SequenceBank(_sequences())
    fit_normalizers(init, step, bank)
    w = bank.window([0, 1], [0, 0], 12)
    pred = rollout(init, step, w)
    assert pred.shape == (2, 12, 76) and torch.isfinite(pred).all()
    torch.testing.assert_close(pred[:, 0], init.qpos(w.camera, w.object_input, w.object_static))
    loss, _ = window_loss(init, step, w)
    loss.backward()
    for net in (init, step):
        grads = [p.grad for p in net.parameters()]
        assert all(g is not None and torch.isfinite(g).all() for g in grads)
        assert sum(g.abs().sum().item() for g in grads) > 0
    # the rollout reacts to the camera input: a camera path moved 0.5 m moves the estimate
    w2 = dataclasses.replace(w, camera=w.camera + torch.tensor([0.5, 0.0, 0.0, 0, 0, 0, 0]))
    assert (rollout(init, step, w2)[:, :, 0] - pred[:, :, 0]).mean() > 0.3
    est = estimate_sequence(init, step, _sequences()[1])
    assert est.shape == (20, 76) and est.dtype == np.float64


def test_normalizers_are_fitted_and_frozen():
    init, step = build_policies(TINY)
    fit_normalizers(init, step, SequenceBank(_sequences()))
    assert step.norm.count.item() == 23 + 19 and bool(step.norm.frozen) and bool(init.norm.frozen)
    assert init.norm.count.item() == 24 + 20  # consecutive chunks cover every frame
    assert step.norm.mean[0].item() == pytest.approx(0.92, abs=0.03)  # root height


# ---------------------------------------------------------------------------
# training
# ---------------------------------------------------------------------------


def _eval_loss(trainer: SupervisedTrainer) -> float:
    w = trainer.bank.window([0, 1], [0, 0], 16)
    with torch.no_grad():
        return window_loss(trainer.init_policy, trainer.step_policy, w)[0].item()


def test_short_training_lowers_the_loss(tmp_path):
    trainer = SupervisedTrainer(_sequences(), tmp_path / "run", _tiny_config(40), progress=False)
    before = _eval_loss(trainer)
    history = trainer.train()
    after = _eval_loss(trainer)
    assert [h["step"] for h in history] == list(range(1, 41))
    assert all(np.isfinite(h["loss"]) and 10 <= h["window"] <= 14 for h in history)
    assert set(LOSS_TERMS) <= set(history[0]) and history[0]["grad_norm"] > 0
    assert after < 0.5 * before, (before, after)
    assert np.mean([h["loss"] for h in history[-5:]]) < np.mean([h["loss"] for h in history[:5]])


def test_checkpoint_and_resume_continue_from_the_same_step(tmp_path):
    data = tmp_path / "data"
    for s in _sequences():
        save_sequence(s, data / f"{s.name}.npz")
    cfg = _tiny_config(6)
    run = tmp_path / "run"
    first = SupervisedTrainer(data, run, cfg, progress=False)
    assert [h["step"] for h in first.train(iterations=3)] == [1, 2, 3]  # stopped early, as a killed run
    assert (run / "checkpoint.pt").is_file() and list((run / "tb").iterdir())
    assert config_from_dict(json.loads((run / "config.json").read_text())) == cfg
    with pytest.raises(KinpolyError, match="already holds a run"):
        SupervisedTrainer(data, run, cfg, progress=False)
    resumed = SupervisedTrainer(data, run, resume=True, progress=False)
    assert resumed.step == 3 and resumed.config == cfg
    assert [h["step"] for h in resumed.train()] == [4, 5, 6]
    # an uninterrupted run draws the same windows and ends with the same weights
    straight = SupervisedTrainer(data, tmp_path / "straight", cfg, progress=False)
    straight.train()
    for a, b in zip(resumed.step_policy.state_dict().values(), straight.step_policy.state_dict().values()):
        torch.testing.assert_close(a, b)
    for a, b in zip(resumed.init_policy.state_dict().values(), straight.init_policy.state_dict().values()):
        torch.testing.assert_close(a, b)
    init, step, loaded_cfg = load_policies(run)
    assert loaded_cfg == cfg and not step.training
    torch.testing.assert_close(step.state_dict()["head.0.weight"], resumed.step_policy.state_dict()["head.0.weight"])
    assert SupervisedTrainer(data, run, resume=True, progress=False).train() == []  # nothing left to do


def test_a_new_run_can_start_from_a_checkpoint(tmp_path):
    data = _sequences()
    first = SupervisedTrainer(data, tmp_path / "first", _tiny_config(4), progress=False)
    first.train()
    export = export_policies(tmp_path / "first", tmp_path / "first.pt")  # fp16, as shipped
    other = replace(TINY, step_hidden=TINY.step_hidden + 8)  # the checkpoint's sizes win
    for name, source in (("from_run", tmp_path / "first"), ("from_export", export)):
        warm = SupervisedTrainer(data, tmp_path / name, replace(_tiny_config(6, init=str(source)), network=other),
                                 progress=False)
        assert warm.step == 0 and warm.config.network == TINY and warm.config.init == str(source)
        atol = 0 if source == tmp_path / "first" else 1e-3
        for a, b in zip(warm.step_policy.state_dict().values(), first.step_policy.state_dict().values()):
            torch.testing.assert_close(a, b, rtol=0, atol=atol)
        assert _eval_loss(warm) == pytest.approx(_eval_loss(first), rel=1e-2)
        assert [h["step"] for h in warm.train()] == list(range(1, 7))
        assert json.loads((tmp_path / name / "config.json").read_text())["init"] == str(source)


def test_training_pi_init_alone_lowers_its_first_frame_loss_and_keeps_pi_step(tmp_path, capsys):
    from kinpoly.cli.main import main

    data = _sequences()
    first = SupervisedTrainer(data, tmp_path / "first", _tiny_config(2), progress=False)
    first.train()
    cfg = _tiny_config(60, init=str(tmp_path / "first"), init_only=True)
    trainer = SupervisedTrainer(data, tmp_path / "init", cfg, progress=False)
    starts = trainer.bank.window([0, 1, 0], [0, 0, 9], TINY.init_frames)

    def loss() -> float:
        with torch.no_grad():
            return first_frame_loss(trainer.init_policy, starts)[0].item()

    before = loss()
    history = trainer.train()
    assert all(h["window"] == TINY.init_frames for h in history)
    assert loss() < 0.5 * before, (before, loss())
    for a, b in zip(trainer.step_policy.state_dict().values(), first.step_policy.state_dict().values()):
        assert torch.equal(a, b)  # pi_step is not trained
    init, step, loaded = load_policies(tmp_path / "init")
    assert loaded.init_only and loaded.init == str(tmp_path / "first")
    torch.testing.assert_close(step.state_dict()["head.0.weight"], first.step_policy.state_dict()["head.0.weight"])
    with pytest.raises(KinpolyError, match="give init"):
        SupervisedTrainer(data, tmp_path / "no_init", _tiny_config(2, init_only=True), progress=False)
    # the CLI: --mode init needs --init, and writes a run that loads as a kinematic policy
    train = tmp_path / "train"
    for i, seq in enumerate(data):
        save_sequence(seq, train / f"s{i}.npz")
    common = ["kin", "train", "--mode", "init", "--data", str(train), "--json", "--iterations", "3", "--batch", "2"]
    assert main(common + ["--run", str(tmp_path / "cli_bad")]) == 2 and "--init" in capsys.readouterr().err
    assert main(common + ["--run", str(tmp_path / "cli"), "--init", str(tmp_path / "first")]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["step"] == 3
    assert load_policies(tmp_path / "cli")[2].batch_size == 2
    resume = ["kin", "train", "--data", str(train), "--json", "--run", str(tmp_path / "cli"), "--resume"]
    assert main(resume + ["--iterations", "5"]) == 0  # the saved config (init_only) carries on
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["step"] == 5
    resumed = load_policies(tmp_path / "cli")
    assert resumed[2].init_only
    torch.testing.assert_close(resumed[1].state_dict()["head.0.weight"], first.step_policy.state_dict()["head.0.weight"])


def test_export_averages_the_checkpoints_of_one_run(tmp_path):
    import shutil

    from kinpoly.cli.main import main

    run = tmp_path / "run"
    trainer = SupervisedTrainer(_sequences(), run, _tiny_config(2), progress=False)
    trainer.train()
    shutil.copy(run / "checkpoint.pt", tmp_path / "at2.pt")
    trainer.config.iterations = 4
    trainer.train()
    a, b = (torch.load(p, map_location="cpu", weights_only=False) for p in (tmp_path / "at2.pt", run / "checkpoint.pt"))
    assert main(["kin", "export", str(tmp_path / "at2.pt"), str(run), str(tmp_path / "soup.pt")]) == 0
    soup = torch.load(tmp_path / "soup.pt", map_location="cpu", weights_only=False)
    assert soup["step"] == 4 and [x["step"] for x in soup["averaged_from"]] == [2, 4]
    params = {k for k, _ in trainer.step_policy.named_parameters()}
    for name, value in soup["step_policy"].items():
        if name in params:
            assert value.dtype == torch.float16 and not torch.equal(a["step_policy"][name], b["step_policy"][name])
            torch.testing.assert_close(value, ((a["step_policy"][name] + b["step_policy"][name]) / 2).half())
        else:
            assert torch.equal(value, b["step_policy"][name])
    _, step, _ = load_policies(tmp_path / "soup.pt")
    torch.testing.assert_close(step.state_dict()["head.0.weight"], soup["step_policy"]["head.0.weight"].float())
    # one file is the plain export; another run's sizes or normalizers are refused, and nothing is written
    single = export_policies(run, tmp_path / "one.pt")
    assert "averaged_from" not in torch.load(single, map_location="cpu", weights_only=False)
    other = SupervisedTrainer(_sequences(), tmp_path / "other",
                              replace(_tiny_config(1), network=replace(TINY, step_hidden=40)), progress=False)
    other.save()
    with pytest.raises(KinpolyError, match="network sizes"):
        export_policies([run, tmp_path / "other"], tmp_path / "bad.pt")
    b["step_policy"]["norm.mean"] = b["step_policy"]["norm.mean"] + 1.0
    torch.save(b, tmp_path / "shifted.pt")
    with pytest.raises(KinpolyError, match="norm.mean differs"):
        export_policies([tmp_path / "at2.pt", tmp_path / "shifted.pt"], tmp_path / "bad.pt")
    assert not (tmp_path / "bad.pt").exists()


def test_the_closed_loop_check_picks_best_pt_and_survives_a_resume(tmp_path):
    run = tmp_path / "run"
    cfg = _tiny_config(4, validate_every=2, validate_sequences=1, uhc="expert")
    trainer = SupervisedTrainer(_sequences(), run, cfg, progress=False)
    history = trainer.train()
    checked = [r for r in history if "val_s_inter" in r]
    assert [r["step"] for r in checked] == [2, 4]
    for row in checked:
        assert row["val_resets"] >= 0 and row["val_mpjpe_mm"] > 0 and 0 <= row["val_s_inter"] <= 1
    assert trainer.init_policy.training and trainer.step_policy.training  # the check leaves the modes alone
    from kinpoly.kin.check import closed_loop_check

    args = (trainer.init_policy, trainer.step_policy, trainer.controller, trainer.validation, 0.5, cfg.fall_height)
    post, regulated = closed_loop_check(*args, regulated=False), closed_loop_check(*args, regulated=True)
    assert post["val_mpjpe_mm"] != regulated["val_mpjpe_mm"]
    assert trainer.validate() == post  # an SL policy is checked in the sl_post loop
    keys = [(-r["val_s_inter"], r["val_mpjpe_mm"]) for r in checked]
    picked = checked[keys.index(min(keys))]
    assert trainer.best["iteration"] == picked["step"] and trainer.best["val_mpjpe_mm"] == picked["val_mpjpe_mm"]
    best = torch.load(run / "best.pt", weights_only=False)
    assert best["step"] == picked["step"] and best["best"] == trainer.best
    load_policies(run / "best.pt")
    resumed = SupervisedTrainer(_sequences(), run, resume=True, progress=False)
    assert resumed.best == trainer.best and len(resumed.validation) == 1


def test_the_check_prefers_s_inter_then_mpjpe():
    from kinpoly.kin.check import check_sequences, improved_best

    first = improved_best(None, {"val_s_inter": 0.5, "val_mpjpe_mm": 100.0, "val_resets": 1.0}, 10)
    assert first["iteration"] == 10 and first["key"] == [-0.5, 100.0]
    assert improved_best(first, {"val_s_inter": 0.5, "val_mpjpe_mm": 120.0, "val_resets": 0.0}, 20) is None
    assert improved_best(first, {"val_s_inter": 0.5, "val_mpjpe_mm": 100.0, "val_resets": 0.0}, 20) is None
    assert improved_best(first, {"val_s_inter": 0.5, "val_mpjpe_mm": 90.0, "val_resets": 2.0}, 20)["iteration"] == 20
    assert improved_best(first, {"val_s_inter": 0.75, "val_mpjpe_mm": 300.0, "val_resets": 2.0}, 30) is not None
    actions = ["sit", "sit", "sit", "step", "step", "loco"]
    seqs = [replace(make_sequence(4, seed=i, with_object=False), name=f"{a}{i}", action=a)
            for i, a in enumerate(actions)]
    # round-robin over the actions (in the order of the sequences' sorted names), each in name order
    assert [s.name for s in check_sequences(seqs, 4)] == ["loco5", "sit0", "step3", "sit1"]
    assert len(check_sequences(seqs, 10)) == 6


def test_a_non_finite_gradient_skips_the_update(tmp_path):
    trainer = SupervisedTrainer(_sequences(), tmp_path / "run", _tiny_config(3), progress=False)
    before = {k: v.clone() for k, v in trainer.step_policy.state_dict().items()}
    hook = trainer.step_policy.head[-1].bias.register_hook(lambda g: g * float("nan"))
    row = trainer.update()
    assert row["skipped"] == 1 and not np.isfinite(row["grad_norm"]) and row["step"] == 1
    for k, v in trainer.step_policy.state_dict().items():
        assert torch.equal(v, before[k]), k
    hook.remove()
    row = trainer.update()
    assert row["skipped"] == 0 and np.isfinite(row["grad_norm"])
    assert not torch.equal(trainer.step_policy.head[-1].bias, before["head.2.bias"])


def test_run_errors_name_the_problem(tmp_path):
    with pytest.raises(KinpolyError, match="checkpoint.pt: checkpoint not found"):
        load_policies(tmp_path)
    with pytest.raises(KinpolyError, match="checkpoint not found"):
        SupervisedTrainer(_sequences(), tmp_path / "none", resume=True, progress=False)
    bad = tmp_path / "bad.pt"
    torch.save({"hello": 1}, bad)
    with pytest.raises(KinpolyError, match="not a kinematic-policy checkpoint"):
        load_policies(bad)
    with pytest.raises(KinpolyError, match="window_min = 60"):
        SupervisedTrainer(_sequences(), tmp_path / "r1", SLConfig(network=TINY), progress=False)
    with pytest.raises(KinpolyError, match="window_min <= window_max"):
        SupervisedTrainer(_sequences(), tmp_path / "r2", replace(_tiny_config(1), window_max=5), progress=False)
    with pytest.raises(KinpolyError, match="no such folder"):
        SupervisedTrainer(tmp_path / "missing", tmp_path / "r3", _tiny_config(1), progress=False)
    with pytest.raises(KinpolyError, match="not a kinematic-policy training config"):
        config_from_dict({"window_min": 10, "learning_rate": 1.0})


@pytest.mark.skipif(not EGO.is_dir(), reason="/work/ego_v1 not found")
def test_one_update_on_the_egocentric_dataset(tmp_path):
    files = sequence_files(EGO / "train")[::50]
    cfg = SLConfig(window_min=60, window_max=70, batch_size=2, iterations=1, network=TINY)
    trainer = SupervisedTrainer([load_sequence(f) for f in files], tmp_path / "run", cfg, progress=False)
    (row,) = trainer.train()
    assert np.isfinite(row["loss"]) and 60 <= row["window"] <= 70
    # an untrained policy starts at the camera: the root is off by the camera-pelvis offset, not metres
    assert 0.05 < row["root_pos"] < 2.0


def test_cli_kin_train_then_resume(tmp_path, capsys):
    import json

    from kinpoly.cli.main import main
    from kinpoly.scene.sequence import save_sequence

    torch.set_num_threads(1)
    for i, seq in enumerate([make_sequence(70, seed=0), make_sequence(66, seed=1, with_object=False)]):
        save_sequence(seq, tmp_path / "train" / f"s{i}.npz")
    common = ["kin", "train", "--data", str(tmp_path / "train"), "--run", str(tmp_path / "run"), "--json"]
    assert main(common + ["--iterations", "1", "--small", "--batch", "2"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["step"] == 1
    assert main(common + ["--resume", "--iterations", "2"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["step"] == 2
    assert main(common) == 2  # the folder holds a run: refused without --resume
    warm = ["kin", "train", "--data", str(tmp_path / "train"), "--run", str(tmp_path / "warm"), "--json",
            "--init", str(tmp_path / "run"), "--iterations", "1", "--batch", "2", "--loss", "foot_pos=2.5"]
    assert main(warm) == 0
    assert json.loads((tmp_path / "warm" / "config.json").read_text())["loss"]["foot_pos"] == 2.5
    bad = ["kin", "train", "--data", str(tmp_path / "train"), "--run", str(tmp_path / "bad"), "--json"]
    assert main(bad + ["--loss", "feet=1"]) == 2 and "NAME=WEIGHT" in capsys.readouterr().err
    assert main(bad + ["--loss", "foot_pos=x"]) == 2
    assert main(bad + ["--init", str(tmp_path / "run"), "--small"]) == 2
    assert not (tmp_path / "bad").exists()
    checked = ["kin", "train", "--data", str(tmp_path / "train"), "--run", str(tmp_path / "checked"), "--json",
               "--iterations", "1", "--small", "--batch", "2", "--check-every", "1", "--check-sequences", "1",
               "--uhc", "expert"]
    assert main(checked) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["best"]["iteration"] == 1
    assert (tmp_path / "checked" / "best.pt").is_file()


def test_an_ensemble_export_loads_as_the_mean_of_its_members(tmp_path):
    """``kin export --ensemble`` (ours): the members (of any sizes) in one fp16 file; ``load_policies``
    gives the first's pi_init and config and a ``StepEnsemble`` whose action is the mean of the
    members'; training from it, averaging it, or one checkpoint alone is refused; ``--member K`` gives
    member K back as its plain export."""
    from kinpoly.cli.main import main
    from kinpoly.kin.networks import StepEnsemble

    first = SupervisedTrainer(_sequences(), tmp_path / "a", _tiny_config(2), progress=False)
    first.train()
    other = SupervisedTrainer(_sequences(), tmp_path / "b",
                              replace(_tiny_config(1), seed=6, network=replace(TINY, step_hidden=40)), progress=False)
    other.train()
    out = tmp_path / "ens.pt"
    assert main(["kin", "export", "--ensemble", str(tmp_path / "a"), str(tmp_path / "b"), str(out)]) == 0
    saved = torch.load(out, map_location="cpu", weights_only=False)
    assert [m["step"] for m in saved["ensemble"]] == [2, 1] and saved["step"] == 2
    assert saved["ensemble"][0]["step_policy"]["head.0.weight"].dtype == torch.float16
    assert saved["ensemble"][1]["file"] == str(tmp_path / "b" / "checkpoint.pt")
    init, step, cfg = load_policies(out)
    assert isinstance(step, StepEnsemble) and [m.hidden_size for m in step.members] == [32, 40]
    assert cfg.network == TINY
    a, b = load_policies(tmp_path / "a"), load_policies(tmp_path / "b")
    torch.testing.assert_close(init.state_dict()["head.0.weight"], a[0].state_dict()["head.0.weight"].half().float())
    c = torch.randn(2, 107)
    with torch.no_grad():
        mean, hidden = step.mean(c, step.initial_hidden(2))
        half = [_fp16_rounded(p[1]) for p in (a, b)]
        ref = sum(p.mean(c, p.initial_hidden(2))[0] for p in half) / 2
    torch.testing.assert_close(mean, ref, rtol=0, atol=1e-6)
    assert [h.shape for h in hidden] == [(2, 32), (2, 40)]
    seqs = _sequences()
    rolled = estimate_sequence(init, step, seqs[0])  # the SL rollout runs with an ensemble too
    assert rolled.shape == seqs[0].qpos.shape and np.isfinite(rolled).all()
    with pytest.raises(KinpolyError, match="for estimation only"):
        SupervisedTrainer(seqs, tmp_path / "c", replace(_tiny_config(1), init=str(out)), progress=False)
    with pytest.raises(KinpolyError, match="for estimation only"):
        export_policies([out, tmp_path / "a"], tmp_path / "bad.pt")
    assert main(["kin", "export", "--ensemble", str(tmp_path / "a"), str(tmp_path / "one.pt")]) == 2
    assert not (tmp_path / "one.pt").exists() and not (tmp_path / "bad.pt").exists()
    # --member K gives a member back as the plain export, which trains
    assert main(["kin", "export", str(out), str(tmp_path / "m1.pt"), "--member", "1"]) == 0
    member = torch.load(tmp_path / "m1.pt", map_location="cpu", weights_only=False)
    plain = torch.load(export_policies(tmp_path / "b", tmp_path / "b.pt"), map_location="cpu", weights_only=False)
    assert member.keys() == plain.keys() and member["step"] == 1
    for key in ("init_policy", "step_policy"):
        assert all(torch.equal(member[key][k], plain[key][k]) for k in plain[key])
    SupervisedTrainer(seqs, tmp_path / "d", replace(_tiny_config(1), init=str(tmp_path / "m1.pt")), progress=False)
    assert main(["kin", "export", str(out), str(tmp_path / "m2.pt"), "--member", "2"]) == 2
    assert main(["kin", "export", str(tmp_path / "b.pt"), str(tmp_path / "m2.pt"), "--member", "0"]) == 2
    assert not (tmp_path / "m2.pt").exists()


def _fp16_rounded(policy):
    """A policy with its parameters rounded to fp16 as an export stores them."""
    import copy

    policy = copy.deepcopy(policy)
    with torch.no_grad():
        for p in policy.parameters():
            p.copy_(p.half().float())
    return policy
