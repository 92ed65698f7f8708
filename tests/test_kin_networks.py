"""pi_init and pi_step (kin/networks.py): paper sizes, shapes, the fixed-std Gaussian API, what the
untrained networks output, bad inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from test_kin_context import make_sequence

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import rest_qpos
from kinpoly.kin.context import CONTEXT_DIM, INIT_CONTEXT_DIM, context, object_static
from kinpoly.kin.integrate import ACTION_DIM, t_finite
from kinpoly.kin.networks import (INIT_OUTPUT_DIM, InitPolicy, NetworkConfig, StepPolicy, build_policies,
                                  decode_init_output)

torch.set_num_threads(1)
TINY = NetworkConfig(step_hidden=16, step_mlp=(16,), init_hidden=8, init_mlp=(8,), init_frames=5)


def _seq_tensors(seq, frames=None):
    f = slice(None, frames)
    static = object_static(seq.object_class, seq.object_size if seq.object_class else None)
    f32 = lambda a: torch.tensor(a, dtype=torch.float32)  # noqa: E731
    return f32(seq.qpos[f]), f32(seq.head_pose_input[f]), f32(seq.object_pose_input[f]), f32(static[None])


def test_defaults_are_the_paper_sizes():
    cfg = NetworkConfig()
    assert (cfg.step_hidden, cfg.step_mlp, cfg.std, cfg.activation) == (1024, (1024, 512, 256), 0.04, "relu")
    init, step = build_policies(cfg)
    assert step.hidden_size == 1024 and step.gru.input_size == CONTEXT_DIM
    widths = [m.out_features for m in step.head if isinstance(m, torch.nn.Linear)]
    assert widths == [1024, 512, 256, ACTION_DIM]
    assert all(isinstance(m, torch.nn.ReLU) for m in step.head if not isinstance(m, torch.nn.Linear))
    assert torch.all(step.std == 0.04) and not any(p is step.std for p in step.parameters())
    assert init.gru.input_size == INIT_CONTEXT_DIM and init.head[-1].out_features == INIT_OUTPUT_DIM == 147


def test_step_policy_shapes_and_gaussian_api():
    torch.manual_seed(0)
    _, step = build_policies(TINY)
    c = torch.randn(5, CONTEXT_DIM)
    h0 = step.initial_hidden(5)
    assert h0.shape == (5, 16) and torch.all(h0 == 0)
    mean, h1 = step.mean(c, h0)
    assert mean.shape == (5, ACTION_DIM) and h1.shape == (5, 16) and not torch.allclose(h1, h0)
    action, logp, h2 = step.act(c, h0)
    torch.testing.assert_close(h2, h1)
    want = torch.distributions.Normal(mean, 0.04).log_prob(action).sum(-1)
    torch.testing.assert_close(logp, want)
    torch.testing.assert_close(step.log_prob(c, action, h0)[0], want)
    assert 0.01 < (action - mean).std().item() < 0.07  # samples spread by the fixed std
    det, _, _ = step.act(c, h0, deterministic=True)
    torch.testing.assert_close(det, mean)
    assert step.entropy().item() == pytest.approx(ACTION_DIM * (0.5 * math.log(2 * math.pi * math.e) + math.log(0.04)),
                                                  rel=1e-6)
    # the recurrent state carries history: the same context after another one gives another action
    other, _ = step.mean(c, step.mean(torch.randn(5, CONTEXT_DIM), h0)[1])
    assert not torch.allclose(other, mean)


def test_untrained_networks_start_near_rest_and_hold_the_pose():
    torch.manual_seed(1)
    init, step = build_policies(TINY)
    seq = make_sequence(10, seed=2)
    q, cam, obj, static = _seq_tensors(seq)
    # the untrained pi_step's action is small: T_finite of it barely moves the pose
    c = context(q[:-1], cam[:-1], cam[1:], obj[1:], static.expand(9, -1))
    mean, _ = step.mean(c, step.initial_hidden(9))
    moved = t_finite(q[:-1], mean) - q[:-1]
    assert moved.abs().max() < 0.05
    # zero pi_init output: the rest pose with its root at the first camera, facing the camera's heading
    zero = decode_init_output(torch.zeros(1, INIT_OUTPUT_DIM), cam[:1])
    np.testing.assert_allclose(zero[0, :3].numpy(), cam[0, :3].numpy(), atol=1e-6)
    np.testing.assert_allclose(zero[0, 7:].numpy(), rest_qpos()[7:], atol=1e-6)
    np.testing.assert_allclose(zero[0, 3:7].numpy(), rot.yaw_quat(cam[0, 3:7]).numpy(), atol=1e-6)
    first = init.qpos(cam[None], obj[None], static)
    assert first.shape == (1, 76) and (first - zero).abs().max() < 0.2


def test_init_policy_reads_only_its_first_frames():
    torch.manual_seed(2)
    init, _ = build_policies(TINY)
    _, cam, obj, static = _seq_tensors(make_sequence(12, seed=3))
    a = init.qpos(cam[None], obj[None], static)
    cam2 = cam.clone()
    cam2[6:, :3] += 1.0  # after the 5 frames it reads
    torch.testing.assert_close(init.qpos(cam2[None], obj[None], static), a)
    cam2[2, :3] += 0.5
    assert not torch.allclose(init.qpos(cam2[None], obj[None], static), a)


def test_decode_init_output_is_rotation_consistent():
    # a turned first camera turns the decoded pose with it, about the camera
    out = torch.randn(1, INIT_OUTPUT_DIM, dtype=torch.float64) * 0.3
    cam = torch.tensor([[1.0, 2.0, 1.6, 1.0, 0.0, 0.0, 0.0]], dtype=torch.float64)
    turn = rot.quat_from_yaw(torch.tensor(0.7, dtype=torch.float64))
    cam_turned = cam.clone()
    cam_turned[:, 3:] = rot.quat_mul(turn, cam[:, 3:])
    a, b = decode_init_output(out, cam), decode_init_output(out, cam_turned)
    torch.testing.assert_close(b[:, :3] - cam[:, :3], rot.quat_apply(turn, a[:, :3] - cam[:, :3]))
    assert rot.quat_angle_between(b[:, 3:7], rot.quat_mul(turn, a[:, 3:7])).item() < 1e-9
    torch.testing.assert_close(b[:, 7:], a[:, 7:])


def test_bad_inputs_are_kinpoly_errors():
    init, step = build_policies(TINY)
    with pytest.raises(KinpolyError, match=r"context must have shape \(B, 107\)"):
        step.mean(torch.zeros(2, 100), step.initial_hidden(2))
    with pytest.raises(KinpolyError, match="start a sequence with initial_hidden"):
        step.mean(torch.zeros(2, CONTEXT_DIM), torch.zeros(3, 16))
    with pytest.raises(KinpolyError, match=r"features must have shape \(B, K, 33\)"):
        init(torch.zeros(2, 33))
    with pytest.raises(KinpolyError, match="unknown activation 'gelu'"):
        build_policies(NetworkConfig(activation="gelu"))
    with pytest.raises(KinpolyError, match="at least 2 frames"):
        InitPolicy(frames=1)
    with pytest.raises(KinpolyError, match=r"output must have shape \(B, 147\)"):
        decode_init_output(torch.zeros(1, 140), torch.zeros(1, 7))
    assert isinstance(step, StepPolicy)
