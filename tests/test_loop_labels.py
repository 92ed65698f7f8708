"""The teacher's labels on the closed loop's states, and their place in the controller's distillation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from kinpoly.errors import KinpolyError
from kinpoly.estimate import estimate_sequence_inputs
from kinpoly.kin.networks import NetworkConfig
from kinpoly.kin.supervised import SLConfig, SupervisedTrainer
from kinpoly.loop_labels import LoopLabeller, _LabellingPath
from kinpoly.scene.objects import make_object
from kinpoly.sim.simulator import HumanoidSim, contact_physics
from kinpoly.uhc import fast as uhc_fast
from kinpoly.uhc.distill import Distiller
from kinpoly.uhc.env import RESIDUAL_SCALE
from kinpoly.uhc.expert import ComputedTorqueExpert, ExpertConfig
from kinpoly.uhc.train import build_networks

from test_kin_context import make_sequence
from test_uhc_env import _swaying_clip
from test_uhc_expert import _tiny


@pytest.fixture(scope="module")
def kin(tmp_path_factory):
    """A one-update kinematic policy run and two short sequences (a sit and a walk)."""
    torch.manual_seed(0)
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("loop")
    seqs = [make_sequence(12, seed=0), make_sequence(12, seed=1, with_object=False)]
    net = NetworkConfig(step_hidden=16, step_mlp=(16,), init_hidden=16, init_mlp=(16,), init_frames=5)
    SupervisedTrainer(seqs, root / "kin", SLConfig(window_min=6, window_max=8, batch_size=1, iterations=1,
                                                   network=net), progress=False).train()
    return root / "kin", seqs


def _student():
    torch.manual_seed(1)
    return build_networks(_tiny(1).policy)[0]


def test_a_labelled_step_records_the_teachers_action_and_executes_the_students():
    seq = make_sequence(12, seed=0)  # a chair 2 m ahead
    inputs = estimate_sequence_inputs(seq)
    pose = inputs["object_pose"][0]
    chair = make_object(inputs["object_class"], pos=pose[:3], quat=pose[3:])
    sim = HumanoidSim(objects=(chair,))
    sim.reset(seq.qpos[0])
    student = _student()
    path = _LabellingPath(ExpertConfig(), noise=0.0, rng=np.random.default_rng(0))
    path.student = uhc_fast.controller_mean(student)
    path.start(sim)
    q, target = sim.qpos, seq.qpos[1]
    target_vel = path.velocity(seq.qpos[0], target)
    sim_fk, kin_fk = (sim.body_positions(), sim.body_quaternions()), path.fk(target)
    pd, residual = path.control(None, q, sim.qvel, target, target_vel, sim_fk, kin_fk, sim.scene_qpos)
    # the label: the teacher planning with the chair, in action units
    teacher = ComputedTorqueExpert(ExpertConfig(), (chair,)).action(q, sim.qvel, target, target_vel, sim.scene_qpos)[0]
    np.testing.assert_allclose(path.labels[0][:69], teacher[:69])
    np.testing.assert_allclose(path.labels[0][69:] * RESIDUAL_SCALE, teacher[69:])
    obs = uhc_fast.observation(q, sim.qvel, target, sim_fk, kin_fk)
    np.testing.assert_allclose(path.obs[0], obs)
    # what is executed: the student's mean on that observation, not the teacher's action
    mean = student.mean(torch.as_tensor(obs[None], dtype=torch.float32))[0].detach().double().numpy()
    np.testing.assert_allclose(pd, target[7:] + mean[:69], atol=1e-5)
    np.testing.assert_allclose(residual, mean[69:] * RESIDUAL_SCALE, atol=1e-3)
    assert not np.allclose(pd, target[7:] + teacher[:69], atol=1e-3)
    # a loop whose body's contacts start 4 mm out: its teacher plans with that margin
    sim = HumanoidSim(objects=(chair,), config=contact_physics(None, 0.004))
    path.start(sim)
    assert path.teacher.config.body_margin == 0.004


def test_the_labeller_runs_sequences_one_after_another_and_labels_every_simulated_frame(kin):
    run, seqs = kin
    labeller = LoopLabeller(seqs, run, noise=0.1, seed=0)
    student = _student()
    obs, labels, stats = labeller.collect(student, 10)
    # pi_init takes 5 frames, then every frame up to the newest is simulated and labelled
    assert len(obs) == len(labels) >= 10 and obs.shape[1] == 640 and labels.shape[1] == 75
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(labels))
    assert stats["loop_episodes"] == 1 and stats["loop_resets_per_1000"] >= 0
    obs2, _, stats = labeller.collect(student, 30)  # the episode carries over, then new ones start
    assert len(obs2) >= 30 and stats["loop_episodes"] >= 3
    with pytest.raises(KinpolyError, match="at least one"):
        LoopLabeller([], run)


def test_distillation_adds_the_loop_labels_to_its_buffer(kin, tmp_path):
    run, seqs = kin
    cfg = dataclasses.replace(_tiny(1), loop_frames=8, loop_scenes="(given)", loop_kin=str(run))
    clips = [_swaying_clip(40)]
    with pytest.raises(KinpolyError, match="loop_frames needs"):
        Distiller(clips, tmp_path / "none", cfg, progress=False)
    distiller = Distiller(clips, tmp_path / "a", cfg, progress=False, loop=LoopLabeller(seqs, run, seed=0))
    history = distiller.train()
    distiller.close()
    loop = history[0]["loop_samples"]
    assert loop >= 8 and history[0]["samples"] == 4 * cfg.steps_per_iteration + loop
    assert distiller.buffer.filled == 4 * cfg.steps_per_iteration + loop


def test_the_loop_limits_the_residual_as_the_teacher_plans_it(kin, tmp_path):
    from kinpoly.cli.main import _loop_labeller
    from kinpoly.scene.sequence import save_sequence
    from kinpoly.uhc.distill import distill_config_from_dict

    run, seqs = kin
    save_sequence(seqs[1], tmp_path / "walk.npz")
    cfg = dataclasses.replace(_tiny(1), loop_frames=8, loop_scenes=str(tmp_path), loop_kin=str(run),
                              expert=ExpertConfig(residual_down=0.0))
    saved = dataclasses.asdict(cfg)
    for down in (0.0, None):
        if down is None:
            del saved["expert"]["residual_down"]  # a run saved before the option: the paper's residual
        labeller = _loop_labeller(distill_config_from_dict(saved))
        assert labeller.config.residual_down == down and labeller.path.expert.residual_down == down


def test_a_distillation_records_its_loop_and_a_resumed_one_keeps_it(kin, tmp_path):
    from kinpoly.cli.main import _loop_labeller, _saved_distill_config, main
    from kinpoly.estimate import DEFAULT_CONTACT_MARGIN
    from kinpoly.motion.io import save_motion
    from kinpoly.scene.sequence import save_sequence

    run, seqs = kin
    save_sequence(seqs[1], tmp_path / "scenes" / "walk.npz")
    save_motion(_swaying_clip(40), tmp_path / "data" / "dataset-1_sway_normal_001.npz", fmt="clip")
    save_motion(_swaying_clip(30), tmp_path / "data" / "dataset-1_sway_happy_001.npz", fmt="clip")
    out = tmp_path / "run"
    assert main(["uhc", "distill", "--data", str(tmp_path / "data"), "--run", str(out), "--test", "happy",
                 "--cache", str(tmp_path / "cache"), "--iterations", "1", "--envs", "2", "--threads", "1",
                 "--policy", "mlp", "--loop-scenes", str(tmp_path / "scenes"), "--loop-kin", str(run),
                 "--loop-frames", "4", "--json"]) == 0
    saved = _saved_distill_config(out)
    assert saved.loop_estimate["contact_margin"] == DEFAULT_CONTACT_MARGIN
    assert saved.loop_estimate["residual_down"] == saved.expert.residual_down == 0.0
    # the recorded loop, not estimate's defaults of the day, is the one a resumed run labels
    changed = dataclasses.replace(saved, loop_estimate={**saved.loop_estimate, "contact_margin": 0.002})
    assert _loop_labeller(changed).config.contact_margin == 0.002
    assert _loop_labeller(dataclasses.replace(saved, loop_estimate=None)).config.contact_margin == DEFAULT_CONTACT_MARGIN
    assert main(["uhc", "distill", "--data", str(tmp_path / "data"), "--run", str(out), "--test", "happy",
                 "--cache", str(tmp_path / "cache"), "--resume", "--iterations", "2", "--json"]) == 0
    assert _saved_distill_config(out).loop_estimate == saved.loop_estimate
