"""Tests for kinpoly.geometry.rotations: round trips, MuJoCo agreement, gradients, dtypes."""

from __future__ import annotations

import itertools
import math

import mujoco
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from kinpoly.geometry import rotations as rot

ORDERS = ["".join(p) for p in itertools.permutations("xyz")]
BATCHES = [(5,), (2, 3)]


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------


def rand_quat(rng: np.random.Generator, shape) -> np.ndarray:
    q = rng.normal(size=(*shape, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def rand_aa(rng: np.random.Generator, shape, max_angle: float = math.pi) -> np.ndarray:
    axis = rng.normal(size=(*shape, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    return axis * rng.uniform(0.0, max_angle, size=(*shape, 1))


def rand_euler(rng: np.random.Generator, shape) -> np.ndarray:
    a = rng.uniform(-math.pi, math.pi, size=(*shape, 3))
    a[..., 1] = rng.uniform(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3, size=shape)
    return a


def special_quats() -> np.ndarray:
    """Identity, tiny rotations, 180 degree turns and near-180 turns, all unit."""
    qs = [
        [1, 0, 0, 0],
        [0, 1, 0, 0],
        [0, 0, 1, 0],
        [0, 0, 0, 1],
        [0, 1, 1, 0],
        [0, 1, 1, 1],
        [1e-9, 1, -1, 0],
        [1, 1e-9, 0, 0],
        [1, 1e-5, -2e-5, 3e-5],
        [-1, 1e-4, 0, 0],
        [1e-3, 0, 0.6, 0.8],
        [-1e-3, 0.6, 0, -0.8],
    ]
    q = np.asarray(qs, dtype=np.float64)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def same_rotation(qa, qb, atol=1e-9) -> bool:
    """Quaternions equal up to sign."""
    qa, qb = np.asarray(qa), np.asarray(qb)
    d = np.minimum(np.abs(qa - qb).max(-1), np.abs(qa + qb).max(-1))
    return bool(np.all(d < atol))


def as_backend(x: np.ndarray, backend: str):
    return torch.as_tensor(x, dtype=torch.float64) if backend == "torch" else x


def to_np(x) -> np.ndarray:
    return x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)


def is_rotation(R, atol=1e-9) -> bool:
    R = np.asarray(R)
    eye = np.broadcast_to(np.eye(3), R.shape)
    return np.allclose(np.swapaxes(R, -1, -2) @ R, eye, atol=atol) and np.allclose(np.linalg.det(R), 1.0, atol=atol)


# ---------------------------------------------------------------------------
# round trips (numpy and torch, batched)
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("backend", ["numpy", "torch"])
@pytest.mark.parametrize("shape", BATCHES)
def test_round_trips(backend, shape):
    rng = np.random.default_rng(0)
    q_np = rot.quat_standardize(rand_quat(rng, shape))
    q = as_backend(q_np, backend)
    aa = as_backend(rand_aa(rng, shape), backend)

    R = rot.quat_to_matrix(q)
    assert type(R) is type(q) and tuple(R.shape) == (*shape, 3, 3)
    assert is_rotation(to_np(R))
    assert np.allclose(to_np(rot.matrix_to_quat(R)), q_np, atol=1e-12)

    assert np.allclose(to_np(rot.axis_angle_to_quat(rot.quat_to_axis_angle(q))), q_np, atol=1e-12)
    assert np.allclose(to_np(rot.quat_to_axis_angle(rot.axis_angle_to_quat(aa))), to_np(aa), atol=1e-9)
    assert np.allclose(to_np(rot.matrix_to_axis_angle(rot.axis_angle_to_matrix(aa))), to_np(aa), atol=1e-9)
    assert np.allclose(to_np(rot.axis_angle_to_matrix(aa)), to_np(rot.quat_to_matrix(rot.axis_angle_to_quat(aa))), atol=1e-12)

    six = rot.matrix_to_6d(R)
    assert tuple(six.shape) == (*shape, 6)
    assert np.allclose(to_np(six[..., :3]), to_np(R)[..., :, 0])
    assert np.allclose(to_np(six[..., 3:]), to_np(R)[..., :, 1])
    assert np.allclose(to_np(rot.sixd_to_matrix(six)), to_np(R), atol=1e-12)

    for order in ORDERS + ["XYZ", "Zxy"]:
        e = as_backend(rand_euler(rng, shape), backend)
        Re = rot.euler_to_matrix(e, order)
        assert np.allclose(to_np(rot.matrix_to_euler(Re, order)), to_np(e), atol=1e-9)
        qe = rot.euler_to_quat(e, order)
        assert np.allclose(to_np(rot.quat_to_matrix(qe)), to_np(Re), atol=1e-12)
        assert np.allclose(to_np(rot.quat_to_euler(qe, order)), to_np(e), atol=1e-9)
        # and from arbitrary rotations
        assert np.allclose(to_np(rot.euler_to_matrix(rot.matrix_to_euler(R, order), order)), to_np(R), atol=1e-9)

    h = as_backend(rand_euler(rng, shape), backend)
    assert np.allclose(to_np(rot.quat_to_hinge_xyz(rot.hinge_xyz_to_quat(h))), to_np(h), atol=1e-9)
    assert np.allclose(to_np(rot.matrix_to_hinge_xyz(rot.hinge_xyz_to_matrix(h))), to_np(h), atol=1e-9)


def test_axis_angle_range_and_special_cases():
    q = special_quats()
    aa = rot.quat_to_axis_angle(q)
    ang = np.linalg.norm(aa, axis=-1)
    assert np.all(ang <= math.pi + 1e-12) and np.all(ang >= 0)
    assert same_rotation(rot.axis_angle_to_quat(aa), q, atol=1e-9)
    assert np.allclose(rot.quat_to_axis_angle([1.0, 0, 0, 0]), 0.0)
    assert np.allclose(rot.axis_angle_to_quat(np.zeros(3)), [1, 0, 0, 0])
    assert np.allclose(rot.axis_angle_to_matrix(np.zeros(3)), np.eye(3))
    # Sign of q does not matter (except the axis sign of exact 180 degree turns, w == 0).
    assert same_rotation(rot.axis_angle_to_quat(rot.quat_to_axis_angle(-q)), q, atol=1e-9)
    nz = q[:, 0] != 0
    assert np.allclose(rot.quat_to_axis_angle(-q[nz]), aa[nz], atol=1e-9)
    # Tiny angles: series branch agrees with the exact formula.
    v = np.array([3e-4, -2e-4, 5e-4])
    th = np.linalg.norm(v)
    exact = np.r_[math.cos(th / 2), v / th * math.sin(th / 2)]
    assert np.allclose(rot.axis_angle_to_quat(v), exact, atol=1e-15, rtol=0)


def test_matrix_to_quat_robust_special_cases():
    q = special_quats()
    R = rot.quat_to_matrix(q)
    back = rot.matrix_to_quat(R)
    assert np.all(back[..., 0] >= 0)
    assert np.allclose(np.linalg.norm(back, axis=-1), 1.0)
    assert same_rotation(back, q, atol=1e-8)
    assert np.allclose(rot.quat_to_matrix(back), R, atol=1e-12)
    for qi, Ri in zip(q, R):
        mj = np.zeros(4)
        mujoco.mju_mat2Quat(mj, Ri.reshape(-1))
        assert same_rotation(rot.matrix_to_quat(Ri), mj, atol=1e-8), qi


def test_basics():
    rng = np.random.default_rng(1)
    q = rand_quat(rng, (2, 3))
    v = rng.normal(size=(2, 3, 3))
    I = rot.quat_identity((2, 3))
    assert I.shape == (2, 3, 4) and np.all(I == [1, 0, 0, 0])
    It = rot.quat_identity(4, like=torch.zeros(1, dtype=torch.float32))
    assert It.dtype == torch.float32 and It.shape == (4, 4)
    assert np.allclose(rot.quat_mul(q, rot.quat_inverse(q)), I, atol=1e-12)
    assert np.allclose(rot.quat_mul(q, rot.quat_conjugate(q)), I, atol=1e-12)
    assert np.allclose(rot.quat_inverse(2.0 * q), rot.quat_conjugate(q) / 2.0)
    assert np.allclose(rot.quat_normalize(3.0 * q), q)
    s = rot.quat_standardize(-q)
    assert np.all(s[..., 0] >= 0) and same_rotation(s, q)
    R = rot.quat_to_matrix(q)
    assert np.allclose(rot.quat_apply(q, v), (R @ v[..., None])[..., 0])
    assert np.allclose(rot.quat_apply_inverse(q, rot.quat_apply(q, v)), v)
    # broadcasting: one quaternion, many vectors
    assert np.allclose(rot.quat_apply(q[0, 0], v), (R[0, 0] @ v[..., None])[..., 0])
    # quat_to_matrix normalises implicitly
    assert np.allclose(rot.quat_to_matrix(5.0 * q), R)
    # composition: R(a*b) = R(a) R(b)
    p = rand_quat(rng, (2, 3))
    assert np.allclose(rot.quat_to_matrix(rot.quat_mul(q, p)), R @ rot.quat_to_matrix(p))


def test_angle_between():
    rng = np.random.default_rng(2)
    q = rand_quat(rng, (5,))
    aa = rand_aa(rng, (5,))
    q2 = rot.quat_mul(q, rot.axis_angle_to_quat(aa))
    d = rot.quat_angle_between(q, q2)
    assert d.shape == (5,)
    assert np.allclose(d, np.linalg.norm(aa, axis=-1), atol=1e-9)
    assert np.allclose(rot.quat_distance(q, -q2), d, atol=1e-9)  # sign invariant
    assert np.allclose(rot.quat_distance(q, q), 0.0, atol=1e-12)
    assert np.allclose(rot.quat_angle_between(q2, q), d, atol=1e-9)


def test_bad_inputs():
    with pytest.raises(ValueError):
        rot.euler_to_matrix(np.zeros(3), "xyx")
    with pytest.raises(ValueError):
        rot.euler_to_quat(np.zeros(3), "xy")
    with pytest.raises(ValueError):
        rot.quat_to_matrix(np.zeros(3))
    with pytest.raises(ValueError):
        rot.matrix_to_quat(np.zeros((3, 4)))
    with pytest.raises(ValueError):
        rot.quat_to_angular_velocity(np.array([1.0, 0, 0, 0]), np.array([1.0, 0, 0, 0]), 1.0, frame="bogus")


# ---------------------------------------------------------------------------
# agreement with MuJoCo
# ---------------------------------------------------------------------------


def test_mujoco_quat_functions():
    rng = np.random.default_rng(3)
    qa = np.concatenate([rand_quat(rng, (20,)), special_quats()])
    qb = rand_quat(rng, (len(qa),))
    v = rng.normal(size=(len(qa), 3))
    ours_mul = rot.quat_mul(qa, qb)
    ours_rot = rot.quat_apply(qa, v)
    ours_mat = rot.quat_to_matrix(qa)
    ours_m2q = rot.matrix_to_quat(ours_mat)
    for i in range(len(qa)):
        res = np.zeros(4)
        mujoco.mju_mulQuat(res, qa[i], qb[i])
        assert np.allclose(ours_mul[i], res, atol=1e-12)
        r3 = np.zeros(3)
        mujoco.mju_rotVecQuat(r3, v[i], qa[i])
        assert np.allclose(ours_rot[i], r3, atol=1e-12)
        m = np.zeros(9)
        mujoco.mju_quat2Mat(m, qa[i])
        assert np.allclose(ours_mat[i], m.reshape(3, 3), atol=1e-12)
        mq = np.zeros(4)
        mujoco.mju_mat2Quat(mq, ours_mat[i].reshape(-1))
        assert same_rotation(ours_m2q[i], mq, atol=1e-8)


def test_mujoco_axis_angle_and_velocity():
    rng = np.random.default_rng(4)
    aa = np.concatenate([rand_aa(rng, (20,)), np.zeros((1, 3)), [[1e-7, 0, 0]]])
    ours = rot.axis_angle_to_quat(aa)
    for i in range(len(aa)):
        ang = np.linalg.norm(aa[i])
        axis = aa[i] / ang if ang > 0 else np.array([1.0, 0, 0])
        q = np.zeros(4)
        mujoco.mju_axisAngle2Quat(q, axis, ang)
        assert np.allclose(ours[i], q, atol=1e-12)
        # mju_quat2Vel: axis-angle / dt
        vel = np.zeros(3)
        mujoco.mju_quat2Vel(vel, q, 0.1)
        assert np.allclose(rot.quat_to_axis_angle(q) / 0.1, vel, atol=1e-9)


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_angular_velocity_vs_mujoco(backend):
    rng = np.random.default_rng(5)
    n, dt = 16, 1.0 / 30.0
    q0 = rand_quat(rng, (n,))
    w_local_true = rand_aa(rng, (n,), max_angle=3.0) / dt
    q1 = np.stack([q0[i].copy() for i in range(n)])
    for i in range(n):
        mujoco.mju_quatIntegrate(q1[i], w_local_true[i], dt)  # q1 = q0 * exp(w dt), body frame
    q1[::2] *= -1.0  # sign of the quaternion must not matter
    w_local = to_np(rot.quat_to_angular_velocity(as_backend(q0, backend), as_backend(q1, backend), dt, frame="local"))
    w_world = to_np(rot.quat_to_angular_velocity(as_backend(q0, backend), as_backend(q1, backend), dt, frame="world"))
    assert np.allclose(w_local, w_local_true, atol=1e-8)
    assert np.allclose(w_world, rot.quat_apply(q0, w_local_true), atol=1e-8)
    for i in range(n):
        res = np.zeros(3)
        mujoco.mju_subQuat(res, q1[i], q0[i])  # q0 * quat(res) = q1
        assert np.allclose(w_local[i] * dt, res, atol=1e-9)
    # integrating our velocity with MuJoCo brings q0 to q1
    for i in range(n):
        q = q0[i].copy()
        mujoco.mju_quatIntegrate(q, w_local[i], dt)
        assert same_rotation(q, q1[i], atol=1e-9)
    # identical quaternions -> zero velocity, array dt broadcasts
    z = rot.quat_to_angular_velocity(q0, q0, np.full(n, dt))
    assert np.allclose(z, 0.0, atol=1e-12)


@pytest.mark.parametrize("order", ORDERS)
def test_mujoco_euler2quat(order):
    """mju_euler2Quat: lowercase sequence = intrinsic, uppercase = extrinsic."""
    rng = np.random.default_rng(6)
    e = rng.uniform(-math.pi, math.pi, size=(10, 3))
    ours = rot.euler_to_quat(e, order)
    for i in range(len(e)):
        q = np.zeros(4)
        mujoco.mju_euler2Quat(q, e[i], order)
        assert same_rotation(ours[i], q, atol=1e-12)
        # extrinsic XYZ(a, b, c) = R_Z(c) R_Y(b) R_X(a) = intrinsic 'zyx' of reversed angles
        qx = np.zeros(4)
        mujoco.mju_euler2Quat(qx, e[i], order.upper())
        assert same_rotation(rot.euler_to_quat(e[i, ::-1], order[::-1]), qx, atol=1e-12)


HINGE_XML = """
<mujoco>
  <worldbody>
    <body name="parent" pos="0 0 1" quat="{pq}">
      <joint name="free_x" type="hinge" axis="1 0 0"/>
      <joint name="free_y" type="hinge" axis="0 1 0"/>
      <joint name="free_z" type="hinge" axis="0 0 1"/>
      <geom type="sphere" size="0.1"/>
      <body name="child" pos="0.3 0 0" quat="{cq}">
        <joint name="c_x" type="hinge" axis="1 0 0"/>
        <joint name="c_y" type="hinge" axis="0 1 0"/>
        <joint name="c_z" type="hinge" axis="0 0 1"/>
        <geom type="sphere" size="0.1"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_hinge_xyz_matches_mj_kinematics():
    rng = np.random.default_rng(7)
    pq = np.array([1.0, 0.0, 0.0, 0.0])
    cq = rand_quat(rng, ())
    model = mujoco.MjModel.from_xml_string(HINGE_XML.format(pq=" ".join(map(str, pq)), cq=" ".join(map(str, cq))))
    data = mujoco.MjData(model)
    pid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "parent")
    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "child")
    body_cq = model.body_quat[cid].copy()  # MuJoCo normalises it
    for _ in range(10):
        qpos = rng.uniform(-math.pi, math.pi, size=6)
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        qp = rot.hinge_xyz_to_quat(qpos[:3])
        assert same_rotation(data.xquat[pid], qp, atol=1e-10)
        assert np.allclose(data.xmat[pid].reshape(3, 3), rot.hinge_xyz_to_matrix(qpos[:3]), atol=1e-10)
        assert np.allclose(data.xmat[pid].reshape(3, 3), rot.euler_to_matrix(qpos[:3], "xyz"), atol=1e-10)
        # child: world = parent * body_quat * hinges
        qc = rot.quat_mul(qp, rot.quat_mul(body_cq, rot.hinge_xyz_to_quat(qpos[3:])))
        assert same_rotation(data.xquat[cid], qc, atol=1e-10)
        # and back: local hinge rotation -> angles reproduce the local rotation
        local = rot.quat_mul(rot.quat_inverse(rot.quat_mul(data.xquat[pid], body_cq)), data.xquat[cid])
        ang = rot.quat_to_hinge_xyz(local)
        assert same_rotation(rot.hinge_xyz_to_quat(ang), local, atol=1e-9)
        if np.abs(qpos[4]) < math.pi / 2:
            assert np.allclose(rot.wrap_angle(ang - qpos[3:]), 0.0, atol=1e-8)
        assert np.allclose(rot.matrix_to_hinge_xyz(rot.hinge_xyz_to_matrix(ang)), ang, atol=1e-9)


# ---------------------------------------------------------------------------
# slerp, wrap, yaw
# ---------------------------------------------------------------------------


def test_slerp():
    rng = np.random.default_rng(8)
    a = rand_quat(rng, (2, 3))
    b = rand_quat(rng, (2, 3))
    assert same_rotation(rot.quat_slerp(a, b, 0.0), a, atol=1e-12)
    assert same_rotation(rot.quat_slerp(a, b, 1.0), b, atol=1e-12)
    m = rot.quat_slerp(a, -b, 0.5)  # sign of b irrelevant: shortest path
    d = rot.quat_distance(a, b)
    assert np.allclose(rot.quat_distance(a, m), d / 2, atol=1e-9)
    assert np.allclose(rot.quat_distance(m, b), d / 2, atol=1e-9)
    t = rng.uniform(size=(2, 3))
    mt = rot.quat_slerp(a, b, t)
    assert np.allclose(rot.quat_distance(a, mt), t * d, atol=1e-9)
    # t broadcast over a trailing leading dim
    t3 = np.array([0.0, 0.25, 1.0])
    assert rot.quat_slerp(a, b, t3).shape == (2, 3, 4)
    # nearly equal quaternions stay finite and unit
    c = rot.quat_normalize(a + 1e-10)
    s = rot.quat_slerp(a, c, 0.3)
    assert np.all(np.isfinite(s)) and np.allclose(np.linalg.norm(s, axis=-1), 1.0)
    at = torch.tensor(a[0, 0], requires_grad=True)
    out = rot.quat_slerp(at, at.detach().clone(), torch.tensor(0.5))
    out.sum().backward()
    assert torch.isfinite(at.grad).all()


def test_wrap_angle():
    x = np.array([0.0, math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 2 * math.pi, 7.0, -7.0, 1e-20, -1e-20])
    w = rot.wrap_angle(x)
    assert np.all(w > -math.pi) and np.all(w <= math.pi)
    assert np.allclose(np.cos(w), np.cos(x)) and np.allclose(np.sin(w), np.sin(x), atol=1e-12)
    assert np.isclose(w[1], math.pi) and np.isclose(w[2], math.pi)
    assert rot.wrap_angle(np.float32(4.0)).dtype == np.float32
    assert torch.allclose(rot.wrap_angle(torch.tensor([4.0])), torch.tensor([4.0 - 2 * math.pi]))


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_yaw(backend):
    rng = np.random.default_rng(9)
    q_np = rand_quat(rng, (2, 3))
    q = as_backend(q_np, backend)
    yaw = to_np(rot.quat_yaw(q))
    fwd = rot.quat_apply(q_np, np.array([1.0, 0.0, 0.0]))
    assert np.allclose(yaw, np.arctan2(fwd[..., 1], fwd[..., 0]))
    yq = to_np(rot.yaw_quat(q))
    assert np.allclose(yq[..., 1:3], 0.0) and np.all(yq[..., 0] >= 0)
    assert np.allclose(rot.quat_yaw(yq), yaw)
    r = to_np(rot.remove_yaw(q))
    assert np.allclose(rot.quat_mul(yq, r), q_np, atol=1e-12)  # q = yaw * rest
    rf = rot.quat_apply(r, np.array([1.0, 0.0, 0.0]))
    assert np.allclose(rf[..., 1], 0.0, atol=1e-12) and np.all(rf[..., 0] >= 0)
    assert np.allclose(rot.quat_yaw(r), 0.0, atol=1e-12)
    # pure yaw in, same yaw out; yaw of hinge-z rotation
    ang = rng.uniform(-math.pi, math.pi, size=7)
    assert np.allclose(rot.quat_yaw(rot.quat_from_yaw(ang)), ang)
    assert np.allclose(rot.quat_yaw(rot.euler_to_quat(np.stack([ang, 0.3 * ang, 0 * ang], -1), "zyx")), ang)
    # degenerate: x-axis straight up -> 0, finite gradient
    qd = torch.tensor(rot.axis_angle_to_quat(np.array([0.0, -math.pi / 2, 0.0])), requires_grad=True)
    rot.quat_yaw(qd).backward()
    assert torch.isfinite(qd.grad).all()


# ---------------------------------------------------------------------------
# dtypes, gradients, properties
# ---------------------------------------------------------------------------


def test_dtypes():
    rng = np.random.default_rng(10)
    q32 = rand_quat(rng, (4,)).astype(np.float32)
    aa32 = rand_aa(rng, (4,)).astype(np.float32)
    assert rot.quat_to_matrix(q32).dtype == np.float32
    assert rot.matrix_to_quat(rot.quat_to_matrix(q32)).dtype == np.float32
    assert rot.axis_angle_to_quat(aa32).dtype == np.float32
    assert rot.matrix_to_euler(rot.quat_to_matrix(q32), "zxy").dtype == np.float32
    assert rot.quat_mul(q32, q32).dtype == np.float32
    assert rot.quat_mul(q32, q32.astype(np.float64)).dtype == np.float64
    assert rot.quat_slerp(q32, q32, 0.5).dtype == np.float32  # python scalar does not promote
    assert rot.quat_to_matrix(q32.astype(np.float64)).dtype == np.float64
    assert isinstance(rot.quat_to_matrix([1.0, 0, 0, 0]), np.ndarray)
    # torch keeps dtype; numpy partners follow the tensor
    t32 = torch.tensor(q32)
    assert rot.quat_to_matrix(t32).dtype == torch.float32
    out = rot.quat_mul(t32, q32.astype(np.float64))
    assert isinstance(out, torch.Tensor) and out.dtype == torch.float32
    # inputs are not modified
    q = rand_quat(rng, (3,))
    q_copy = q.copy()
    rot.quat_standardize(-q)
    rot.matrix_to_quat(rot.quat_to_matrix(q))
    assert np.array_equal(q, q_copy)


def test_gradcheck_at_identity_and_generic():
    dt = torch.float64
    zero = torch.zeros(3, dtype=dt, requires_grad=True)
    tiny = torch.tensor([1e-5, -2e-5, 3e-6], dtype=dt, requires_grad=True)
    generic = torch.tensor([0.3, -1.2, 0.7], dtype=dt, requires_grad=True)
    ident = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=dt, requires_grad=True)
    for x in (zero, tiny, generic):
        assert torch.autograd.gradcheck(rot.axis_angle_to_quat, (x,))
        assert torch.autograd.gradcheck(rot.axis_angle_to_matrix, (x,))
    assert torch.autograd.gradcheck(rot.quat_to_axis_angle, (ident,))
    q = torch.tensor([0.5, -0.3, 0.6, 0.2], dtype=dt, requires_grad=True)
    assert torch.autograd.gradcheck(rot.quat_to_axis_angle, (q,))
    assert torch.autograd.gradcheck(rot.quat_to_matrix, (q,))
    # matrix_to_quat at identity and near a 180 degree turn (x-row branch)
    eye = torch.eye(3, dtype=dt, requires_grad=True)
    assert torch.autograd.gradcheck(rot.matrix_to_quat, (eye,))
    R_big = rot.axis_angle_to_matrix(torch.tensor([3.0, 0.2, -0.1], dtype=dt)).requires_grad_(True)
    assert torch.autograd.gradcheck(rot.matrix_to_quat, (R_big,))
    R_gen = rot.euler_to_matrix(generic.detach(), "zxy").requires_grad_(True)
    assert torch.autograd.gradcheck(lambda R: rot.matrix_to_euler(R, "zxy"), (R_gen,))
    six = torch.randn(2, 6, dtype=dt, generator=torch.Generator().manual_seed(0), requires_grad=True)
    assert torch.autograd.gradcheck(rot.sixd_to_matrix, (six,))
    # angular velocity of identical rotations, and slerp of nearly equal ones
    q0 = torch.tensor([0.5, -0.3, 0.6, 0.2], dtype=dt)
    q0 = q0 / q0.norm()
    q1 = q0.clone()  # gradcheck perturbs its input in place: keep the partner separate
    q0.requires_grad_(True)
    assert torch.autograd.gradcheck(lambda a: rot.quat_to_angular_velocity(a, q1, 0.1), (q0,))
    assert torch.autograd.gradcheck(lambda a: rot.quat_to_angular_velocity(q1, a, 0.1, frame="local"), (q0,))
    assert torch.autograd.gradcheck(lambda a: rot.quat_slerp(a, q1, 0.3), (q0,))
    assert torch.autograd.gradcheck(lambda a: rot.quat_slerp(q1, a, 0.3), (q0,))


def test_gradients_finite_everywhere_special():
    q = torch.tensor(special_quats(), requires_grad=True)
    outs = [
        rot.quat_to_axis_angle(q),
        rot.matrix_to_quat(rot.quat_to_matrix(q)),
        rot.matrix_to_axis_angle(rot.quat_to_matrix(q)),
        rot.quat_distance(q, q.detach()),
        rot.quat_to_euler(q, "xyz"),
        rot.remove_yaw(q),
    ]
    for o in outs:
        (g,) = torch.autograd.grad(o.sum(), q)
        assert torch.isfinite(g).all()
    aa = torch.zeros(4, 3, dtype=torch.float64, requires_grad=True)
    (g,) = torch.autograd.grad(rot.axis_angle_to_quat(aa).sum() + rot.axis_angle_to_matrix(aa).sum(), aa)
    assert torch.isfinite(g).all()


unit_quats = st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
    lambda v: sum(x * x for x in v) > 1e-3
).map(lambda v: np.asarray(v) / np.linalg.norm(v))


def test_euler_angles_near_gimbal_lock_give_back_the_matrix():
    """Within 1e-6 rad of the lock the first angle comes from the third (a Hypothesis draw, order yxz
    with the middle angle 4e-8 from 90 degrees, was 6e-8 off before); at the lock the third is 0; the
    numpy mirror agrees."""
    from kinpoly.geometry.fast import EulerOrders

    rng = np.random.default_rng(4)
    for order in ORDERS:
        for gap in (1e-3, 1e-6 * 1.01, 1e-6 * 0.99, 4e-8, 1e-10, 1e-13, 0.0):
            for sign in (1.0, -1.0):
                e = np.array([rng.uniform(-3, 3), sign * (math.pi / 2 - gap), rng.uniform(-3, 3)])
                R = rot.euler_to_matrix(e, order)
                back = rot.matrix_to_euler(R, order)
                assert np.abs(rot.euler_to_matrix(back, order) - R).max() < 1e-12, (order, gap, sign)
                assert -math.pi <= back[0] <= math.pi and -math.pi <= back[2] <= math.pi
                np.testing.assert_allclose(EulerOrders((order,)).from_matrix(R[None])[0], back, rtol=0, atol=1e-12)
                if gap < rot.GIMBAL_LOCK:
                    assert back[2] == 0.0
    q = np.array([0.7071067811865476, 0.7071067811865476, 0.0, 4.2e-8])
    q /= np.linalg.norm(q)
    R = rot.quat_to_matrix(q)
    assert np.abs(rot.euler_to_matrix(rot.quat_to_euler(q, "yxz"), "yxz") - R).max() < 1e-12


@settings(max_examples=60, deadline=None)
@given(unit_quats, unit_quats, st.sampled_from(ORDERS))
def test_properties(a, b, order):
    Ra, Rb = rot.quat_to_matrix(a), rot.quat_to_matrix(b)
    assert np.allclose(rot.quat_to_matrix(rot.quat_mul(a, b)), Ra @ Rb, atol=1e-12)
    assert same_rotation(rot.matrix_to_quat(Ra), a, atol=1e-9)
    assert np.allclose(rot.euler_to_matrix(rot.quat_to_euler(a, order), order), Ra, atol=1e-8)
    assert same_rotation(rot.axis_angle_to_quat(rot.quat_to_axis_angle(a)), a, atol=1e-9)
    d = rot.quat_distance(a, b)
    assert 0 <= d <= math.pi + 1e-12
    assert np.isclose(d, rot.quat_distance(b, a), atol=1e-9)
    assert np.isclose(d, np.linalg.norm(rot.matrix_to_axis_angle(Ra.T @ Rb)), atol=1e-7)


def test_euler_rows_equal_the_per_order_functions():
    """EulerRows (every row its own order) gives what euler_to_matrix / matrix_to_euler give order by
    order (to float64 rounding: torch's vectorized atan2 may differ in the last bit), for torch and numpy,
    with leading dims, gimbal lock and gradients."""
    rng = np.random.default_rng(3)
    orders = ["yxz", "zxy", "xyz", "zyx", "yxz", "xzy", "yzx"]
    rows = rot.EulerRows(orders)
    e = rand_euler(rng, (5, 2, len(orders)))
    e[0, 0, 2, 1] = np.pi / 2  # a row at gimbal lock
    R = rows.to_matrix(e)
    assert isinstance(R, np.ndarray) and R.shape == (5, 2, len(orders), 3, 3)
    back = rows.to_euler(R)
    for r, order in enumerate(orders):
        assert np.array_equal(R[..., r, :, :], rot.euler_to_matrix(e[..., r, :], order))
        assert np.allclose(back[..., r, :], rot.matrix_to_euler(R[..., r, :, :], order), rtol=0, atol=1e-15)
    assert back[0, 0, 2, 2] == 0.0  # locked: the third angle is 0, as matrix_to_euler
    assert np.allclose(rows.to_matrix(back), R, atol=1e-12)
    t = torch.tensor(e[1], requires_grad=True)
    loss = (rows.to_euler(rows.to_matrix(t) @ rows.to_matrix(0.5 * t)) ** 2).sum()
    ref = sum((rot.matrix_to_euler(rot.euler_to_matrix(t[:, r], o) @ rot.euler_to_matrix(0.5 * t[:, r], o), o) ** 2).sum()
              for r, o in enumerate(orders))
    g, g_ref = torch.autograd.grad(loss, t)[0], torch.autograd.grad(ref, t)[0]
    assert torch.allclose(g, g_ref, atol=1e-12)
    with pytest.raises(ValueError, match="end in"):
        rows.to_matrix(np.zeros((2, 3)))
