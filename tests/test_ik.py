"""Batched inverse kinematics (humanoid.ik): exact Jacobians, convergence on reachable targets, limits."""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch

from kinpoly.errors import KinpolyError
from kinpoly.humanoid import ik
from kinpoly.humanoid.fk import rest_qpos
from kinpoly.humanoid.hinges import hinge_axis_names
from kinpoly.humanoid.skeleton import MUJOCO_NAMES, NQ
from kinpoly.synth.common import blend_poses


def _cols(bodies) -> np.ndarray:
    return np.array([7 + 3 * (MUJOCO_NAMES.index(b) - 1) + i for b in bodies for i in range(3)])


def _limits(bodies) -> np.ndarray:
    return np.concatenate([ik.hinge_limits(b) for b in bodies])


def _motion(T: int, bodies, rng: np.random.Generator, amplitude: float = 0.4) -> np.ndarray:
    """A smooth motion (T, 76): the rest pose moving forward with the elbows and knees bent, the hinges
    of ``bodies`` swinging sinusoidally about random middles, all inside the joint limits."""
    q = np.repeat(rest_qpos()[None], T, axis=0)
    q[:, 0] = np.linspace(0.0, 1.0, T)
    names = hinge_axis_names()
    for hinge, angle in (("L_Elbow_z", -1.0), ("R_Elbow_z", 1.0), ("L_Knee_y", 0.6), ("R_Knee_y", 0.6),
                         ("L_Shoulder_x", -1.0), ("R_Shoulder_x", 1.0)):
        q[:, 7 + names.index(hinge)] = angle
    cols, lim = _cols(bodies), _limits(bodies)
    mid = q[0, cols] + rng.uniform(-0.3, 0.3, len(cols))
    t = np.arange(T)[:, None] / 30.0
    swing = amplitude * np.sin(2 * np.pi * rng.uniform(0.3, 1.0, len(cols)) * t + rng.uniform(0, 2 * np.pi, len(cols)))
    q[:, cols] = np.clip(mid + swing, lim[:, 0] + 1e-3, lim[:, 1] - 1e-3)
    return q


def _other(q: np.ndarray, bodies, rng: np.random.Generator, change: float = 0.5) -> np.ndarray:
    """``q`` with the hinges of ``bodies`` moved by up to ``change`` rad (a constant offset per hinge
    plus a slow drift), inside the limits: a pose whose targets are reachable from ``q``."""
    cols, lim = _cols(bodies), _limits(bodies)
    t = np.linspace(0.0, 1.0, len(q))[:, None]
    offset = rng.uniform(-change, change, len(cols)) * (0.5 + 0.5 * np.cos(np.pi * t))
    out = q.copy()
    out[:, cols] = np.clip(q[:, cols] + offset, lim[:, 0] + 1e-3, lim[:, 1] - 1e-3)
    return out


LIMBS = ("L_Shoulder", "L_Elbow", "L_Wrist", "R_Hip", "R_Knee", "R_Ankle")


def test_jacobian_matches_finite_differences_for_points_and_root():
    rng = np.random.default_rng(0)
    q = _motion(4, ik.ARMS + ik.LEGS + ik.SPINE, rng)
    targets = {"L_Hand": np.zeros((4, 3)), ("R_Toe", (0.0, 0.04, 0.0)): np.zeros((4, 3)), "Head": np.zeros((4, 3))}
    prob = ik._Problem(q, targets, None, list(ik.ARMS + ik.LEGS + ik.SPINE), "xz", 1e-4, 1e-4, None)
    x = prob.x0 + rng.normal(scale=0.2, size=prob.x0.shape)
    r, pos, mats = prob.residual(x)
    J = prob.jacobian(x, pos, mats)
    eps = 1e-6
    for i in range(prob.n):
        xp = x.copy()
        xp[:, i] += eps
        numeric = (prob.residual(xp)[0].numpy() - r.numpy()) / eps
        np.testing.assert_allclose(J[..., i], numeric, atol=1e-5)


def test_linear_step_solves_the_coupled_system():
    """The conjugate-gradient step equals a dense solve of blockdiag(blocks) + smooth D2^T D2 (to the
    accuracy a damped Gauss-Newton step needs)."""
    rng = np.random.default_rng(1)
    T, n = 7, 3
    q = np.repeat(rest_qpos()[None], T, axis=0)
    prob = ik._Problem(q, {"L_Hand": np.zeros((T, 3))}, None, ["L_Shoulder"], "", 1e-4, 0.3, None)
    m = rng.normal(size=(T, n, n))
    blocks = m @ np.swapaxes(m, 1, 2) + 0.1 * np.eye(n)
    rhs = rng.normal(size=(T, n))
    D2 = np.zeros((T - 2, T))
    for i in range(T - 2):
        D2[i, i:i + 3] = (1.0, -2.0, 1.0)
    dense = np.kron(0.3 * D2.T @ D2, np.eye(n))
    for t in range(T):
        dense[t * n:(t + 1) * n, t * n:(t + 1) * n] += blocks[t]
    expected = np.linalg.solve(dense, rhs.reshape(-1)).reshape(T, n)
    np.testing.assert_allclose(ik._solve_step(prob, blocks, rhs), expected, atol=1e-3 * np.abs(expected).max())


def test_reaches_another_poses_hand_and_foot_over_300_frames_in_seconds():
    """Targets from a known pose (same root, other arm and leg angles) are reachable: the solve from a
    different pose gets within 5 mm at every frame, inside the limits, in a few seconds."""
    torch.set_num_threads(1)
    rng = np.random.default_rng(2)
    T = 300
    start = _motion(T, LIMBS, rng)
    goal = _other(start, LIMBS, rng)
    keys = ("L_Hand", ("L_Hand", (0.0, 0.03, 0.0)), "R_Ankle", "R_Toe", ("R_Toe", (0.0, 0.04, 0.0)))
    targets = ik.point_positions(goal, keys)
    t0 = time.perf_counter()
    out = ik.solve_ik(start, targets, joints=LIMBS)
    elapsed = time.perf_counter() - t0
    errors = ik.target_errors(out, targets)
    worst = max(float(e.max()) for e in errors.values())
    assert worst < 5e-3, f"worst target error {worst * 1000:.1f} mm"
    assert np.median(np.concatenate(list(errors.values()))) < 1e-3
    lim = _limits(LIMBS)
    h = out[:, _cols(LIMBS)]
    assert np.all(h >= lim[:, 0] - 1e-9) and np.all(h <= lim[:, 1] + 1e-9)
    assert elapsed < 10.0, f"{elapsed:.1f} s for 300 frames, two limbs"


def test_only_the_chosen_joints_move():
    rng = np.random.default_rng(3)
    q = _motion(20, ik.ARMS + ik.LEGS, rng)
    goal = ik.point_positions(_other(q, ("R_Shoulder", "R_Elbow"), rng), ["R_Hand"])
    out = ik.solve_ik(q, goal, joints=("R_Shoulder", "R_Elbow"))
    moved = np.nonzero(np.abs(out - q).max(axis=0) > 0)[0]
    assert set(moved) <= set(_cols(("R_Shoulder", "R_Elbow")))
    assert ik.target_errors(out, goal)["R_Hand"].max() < 2e-3


def test_unreachable_targets_stay_inside_the_limits_and_the_narrowed_ones():
    rng = np.random.default_rng(4)
    q = _motion(30, ik.LEGS, rng)
    far = {"R_Ankle": ik.point_positions(q, ["R_Ankle"])["R_Ankle"] + np.array([0.0, 0.0, 2.0]),
           "L_Ankle": ik.point_positions(q, ["L_Ankle"])["L_Ankle"] + np.array([0.0, 0.0, -2.0])}
    out = ik.solve_ik(q, far, joints=ik.LEGS, limits=ik.KNEE_LIMITS, iters=15)
    lim = _limits(ik.LEGS)
    h = out[:, _cols(ik.LEGS)]
    assert np.all(h >= lim[:, 0] - 1e-12) and np.all(h <= lim[:, 1] + 1e-12)
    names = hinge_axis_names()
    for knee in ("L_Knee_y", "R_Knee_y"):
        assert out[:, 7 + names.index(knee)].min() >= 0.0  # no hyperextension when narrowed


def test_masked_frames_keep_their_pose():
    rng = np.random.default_rng(5)
    q = _motion(40, ik.ARMS, rng)
    goal = ik.point_positions(_other(q, ik.ARMS, rng), ["L_Hand"])
    w = np.zeros(40)
    w[20:] = 1.0
    out = ik.solve_ik(q, goal, {"L_Hand": w}, joints=ik.ARMS, smooth=0.0)
    np.testing.assert_array_equal(out[:20], q[:20])
    assert ik.target_errors(out, goal)["L_Hand"][20:].max() < 2e-3


def test_blend_poses_ends_exactly_keeps_a_raised_arm_raised_and_stays_in_limits():
    rng = np.random.default_rng(6)
    a = _motion(5, ik.ARMS + ik.LEGS, rng)
    b = a.copy()
    col = 7 + 3 * (MUJOCO_NAMES.index("L_Shoulder") - 1) + 1  # the middle hinge of "zxy"
    b[:, col] = np.deg2rad(150.0)  # past 90 degrees: Euler angles have a twin triple for it
    out = blend_poses(a, b, np.array([0.0, 1.0, 0.0, 1.0, 1.0]), ik.ARMS + ik.LEGS)
    np.testing.assert_allclose(out[[0, 2]], a[[0, 2]], atol=1e-9)
    np.testing.assert_allclose(out[[1, 3, 4]], b[[1, 3, 4]], atol=1e-9)  # the same triple, not its twin
    half = blend_poses(a, b, np.full(5, 0.5), ik.ARMS + ik.LEGS)
    for body in ik.ARMS + ik.LEGS:
        k = 7 + 3 * (MUJOCO_NAMES.index(body) - 1)
        lim = ik.hinge_limits(body)
        assert np.all(half[:, k:k + 3] >= lim[:, 0]) and np.all(half[:, k:k + 3] <= lim[:, 1])


def test_bad_inputs_are_errors():
    q = np.repeat(rest_qpos()[None], 3, axis=0)
    with pytest.raises(KinpolyError, match="unknown body"):
        ik.solve_ik(q, {"Nose": np.zeros((3, 3))})
    with pytest.raises(KinpolyError, match=r"\(3, 3\)"):
        ik.solve_ik(q, {"L_Hand": np.zeros((2, 3))})
    with pytest.raises(KinpolyError, match="Pelvis"):
        ik.solve_ik(q, {"L_Hand": np.zeros((3, 3))}, joints=("Pelvis",))
    with pytest.raises(KinpolyError, match="qpos"):
        ik.solve_ik(np.zeros((3, NQ - 1)), {"L_Hand": np.zeros((3, 3))})
