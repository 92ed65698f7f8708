"""Kinematic-policy context T_AC (kin/context.py): shapes, a slow per-sample reference, invariance to
rotating the scene about z and translating it, the no-object case, gradients, bad inputs.

``make_sequence`` (a short smooth walk with its head camera and a chair) is shared by the other
``test_kin_*`` files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.skeleton import NQ, NUM_JOINTS
from kinpoly.kin.context import (CONTEXT_DIM, CONTEXT_TERMS, INIT_CONTEXT_DIM, OBJECT_CLASSES, OBJECT_STATIC_DIM,
                                 context, context_slices, init_context, object_static)
from kinpoly.motion.clip import MotionClip
from kinpoly.scene.camera import head_camera_pose
from kinpoly.scene.objects import OBJECT_SIZES
from kinpoly.scene.sequence import EgoSequence, load_sequence, sequence_files

torch.set_num_threads(1)
EGO = Path("/work/ego_v1")


def walk_clip(frames: int = 40, seed: int = 0, speed: float = 1.0, turn: float = 0.3) -> MotionClip:
    """A smooth walk-like motion at 30 Hz: the root advances along its turning heading, bobs and sways;
    every hinge swings sinusoidally (amplitudes up to 0.3 rad)."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / 30.0
    yaw = rng.uniform(-math.pi, math.pi) + turn * t
    q = np.zeros((frames, NQ))
    q[:, 0] = rng.uniform(-1, 1) + np.cumsum(speed * np.cos(yaw)) / 30.0
    q[:, 1] = rng.uniform(-1, 1) + np.cumsum(speed * np.sin(yaw)) / 30.0
    q[:, 2] = 0.92 + 0.02 * np.sin(2 * math.pi * 1.8 * t)
    sway = rot.axis_angle_to_quat(np.stack([0.05 * np.sin(2 * math.pi * 0.9 * t), 0.04 * np.ones(frames),
                                            np.zeros(frames)], axis=1))
    q[:, 3:7] = rot.quat_standardize(rot.quat_mul(rot.quat_from_yaw(yaw), sway))
    amp = rng.uniform(0.0, 0.3, 3 * NUM_JOINTS)
    phase = rng.uniform(0, 2 * math.pi, 3 * NUM_JOINTS)
    q[:, 7:] = amp * np.sin(2 * math.pi * 0.9 * t[:, None] + phase)
    return MotionClip(q, fps=30.0, name=f"walk{seed}")


def make_sequence(frames: int = 40, seed: int = 0, with_object: bool = True) -> EgoSequence:
    """An EgoSequence of :func:`walk_clip`: its head camera (the input with a small VIO-like offset) and,
    with ``with_object``, a chair 2 m ahead of the start (the detection 2 cm off)."""
    clip = walk_clip(frames, seed)
    head = head_camera_pose(clip.qpos)
    noisy = head.copy()
    noisy[:, :3] += np.linspace(0.0, 0.02, frames)[:, None]
    kw = {}
    if with_object:
        obj = np.zeros((frames, 7))
        yaw = rot.quat_yaw(clip.qpos[0, 3:7])
        obj[:, :2] = clip.qpos[0, :2] + 2.0 * np.array([math.cos(yaw), math.sin(yaw)])
        obj[:, 3:] = rot.quat_from_yaw(np.full(frames, yaw + 2.5))
        kw = dict(object_class="chair", object_size=np.array([0.25, 0.2, 0.22, 0.3]), object_pose=obj,
                  object_pose_input=obj + [0.02, -0.01, 0, 0, 0, 0, 0])
    return EgoSequence(name=clip.name, action="sit" if with_object else "loco", qpos=clip.qpos, head_pose=head,
                       head_pose_input=noisy, meta={"synthetic": True, "seed": seed}, **kw)


def _step_inputs(seq: EgoSequence):
    """float64 tensors of every step t -> t+1: qpos_t, camera_t, camera_{t+1}, object_{t+1}, static."""
    t64 = lambda a: torch.tensor(np.asarray(a, dtype=np.float64))  # noqa: E731  (a copy: tests edit them)
    n = seq.num_frames - 1
    obj = seq.object_pose_input if seq.object_class else np.tile([0, 0, 0, 1.0, 0, 0, 0], (seq.num_frames, 1))
    static = np.tile(object_static(seq.object_class, seq.object_size if seq.object_class else None), (n, 1))
    return (t64(seq.qpos[:-1]), t64(seq.head_pose_input[:-1]), t64(seq.head_pose_input[1:]), t64(obj[1:]),
            t64(static))


def _transformed(seq: EgoSequence, yaw: float, shift) -> EgoSequence:
    """The whole scene turned by ``yaw`` about world +Z (through the origin), then shifted by ``shift``."""
    qz = rot.quat_from_yaw(np.float64(yaw))
    shift = np.asarray(shift, dtype=np.float64)

    def move(p):
        out = p.copy()
        out[:, :3] = rot.quat_apply(qz, p[:, :3]) + shift
        out[:, 3:7] = rot.quat_mul(qz, p[:, 3:7])
        return out

    q = seq.qpos.copy()
    q[:, :7] = move(q[:, :7])
    kw = {}
    if seq.object_class:
        kw = dict(object_pose=move(seq.object_pose), object_pose_input=move(seq.object_pose_input))
    return EgoSequence(name=seq.name, action=seq.action, qpos=q, head_pose=move(seq.head_pose),
                       head_pose_input=move(seq.head_pose_input), object_class=seq.object_class,
                       object_size=seq.object_size, **kw)


def _terms(c: torch.Tensor) -> dict[str, np.ndarray]:
    return {name: c[:, s].numpy() for name, s in context_slices().items()}


def test_shapes_and_term_sizes():
    seq = make_sequence(12)
    c = context(*_step_inputs(seq))
    assert c.shape == (11, CONTEXT_DIM) and c.dtype == torch.float64 and torch.isfinite(c).all()
    torch.testing.assert_close(context(*(x.numpy() for x in _step_inputs(seq))), c)  # numpy in: the same
    assert CONTEXT_DIM == 107 and sum(size for _, size in CONTEXT_TERMS.values()) == CONTEXT_DIM
    slices = context_slices()
    assert list(slices) == ["root_height", "root_rot_ac", "joint_angles", "object_ac", "camera_ac",
                            "camera_velocity_ac"]
    assert slices["joint_angles"] == slice(5, 74)
    f = init_context(*(x[None] for x in _step_inputs(seq)[2:4]), _step_inputs(seq)[4][:1])
    assert f.shape == (1, 11, INIT_CONTEXT_DIM) and torch.isfinite(f).all()


def _quat_matrix(q):
    return Rotation.from_quat(np.asarray(q), scalar_first=True).as_matrix()


def test_terms_match_a_slow_per_sample_reference():
    seq = make_sequence(10, seed=3)
    inputs = _step_inputs(seq)
    terms = _terms(context(*inputs))
    q, cam, cam_next, obj_next, static = (x.numpy() for x in inputs)
    for i in range(len(q)):
        r_root = _quat_matrix(q[i, 3:7])
        yaw = math.atan2(r_root[1, 0], r_root[0, 0])
        r_h = _quat_matrix([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
        np.testing.assert_allclose(terms["root_height"][i], [q[i, 2]], atol=1e-12)
        r_ac = Rotation.from_matrix(r_h.T @ r_root).as_quat(scalar_first=True)
        r_ac = -r_ac if r_ac[0] < 0 else r_ac
        np.testing.assert_allclose(terms["root_rot_ac"][i], r_ac, atol=1e-10)
        np.testing.assert_allclose(terms["joint_angles"][i], q[i, 7:], atol=0)
        r_cam = r_h.T @ _quat_matrix(cam_next[i, 3:])
        want_cam = np.concatenate([r_h.T @ (cam_next[i, :3] - q[i, :3]), r_cam[:, 0], r_cam[:, 1]])
        np.testing.assert_allclose(terms["camera_ac"][i], want_cam, atol=1e-10)
        r_obj = r_h.T @ _quat_matrix(obj_next[i, 3:])
        want_obj = np.concatenate([static[i], r_h.T @ (obj_next[i, :3] - q[i, :3]), r_obj[:, 0], r_obj[:, 1]])
        np.testing.assert_allclose(terms["object_ac"][i], want_obj, atol=1e-10)
        lin = (cam_next[i, :3] - cam[i, :3]) * 30.0
        ang = (Rotation.from_quat(cam_next[i, 3:], scalar_first=True)
               * Rotation.from_quat(cam[i, 3:], scalar_first=True).inv()).as_rotvec() * 30.0
        np.testing.assert_allclose(terms["camera_velocity_ac"][i], np.concatenate([r_h.T @ lin, r_h.T @ ang]),
                                   atol=1e-9)


def test_object_static_layout():
    s = object_static("chair", [0.25, 0.2, 0.22, 0.3])
    assert s.shape == (OBJECT_STATIC_DIM,) == (9,)
    np.testing.assert_array_equal(s, [1, 1, 0, 0, 0, 0.25, 0.2, 0.22, 0.3])
    box = object_static("step_box")
    np.testing.assert_array_equal(box[:5], [1, 0, 0, 1, 0])
    np.testing.assert_array_equal(box[5:], [*OBJECT_SIZES["step_box"], 0.0])
    np.testing.assert_array_equal(object_static(""), np.zeros(9))
    assert OBJECT_CLASSES == ("chair", "push_box", "step_box", "obstacle")
    with pytest.raises(KinpolyError, match="unknown object class 'table'"):
        object_static("table")
    with pytest.raises(KinpolyError, match="a push_box size is 3 numbers"):
        object_static("push_box", [0.1, 0.2])


@pytest.mark.parametrize("with_object", [True, False])
def test_invariant_to_rotating_the_scene_about_z_and_translating_it(with_object):
    seq = make_sequence(15, seed=1, with_object=with_object)
    base = _terms(context(*_step_inputs(seq)))
    moved = _transformed(seq, yaw=2.4, shift=[3.0, -7.5, 0.0])
    for name, value in _terms(context(*_step_inputs(moved))).items():
        np.testing.assert_allclose(value, base[name], atol=1e-9, err_msg=name)
    # a vertical shift moves the floor away: only the height above it changes, by the shift
    lifted = _terms(context(*_step_inputs(_transformed(seq, yaw=-1.0, shift=[0.5, 0.2, 0.3]))))
    for name, value in lifted.items():
        np.testing.assert_allclose(value, base[name] + (0.3 if name == "root_height" else 0.0), atol=1e-9,
                                   err_msg=name)
    # and the terms do see the scene: moving the camera alone changes camera_ac
    other = _step_inputs(seq)
    other[2][:, 0] += 0.1
    assert not np.allclose(_terms(context(*other))["camera_ac"], base["camera_ac"])

    def init_features(s):
        _, cam, _, obj, static = _step_inputs(s)
        return init_context(cam[None], obj[None], static[:1]).numpy()

    np.testing.assert_allclose(init_features(moved), init_features(seq), atol=1e-9)


def test_no_object_gives_zeros_and_a_zero_flag():
    seq = make_sequence(8, with_object=False)
    inputs = list(_step_inputs(seq))
    terms = _terms(context(*inputs))
    np.testing.assert_array_equal(terms["object_ac"], 0.0)
    inputs[3] = inputs[3] + torch.tensor([5.0, 1.0, 0, 0, 0, 0, 0], dtype=torch.float64)  # ignored
    np.testing.assert_array_equal(_terms(context(*inputs))["object_ac"], 0.0)
    with_obj = _terms(context(*_step_inputs(make_sequence(8))))["object_ac"]
    assert np.all(with_obj[:, 0] == 1.0) and np.all(np.abs(with_obj[:, 9:12]).sum(1) > 0.5)
    f = init_context(inputs[2][None], inputs[3][None], inputs[4][:1])
    np.testing.assert_array_equal(f[..., 15:], 0.0)


def test_context_is_differentiable_in_the_pose():
    seq = make_sequence(4, seed=2)
    q, cam, cam_next, obj, static = _step_inputs(seq)
    q = q.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: context(x, cam, cam_next, obj, static), (q,), eps=1e-6, atol=1e-5)


def test_bad_inputs_are_kinpoly_errors():
    q, cam, cam_next, obj, static = _step_inputs(make_sequence(5))
    with pytest.raises(KinpolyError, match=r"qpos must have shape \(\*, 76\)"):
        context(q[:, :70], cam, cam_next, obj, static)
    with pytest.raises(KinpolyError, match=r"camera_next must have shape \(4, 7\)"):
        context(q, cam, cam_next[:3], obj, static)
    with pytest.raises(KinpolyError, match=r"object_static must have shape \(4, 9\)"):
        context(q, cam, cam_next, obj, static[:, :5])
    with pytest.raises(KinpolyError, match="dt must be positive"):
        context(q, cam, cam_next, obj, static, dt=0.0)
    with pytest.raises(KinpolyError, match="at least 2 frames"):
        init_context(cam[None, :1], obj[None, :1], static[:1])


@pytest.mark.skipif(not EGO.is_dir(), reason="/work/ego_v1 not found")
def test_on_the_egocentric_dataset():
    files = sequence_files(EGO / "train")
    for f in files[::40]:
        seq = load_sequence(f)
        c = context(*_step_inputs(seq))
        assert c.shape == (seq.num_frames - 1, CONTEXT_DIM) and torch.isfinite(c).all(), f
        terms = _terms(c)
        # the input camera is on the head, less than a metre from the pelvis (above it when upright;
        # the stooped pushes hold it below)
        rel = terms["camera_ac"][:, :3]
        assert np.all(np.linalg.norm(rel, axis=1) < 1.0), f
        assert np.all(terms["object_ac"][:, 0] == (1.0 if seq.object_class else 0.0)), f
