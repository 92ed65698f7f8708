"""Scene objects: the original release's sizes and masses, placement on the floor, simulated vs static."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from kinpoly.errors import KinpolyError
from kinpoly.humanoid.fk import rest_qpos
from kinpoly.scene import OBJECT_CLASSES, chair, make_object, obstacle, push_box, step_box
from kinpoly.sim import HumanoidSim


def _body(model, name):
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)


def _geoms(model, name):
    b = _body(model, name)
    return [g for g in range(model.ngeom) if model.geom_bodyid[g] == b]


@pytest.fixture(scope="module")
def scene():
    objs = (chair((2.0, 0.0, 0.0)), push_box((0.0, 2.0, 0.0)), step_box((-2.0, 0.0, 0.0)),
            obstacle((0.0, -2.0, 0.0)))
    return HumanoidSim(objects=objs)


# The generated MJCF writes numbers with 6 significant digits (``mjcf._fmt``): masses come out within a
# few ppm (via the density), the back's tilt within 1e-4 degrees (via its quaternion).
MJCF_REL = 1e-5


def test_masses_match_reference(scene):
    m = scene.model
    assert m.body_mass[_body(m, "chair")] == pytest.approx(10.0, rel=MJCF_REL)
    assert m.body_mass[_body(m, "push_box")] == pytest.approx(1.0, rel=MJCF_REL)
    assert m.body_mass[_body(m, "step_box")] == pytest.approx(40.0, rel=MJCF_REL)


def test_sizes_match_reference(scene):
    m = scene.model
    seat, back = _geoms(m, "chair")
    np.testing.assert_allclose(m.geom_size[seat], [0.209, 0.165, 0.2])
    np.testing.assert_allclose(m.geom_size[back], [0.209, 0.021, 0.33])
    (box,) = _geoms(m, "push_box")
    np.testing.assert_allclose(m.geom_size[box], [0.15, 0.19, 0.12])
    (step,) = _geoms(m, "step_box")
    np.testing.assert_allclose(m.geom_size[step], [0.4, 0.4, 0.17])
    (post,) = _geoms(m, "obstacle")
    assert m.geom_type[post] == mujoco.mjtGeom.mjGEOM_CYLINDER


def test_heights_and_back_tilt(scene):
    m, d = scene.model, scene.data
    seat, back = _geoms(m, "chair")
    # seat: bottom on the floor, top at 0.4 m
    assert d.geom_xpos[seat, 2] - m.geom_size[seat, 2] == pytest.approx(0.0, abs=1e-9)
    assert d.geom_xpos[seat, 2] + m.geom_size[seat, 2] == pytest.approx(0.4)
    # back: its long axis leans 14 degrees from vertical, towards -y (behind the sitter)
    axis = d.geom_xmat[back].reshape(3, 3)[:, 2]
    assert np.degrees(np.arccos(axis[2])) == pytest.approx(14.0, abs=1e-4)
    assert axis[1] < 0 and abs(axis[0]) < 1e-12
    assert d.geom_xpos[back, 1] < d.geom_xpos[seat, 1]
    (step,) = _geoms(m, "step_box")
    assert d.geom_xpos[step, 2] + m.geom_size[step, 2] == pytest.approx(0.34)
    (box,) = _geoms(m, "push_box")
    assert d.geom_xpos[box, 2] - m.geom_size[box, 2] == pytest.approx(0.0, abs=1e-9)


def test_free_objects_rest_on_floor_and_obstacle_is_static(scene):
    m = scene.model
    for name in ("chair", "push_box", "step_box"):
        b = _body(m, name)
        assert m.body_jntnum[b] == 1 and m.jnt_type[m.body_jntadr[b]] == mujoco.mjtJoint.mjJNT_FREE
    assert m.body_jntnum[_body(m, "obstacle")] == 0
    assert scene.layout.object_qpos_adr[3] is None
    q0 = rest_qpos()
    scene.reset(q0)
    for _ in range(15):  # half a second
        scene.step(q0[7:])
    disp = scene.object_displacement()
    assert max(disp.values()) < 2e-3  # nothing sinks, slides or jumps
    c = scene.contacts()
    assert c.object_floor["chair"] and c.object_floor["push_box"] and c.object_floor["step_box"]
    assert not c.object_floor["obstacle"]  # welded to the world: no contact computed


def test_pose_placement_and_object_states():
    yaw = np.radians(90.0)
    q = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    sim = HumanoidSim(objects=(chair((1.5, 0.5, 0.0), q), push_box((0.0, 1.0, 0.0))))
    np.testing.assert_allclose(sim.object_positions()[0], [1.5, 0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(sim.object_quaternions()[0], q, atol=1e-12)
    sim.reset(rest_qpos(), object_states={"push_box": [0.5, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0]})
    np.testing.assert_allclose(sim.object_poses()["push_box"][:3], [0.5, 1.0, 0.0], atol=1e-12)
    assert sim.object_displacement()["push_box"] == 0.0
    with pytest.raises(KinpolyError):
        sim.reset(rest_qpos(), object_states={"table": np.zeros(7)})


def test_registry_and_unknown_class():
    assert set(OBJECT_CLASSES) == {"chair", "push_box", "step_box", "obstacle"}
    for cls in OBJECT_CLASSES:
        obj = make_object(cls, (1.0, 2.0, 0.0))
        assert obj.name == cls and obj.pos == (1.0, 2.0, 0.0)
        assert obj.free == (cls != "obstacle")
    assert make_object("push_box", name="box2").name == "box2"
    with pytest.raises(KinpolyError, match="unknown scene object class"):
        make_object("table")
    with pytest.raises(KinpolyError):
        push_box((0.0, 0.0))
    with pytest.raises(KinpolyError):
        push_box((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0))


def test_duplicate_names_rejected():
    with pytest.raises(KinpolyError, match="unique"):
        HumanoidSim(objects=(push_box(), push_box()))


def test_head_camera_from_known_body_poses_equals_the_fk_one():
    import torch

    from kinpoly.humanoid.fk import forward_kinematics
    from kinpoly.scene.camera import head_camera_from_bodies, head_camera_pose

    q = np.random.default_rng(3).normal(size=(6, 76)) * 0.5
    q[:, 3:7] /= np.linalg.norm(q[:, 3:7], axis=1, keepdims=True)
    got = head_camera_from_bodies(*forward_kinematics(torch.as_tensor(q))).numpy()
    np.testing.assert_allclose(got, head_camera_pose(q), atol=1e-12)
