"""Imitation in the egocentric sequences' scenes, the teacher planning with the objects where they are,
and DAgger over clips and scenes together."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from kinpoly.humanoid.fk import rest_qpos
from kinpoly.scene.camera import head_camera_pose
from kinpoly.scene.objects import STEP_BOX_HALF
from kinpoly.scene.sequence import EgoSequence
from kinpoly.sim.simulator import HumanoidSim
from kinpoly.uhc.distill import Distiller, validation_sequences
from kinpoly.uhc.env import RESIDUAL_SCALE, EnvConfig
from kinpoly.uhc.expert import ComputedTorqueExpert
from kinpoly.uhc.scene_env import SceneImitationEnv

from test_uhc_env import _swaying_clip
from test_uhc_expert import _tiny

BOX_TOP = 2 * STEP_BOX_HALF[2]


def _standing_on_box(frames: int = 40, box_x: float = 0.0) -> EgoSequence:
    """The rest pose standing still on a step box (the box under the feet, its top at 0.34 m)."""
    q = np.repeat(rest_qpos()[None], frames, axis=0)
    q[:, 2] += BOX_TOP
    box = np.repeat(np.array([[box_x, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]]), frames, axis=0)
    return EgoSequence(name="on-box", action="step", qpos=q, head_pose=head_camera_pose(q),
                       object_class="step_box", object_pose=box, meta={"synthetic": True})


def _loco(frames: int = 40) -> EgoSequence:
    clip = _swaying_clip(frames)
    return EgoSequence(name="sway", action="loco", qpos=clip.qpos, head_pose=head_camera_pose(clip.qpos))


def test_scene_envs_simulate_each_sequence_with_its_object():
    env = SceneImitationEnv([_standing_on_box(), _loco()], n=4, config=EnvConfig(episode_len=20), seed=0)
    obs, _ = env.reset()
    assert obs.shape == (4, 640)
    for i, k in enumerate(env.sequence_index()):
        sim = env.sim.sims[i]
        if env.sequences[k].action == "step":
            assert sim.layout.object_names and np.allclose(sim.object_positions()[0], [0.0, 0.0, 0.0])
            assert env.experts[i] is not env._plain_expert
        else:
            assert not sim.layout.object_names and env.experts[i] is env._plain_expert
        assert np.allclose(sim.qpos, env.sequences[k].qpos[env.frame[i] - env.refs.clip_start[k]])
    for _ in range(25):  # past the episode length: environments restart in their scenes
        obs, reward, terminated, truncated, _ = env.step(env.expert_action())
        assert obs.shape == (4, 640) and np.all(np.isfinite(obs)) and reward.shape == (4,)
    env.close()


def test_the_teacher_standing_on_the_box_is_carried_by_it_not_by_the_residual():
    env = SceneImitationEnv([_standing_on_box()], n=2, config=EnvConfig(episode_len=30), seed=0)
    env.reset()
    for _ in range(10):
        obs, _, terminated, _, info = env.step(env.expert_action())
        assert not terminated.any()
    assert info["joint_deviation"].max() < 0.05
    residual = env.expert_action()[:, 69:72] * RESIDUAL_SCALE[:3]
    assert np.linalg.norm(residual, axis=1).max() < 150.0  # body weight is about 700 N
    env.close()


def test_the_teacher_plans_with_the_objects_current_pose():
    seq = _standing_on_box()
    obj = seq.scene_object()
    sim = HumanoidSim(objects=(obj,))
    sim.reset(seq.qpos[0])
    expert = ComputedTorqueExpert(objects=(obj,))
    args = (sim.qpos, sim.qvel, seq.qpos[1], np.zeros(75))
    on_box = expert.action(*args, sim.scene_qpos[None])
    moved = sim.scene_qpos
    moved[0] += 3.0  # the box 3 m away: nothing under the feet
    in_air = expert.action(*args, moved[None])
    assert np.linalg.norm(on_box[0, 69:72]) < 150.0 < 500.0 < np.linalg.norm(in_air[0, 69:72])
    with pytest.raises(Exception, match="scene_qpos"):
        expert.action(*args, np.zeros((1, 3)))


def test_validation_sequences_spread_over_the_actions():
    seqs = [_standing_on_box() for _ in range(3)] + [_loco() for _ in range(3)]
    for i, s in enumerate(seqs):
        s.name = f"{s.action}{i}"
    picked = validation_sequences(seqs, 4, seed=0)
    assert [s.action for s in picked].count("step") == 2 and [s.action for s in picked].count("loco") == 2
    assert validation_sequences(seqs, 4, seed=0) == picked
    assert len(validation_sequences(seqs, 10, seed=0)) == 6


def test_distill_over_clips_and_scenes_from_an_initial_controller(tmp_path):
    torch.set_num_threads(1)
    clips = [_swaying_clip(40)]
    first = Distiller(clips, tmp_path / "a", _tiny(1), progress=False)
    first.train()
    first.close()
    cfg = _tiny(2)
    cfg.scene_envs, cfg.validation_scenes, cfg.validate_every = 2, 2, 2
    run = Distiller(clips, tmp_path / "b", cfg, progress=False, scenes=[_standing_on_box(), _loco()],
                    init=tmp_path / "a")
    for k, v in first.policy.state_dict().items():
        assert torch.equal(run.policy.state_dict()[k], v)
    history = run.train()
    run.close()
    assert history[0]["samples"] == (4 + 2) * cfg.steps_per_iteration
    assert {"scene_mean_reward", "scene_student_terminations_per_1000"} <= set(history[0])
    assert 0.0 <= history[-1]["val_scene_success_rate"] <= 1.0
    assert (tmp_path / "b" / "best.pt").is_file()
