"""The baselines (kinpoly.baselines): PoseReg's features and per-frame poses, EgoPose's targets and its
run in the simulator with the fail-safe, training that lowers the loss, resume, export, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from test_kin_context import _transformed, make_sequence

from kinpoly.baselines import (FEATURE_DIM, BaselineConfig, BaselineTrainer, EgoPoseStep, PoseRegNet,
                               build_model, config_from_dict, export_baseline, load_baseline, model_loss,
                               posereg_features, run_baseline)
from kinpoly.errors import KinpolyError
from kinpoly.estimate import EstimateConfig, estimate_sequence_inputs, result_metrics
from kinpoly.kin.context import CONTEXT_DIM, object_static
from kinpoly.kin.supervised import SequenceBank
from kinpoly.scene.sequence import save_sequence
from kinpoly.uhc.expert import ComputedTorqueExpert

torch.set_num_threads(1)


def tiny(method: str, **kw) -> BaselineConfig:
    base = dict(method=method, hidden=16, mlp=(16,), init_frames=5, window_min=8, window_max=10, batch_size=2,
                iterations=6, checkpoint_minutes=60.0)
    return BaselineConfig(**{**base, **kw})


def _features(seq):
    inputs = estimate_sequence_inputs(seq)
    static = object_static(seq.object_class, seq.object_size if seq.object_class else None)
    obj = inputs["object_pose"] if seq.object_class else np.tile([0, 0, 0, 1.0, 0, 0, 0], (seq.num_frames, 1))
    return posereg_features(torch.tensor(inputs["camera"][None]), torch.tensor(obj[None]), torch.tensor(static[None]))


def test_posereg_features_are_frame_invariant_and_causal():
    seq = make_sequence(12, seed=0)
    f = _features(seq)
    assert f.shape == (1, 12, FEATURE_DIM) and torch.all(f[0, 0, 7:13] == 0)  # no velocity before frame 0
    moved = _features(_transformed(seq, yaw=1.1, shift=(3.0, -2.0, 0.0)))
    torch.testing.assert_close(moved, f, atol=1e-9, rtol=0)
    late = make_sequence(12, seed=0)
    late.head_pose_input[8:, :3] += 0.5  # a change after frame 7 leaves frames 0..7 alone
    torch.testing.assert_close(_features(late)[:, :8], f[:, :8])


def test_posereg_poses_are_causal_and_start_below_the_camera():
    torch.manual_seed(0)
    net = PoseRegNet(hidden=16, mlp=(16,)).eval()
    seq = make_sequence(10, seed=1)
    bank = SequenceBank([seq])
    net.fit_normalizer(bank)
    w = bank.whole(0)
    moved = w.camera.clone()
    moved[:, 6:, :2] += 1.0
    with torch.no_grad():
        q = net.qpos(w.camera, w.object_input, w.object_static)
        q_late = net.qpos(moved, w.object_input, w.object_static)
    assert q.shape == (1, 10, 76)
    torch.testing.assert_close(q_late[:, :6], q[:, :6])  # frame t reads inputs up to t only
    assert not torch.allclose(q_late[:, 6:], q[:, 6:])
    # the scaled-down last layer: the untrained root sits (about) at each camera
    assert torch.linalg.norm(q[0, :, :2] - w.camera[0, :, :2], dim=-1).max() < 0.1


def test_egopose_target_is_read_in_the_root_frame():
    torch.manual_seed(0)
    step = EgoPoseStep(hidden=16, mlp=(16,))
    seq = make_sequence(6, seed=2, with_object=False)
    q = torch.tensor(seq.qpos[:3], dtype=torch.float32)
    out, hidden = step(torch.zeros(1, 3, CONTEXT_DIM))
    assert out.shape == (1, 3, 147) and hidden.shape == (1, 1, 16) == step.initial_hidden(1).shape
    target = step.target(q, torch.zeros(3, 147))  # a zero output: the rest pose where the root is
    torch.testing.assert_close(target[:, :3], q[:, :3])
    assert torch.all(target[:, 7:].abs() < 1e-6)
    with pytest.raises(KinpolyError, match="contexts must have shape"):
        step(torch.zeros(1, 3, 5))


@pytest.mark.parametrize("method", ["posereg", "egopose"])
def test_a_short_training_lowers_the_loss(method, tmp_path):
    seqs = [make_sequence(10, seed=3), make_sequence(10, seed=4, with_object=False)]
    cfg = tiny(method, window_min=10, window_max=10, iterations=40, lr=1e-2, state_noise=0.0)
    history = BaselineTrainer(seqs, tmp_path / "run", cfg, progress=False).train()
    assert len(history) == 40 and all(np.isfinite(h["loss"]) for h in history)
    assert np.mean([h["loss"] for h in history[-5:]]) < 0.7 * np.mean([h["loss"] for h in history[:5]])
    if method == "egopose":
        assert "init" in history[0]  # pi_init's term is logged


def test_egopose_state_noise_changes_the_loss():
    cfg = tiny("egopose", state_noise=0.05)
    torch.manual_seed(0)
    model = build_model(cfg)
    window = SequenceBank([make_sequence(10, seed=5)]).whole(0)
    with torch.no_grad():
        clean, _ = model_loss(model, cfg, window)
        noisy, _ = model_loss(model, cfg, window, np.random.default_rng(0))
    assert float(clean) != pytest.approx(float(noisy))


def test_checkpoint_resume_and_export(tmp_path):
    data = tmp_path / "data"
    for i, s in enumerate([make_sequence(12, seed=6), make_sequence(12, seed=7, with_object=False)]):
        save_sequence(s, data / f"s{i}.npz")
    cfg = tiny("egopose")
    run = tmp_path / "run"
    assert [h["step"] for h in BaselineTrainer(data, run, cfg, progress=False).train(iterations=3)] == [1, 2, 3]
    assert (run / "checkpoint.pt").is_file() and list((run / "tb").iterdir())
    assert config_from_dict(json.loads((run / "config.json").read_text())) == cfg
    with pytest.raises(KinpolyError, match="already holds a run"):
        BaselineTrainer(data, run, cfg, progress=False)
    resumed = BaselineTrainer(data, run, resume=True, progress=False)
    assert resumed.step == 3 and [h["step"] for h in resumed.train()] == [4, 5, 6]
    straight = BaselineTrainer(data, tmp_path / "straight", cfg, progress=False)
    straight.train()
    for a, b in zip(resumed.model.state_dict().values(), straight.model.state_dict().values()):
        torch.testing.assert_close(a, b)  # the same windows and noise as an uninterrupted run
    out = export_baseline(run, tmp_path / "egopose.pt", metrics={"note": "test"})
    saved = torch.load(out, weights_only=False)
    assert saved["metrics"] == {"note": "test"} and "optimizer" not in saved
    assert saved["model"]["step.head.0.weight"].dtype == torch.float16
    assert saved["model"]["step.norm.mean"].dtype == torch.float64  # normalizer statistics stay exact
    model, loaded = load_baseline(out)
    assert loaded == cfg and not model.training


def test_egopose_runs_in_the_simulator_with_the_failsafe():
    torch.manual_seed(0)
    cfg = tiny("egopose")
    model = build_model(cfg)
    seq = make_sequence(12, seed=8, with_object=False)
    model["init"].norm.freeze()
    model["step"].norm.freeze()
    always = run_baseline(model, cfg, ComputedTorqueExpert(), **estimate_sequence_inputs(seq),
                          config=EstimateConfig(failsafe_m=0.0))
    assert always.resets == list(range(1, 12))
    np.testing.assert_allclose(always.sim_qpos[1:], always.kin_qpos[1:], atol=1e-9)  # reset onto the target
    never = run_baseline(model, cfg, ComputedTorqueExpert(), **estimate_sequence_inputs(seq),
                         config=EstimateConfig(failsafe_m=np.inf, fall_height=-1.0))
    assert never.resets == [] and never.sim_qpos.shape == (12, 76)
    assert not np.allclose(never.sim_qpos[1:], never.kin_qpos[1:])  # simulated, not copied
    assert result_metrics(seq, always)["s_inter"] is False  # a sequence needing resets fails


def test_posereg_result_is_kinematic_and_judged_like_the_loop():
    torch.manual_seed(0)
    cfg = tiny("posereg")
    model = build_model(cfg)
    seq = make_sequence(10, seed=9)
    result = run_baseline(model, cfg, None, **estimate_sequence_inputs(seq))
    np.testing.assert_array_equal(result.sim_qpos, result.kin_qpos)
    assert result.resets == [] and result.object_pose.shape == (10, 7) and result.object_contact.shape == (10, 24)
    row = result_metrics(seq, result)
    assert row["frames"] == 10 and row["mpjpe_mm"] > 0 and row["action"] == "sit"


def test_bad_files_and_configs_are_clear_errors(tmp_path):
    with pytest.raises(KinpolyError, match="nope.pt: baseline checkpoint not found"):
        load_baseline(tmp_path / "nope.pt")
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(KinpolyError, match="other.pt: not a baseline checkpoint"):
        load_baseline(tmp_path / "other.pt")
    (tmp_path / "junk.pt").write_text("not a torch file")
    with pytest.raises(KinpolyError, match="junk.pt: cannot read"):
        load_baseline(tmp_path / "junk.pt")
    with pytest.raises(KinpolyError, match="unknown baseline"):
        build_model(BaselineConfig(method="posenet"))
    with pytest.raises(KinpolyError, match="not a baseline training config"):
        config_from_dict({"method": "posereg", "colour": "red"})


def test_cli_train_resume_and_export(tmp_path, capsys):
    from kinpoly.cli.main import main

    data = tmp_path / "data"
    save_sequence(make_sequence(64, seed=10), data / "a.npz")
    run = tmp_path / "run"
    base = ["baselines", "train", "--method", "posereg", "--data", str(data), "--run", str(run), "--small",
            "--hidden", "8", "--batch", "1", "--json"]
    assert main(base + ["--iterations", "1"]) == 0
    assert json.loads(capsys.readouterr().out)["step"] == 1
    assert main(base + ["--iterations", "2", "--resume"]) == 0
    assert json.loads(capsys.readouterr().out)["step"] == 2
    assert main(["baselines", "train", "--method", "egopose", "--data", str(data), "--run", str(run), "--resume"]) == 2
    assert "a posereg run" in capsys.readouterr().err
    assert main(["baselines", "export", str(run), str(tmp_path / "p.pt"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["bytes"] < 200_000
    assert main(["baselines", "export", str(tmp_path / "missing"), str(tmp_path / "q.pt")]) == 2
    assert "missing: baseline checkpoint not found" in capsys.readouterr().err
