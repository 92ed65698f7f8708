"""T_finite (kin/integrate.py): inverse-then-forward round trip, agreement with finite differences of
the motion (MotionClip.qvel) and of the function itself (gradcheck), zero action, bad inputs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import random_qpos
from test_kin_context import walk_clip

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import forward_kinematics
from kinpoly.kin.integrate import (ACTION_DIM, IDENTITY_6D, JOINT_ROT, ROOT_ANGVEL, ROOT_LINVEL, keep_root_momentum,
                                   split_action, t_finite, t_finite_inverse)
from kinpoly.scene.sequence import load_sequence, sequence_files

torch.set_num_threads(1)
EGO = Path("/work/ego_v1")
DT = 1.0 / 30.0


def _t(a) -> torch.Tensor:
    return torch.tensor(np.asarray(a, dtype=np.float64))


def test_layout():
    assert ACTION_DIM == 144
    assert (ROOT_ANGVEL, ROOT_LINVEL, JOINT_ROT) == (slice(0, 3), slice(3, 6), slice(6, 144))
    omega, v, delta = split_action(torch.zeros(2, ACTION_DIM))
    assert omega.shape == v.shape == (2, 3) and delta.shape == (2, 23, 3, 3)
    np.testing.assert_allclose(delta.numpy(), np.broadcast_to(np.eye(3), (2, 23, 3, 3)), atol=1e-12)
    assert IDENTITY_6D == (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)


def test_round_trip_on_consecutive_frames_of_a_motion():
    q = _t(walk_clip(60, seed=4).qpos)
    action = t_finite_inverse(q[:-1], q[1:])
    back = t_finite(q[:-1], action)
    np.testing.assert_allclose(back.numpy(), q[1:].numpy(), atol=1e-9)
    # integrating the ground-truth actions from the first pose alone reproduces the whole motion
    pose = q[:1]
    for t in range(len(q) - 1):
        pose = t_finite(pose, action[t:t + 1])
    np.testing.assert_allclose(pose.numpy(), q[-1:].numpy(), atol=1e-9)


def test_round_trip_on_unrelated_poses():
    # random poses far apart (root turns below pi per step, hinges in the canonical Euler ranges)
    rng = np.random.default_rng(0)
    q0, q1 = _t(random_qpos(rng, 64)), _t(random_qpos(rng, 64))
    turn = rot.quat_angle_between(q0[:, 3:7], q1[:, 3:7])
    keep = turn < math.pi - 1e-3
    back = t_finite(q0[keep], t_finite_inverse(q0[keep], q1[keep]))
    np.testing.assert_allclose(back.numpy(), q1[keep].numpy(), atol=1e-8)
    pos, _ = forward_kinematics(back)
    np.testing.assert_allclose(pos.numpy(), forward_kinematics(q1[keep])[0].numpy(), atol=1e-8)
    # and the other way: an action's next pose gives that action back
    action = torch.tensor(rng.normal(scale=0.3, size=(16, ACTION_DIM)))
    start = _t(walk_clip(16, seed=1).qpos)
    again = t_finite_inverse(start, t_finite(start, action))
    # the 6D is not unique (Gram-Schmidt normalizes), the rotation it stands for is
    _, _, d_in = split_action(action)
    _, _, d_out = split_action(again)
    np.testing.assert_allclose(again[:, :6].numpy(), action[:, :6].numpy(), atol=1e-9)
    np.testing.assert_allclose(d_out.numpy(), d_in.numpy(), atol=1e-8)


def test_velocities_are_the_finite_differences_of_the_motion():
    clip = walk_clip(30, seed=2, speed=1.4, turn=0.8)
    q = _t(clip.qpos)
    action = t_finite_inverse(q[:-1], q[1:]).numpy()
    qvel = clip.qvel()[:-1]  # forward differences: root linear (world), angular (root frame), hinges
    heading = rot.yaw_quat(clip.qpos[:-1, 3:7])
    np.testing.assert_allclose(action[:, ROOT_LINVEL], rot.quat_apply_inverse(heading, qvel[:, :3]), atol=1e-9)
    omega_world = rot.quat_apply(clip.qpos[:-1, 3:7], qvel[:, 3:6])
    np.testing.assert_allclose(action[:, ROOT_ANGVEL], rot.quat_apply_inverse(heading, omega_world), atol=1e-9)
    # a walk at 1.4 m/s: forward in the heading frame, about 1.4 m/s, turning about +z at 0.8 rad/s
    assert np.all(np.abs(np.linalg.norm(action[:, ROOT_LINVEL][:, :2], axis=1) - 1.4) < 0.05)
    assert np.all(action[:, 3] > 1.3)
    assert abs(np.mean(action[:, 2]) - 0.8) < 0.05


def test_constant_action_integrates_like_its_velocities():
    q = _t(walk_clip(1, seed=5).qpos)
    action = torch.zeros(1, ACTION_DIM, dtype=torch.float64)
    action[0, ROOT_ANGVEL] = torch.tensor([0.0, 0.0, 0.9])
    action[0, ROOT_LINVEL] = torch.tensor([1.2, 0.1, 0.0])
    poses = [q]
    for _ in range(30):
        poses.append(t_finite(poses[-1], action))
    qs = torch.cat(poses).numpy()
    # the heading turns by omega_z dt per frame, the speed is |v|, the height stays
    yaw = rot.quat_yaw(qs[:, 3:7])
    np.testing.assert_allclose(rot.wrap_angle(np.diff(yaw)), 0.9 * DT, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(np.diff(qs[:, :3], axis=0), axis=1), np.hypot(1.2, 0.1) * DT,
                               atol=1e-12)
    np.testing.assert_allclose(qs[:, 2], qs[0, 2], atol=1e-12)
    np.testing.assert_allclose(qs[:, 7:], np.broadcast_to(qs[0, 7:], qs[:, 7:].shape), atol=1e-9)
    # v is in the heading frame: every step heads atan2(0.1, 1.2) left of the heading it starts from
    direction = np.arctan2(np.diff(qs[:, 1]), np.diff(qs[:, 0]))
    np.testing.assert_allclose(rot.wrap_angle(direction - yaw[:-1]), math.atan2(0.1, 1.2), atol=1e-7)


def test_zero_action_keeps_the_pose():
    q = _t(walk_clip(8, seed=3).qpos)
    np.testing.assert_allclose(t_finite(q, torch.zeros(8, ACTION_DIM, dtype=torch.float64)).numpy(), q.numpy(),
                               atol=1e-12)


def test_gradients_match_finite_differences():
    q = _t(walk_clip(3, seed=6).qpos)
    q1 = _t(walk_clip(4, seed=6).qpos[1:])
    action = t_finite_inverse(q, q1).detach().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda a: t_finite(q, a), (action,), eps=1e-6, atol=1e-5)
    qg = q.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: t_finite(x, action.detach()), (qg,), eps=1e-6, atol=1e-5)
    assert torch.autograd.gradcheck(lambda x: t_finite_inverse(q, x), (q1.clone().requires_grad_(True),),
                                    eps=1e-6, atol=1e-5)


def test_keeping_root_momentum_mixes_only_the_horizontal_root_step():
    rng = np.random.default_rng(5)
    q_from, q_next = random_qpos(rng, 3), random_qpos(rng, 3)
    v = rng.normal(size=(3, 75))
    same = keep_root_momentum(q_next, q_from, v, 0.0)
    assert same is not q_next and np.array_equal(same, q_next)  # share 0: the paper's target, a copy
    all_sim = keep_root_momentum(q_next, q_from, v, 1.0, dt=0.1)
    np.testing.assert_allclose(all_sim[:, :2], q_from[:, :2] + 0.1 * v[:, :2])  # the body's own velocity
    half = keep_root_momentum(torch.as_tensor(q_next), torch.as_tensor(q_from), torch.as_tensor(v), 0.5, dt=0.1)
    np.testing.assert_allclose(half[:, :2].numpy(), 0.5 * (q_next[:, :2] + all_sim[:, :2]))
    np.testing.assert_array_equal(half[:, 2:].numpy(), q_next[:, 2:])  # height, orientation, joints untouched
    with pytest.raises(KinpolyError, match="in \\[0, 1\\]"):
        keep_root_momentum(q_next, q_from, v, 1.5)


def test_bad_inputs_are_kinpoly_errors():
    q = _t(walk_clip(2).qpos)
    with pytest.raises(KinpolyError, match=r"action must have shape \(B, 144\)"):
        t_finite(q, torch.zeros(2, 75, dtype=torch.float64))
    with pytest.raises(KinpolyError, match="different batch sizes"):
        t_finite(q, torch.zeros(3, ACTION_DIM, dtype=torch.float64))
    with pytest.raises(KinpolyError, match=r"qpos_next must have shape \(B, 76\)"):
        t_finite_inverse(q, q[:, :70])
    with pytest.raises(KinpolyError, match=r"qpos must have shape \(B, 76\)"):
        t_finite(q[0], torch.zeros(1, ACTION_DIM))


@pytest.mark.skipif(not EGO.is_dir(), reason="/work/ego_v1 not found")
def test_round_trip_on_the_egocentric_dataset():
    for f in sequence_files(EGO / "test")[::10]:
        q = _t(load_sequence(f).qpos)
        back = t_finite(q[:-1], t_finite_inverse(q[:-1], q[1:]))
        np.testing.assert_allclose(back.numpy(), q[1:].numpy(), atol=1e-6, err_msg=str(f))
        q32 = q.float()
        back32 = t_finite(q32[:-1], t_finite_inverse(q32[:-1], q32[1:]))
        assert (back32 - q32[1:]).abs().max() < 1e-4, f
