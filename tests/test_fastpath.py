"""The numpy fast path of the test-time loop (geometry/fast.py, rl/fast.py, kin/fast.py, uhc/fast.py)
against the torch reference modules it mirrors: each function on random poses (hinge angles up to
+-3 rad, every root orientation) and on the demo sequence, then the whole ``estimate`` of the demo by
both paths.

Tolerances: float64 functions agree to 1e-12 (float64 rounding); the float32 networks to 1e-5 of their
output's scale (typically 4e-7): float32 rounding of sums over 640 to 4096 terms in another order, the
same size as torch's own float32 error against the float64 network (checked below). The closed loop amplifies such
differences the way any float32-rounding-sized perturbation does (measured: the torch path against
itself with 1e-7 relative noise on its PD targets drifts by 5e-5 m over the demo), so the two paths'
simulated motions are compared at 1e-4 m, with the same resets.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import torch

from kinpoly.errors import KinpolyError
from kinpoly.estimate import EstimateConfig, estimate, estimate_sequence_inputs
from kinpoly.geometry import fast as rf
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import forward_kinematics
from kinpoly.humanoid.hinges import hinge_to_matrix, matrix_to_hinge
from kinpoly.humanoid.skeleton import NUM_JOINTS, NV
from kinpoly.kin import fast as kf
from kinpoly.kin.context import context, object_static
from kinpoly.kin.integrate import ACTION_DIM, t_finite
from kinpoly.kin.networks import StepEnsemble, StepPolicy
from kinpoly.kin.supervised import load_policies
from kinpoly.motion.clip import forward_differences
from kinpoly.rl import fast as nf
from kinpoly.rl.networks import GaussianPolicy, MCPMean, MLPMean, RunningNorm
from kinpoly.scene.sequence import load_sequence
from kinpoly.sim.simulator import HumanoidSim
from kinpoly.uhc import fast as uf
from kinpoly.uhc.evaluate import control, evaluate_clip, load_controller
from kinpoly.uhc.expert import ComputedTorqueExpert
from kinpoly.uhc.observation import OBS_DIM, observation

from conftest import random_qpos
from test_kin_context import make_sequence

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "src" / "kinpoly" / "data" / "demo_avoid.npz"
KIN = ROOT / "checkpoints" / "kin" / "kin_sl.pt"
UHC = ROOT / "checkpoints" / "uhc" / "uhc_scene.pt"  # a shipped controller (the default until 2026-12-23)
F64 = dict(rtol=0, atol=1e-12)


def _t(x) -> torch.Tensor:
    return torch.as_tensor(np.array(x, dtype=np.float64))


def _quats(rng, n: int) -> np.ndarray:
    """Unit quaternions of both signs, with a few special ones (identity, 180 degree turns, pure yaw)."""
    q = rng.normal(size=(n, 4))
    q[:4] = [[1, 0, 0, 0], [0, 0, 0, 1], [0, 1, 0, 0], [np.cos(1.0), 0, 0, np.sin(1.0)]]
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _close_f32(fast, ref, what: str) -> None:
    """float32 outputs equal to 1e-5 of the reference's scale."""
    ref = np.asarray(ref, dtype=np.float64)
    err = np.abs(np.asarray(fast, dtype=np.float64) - ref).max()
    assert err <= 1e-5 * max(np.abs(ref).max(), 1.0), f"{what}: max error {err:.3g}"


@pytest.fixture(scope="module")
def demo():
    return load_sequence(DEMO)


@pytest.fixture(scope="module")
def shipped():
    _, step, _ = load_policies(KIN)
    return step, load_controller(UHC)


# -- geometry/fast.py ------------------------------------------------------------------------------


def test_quaternion_kernels_equal_rotations():
    rng = np.random.default_rng(0)
    a, b = _quats(rng, 64), _quats(rng, 64)[::-1].copy()
    a[10:20] *= 1.7  # not unit: normalize and quat_to_6d normalize implicitly
    for i in range(64):
        np.testing.assert_allclose(rf.quat_mul(a[i], b[i]), rot.quat_mul(a[i], b[i]), **F64)
        np.testing.assert_allclose(rf.quat_normalize(a[i]), rot.quat_normalize(a[i]), **F64)
        np.testing.assert_allclose(rf.quat_standardize(a[i]), rot.quat_standardize(a[i]), **F64)
        np.testing.assert_allclose(rf.quat_conjugate(a[i]), rot.quat_conjugate(a[i]), **F64)
        assert abs(rf.quat_yaw(a[i]) - float(rot.quat_yaw(a[i]))) < 1e-12
        np.testing.assert_allclose(rf.quat_to_6d(a[i]), rot.matrix_to_6d(rot.quat_to_matrix(a[i])), **F64)
        np.testing.assert_allclose(rf.quat_to_axis_angle(a[i]), rot.quat_to_axis_angle(a[i]), **F64)
    np.testing.assert_allclose(rf.quat_mul_rows(a, b), rot.quat_mul(a, b), **F64)
    np.testing.assert_allclose(rf.quat_mul_rows(a[0], b), rot.quat_mul(a[:1], b), **F64)
    np.testing.assert_allclose(rf.quat_standardize_rows(a), rot.quat_standardize(a), **F64)
    up = np.array([0.5 ** 0.5, 0.0, -(0.5 ** 0.5), 0.0])  # the x-axis turned straight up: no heading
    assert rf.quat_yaw(up) == float(rot.quat_yaw(up)) == 0.0


def test_axis_angle_heading_6d_and_wrap_equal_rotations():
    rng = np.random.default_rng(1)
    for scale in (1e-5, 1e-3, 0.5, 3.0):  # both sides of the small-angle branch
        aa = rng.normal(size=(16, 3)) * scale
        for v in aa:
            np.testing.assert_allclose(rf.axis_angle_to_quat(v), rot.axis_angle_to_quat(v), **F64)
            q = rot.axis_angle_to_quat(v)
            np.testing.assert_allclose(rf.quat_to_axis_angle(q), rot.quat_to_axis_angle(q), **F64)
    v = rng.normal(size=(8, 3))
    for yaw in (-3.1, -1.0, 0.0, 0.4, np.pi):
        h = rot.quat_from_yaw(np.array(yaw))
        np.testing.assert_allclose(v @ rf.heading_matrix(yaw), rot.quat_apply_inverse(h, v), **F64)
        np.testing.assert_allclose(v @ rf.heading_matrix(yaw).T, rot.quat_apply(h, v), **F64)
    x = rng.normal(size=(23, 6))
    np.testing.assert_allclose(rf.sixd_to_matrix(x), rot.sixd_to_matrix(x), **F64)
    a = rng.uniform(-20, 20, size=100)
    a[:4] = [np.pi, -np.pi, 3 * np.pi, 0.0]
    np.testing.assert_allclose(rf.wrap_angle(a), rot.wrap_angle(a), **F64)


def test_hinges_equal_the_per_body_euler_conversions():
    rng = np.random.default_rng(2)
    for hinge_max in (0.3, 3.0):
        for q in random_qpos(rng, 8, hinge_max):
            angles = q[7:].reshape(NUM_JOINTS, 3)
            mats = hinge_to_matrix(angles)
            np.testing.assert_allclose(kf.hinge_to_matrix(angles), mats, **F64)
            np.testing.assert_allclose(kf.matrix_to_hinge(mats), matrix_to_hinge(mats), **F64)
    angles = rng.uniform(-1, 1, size=(NUM_JOINTS, 3))
    angles[::2, 1] = np.pi / 2  # gimbal lock of the middle hinge
    mats = hinge_to_matrix(angles)
    np.testing.assert_allclose(kf.matrix_to_hinge(mats), matrix_to_hinge(mats), rtol=0, atol=1e-9)


# -- kin/fast.py ------------------------------------------------------------------------------------


def _random_inputs(rng, n: int, hinge_max: float):
    q = random_qpos(rng, n, hinge_max)
    q[:, 3:7] *= rng.uniform(0.8, 1.2, size=(n, 1))  # T_AC and T_finite normalize the root quaternion
    cam = np.concatenate([rng.uniform(-2, 2, (n, 3)), _quats(rng, n)], 1)
    cam_next = cam + np.concatenate([rng.normal(0, 0.03, (n, 3)), rng.normal(0, 0.05, (n, 4))], 1)
    obj = np.concatenate([rng.uniform(-3, 3, (n, 3)), _quats(rng, n)], 1)
    return q, cam, cam_next, obj


@pytest.mark.parametrize("object_class", ["chair", ""])
def test_context_equals_t_ac(object_class):
    rng = np.random.default_rng(3)
    q, cam, cam_next, obj = _random_inputs(rng, 32, 3.0)
    static = object_static(object_class)
    ref = context(_t(q), _t(cam), _t(cam_next), _t(obj), _t(np.tile(static, (32, 1)))).numpy()
    for i in range(32):
        np.testing.assert_allclose(kf.context(q[i], cam[i], cam_next[i], obj[i], static), ref[i], **F64)


def test_t_finite_and_forward_difference_equal_the_reference():
    rng = np.random.default_rng(4)
    q, _, _, _ = _random_inputs(rng, 32, 3.0)
    action = rng.normal(0, 0.3, size=(32, ACTION_DIM))
    action[:8] *= 10  # fast turns and large joint changes
    ref = t_finite(_t(q), _t(action)).numpy()
    for i in range(32):
        q_next = kf.t_finite(q[i], action[i])
        np.testing.assert_allclose(q_next, ref[i], **F64)
        np.testing.assert_allclose(kf.forward_difference(ref[i], ref[(i + 1) % 32]),
                                   forward_differences(ref[[i, (i + 1) % 32]], 1 / 30)[0], rtol=0, atol=1e-10)


def test_kinematic_calls_on_the_demo_sequence(demo):
    """T_AC, T_finite and the velocity on the demo's ground truth, every frame."""
    q, cam = demo.qpos, demo.head_pose_input
    obj = np.broadcast_to(demo.object_pose_input, (demo.num_frames, 7))
    static = object_static(demo.object_class, demo.object_size)
    ref = context(_t(q[:-1]), _t(cam[:-1]), _t(cam[1:]), _t(obj[1:]), _t(np.tile(static, (len(q) - 1, 1)))).numpy()
    action = np.random.default_rng(5).normal(0, 0.1, size=(len(q) - 1, ACTION_DIM))
    ref_next = t_finite(_t(q[:-1]), _t(action)).numpy()
    vel = forward_differences(q, 1 / 30)
    for t in range(len(q) - 1):
        np.testing.assert_allclose(kf.context(q[t], cam[t], cam[t + 1], obj[t + 1], static), ref[t], **F64)
        np.testing.assert_allclose(kf.t_finite(q[t], action[t]), ref_next[t], **F64)
        np.testing.assert_allclose(kf.forward_difference(q[t], q[t + 1]), vel[t], rtol=0, atol=1e-10)


def test_step_policy_mean_equals_pi_step(shipped):
    rng = np.random.default_rng(6)
    torch.manual_seed(0)
    tiny = StepPolicy(hidden=32, mlp=(32, 16))
    tiny.norm.update(torch.randn(100, tiny.norm.mean.shape[0]) * 3 + 1)
    for policy in (shipped[0], tiny):
        fast = kf.StepPolicyMean(policy)
        h_ref, h = policy.initial_hidden(1), fast.initial_hidden()
        for _ in range(10):  # the recurrence carries the state forward
            c = rng.normal(0, 2, size=107)
            with torch.no_grad():
                a_ref, h_ref = policy.mean(torch.as_tensor(c[None], dtype=torch.float32), h_ref)
            a, h = fast(c, h)
            assert a.dtype == np.float32 and h.dtype == np.float32
            _close_f32(a, a_ref[0], "action")
            _close_f32(h, h_ref[0], "hidden")


def test_ensemble_mean_is_the_members_mean_by_both_paths(shipped):
    """``StepEnsemble`` (ours): its action is the mean of its members' (each carrying its own GRU
    state, members of different sizes), and its numpy mirror equals it to float32 rounding."""
    rng = np.random.default_rng(9)
    torch.manual_seed(2)
    tiny = StepPolicy(hidden=32, mlp=(32, 16))
    tiny.norm.update(torch.randn(100, tiny.norm.mean.shape[0]) * 3 + 1)
    members = (shipped[0], tiny)
    ensemble = StepEnsemble(list(members)).eval()
    fast = kf.step_mean(ensemble)
    assert isinstance(fast, kf.StepEnsembleMean) and isinstance(kf.step_mean(tiny), kf.StepPolicyMean)
    h, h_fast, h_members = ensemble.initial_hidden(1), fast.initial_hidden(), [m.initial_hidden(1) for m in members]
    for _ in range(10):
        c = rng.normal(0, 2, size=107)
        ct = torch.as_tensor(c[None], dtype=torch.float32)
        with torch.no_grad():
            a, h = ensemble.mean(ct, h)
            outs = [m.mean(ct, hm) for m, hm in zip(members, h_members)]
        h_members = [o[1] for o in outs]
        torch.testing.assert_close(a, (outs[0][0] + outs[1][0]) / 2, rtol=0, atol=1e-6)
        a_fast, h_fast = fast(c, h_fast)
        _close_f32(a_fast, a[0], "ensemble action")
        for hf, hr in zip(h_fast, h):
            _close_f32(hf, hr[0], "member hidden")
    with pytest.raises(KinpolyError, match="at least 2"):
        StepEnsemble([tiny])
    with pytest.raises(KinpolyError, match="tuple of 2"):
        ensemble.mean(torch.zeros(1, 107), tiny.initial_hidden(1))


# -- rl/fast.py and uhc/fast.py ----------------------------------------------------------------------


def test_networks_equal_their_modules(shipped):
    rng = np.random.default_rng(7)
    torch.manual_seed(1)
    norm = RunningNorm(OBS_DIM)
    norm.update(torch.randn(200, OBS_DIM, dtype=torch.float64) * 2)
    mlp = GaussianPolicy(MLPMean(OBS_DIM, 75, (64, 32), torch.nn.Tanh), 75, obs_norm=norm)
    # MCPs of other shapes: one hidden layer and a bare composer; no hidden layer at all, ReLU
    mcp_small = GaussianPolicy(MCPMean(OBS_DIM, 75, 3, (16,), ()), 75, obs_norm=norm)
    mcp_flat = GaussianPolicy(MCPMean(OBS_DIM, 75, 4, (), (8,), torch.nn.ReLU), 75)
    cell = torch.nn.GRUCell(20, 12)
    x = rng.normal(0, 3, size=(4, OBS_DIM)).astype(np.float32)
    for policy in (shipped[1], mlp, mcp_small, mcp_flat):
        fast = nf.GaussianMean(policy)
        with torch.no_grad():
            ref = policy.mean(torch.as_tensor(x)).numpy()
            exact = copy.deepcopy(policy).double().mean(_t(x)).numpy()
        out = np.array([fast(xi) for xi in x])
        for i in range(4):
            _close_f32(out[i], ref[i], type(policy.mean_net).__name__)
        # no further from the float64 network than torch's float32 is
        assert np.abs(out - exact).max() <= 2 * np.abs(ref - exact).max() + 1e-7 * np.abs(exact).max()
    fast_cell = nf.GRUCell(cell)
    xs, h = rng.normal(size=(5, 20)).astype(np.float32), rng.normal(size=12).astype(np.float32)
    with torch.no_grad():
        ref = cell(torch.as_tensor(xs), torch.as_tensor(np.tile(h, (5, 1)))).numpy()
    for i in range(5):
        _close_f32(fast_cell(xs[i], h), ref[i], "GRUCell")


def test_observation_and_control_equal_the_reference(shipped):
    rng = np.random.default_rng(8)
    sim = HumanoidSim()
    kinematics = uf.BodyKinematics(sim.model, sim.layout.humanoid_body_ids)
    fast_policy = uf.controller_mean(shipped[1])
    q, target = random_qpos(rng, 16, 3.0), random_qpos(rng, 16, 3.0)
    target[:8, :3] = q[:8, :3] + rng.normal(0, 0.05, (8, 3))  # near ones too
    qvel = rng.normal(0, 1, size=(16, NV))
    ref = observation(_t(q), _t(qvel), _t(target)).numpy()  # the reference runs its own FK
    for i in range(16):
        sim_fk = tuple(np.copy(a) for a in kinematics(q[i]))
        target_fk = kinematics(target[i])
        fk_pos, fk_quat = forward_kinematics(_t(target[i][None]))
        np.testing.assert_allclose(target_fk[0], fk_pos[0].numpy(), rtol=0, atol=1e-12)
        assert np.allclose(np.abs((target_fk[1] * fk_quat[0].numpy()).sum(-1)), 1.0, atol=1e-12)  # same rotations
        obs = uf.observation(q[i], qvel[i], target[i], sim_fk, target_fk)
        np.testing.assert_allclose(obs, ref[i], rtol=0, atol=1e-10)
        pd, residual = uf.control(fast_policy, q[i], qvel[i], target[i], None, sim_fk, target_fk)
        pd_ref, residual_ref = control(shipped[1], q[i], qvel[i], target[i], None)
        _close_f32(pd, pd_ref, "PD targets")
        _close_f32(residual, residual_ref, "residual")
    assert uf.controller_mean(ComputedTorqueExpert()).__class__ is ComputedTorqueExpert


# -- the whole loop --------------------------------------------------------------------------------


#: frames of the demo over which the two paths stay within 1e-4: the closed loop is chaotic and grows
#: the float32 rounding differences of the networks (measured with kin_sl.pt and uhc_scene.pt: 2.5e-5 at
#: frame 45, 2.8e-4 at frame 55, when the SL policy's fail-safe resets have begun)
HORIZON = 45


def test_estimate_of_the_demo_by_both_paths(demo, shipped):
    """The demo with the shipped policies: over its first ``HORIZON`` frames the same fail-safe resets,
    simulated and kinematic motion within 1e-4 (m and rad), the same object contacts."""
    init, step, _ = load_policies(KIN)
    controller = shipped[1]
    inputs = estimate_sequence_inputs(demo)
    fast = estimate(init, step, controller, **inputs)
    ref = estimate(init, step, controller, **inputs, config=EstimateConfig(fast=False))
    assert fast.num_frames == ref.num_frames == demo.num_frames >= 150
    h = slice(0, HORIZON)
    assert [t for t in fast.resets if t < HORIZON] == [t for t in ref.resets if t < HORIZON]
    # No check after the horizon: there the two runs are different chaotic trajectories, and how far
    # their reset counts differ depends on the CPU's float kernels (kin_sl.pt on the demo: within 10%
    # on one machine, 43 against 59 resets on an AMD EPYC).
    np.testing.assert_allclose(fast.sim_qpos[h], ref.sim_qpos[h], rtol=0, atol=1e-4)
    np.testing.assert_allclose(fast.kin_qpos[h], ref.kin_qpos[h], rtol=0, atol=1e-4)
    np.testing.assert_allclose(fast.object_pose[h], ref.object_pose[h], rtol=0, atol=1e-4)
    np.testing.assert_array_equal(fast.object_contact[h], ref.object_contact[h])


def test_estimate_with_the_shipped_ensemble_by_both_paths(demo, shipped):
    """The shipped default policy is an ensemble (``kin.networks.StepEnsemble``): the loop runs it by the
    numpy mirror as by the torch modules, the same over ``HORIZON`` frames (the shipped controller)."""
    init, step, _ = load_policies(ROOT / "checkpoints" / "kin" / "kin_dyna.pt")
    assert isinstance(step, StepEnsemble) and len(step.members) == 3
    inputs = estimate_sequence_inputs(demo)
    fast = estimate(init, step, shipped[1], **inputs)
    ref = estimate(init, step, shipped[1], **inputs, config=EstimateConfig(fast=False))
    h = slice(0, HORIZON)
    assert [t for t in fast.resets if t < HORIZON] == [t for t in ref.resets if t < HORIZON]
    np.testing.assert_allclose(fast.kin_qpos[h], ref.kin_qpos[h], rtol=0, atol=1e-4)
    np.testing.assert_allclose(fast.sim_qpos[h], ref.sim_qpos[h], rtol=0, atol=1e-4)


def test_clip_evaluation_by_both_paths(demo, shipped):
    """``evaluate_clip`` with the controller's numpy mean (``uhc eval --fast``) tracks the demo's
    ground-truth motion, obstacle in the scene, as the torch modules do: the same motion within 1e-4 over
    the first ``HORIZON`` frames, the same outcome and metrics close."""
    controller = shipped[1]
    clip, obj = demo.clip(), (demo.scene_object(),)
    fast = evaluate_clip(uf.controller_mean(controller), clip, objects=obj)
    ref = evaluate_clip(controller, clip, objects=obj)
    np.testing.assert_allclose(fast.simulated.qpos[:HORIZON], ref.simulated.qpos[:HORIZON], rtol=0, atol=1e-4)
    assert fast.success and ref.success
    assert abs(fast.mpjpe_mm - ref.mpjpe_mm) < 0.2 * ref.mpjpe_mm
    np.testing.assert_array_equal(fast.object_contact[obj[0].name][:HORIZON], ref.object_contact[obj[0].name][:HORIZON])


def test_post_processing_mode_and_the_teacher_by_both_paths(demo):
    """``regulated=False`` (pi_step on its own poses): the kinematic motion agrees over the whole demo
    (its simulated motion, never reset there, drifts apart chaotically, as on the torch path against a
    1e-7 perturbation of itself: not compared);
    the model-based teacher on a short walk with a chair: the same motion and resets."""
    init, step, _ = load_policies(KIN)
    controller = load_controller(UHC)
    inputs = estimate_sequence_inputs(demo)
    post = [estimate(init, step, controller, **inputs, config=EstimateConfig(regulated=False, fast=fast))
            for fast in (True, False)]
    np.testing.assert_allclose(post[0].kin_qpos, post[1].kin_qpos, rtol=0, atol=1e-4)
    seq = make_sequence(20, seed=3)
    walk = [estimate(init, step, ComputedTorqueExpert(), **estimate_sequence_inputs(seq),
                     config=EstimateConfig(fast=fast)) for fast in (True, False)]
    assert walk[0].resets == walk[1].resets
    np.testing.assert_allclose(walk[0].sim_qpos, walk[1].sim_qpos, rtol=0, atol=1e-4)
