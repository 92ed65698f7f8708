"""The controller's imitation environment: Gymnasium API, episode rules, start-frame sampling."""

from __future__ import annotations

import warnings

import gymnasium as gym
from gymnasium.utils.env_checker import check_env
import numpy as np
import pytest

from kinpoly.errors import KinpolyError
from kinpoly.humanoid.fk import rest_qpos
from kinpoly.motion.clip import MotionClip
from kinpoly.uhc.env import ACT_DIM, EnvConfig, ImitationEnv, ReferenceMotions, VecImitationEnv
from kinpoly.uhc.observation import OBS_DIM


def _swaying_clip(frames: int, amplitude: float = 0.2) -> MotionClip:
    """A standing clip whose arms swing slowly (a motion PD can follow)."""
    q = np.repeat(rest_qpos()[None], frames, axis=0)
    q[:, 7 + 3 * 15] = amplitude * np.sin(np.linspace(0, 2 * np.pi, frames))  # L_Shoulder first hinge
    return MotionClip(q)


def test_gymnasium_env_checker_and_registration():
    clips = [_swaying_clip(40)]
    env = ImitationEnv(clips)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # unbounded Box spaces are intended
        check_env(env, skip_render_check=True)
    made = gym.make("kinpoly/UHCImitation-v0", clips=clips)
    obs, _ = made.reset(seed=0)
    assert obs.shape == (OBS_DIM,)
    obs, reward, terminated, truncated, info = made.step(np.zeros(ACT_DIM))
    assert 0.0 < reward <= 1.0 and set(info["reward_terms"]) == {"jr", "jp", "jv", "res"}
    made.close()


def test_vector_env_shapes_and_high_reward_for_a_followable_motion():
    env = VecImitationEnv([_swaying_clip(60)], n=4, config=EnvConfig(nthread=1))
    obs, _ = env.reset(seed=1)
    assert obs.shape == (4, OBS_DIM)
    rewards = []
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(np.zeros((4, ACT_DIM)))
        assert reward.shape == terminated.shape == truncated.shape == (4,)
        rewards.append(reward)
    # standing with zero residual: the PD holds the pose for these few steps, so the imitation is good
    assert np.mean(rewards[0]) > 0.8
    with pytest.raises(KinpolyError, match="action"):
        env.step(np.zeros((3, ACT_DIM)))
    env.close()


def test_episodes_truncate_at_the_clip_end_and_return_final_observations():
    env = VecImitationEnv([_swaying_clip(4)], n=3, config=EnvConfig(nthread=1))
    env.reset(seed=2)
    seen_truncation = False
    for _ in range(4):
        _, _, terminated, truncated, info = env.step(np.zeros((3, ACT_DIM)))
        assert not np.any(terminated)
        if np.any(truncated):
            seen_truncation = True
            assert info["final_obs"].shape == (3, OBS_DIM)
            assert np.all(np.isfinite(info["final_obs"]))
    assert seen_truncation  # a 4-frame clip has at most 3 steps to imitate
    assert np.all(env.steps <= 3)
    env.close()


def test_large_residual_torques_end_the_episode_by_deviation():
    env = VecImitationEnv([_swaying_clip(200)], n=2, config=EnvConfig(nthread=1))
    env.reset(seed=3)
    action = np.zeros((2, ACT_DIM))
    action[:, 69:72] = 6.0  # 600 N sideways on the root: it is thrown off the reference
    ended = np.zeros(2, dtype=bool)
    for _ in range(30):
        _, _, terminated, _, info = env.step(action)
        ended |= terminated
    assert ended.all()
    env.close()


def test_start_frames_follow_exp_minus_value_over_tau():
    refs = ReferenceMotions([_swaying_clip(5), _swaying_clip(3)], tau=2.0)
    assert len(refs.start_frames) == 4 + 2  # every frame but each clip's last
    values = np.array([0.0, 10.0, 10.0, 10.0, 10.0, 10.0])
    refs.set_values(values)
    expected = np.exp(-values / 2.0) / np.exp(-values / 2.0).sum()
    np.testing.assert_allclose(refs.probabilities, expected)
    starts = refs.sample_starts(np.random.default_rng(0), 4000)
    assert abs(np.mean(starts == refs.start_frames[0]) - expected[0]) < 0.03
    with pytest.raises(KinpolyError):
        refs.set_values(np.zeros(3))


def test_cached_reference_fk_gives_the_observation_and_reward_computed_from_scratch():
    """The env runs FK once per step (reference FK precomputed): same numbers as the plain functions."""
    import torch

    from kinpoly.uhc.env import RESIDUAL_SCALE
    from kinpoly.uhc.observation import observation
    from kinpoly.uhc.reward import imitation_reward

    env = VecImitationEnv([_swaying_clip(50), _swaying_clip(30, amplitude=0.4)], 6, EnvConfig(nthread=1))
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(35):  # long enough for some episodes to end and restart
        a = rng.normal(0, 0.1, (6, ACT_DIM))
        frame = env.frame + 1
        obs, reward, term, trunc, info = env.step(a)
        t = lambda x: torch.as_tensor(x)  # noqa: E731
        ref_r, _ = imitation_reward(t(env._qpos), t(env._qvel), t(env.refs.qpos[frame]), t(env.refs.qvel[frame]),
                                    t(a[:, 69:] * RESIDUAL_SCALE))
        keep = ~(term | trunc)
        np.testing.assert_allclose(reward[keep], ref_r.numpy()[keep], atol=1e-12)
        ref_obs = observation(t(env._qpos), t(env._qvel), t(env.refs.qpos[env.frame + 1])).numpy()
        np.testing.assert_allclose(obs, ref_obs, atol=1e-9)
    env.close()


def test_tip_pelvis_turns_the_pelvis_alone_and_keeps_the_feet_height():
    import torch

    from kinpoly.geometry import rotations as rot
    from kinpoly.humanoid.fk import forward_kinematics_np, lowest_point
    from kinpoly.humanoid.perturb import random_tilts, tip_pelvis

    rng = np.random.default_rng(3)
    q = np.repeat(rest_qpos()[None], 5, axis=0)
    q[:, 7:] = rng.normal(0.0, 0.3, (5, 69))
    aa = random_tilts(rng, 5, 40.0)
    assert np.allclose(aa[:, 2], 0.0) and np.all(np.degrees(np.linalg.norm(aa, axis=1)) <= 40.0)
    tipped = tip_pelvis(q, aa)
    _, before = forward_kinematics_np(q)
    _, after = forward_kinematics_np(tipped)
    np.testing.assert_allclose(after[:, 1:], before[:, 1:], atol=1e-9)  # every other body's orientation
    angle = rot.quat_angle_between(torch.as_tensor(q[:, 3:7]), torch.as_tensor(tipped[:, 3:7])).numpy()
    np.testing.assert_allclose(angle, np.linalg.norm(aa, axis=1), atol=1e-9)
    np.testing.assert_allclose(lowest_point(tipped), lowest_point(q), atol=1e-9)
    with pytest.raises(ValueError, match="axis_angle"):
        tip_pelvis(q, aa[:3])


def test_tipped_starts_begin_off_the_reference_with_consistent_fk():
    import torch

    from kinpoly.geometry import rotations as rot
    from kinpoly.humanoid.fk import forward_kinematics

    env = VecImitationEnv([_swaying_clip(60)], 8, EnvConfig(nthread=1, tip_fraction=0.5, tip_max_deg=30.0))
    env.reset(seed=4)
    ref = env.refs.qpos[env.frame]
    angle = np.degrees(rot.quat_angle_between(torch.as_tensor(ref[:, 3:7]), torch.as_tensor(env._qpos[:, 3:7])).numpy())
    assert np.all(angle <= 30.0 + 1e-6) and 0 < np.sum(angle > 1e-6) < 8  # some tipped, some not
    np.testing.assert_allclose(env._fk[0].numpy(), forward_kinematics(torch.as_tensor(env._qpos))[0].numpy(), atol=1e-9)
    np.testing.assert_allclose(env.sim.qpos, env._qpos, atol=1e-12)  # the simulators start there
    env.close()
    with pytest.raises(KinpolyError, match="tip_fraction"):
        EnvConfig(tip_fraction=1.5)
