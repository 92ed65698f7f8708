"""UHC training runs, logs, checkpoints atomically and resumes from the same iteration."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from kinpoly.errors import KinpolyError
from kinpoly.rl.ppo import PPOConfig
from kinpoly.uhc.env import EnvConfig
from kinpoly.uhc.train import PolicyConfig, TrainConfig, Trainer, config_from_dict

from test_uhc_env import _swaying_clip


def _tiny_config(iterations: int) -> TrainConfig:
    return TrainConfig(n_envs=4, iterations=iterations, value_refresh_iterations=2, seed=3,
                       env=EnvConfig(episode_len=30, nthread=1),
                       policy=PolicyConfig(kind="mlp", mlp_hidden=(32, 32), value_hidden=(32, 32)),
                       ppo=PPOConfig(batch_size=4 * 8, minibatch_size=16, num_epochs=2))


def test_config_round_trips_through_json():
    cfg = _tiny_config(5)
    assert config_from_dict(json.loads(json.dumps(dataclasses.asdict(cfg)))) == cfg
    assert cfg.rollout_steps == 8


def test_train_checkpoint_and_resume_continue_from_the_saved_iteration(tmp_path):
    torch.set_num_threads(1)
    clips = [_swaying_clip(40)]
    run = tmp_path / "run"
    first = Trainer(clips, run, _tiny_config(6), progress=False)
    history = first.train(iterations=3)  # stop early, as a killed run would have
    assert [h["iteration"] for h in history] == [1, 2, 3]
    assert all(np.isfinite(h["policy_loss"]) and h["samples"] == 32 for h in history)
    assert (run / "checkpoint.pt").is_file() and json.loads((run / "config.json").read_text())["n_envs"] == 4
    assert list((run / "tb").iterdir())  # TensorBoard events written
    saved = {k: v.clone() for k, v in first.policy.state_dict().items()}
    first.env.close()

    with pytest.raises(KinpolyError, match="--resume"):
        Trainer(clips, run, _tiny_config(6), progress=False)
    resumed = Trainer(clips, run, resume=True, progress=False)
    assert resumed.iteration == 3 and resumed.config == _tiny_config(6)
    for k, v in resumed.policy.state_dict().items():
        assert torch.equal(v, saved[k]), k  # networks and observation statistics restored exactly
    # the value-based start distribution was refreshed at iteration 2 and restored
    np.testing.assert_allclose(resumed.env.refs.probabilities, first.env.refs.probabilities)
    rest = resumed.train()
    assert [h["iteration"] for h in rest] == [4, 5, 6]
    assert torch.load(run / "checkpoint.pt", weights_only=False)["iteration"] == 6
    resumed.env.close()


def test_resume_without_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(KinpolyError, match="no checkpoint"):
        Trainer([_swaying_clip(10)], tmp_path / "nothing", resume=True, progress=False)


def test_cli_train_then_resume_with_a_new_total(capsys, tmp_path, data_dir):
    from kinpoly.cli.main import main
    from kinpoly.motion.io import load_motion, save_motion

    folder = tmp_path / "data"
    for name in ("dataset-1_walk_happy_001", "dataset-1_bow_normal_001"):
        save_motion(load_motion(data_dir / "bandai" / "dataset-1" / f"{name}.bvh"), folder / f"{name}.npz",
                    fmt="clip")
    common = ["uhc", "train", "--data", str(folder), "--run", str(tmp_path / "run"), "--cache",
              str(tmp_path / "cache"), "--test", "happy", "--json"]
    assert main(common + ["--iterations", "1", "--envs", "4", "--batch", "32", "--threads", "1",
                          "--policy", "mlp"]) == 0
    first = json.loads(capsys.readouterr().out)
    assert first["iteration"] == 1 and first["train_clips"] == 1 and first["test_clips"] == 1
    assert main(common + ["--resume", "--iterations", "2"]) == 0
    assert json.loads(capsys.readouterr().out)["iteration"] == 2


def test_smoke_training_raises_the_mean_reward(tmp_path):
    # About 70 s on 2 cores: 80 PPO updates of 512 samples on a standing clip with a slow arm sway.
    # With zero residual force the humanoid tips over within ~1.3 s; the policy learns to hold it longer.
    # The run is chaotic, and not the same in every process: seed 0's gain at 50 updates was 0.066 alone
    # and 0.015 inside the full suite (2026-12-22); seeds 1-5 gave 0.06-0.12. At 80 updates seeds 0-3
    # gain 0.15-0.19. Update 1 is left out of the baseline: its episodes all start fresh, before any fall.
    torch.set_num_threads(1)
    config = TrainConfig(n_envs=16, iterations=80, value_refresh_iterations=0, seed=0,
                         env=EnvConfig(episode_len=60, nthread=1),
                         policy=PolicyConfig(kind="mlp", std=0.1, mlp_hidden=(128, 128), value_hidden=(128, 128)),
                         ppo=PPOConfig(batch_size=16 * 32, minibatch_size=256, num_epochs=10, policy_lr=3e-4,
                                       value_lr=1e-3))
    trainer = Trainer([_swaying_clip(120)], tmp_path / "run", config, progress=False)
    history = trainer.train()
    trainer.env.close()
    rewards = np.array([h["mean_reward"] for h in history])
    first, last = rewards[1:11].mean(), rewards[-10:].mean()
    assert last > first + 0.06, (first, last)


def test_eval_cli_reports_per_clip_and_summary(capsys, tmp_path):
    from kinpoly.cli.main import main
    from kinpoly.motion.io import save_motion

    torch.set_num_threads(1)
    trainer = Trainer([_swaying_clip(40)], tmp_path / "run", _tiny_config(1), progress=False)
    trainer.train()
    trainer.env.close()
    clip = tmp_path / "sway.npz"
    save_motion(_swaying_clip(45), clip, fmt="clip")
    video = tmp_path / "eval.mp4"
    code = main(["uhc", "eval", "--checkpoint", str(tmp_path / "run"), "--data", str(clip), "--json",
                 "--render", str(video)])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["clips"] == 1 and 0.0 <= out["success_rate"] <= 1.0
    row = out["per_clip"][0]
    assert row["frames"] == 45 and np.isfinite(row["mpjpe_mm"]) and row["residual_force_mean"] >= 0.0
    assert video.stat().st_size > 1000
    assert main(["uhc", "eval", "--checkpoint", str(tmp_path / "none"), "--data", str(clip)]) == 2
    assert "checkpoint not found" in capsys.readouterr().err


def test_exported_weights_are_small_evaluate_alike_and_start_a_new_run(tmp_path, capsys):
    from kinpoly.cli.main import main
    from kinpoly.uhc.evaluate import evaluate_clip, load_policy

    torch.set_num_threads(1)
    trainer = Trainer([_swaying_clip(40)], tmp_path / "run", _tiny_config(2), progress=False)
    trainer.train()
    trainer.close()
    assert main(["uhc", "curve", str(tmp_path / "run"), str(tmp_path / "curve.png")]) == 0
    assert (tmp_path / "curve.png").stat().st_size > 5000
    capsys.readouterr()
    out = tmp_path / "weights.pt"
    (tmp_path / "m.json").write_text('{"success_rate": 0.5}')
    assert main(["uhc", "export", str(tmp_path / "run"), str(out), "--metrics", str(tmp_path / "m.json"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["bytes"] < (tmp_path / "run" / "checkpoint.pt").stat().st_size / 4
    saved = torch.load(out, weights_only=False)
    assert saved["metrics"] == {"success_rate": 0.5} and saved["iteration"] == 2
    assert saved["policy"]["obs_norm.count"].dtype == torch.float64  # statistics are not rounded
    clip = _swaying_clip(30)
    full, small = evaluate_clip(load_policy(tmp_path / "run"), clip), evaluate_clip(load_policy(out), clip)
    assert small.mpjpe_mm == pytest.approx(full.mpjpe_mm, abs=2.0)
    warm = Trainer([_swaying_clip(40)], tmp_path / "run2", init=out, progress=False)
    assert warm.iteration == 2 and warm.config == trainer.config
    warm.config.iterations = 3
    assert [h["iteration"] for h in warm.train()] == [3]
    warm.close()
    with pytest.raises(KinpolyError, match="pick one"):
        Trainer([_swaying_clip(40)], tmp_path / "run2", init=out, resume=True, progress=False)


def test_sigterm_ends_a_cli_run_with_a_checkpoint(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    from kinpoly.motion.io import save_motion

    data = tmp_path / "clips"
    save_motion(_swaying_clip(60), data / "sway.npz", fmt="clip")
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "kinpoly.cli.main", "uhc", "train", "--data", str(data), "--run", str(run),
           "--envs", "4", "--batch", "64", "--policy", "mlp", "--iterations", "100000", "--threads", "1",
           "--split-by", "name", "--test", "", "--test-fraction", "0", "--cache", str(tmp_path / "cache"), "--json"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env={**os.environ, "OMP_NUM_THREADS": "1"})
    deadline = time.time() + 120
    while not (run / "tb").is_dir() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.5)
    time.sleep(4.0)  # a few updates
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err.decode()[-2000:]
    done = json.loads(out.decode().strip().splitlines()[-1])
    saved = torch.load(run / "checkpoint.pt", weights_only=False)
    assert saved["iteration"] == done["iteration"] > 0
