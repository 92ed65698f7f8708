"""Rollouts on Ray actors: the batch and the normalizer statistics equal in-process collection with the same
environments and seeds; training, checkpoint and resume with workers; Ray stays optional.

Ray 2.61 has no ``local_mode`` any more, so these tests start one real local Ray of 2 CPUs for the module
(each actor takes one; every test closes its actors so the next can start).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import subprocess
import sys
from functools import partial

import numpy as np
import pytest
import torch

from kinpoly.errors import KinpolyError
from kinpoly.rl.ray_workers import RayCollector, merge_batches, merge_stats
from kinpoly.rl.rollout import collect
from kinpoly.uhc.env import EnvConfig, VecImitationEnv
from kinpoly.uhc.observation import OBS_DIM
from kinpoly.uhc.train import PolicyConfig, Trainer, build_networks

from test_uhc_env import _swaying_clip
from test_uhc_train import _tiny_config

BATCH_KEYS = {"obs", "actions", "log_probs", "values", "advantages", "returns"}


@pytest.fixture(scope="module")
def ray_local():
    ray = pytest.importorskip("ray", reason="Ray is not installed: pip install 'kinpoly[ray]' to test the workers")
    ray.init(num_cpus=2, include_dashboard=False)
    yield ray
    ray.shutdown()


def test_merge_batches_gives_the_time_major_layout_of_one_env_of_all_envs():
    steps, sizes = 3, (2, 3)
    # value = 10 * step + global env index, as one vectorized env of 5 envs would lay it out
    parts, offset = [], 0
    for n in sizes:
        v = np.array([[10 * t + offset + i for i in range(n)] for t in range(steps)], dtype=np.float32)
        parts.append({"values": v.reshape(-1), "obs": np.repeat(v.reshape(-1, 1), 4, axis=1)})
        offset += n
    merged = merge_batches(parts, steps)
    expected = torch.tensor([10.0 * t + e for t in range(steps) for e in range(5)])
    assert torch.equal(merged["values"], expected)
    assert merged["obs"].shape == (15, 4) and torch.equal(merged["obs"][:, 2], expected)


def test_merge_stats_weights_samples_and_episodes():
    nan = float("nan")
    a = {"mean_reward": 1.0, "mean_episode_return": 2.0, "mean_episode_length": 4.0, "episodes": 1.0, "reward_jp": 0.5}
    b = {"mean_reward": 3.0, "mean_episode_return": nan, "mean_episode_length": nan, "episodes": 0.0, "reward_jp": 0.9}
    merged = merge_stats([a, b], [10, 30])
    assert list(merged) == list(a)
    assert merged == pytest.approx({"mean_reward": 2.5, "mean_episode_return": 2.0, "mean_episode_length": 4.0,
                                    "episodes": 1.0, "reward_jp": 0.8})
    assert np.isnan(merge_stats([b, b], [1, 1])["mean_episode_return"])


def test_ray_batches_and_normalizer_equal_in_process_collection_with_the_same_envs_and_seeds(ray_local):
    torch.set_num_threads(1)
    make_env = partial(VecImitationEnv, [_swaying_clip(40)], 3, EnvConfig(episode_len=4, nthread=1))
    policy, value, norm = build_networks(PolicyConfig(kind="mlp", mlp_hidden=(32, 32), value_hidden=(32, 32)))
    ref_policy, ref_value = copy.deepcopy((policy, value))  # one deep copy keeps the shared normalizer shared
    ref_norm = ref_policy.obs_norm
    # The in-process reference: actor w's environment and torch generator, seeded seed + w as the actor does.
    seed, n_steps = 7, 6
    envs, states, rng_states = [], [None, None], []
    for w in range(2):
        torch.manual_seed(seed + w)
        rng_states.append(torch.get_rng_state())
        envs.append(make_env(seed=seed + w))
    collector = RayCollector(make_env, policy, value, workers=2, seed=seed)
    try:
        for _ in range(2):
            batch, stats = collector.collect(policy, value, n_steps, obs_norm=norm)
            parts, part_stats = [], []
            for w, env in enumerate(envs):
                torch.set_rng_state(rng_states[w])
                b, s, states[w] = collect(env.step, lambda env=env: env.reset()[0], ref_policy, ref_value, n_steps,
                                          state=states[w])
                rng_states[w] = torch.get_rng_state()
                parts.append({k: v.numpy() for k, v in b.items()})
                part_stats.append(s)
            expected = merge_batches(parts, n_steps)
            ref_norm.update(expected["obs"])

            assert set(batch) == BATCH_KEYS and batch["obs"].shape == (n_steps * 6, OBS_DIM)
            for key in BATCH_KEYS:
                assert batch[key].dtype == torch.float32 and torch.equal(batch[key], expected[key]), key
            for name in ("mean", "var", "count"):
                assert torch.equal(getattr(norm, name), getattr(ref_norm, name)), name
            assert stats["episodes"] == sum(s["episodes"] for s in part_stats) > 0  # 4-frame episodes end
            assert 0.0 < stats["mean_reward"] <= 1.0 and 0.0 < stats["reward_jp"] <= 1.0
            # a learner step, mirrored on the reference: the next collection must use the new weights
            with torch.no_grad():
                for p, q in zip(policy.parameters(), ref_policy.parameters()):
                    p.add_(0.05)
                    q.add_(0.05)
        assert norm.count == 2 * n_steps * 6
    finally:
        collector.close()
        for env in envs:
            env.close()


def test_training_with_workers_checkpoints_and_resumes(ray_local, tmp_path):
    torch.set_num_threads(1)
    clips = [_swaying_clip(40)]
    in_process = Trainer(clips, tmp_path / "in_process", _tiny_config(1), progress=False)
    (row,) = in_process.train()
    in_process.close()

    run = tmp_path / "run"
    config = dataclasses.replace(_tiny_config(3), n_envs=2, workers=2)  # 2 x 2 envs x 8 steps = 32 samples
    first = Trainer(clips, run, config, progress=False)
    try:
        assert first.env is None and first.config.rollout_steps == 8
        history = first.train(iterations=2)  # start frames re-scored at iteration 2, forwarded to the actors
        for p in first.collector.call_envs(lambda env: env.refs.probabilities):
            np.testing.assert_array_equal(p, first.refs.probabilities)
    finally:
        first.close()
    assert [h["iteration"] for h in history] == [1, 2] and set(history[0]) == set(row)
    assert all(h["samples"] == row["samples"] == 32 and np.isfinite(h["policy_loss"]) for h in history)
    saved = json.loads((run / "config.json").read_text())
    assert saved["workers"] == 2 and saved["ray_address"] is None

    resumed = Trainer(clips, run, resume=True, progress=False)
    try:
        assert resumed.config == config and resumed.iteration == 2 and resumed.collector.workers == 2
        for k, v in resumed.norm.state_dict().items():
            assert torch.equal(v, first.norm.state_dict()[k]), k
        for p in resumed.collector.call_envs(lambda env: env.refs.probabilities):
            np.testing.assert_array_equal(p, first.refs.probabilities)
        assert [h["iteration"] for h in resumed.train()] == [3]
    finally:
        resumed.close()


def test_cli_train_with_workers_then_resume(ray_local, capsys, tmp_path, data_dir):
    from kinpoly.cli.main import main
    from kinpoly.motion.io import load_motion, save_motion

    folder = tmp_path / "data"
    for name in ("dataset-1_walk_happy_001", "dataset-1_bow_normal_001"):
        save_motion(load_motion(data_dir / "bandai" / "dataset-1" / f"{name}.bvh"), folder / f"{name}.npz",
                    fmt="clip")
    common = ["uhc", "train", "--data", str(folder), "--run", str(tmp_path / "run"), "--cache",
              str(tmp_path / "cache"), "--test", "happy", "--json"]
    assert main(common + ["--iterations", "1", "--envs", "2", "--batch", "16", "--threads", "1", "--policy", "mlp",
                          "--workers", "2"]) == 0
    first = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert first["iteration"] == 1 and first["workers"] == 2
    assert main(common + ["--resume", "--iterations", "2"]) == 0
    resumed = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert resumed["iteration"] == 2 and resumed["workers"] == 2


def test_workers_without_ray_is_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # makes `import ray` fail as if it were not installed
    with pytest.raises(KinpolyError, match=r"kinpoly\[ray\]"):
        Trainer([_swaying_clip(10)], tmp_path / "run", _tiny_config(1), progress=False, workers=2)


def test_importing_kinpoly_does_not_import_ray():
    code = ("import sys, kinpoly.cli.main, kinpoly.uhc.train, kinpoly.rl.ray_workers; "
            "assert 'ray' not in sys.modules, 'ray imported'")
    subprocess.run([sys.executable, "-c", code], check=True)
