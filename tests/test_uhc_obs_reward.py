"""UHC observation (640-D T_AC) and imitation reward: shapes, slow per-env/per-joint references,
yaw/translation invariances, zero-error cases, monotonicity, and a timing print."""

from __future__ import annotations

import math
import time

import mujoco
import numpy as np
import pytest
import torch
from conftest import random_qpos

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.mjcf import build_model
import kinpoly.uhc as uhc
from kinpoly.uhc.observation import OBS_DIM, OBS_TERMS, observation, observation_slices, prepare_inputs
from kinpoly.uhc.reward import (REWARD_TERMS, ResidualNormalization, RewardScales, RewardWeights,
                                imitation_reward, weights_total)

N = 5
ATOL = 1e-9


@pytest.fixture(scope="module")
def model():
    return build_model()


def _batch(seed: int, n: int = N):
    rng = np.random.default_rng(seed)
    qpos = random_qpos(rng, n)
    target = random_qpos(rng, n)
    qvel = rng.normal(size=(n, 75))
    target_qvel = rng.normal(size=(n, 75))
    residual = rng.normal(scale=50.0, size=(n, 6))
    return qpos, qvel, target, target_qvel, residual


def _t(a):
    return torch.as_tensor(np.asarray(a, dtype=np.float64))


def _terms(qpos, qvel, target) -> dict[str, np.ndarray]:
    o = observation(_t(qpos), _t(qvel), _t(target)).numpy()
    return {name: o[:, s] for name, s in observation_slices().items()}


# ---------------------------------------------------------------------------
# slow reference: one env, one joint at a time, MuJoCo for the bodies
# ---------------------------------------------------------------------------


def _std(q):
    q = np.asarray(q, dtype=np.float64)
    return -q if q[0] < 0 else q


def _wrap(a: float) -> float:
    """wrap_angle on one scalar (the rotations module returns numpy scalars as shape (1,))."""
    return float(np.asarray(rot.wrap_angle(np.float64(a))).reshape(-1)[0])


def _bodies(model, qpos):
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    return data.xpos[1:25].copy(), data.xquat[1:25].copy()


def _heading(q):
    """Yaw of the rotated x-axis and the pure-yaw quaternion, computed independently of quat_yaw."""
    fx = rot.quat_apply(np.asarray(q, dtype=np.float64), np.array([1.0, 0.0, 0.0]))
    yaw = math.atan2(fx[1], fx[0])
    return yaw, rot.axis_angle_to_quat(np.array([0.0, 0.0, yaw]))


def _reference_obs(model, qpos, qvel, target) -> dict[str, np.ndarray]:
    out = {name: [] for name in OBS_TERMS}
    for e in range(qpos.shape[0]):
        q, v, tq = qpos[e], qvel[e], target[e]
        sp, sq = _bodies(model, q)
        tp, tqq = _bodies(model, tq)
        yaw_s, h = _heading(q[3:7])
        yaw_t, _ = _heading(tq[3:7])
        hc = rot.quat_conjugate(h)
        root_ac = _std(rot.quat_mul(hc, q[3:7]))
        out["root_rot_ac"].append(root_ac)
        out["sim_pose_ac"].append([q[2], *root_ac, *[q[7 + i] for i in range(69)]])
        out["target_pose_ac"].append([tq[2], *_std(rot.quat_mul(hc, tq[3:7])), *[tq[7 + i] for i in range(69)]])
        dpos = [tq[i] - q[i] for i in range(3)]
        drot = _std(rot.quat_mul(tq[3:7], rot.quat_conjugate(q[3:7])))
        dh = [_wrap(tq[7 + i] - q[7 + i]) for i in range(69)]
        out["pose_diff"].append([*dpos, *drot, *dh])
        out["qvel"].append([v[i] for i in range(75)])
        out["heading_diff"].append([_wrap(yaw_t - yaw_s)])
        tj, dj, jr, jd = [], [], [], []
        for k in range(24):
            tj.extend(rot.quat_apply_inverse(h, tp[k] - q[:3]))
            dj.extend(rot.quat_apply_inverse(h, sp[k] - tp[k]))
            jr.extend(_std(sq[k]))
            d_world = rot.quat_mul(tqq[k], rot.quat_conjugate(sq[k]))
            jd.extend(_std(rot.quat_mul(rot.quat_mul(hc, d_world), h)))  # conj(h) d h
        out["target_jpos_ac"].append(tj)
        out["jpos_diff_ac"].append(dj)
        out["sim_jrot_world"].append(jr)
        out["jrot_diff_ac"].append(jd)
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}


def _reference_reward(model, qpos, qvel, target, target_qvel, residual, norm=ResidualNormalization()):
    w, k = RewardWeights(), RewardScales()
    totals, terms = [], {n: [] for n in REWARD_TERMS}
    for e in range(qpos.shape[0]):
        sp, sq = _bodies(model, qpos[e])
        tp, tqq = _bodies(model, target[e])
        e_jr = e_jp = 0.0
        for j in range(24):
            a, b = sq[j] / np.linalg.norm(sq[j]), tqq[j] / np.linalg.norm(tqq[j])
            ang = 2.0 * math.acos(min(1.0, abs(float(a @ b))))
            e_jr += ang * ang
            e_jp += sum((sp[j, i] - tp[j, i]) ** 2 for i in range(3))
        e_jv = sum((qvel[e, i] - target_qvel[e, i]) ** 2 for i in range(75))
        div = [norm.force] * 3 + [norm.torque] * 3
        e_res = sum((residual[e, i] / div[i]) ** 2 for i in range(6))
        r = {"jr": math.exp(-k.jr * e_jr), "jp": math.exp(-k.jp * e_jp), "jv": math.exp(-k.jv * e_jv),
             "res": math.exp(-k.res * e_res)}
        for n in r:
            terms[n].append(r[n])
        totals.append(w.jr * r["jr"] + w.jp * r["jp"] + w.jv * r["jv"] + w.res * r["res"])
    return np.array(totals), {n: np.array(v) for n, v in terms.items()}


# ---------------------------------------------------------------------------
# tests
# ---------------------------------------------------------------------------


def test_shape_and_slices():
    qpos, qvel, target, _, _ = _batch(0)
    o = observation(_t(qpos), _t(qvel), _t(target))
    assert o.shape == (N, 640) and OBS_DIM == 640 and o.dtype == torch.float64
    assert torch.isfinite(o).all()
    slices = observation_slices()
    assert list(slices) == list(OBS_TERMS)
    assert sum(size for _, size in OBS_TERMS.values()) == 640
    start = 0
    x = prepare_inputs(_t(qpos), _t(qvel), _t(target))
    for name, s in slices.items():
        fn, size = OBS_TERMS[name]
        assert s.start == start and s.stop - s.start == size
        torch.testing.assert_close(o[:, s], fn(x), rtol=0, atol=0)
        start = s.stop
    assert start == 640
    assert [size for _, size in OBS_TERMS.values()] == [4, 74, 74, 76, 75, 1, 72, 72, 96, 96]
    # float32 works too
    o32 = observation(_t(qpos).float(), _t(qvel).float(), _t(target).float())
    assert o32.dtype == torch.float32 and o32.shape == (N, 640)


def test_bad_shapes_raise():
    qpos, qvel, target, tqv, res = _batch(0)
    with pytest.raises(ValueError):
        observation(_t(qpos[:, :75]), _t(qvel), _t(target))
    with pytest.raises(ValueError):
        observation(_t(qpos), _t(qvel[:3]), _t(target))
    with pytest.raises(ValueError):
        imitation_reward(_t(qpos), _t(qvel), _t(target), _t(tqv), _t(res[:, :3]))


@pytest.mark.parametrize("seed", [1, 2])
def test_terms_match_slow_reference(model, seed):
    qpos, qvel, target, _, _ = _batch(seed)
    got = _terms(qpos, qvel, target)
    ref = _reference_obs(model, qpos, qvel, target)
    for name in OBS_TERMS:
        assert got[name].shape == ref[name].shape, name
        np.testing.assert_allclose(got[name], ref[name], atol=ATOL, rtol=0, err_msg=name)


@pytest.mark.parametrize("seed", [3, 4])
def test_reward_matches_slow_reference(model, seed):
    qpos, qvel, target, tqv, res = _batch(seed)
    # a target close to the sim pose so that no term underflows to 0
    rng = np.random.default_rng(seed)
    near = qpos.copy()
    near[:, :3] += rng.normal(scale=0.02, size=(N, 3))
    near[:, 3:7] = rot.quat_mul(rot.axis_angle_to_quat(rng.normal(scale=0.05, size=(N, 3))), qpos[:, 3:7])
    near[:, 7:] += rng.normal(scale=0.05, size=(N, 69))
    for tgt in (target, near):
        total, terms = imitation_reward(_t(qpos), _t(qvel), _t(tgt), _t(tqv), _t(res))
        ref_total, ref_terms = _reference_reward(model, qpos, qvel, tgt, tqv, res)
        assert total.shape == (N,) and set(terms) == set(REWARD_TERMS)
        np.testing.assert_allclose(total.numpy(), ref_total, atol=1e-9, rtol=1e-7)
        for n in REWARD_TERMS:
            assert terms[n].shape == (N,)
            np.testing.assert_allclose(terms[n].numpy(), ref_terms[n], atol=1e-9, rtol=1e-7, err_msg=n)
    assert (ref_terms["jr"] > 0.01).all() and (ref_terms["jp"] > 0.01).all()


def _yaw_shift(qpos, qvel, yaw, shift):
    """Turn poses (and velocities) about world z by yaw and translate them by shift (xy)."""
    qz = rot.quat_from_yaw(np.float64(yaw))
    q, v = qpos.copy(), qvel.copy()
    q[:, :3] = rot.quat_apply(qz, qpos[:, :3]) + np.array([shift[0], shift[1], 0.0])
    q[:, 3:7] = rot.quat_mul(qz, qpos[:, 3:7])
    v[:, :3] = rot.quat_apply(qz, qvel[:, :3])  # world linear velocity turns; local angular does not
    return q, v, qz


def test_yaw_and_translation_invariance():
    qpos, qvel, target, tqv, res = _batch(5)
    yaw, shift = 1.234, (3.0, -1.5)
    q2, v2, qz = _yaw_shift(qpos, qvel, yaw, shift)
    t2, tv2, _ = _yaw_shift(target, tqv, yaw, shift)
    a, b = _terms(qpos, qvel, target), _terms(q2, v2, t2)
    for name in ("root_rot_ac", "sim_pose_ac", "target_pose_ac", "heading_diff", "target_jpos_ac",
                 "jpos_diff_ac", "jrot_diff_ac"):
        np.testing.assert_allclose(b[name], a[name], atol=ATOL, rtol=0, err_msg=name)
    # world terms change only as a world rotation by qz would
    pa, pb = a["pose_diff"], b["pose_diff"]
    np.testing.assert_allclose(pb[:, :3], rot.quat_apply(qz, pa[:, :3]), atol=ATOL)
    drot = rot.quat_standardize(rot.quat_mul(rot.quat_mul(qz, pa[:, 3:7]), rot.quat_conjugate(qz)))
    np.testing.assert_allclose(pb[:, 3:7], drot, atol=ATOL)
    np.testing.assert_allclose(pb[:, 7:], pa[:, 7:], atol=ATOL)
    np.testing.assert_allclose(b["qvel"][:, :3], rot.quat_apply(qz, a["qvel"][:, :3]), atol=ATOL)
    np.testing.assert_allclose(b["qvel"][:, 3:], a["qvel"][:, 3:], atol=0)
    jr_a = a["sim_jrot_world"].reshape(N, 24, 4)
    jr_b = b["sim_jrot_world"].reshape(N, 24, 4)
    np.testing.assert_allclose(jr_b, rot.quat_standardize(rot.quat_mul(qz, jr_a)), atol=ATOL)
    # and the reward (all world distances / angles / norms) is unchanged
    ra, ta = imitation_reward(_t(qpos), _t(qvel), _t(target), _t(tqv), _t(res))
    rb, tb = imitation_reward(_t(q2), _t(v2), _t(t2), _t(tv2), _t(res))
    torch.testing.assert_close(rb, ra, atol=1e-9, rtol=1e-9)


def test_target_equal_sim_zero_differences():
    qpos, qvel, _, _, res = _batch(6)
    o = _terms(qpos, qvel, qpos)
    ident = np.tile([1.0, 0.0, 0.0, 0.0], (N, 24))
    np.testing.assert_array_equal(o["pose_diff"][:, :3], 0.0)
    np.testing.assert_allclose(o["pose_diff"][:, 3:7], np.tile([1.0, 0, 0, 0], (N, 1)), atol=1e-15)
    np.testing.assert_array_equal(o["pose_diff"][:, 7:], 0.0)
    np.testing.assert_array_equal(o["heading_diff"], 0.0)
    np.testing.assert_array_equal(o["jpos_diff_ac"], 0.0)
    np.testing.assert_allclose(o["jrot_diff_ac"], ident, atol=1e-15)
    np.testing.assert_array_equal(o["target_pose_ac"], o["sim_pose_ac"])
    # target joints relative to the (same) root: the root itself sits at the origin
    np.testing.assert_array_equal(o["target_jpos_ac"][:, :3], 0.0)

    w = RewardWeights()
    total, terms = imitation_reward(_t(qpos), _t(qvel), _t(qpos), _t(qvel), _t(res))
    for n in ("jr", "jp", "jv"):
        np.testing.assert_array_equal(terms[n].numpy(), 1.0)
    r_res = np.exp(-((res / 100.0) ** 2).sum(-1))
    np.testing.assert_allclose(terms["res"].numpy(), r_res, rtol=1e-12)
    np.testing.assert_allclose(total.numpy(), 1.0 - w.res * (1.0 - r_res), rtol=0, atol=1e-12)
    total0, _ = imitation_reward(_t(qpos), _t(qvel), _t(qpos), _t(qvel), torch.zeros(N, 6))
    assert (total0.numpy() == 1.0).all(), total0


def test_each_term_decreases_with_its_error():
    qpos, qvel, _, _, _ = _batch(7, n=1)
    q, v = _t(qpos), _t(qvel)
    k = RewardScales()
    amounts = [0.0, 0.05, 0.1, 0.2, 0.4]
    seen = {n: [] for n in REWARD_TERMS}
    for a in amounts:
        # jp: the target shifted by a along x -> every joint is a away, rotations equal
        tgt = q.clone()
        tgt[:, 0] += a
        _, t = imitation_reward(q, v, tgt, v, torch.zeros(1, 6))
        seen["jp"].append(t["jp"].item())
        np.testing.assert_allclose(t["jp"].item(), math.exp(-k.jp * 24 * a * a), rtol=1e-9)
        assert t["jr"].item() == 1.0
        # jr: the target turned by a about world z -> every body is a rad away
        tgt = q.clone()
        tgt[:, 3:7] = rot.quat_mul(rot.quat_from_yaw(torch.tensor([a], dtype=torch.float64)), q[:, 3:7])
        _, t = imitation_reward(q, v, tgt, v, torch.zeros(1, 6))
        seen["jr"].append(t["jr"].item())
        np.testing.assert_allclose(t["jr"].item(), math.exp(-k.jr * 24 * a * a), rtol=1e-7, atol=1e-12)
        # jv: a on every velocity
        _, t = imitation_reward(q, v, q, v + a, torch.zeros(1, 6))
        seen["jv"].append(t["jv"].item())
        np.testing.assert_allclose(t["jv"].item(), math.exp(-k.jv * 75 * a * a), rtol=1e-12)
        # res: 100 a N and 100 a N m on each component -> |eta_normalized|^2 = 6 a^2
        _, t = imitation_reward(q, v, q, v, torch.full((1, 6), 100.0 * a, dtype=torch.float64))
        seen["res"].append(t["res"].item())
        np.testing.assert_allclose(t["res"].item(), math.exp(-k.res * 6 * a * a), rtol=1e-12)
    for n, vals in seen.items():
        assert vals[0] == 1.0, n
        assert all(x > y for x, y in zip(vals, vals[1:])), (n, vals)


def test_weights_and_scales():
    w, k = RewardWeights(), RewardScales()
    assert (w.jr, w.jp, w.jv, w.res) == (0.3, 0.55, 0.1, 0.05)
    assert (k.jr, k.jp, k.jv, k.res) == (2.0, 5.0, 0.005, 1.0)
    assert math.isclose(weights_total(w), 1.0, abs_tol=1e-15)
    with pytest.raises(Exception):
        w.jr = 1.0  # frozen
    assert list(REWARD_TERMS) == ["jr", "jp", "jv", "res"]


def test_timing_n64_one_thread(capsys):
    qpos, qvel, target, tqv, res = (_t(a) for a in _batch(8, n=64))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for _ in range(3):
            observation(qpos, qvel, target)
            imitation_reward(qpos, qvel, target, tqv, res)
        times = []
        for _ in range(20):
            t0 = time.perf_counter()
            observation(qpos, qvel, target)
            t1 = time.perf_counter()
            imitation_reward(qpos, qvel, target, tqv, res)
            times.append((t1 - t0, time.perf_counter() - t1))
    finally:
        torch.set_num_threads(threads)
    obs_ms, rew_ms = (1e3 * float(np.median([t[i] for t in times])) for i in (0, 1))
    with capsys.disabled():
        print(f"\nUHC N=64, 1 thread, float64: observation {obs_ms:.2f} ms, reward {rew_ms:.2f} ms, "
              f"total {obs_ms + rew_ms:.2f} ms")
    assert obs_ms + rew_ms < 500.0


def test_package_exports():
    assert uhc.OBS_DIM == 640 and uhc.OBS_TERMS is OBS_TERMS and uhc.imitation_reward is imitation_reward
    assert uhc.observation.observation is observation  # the submodule is not shadowed
