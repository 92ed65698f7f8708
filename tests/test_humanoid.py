"""The generated MuJoCo humanoid: sizes, physics options, actuators, limits, joint orders, and the torch
forward kinematics checked against MuJoCo's own."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
import torch

from conftest import quat_close_up_to_sign, random_qpos
from kinpoly.humanoid import skeleton as sk
from kinpoly.humanoid.fk import forward_kinematics, forward_kinematics_matrices
from kinpoly.humanoid.hinges import HINGE_ORDERS, hinge_axis_names
from kinpoly.humanoid.mjcf import (JOINT_LIMITS_DEG, GeomSpec, HumanoidConfig, SceneObject, build_mjcf,
                                   build_model, default_model, humanoid_summary)


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return build_model()


def _body_name(model, i: int) -> str:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i)


def _joint_name(model, i: int) -> str:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, i)


def test_model_sizes_and_body_order(model):
    assert (model.nq, model.nv, model.nu, model.nbody) == (76, 75, 69, 25)
    assert (model.nq, model.nv) == (sk.NQ, sk.NV)
    assert [_body_name(model, i) for i in range(1, model.nbody)] == list(sk.MUJOCO_NAMES)
    assert len(sk.MUJOCO_NAMES) == 24
    # MuJoCo's parent of each body is the skeleton's parent.
    for k in range(1, 24):
        assert model.body_parentid[k + 1] == sk.MUJOCO_PARENTS[k] + 1, sk.MUJOCO_NAMES[k]


def test_physics_options(model):
    assert model.opt.timestep == 1.0 / 450.0
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_root_is_free_and_every_other_body_has_three_hinges_in_its_order(model):
    assert model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert model.jnt_bodyid[0] == 1
    assert model.njnt == 1 + 69
    for k, name in enumerate(sk.MUJOCO_NAMES[1:]):
        order = HINGE_ORDERS[name]
        assert sorted(order) == ["x", "y", "z"]
        for a, axis in enumerate(order):
            j = 1 + 3 * k + a
            assert _joint_name(model, j) == f"{name}_{axis}"
            assert model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
            assert model.jnt_bodyid[j] == k + 2
            np.testing.assert_array_equal(model.jnt_axis[j], np.eye(3)["xyz".index(axis)])
            assert model.jnt_qposadr[j] == 7 + 3 * k + a


def test_hinge_orders_put_flexion_first_where_joints_bend_far(model):
    # knees and hips flex past 90 degrees (sitting): flexion must not be the gimbal-locking middle hinge
    for name in ("L_Hip", "R_Hip", "L_Knee", "R_Knee"):
        assert HINGE_ORDERS[name][0] == "y"
    assert hinge_axis_names()[:3] == ["L_Hip_y", "L_Hip_x", "L_Hip_z"]


def test_mass_and_height(model):
    summary = humanoid_summary(model)
    assert 60.0 < summary["mass_kg"] < 80.0
    assert summary["mass_kg"] == pytest.approx(float(model.body_subtreemass[1]), abs=1e-3)
    assert 1.5 < summary["height_m"] < 1.9


def test_actuators_are_position_pd_on_every_hinge(model):
    assert model.nu == 69
    hinge_ids = set(range(1, 70))
    seen = []
    for a in range(model.nu):
        assert model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        assert model.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_NONE
        assert model.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
        assert model.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE
        kp = model.actuator_gainprm[a, 0]
        kv = -model.actuator_biasprm[a, 2]
        assert kp > 0 and kv > 0
        assert model.actuator_biasprm[a, 1] == pytest.approx(-kp)  # position servo: -kp q
        assert model.actuator_forcelimited[a]
        seen.append(int(model.actuator_trnid[a, 0]))
    assert sorted(seen) == sorted(hinge_ids)


def test_joint_ranges_contain_zero_and_are_radians(model):
    for j in range(1, model.njnt):
        lo, hi = model.jnt_range[j]
        assert model.jnt_limited[j], _joint_name(model, j)
        assert lo < 0.0 < hi, _joint_name(model, j)
        assert hi - lo > 0.1
        # A hinge range wider than a full turn is meaningless: the range must be in radians.
        assert -np.pi - 1e-4 <= lo and hi <= np.pi + 1e-4, (_joint_name(model, j), lo, hi)
    expected = np.deg2rad([JOINT_LIMITS_DEG[n]["xyz".index(a)] for n in sk.MUJOCO_NAMES[1:]
                           for a in HINGE_ORDERS[n]])
    np.testing.assert_allclose(model.jnt_range[1:], expected, atol=1e-5)
    # The actuators' control ranges are the joint ranges.
    order = model.actuator_trnid[:, 0]
    np.testing.assert_allclose(model.actuator_ctrlrange, model.jnt_range[order], atol=1e-5)


def test_smpl_mujoco_orders_are_inverse_permutations():
    s2m, m2s = sk.SMPL_TO_MUJOCO, sk.MUJOCO_TO_SMPL
    assert sorted(s2m.tolist()) == list(range(24))
    np.testing.assert_array_equal(s2m[m2s], np.arange(24))
    np.testing.assert_array_equal(m2s[s2m], np.arange(24))
    for k, name in enumerate(sk.MUJOCO_NAMES):
        assert sk.SMPL_NAMES[s2m[k]] == name
    # Parents agree by name between the two orders.
    for i, name in enumerate(sk.SMPL_NAMES):
        k = sk.MUJOCO_NAMES.index(name)
        p_smpl, p_mj = sk.SMPL_PARENTS[i], sk.MUJOCO_PARENTS[k]
        if p_smpl < 0:
            assert p_mj < 0
        else:
            assert sk.SMPL_NAMES[p_smpl] == sk.MUJOCO_NAMES[p_mj]
    x = np.arange(24 * 2, dtype=float).reshape(24, 2)
    np.testing.assert_array_equal(sk.mujoco_to_smpl(sk.smpl_to_mujoco(x)), x)
    # The data README's order of SMPL joints.
    assert sk.SMPL_NAMES[:4] == ("Pelvis", "L_Hip", "R_Hip", "Torso")
    assert list(sk.SMPL_PARENTS) == [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18,
                                     19, 20, 21]


def test_fk_matches_mujoco(model):
    rng = np.random.default_rng(0)
    qpos = random_qpos(rng, 50)
    pos, quat = forward_kinematics(torch.as_tensor(qpos, dtype=torch.float64))
    assert pos.dtype == torch.float64 and pos.shape == (50, 24, 3) and quat.shape == (50, 24, 4)
    data = mujoco.MjData(model)
    for t in range(50):
        data.qpos[:] = qpos[t]
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(pos[t].numpy(), data.xpos[1:], atol=1e-5, rtol=0)
        assert quat_close_up_to_sign(quat[t].numpy(), data.xquat[1:], 1e-5), t


def test_fk_batched_shapes_match_flat():
    rng = np.random.default_rng(1)
    q = torch.as_tensor(random_qpos(rng, 6).reshape(2, 3, 76))
    pos, quat = forward_kinematics(q)
    assert pos.shape == (2, 3, 24, 3) and quat.shape == (2, 3, 24, 4)
    flat_pos, flat_quat = forward_kinematics(q.reshape(6, 76))
    torch.testing.assert_close(pos.reshape(6, 24, 3), flat_pos)
    torch.testing.assert_close(quat.reshape(6, 24, 4), flat_quat)
    with pytest.raises(ValueError):
        forward_kinematics(torch.zeros(3, 75, dtype=torch.float64))


def test_fk_is_differentiable():
    rng = np.random.default_rng(2)
    q = torch.as_tensor(random_qpos(rng, 2), dtype=torch.float64).requires_grad_(True)

    def f(x):
        pos, mats = forward_kinematics_matrices(x)
        return pos, mats

    assert torch.autograd.gradcheck(f, (q,), eps=1e-6, atol=1e-5)
    pos, _ = forward_kinematics(q)
    pos[:, sk.MUJOCO_NAMES.index("L_Hand")].sum().backward()
    g = q.grad
    assert torch.all(torch.isfinite(g))
    # The left hand moves with the root, the left arm chain, not with the right leg.
    assert g[:, :3].abs().sum() > 0
    l_elbow = 7 + 3 * (sk.MUJOCO_NAMES.index("L_Elbow") - 1)
    r_knee = 7 + 3 * (sk.MUJOCO_NAMES.index("R_Knee") - 1)
    assert g[:, l_elbow:l_elbow + 3].abs().sum() > 1e-3
    assert g[:, r_knee:r_knee + 3].abs().sum() == 0


def test_scene_object_free_box():
    box = SceneObject(name="box", geoms=(GeomSpec("box", (0.2, 0.15, 0.1)),), pos=(1.0, 0.0, 0.1), mass=7.5)
    m = build_model(HumanoidConfig(objects=(box,)))
    assert m.nq == 76 + 7 and m.nv == 75 + 6 and m.nu == 69
    assert m.nbody == 26
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "box")
    assert bid == 25
    jid = m.body_jntadr[bid]
    assert m.body_jntnum[bid] == 1 and m.jnt_type[jid] == mujoco.mjtJoint.mjJNT_FREE
    assert m.jnt_qposadr[jid] == 76
    assert m.body_mass[bid] == pytest.approx(7.5, rel=1e-4)
    # The humanoid is unchanged by the object.
    assert m.body_subtreemass[1] == pytest.approx(default_model().body_subtreemass[1])
    fixed = SceneObject(name="seat", geoms=(GeomSpec("box", (0.2, 0.2, 0.2)),), free=False, mass=3.0)
    m2 = build_model(HumanoidConfig(objects=(fixed,)))
    assert m2.nq == 76
    assert "seat" in build_mjcf(HumanoidConfig(objects=(fixed,)))


def test_cli_humanoid_info_json(capsys, tmp_path):
    from kinpoly.cli.main import main

    xml = tmp_path / "humanoid.xml"
    assert main(["humanoid", "info", "--json", "--xml", str(xml)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out == humanoid_summary()
    assert (out["nq"], out["nv"], out["nu"], out["nbody"]) == (76, 75, 69, 25)
    assert 60 < out["mass_kg"] < 80 and 1.5 < out["height_m"] < 1.9
    m = mujoco.MjModel.from_xml_path(str(xml))
    assert m.nq == 76
