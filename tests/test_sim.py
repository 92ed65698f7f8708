"""The simulator: PD standing with/without residual force, a scripted hand pushing a box, batched ==
single, contacts and penetration, fall detection."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from kinpoly.errors import KinpolyError
from kinpoly.humanoid.fk import lowest_point, rest_qpos
from kinpoly.humanoid.hinges import hinge_axis_names
from kinpoly.humanoid.mjcf import HumanoidConfig
from kinpoly.humanoid.skeleton import MUJOCO_NAMES
from kinpoly.scene import push_box
from kinpoly.scene.objects import make_object
from kinpoly.sim import CONTROL_DT, BatchedHumanoidSim, HumanoidSim, landing_penetration, root_pd_residual
from kinpoly.sim.simulator import contact_physics, contacts_from_data

SLOT = {n: 7 + i for i, n in enumerate(hinge_axis_names())}
BODY = {n: i for i, n in enumerate(MUJOCO_NAMES)}
STEPS_2S = int(round(2.0 / CONTROL_DT))  # 60 control steps


def on_floor(q: np.ndarray) -> np.ndarray:
    q = q.copy()
    q[2] -= lowest_point(q)
    return q


def leaning_pose(deg: float = 2.0) -> np.ndarray:
    """The rest pose tipped forward by ``deg`` about the ankles (feet flat on the floor).

    The exact rest T-pose is itself unstable under the PD gains (it tips 33 degrees in 2 s but is not
    yet down); a 2 degree lean makes the fall happen inside the 2 s window, same physics.
    """
    q = rest_qpos()
    th = np.radians(deg)
    q[3:7] = [np.cos(th / 2), 0.0, np.sin(th / 2), 0.0]
    for side in "LR":
        q[SLOT[f"{side}_Ankle_y"]] = -th
    return on_floor(q)


def kneeling_pose(bow: float = 0.5, shoulder: float = 1.0) -> np.ndarray:
    """Kneeling on both shins, spine bowed forward (``bow`` rad at each of 3 spine joints), right arm
    swung down by ``shoulder`` rad about the chest's forward axis."""
    q = rest_qpos()
    for side in "LR":
        q[SLOT[f"{side}_Knee_y"]] = 1.5
        q[SLOT[f"{side}_Ankle_y"]] = 1.35
    for b in ("Torso", "Spine", "Chest"):
        q[SLOT[f"{b}_y"]] = bow
    q[SLOT["R_Shoulder_z"]] = shoulder
    return on_floor(q)


def tilt_deg(q: np.ndarray) -> float:
    """Angle between the pelvis' z axis and the world's up."""
    w, x, y, z = q[3:7] / np.linalg.norm(q[3:7])
    up_z = 1.0 - 2.0 * (x * x + y * y)
    return float(np.degrees(np.arccos(np.clip(up_z, -1.0, 1.0))))


def hold(sim: HumanoidSim, q0: np.ndarray, steps: int, residual: bool, targets=None):
    """Step with PD targets = the pose's hinge angles, optionally the root held by a PD residual."""
    worst_dz, worst_tilt = 0.0, 0.0
    for k in range(steps):
        tgt = q0[7:] if targets is None else targets(k)
        r = root_pd_residual(sim.qpos, sim.qvel, q0[:3], q0[3:7]) if residual else None
        q, _ = sim.step(tgt, r)
        worst_dz = max(worst_dz, abs(q[2] - q0[2]))
        worst_tilt = max(worst_tilt, tilt_deg(q))
    return worst_dz, worst_tilt


# (a) standing -------------------------------------------------------------------------------------


def test_standing_with_residual_force_stays_upright():
    q0 = leaning_pose()
    sim = HumanoidSim()
    sim.reset(q0)
    worst_dz, worst_tilt = hold(sim, q0, STEPS_2S, residual=True)
    assert sim.time == pytest.approx(2.0)
    assert worst_dz < 0.05
    assert worst_tilt < 10.0
    assert not sim.fell()
    assert not sim.fell(reference_qpos=q0, threshold=0.1)


def test_standing_without_residual_force_falls():
    q0 = leaning_pose()
    sim = HumanoidSim()
    sim.reset(q0)
    hold(sim, q0, STEPS_2S, residual=False)
    q = sim.qpos
    assert q[2] < 0.5 or tilt_deg(q) > 45.0
    assert sim.fell()  # pelvis below 0.3 m
    assert sim.fell(reference_qpos=q0)  # mean joint deviation > 0.5 m


# (b) a scripted hand pushes a box ------------------------------------------------------------------


def test_scripted_hand_pushes_box():
    q0 = kneeling_pose(shoulder=1.0)
    sim = HumanoidSim(objects=(push_box((0.28, -0.01, 0.0)),))
    sim.reset(q0)
    assert not sim.contacts().objects["push_box"].any()
    start = sim.object_positions()[0].copy()
    sweep = SLOT["R_Shoulder_z"] - 7
    touched = np.zeros(len(MUJOCO_NAMES), dtype=bool)

    def targets(k):  # swing the right arm from 1.0 to 2.2 rad over 1 s, then hold
        t = q0[7:].copy()
        t[sweep] = 1.0 + 1.2 * min(1.0, k / 30)
        return t

    for k in range(45):
        r = root_pd_residual(sim.qpos, sim.qvel, q0[:3], q0[3:7])
        sim.step(targets(k), r)
        touched |= sim.contacts().objects["push_box"]
    moved = sim.object_positions()[0] - start
    assert np.linalg.norm(moved[:2]) > 0.05
    assert moved[1] > 0.05  # pushed along +y, the direction of the sweep
    assert sim.object_displacement()["push_box"] == pytest.approx(np.linalg.norm(moved))
    assert touched[[BODY["R_Wrist"], BODY["R_Hand"]]].any()
    assert not touched[[BODY["L_Hand"], BODY["Head"]]].any()
    assert abs(sim.qpos[2] - q0[2]) < 0.05 and not sim.fell()


# (c) batched == single ------------------------------------------------------------------------------


@pytest.mark.parametrize("with_box", [False, True])
def test_batched_matches_single(with_box):
    n = 3
    rng = np.random.default_rng(7)
    objects = (push_box((0.45, 0.0, 0.0)),) if with_box else ()
    q0 = np.tile(rest_qpos(), (n, 1))
    q0[:, :2] += rng.normal(0.0, 0.02, size=(n, 2))
    v0 = rng.normal(0.0, 0.1, size=(n, 75))
    batched = BatchedHumanoidSim(n, objects=objects, nthread=2)
    singles = [HumanoidSim(objects=objects) for _ in range(n)]
    batched.reset(q0, v0)
    for i, s in enumerate(singles):
        s.reset(q0[i], v0[i])
    assert np.array_equal(batched.get_state(), np.stack([s.get_state() for s in singles]))
    for _ in range(10):
        targets = rest_qpos()[7:] + rng.normal(0.0, 0.4, size=(n, 69))  # some beyond the limits
        residual = rng.normal(0.0, 30.0, size=(n, 6))
        qb, vb = batched.step(targets, residual)
        for i, s in enumerate(singles):
            s.step(targets[i], residual[i])
            s.contacts()  # a collision pass between steps must not change the physics
        assert np.array_equal(batched.get_state(), np.stack([s.get_state() for s in singles]))
    assert np.array_equal(qb, np.stack([s.qpos for s in singles]))
    assert np.array_equal(vb, np.stack([s.qvel for s in singles]))
    np.testing.assert_allclose(batched.body_positions(), np.stack([s.body_positions() for s in singles]),
                               atol=1e-12)
    if with_box:
        np.testing.assert_allclose(batched.object_displacement()[:, 0],
                                   [s.object_displacement()["push_box"] for s in singles], atol=1e-12)
    assert not batched.diverged.any()
    batched.close()


def test_batched_thread_counts_agree():
    rng = np.random.default_rng(3)
    targets = rest_qpos()[7:] + rng.normal(0.0, 0.3, size=(5, 69))
    states = []
    for nthread in (1, 2, 4):
        with BatchedHumanoidSim(5, nthread=nthread) as sim:
            for _ in range(3):
                sim.step(targets)
            states.append(sim.get_state())
    assert np.array_equal(states[0], states[1]) and np.array_equal(states[0], states[2])


def test_step_shape_errors():
    sim = HumanoidSim()
    with pytest.raises(KinpolyError):
        sim.step(np.zeros(68))
    with pytest.raises(KinpolyError):
        sim.step(np.zeros(69), np.zeros(3))
    with pytest.raises(KinpolyError):
        sim.reset(np.zeros(75))
    with BatchedHumanoidSim(2, nthread=1) as b:
        with pytest.raises(KinpolyError):
            b.step(np.zeros((3, 69)))
        with pytest.raises(KinpolyError):
            b.reset(np.zeros((2, 76)) + np.nan)


def test_targets_are_clamped_to_ctrlrange():
    sim = HumanoidSim()
    sim.step(np.full(69, 100.0))
    np.testing.assert_array_equal(sim.data.ctrl, sim.model.actuator_ctrlrange[:, 1])


# (d) contacts and penetration ---------------------------------------------------------------------


def test_standing_contacts_and_penetration():
    q0 = rest_qpos()
    sim = HumanoidSim()
    sim.reset(q0)
    for _ in range(10):
        sim.step(q0[7:], root_pd_residual(sim.qpos, sim.qvel, q0[:3], q0[3:7]))
    c = sim.contacts()
    feet = [BODY[n] for n in ("L_Ankle", "R_Ankle", "L_Toe", "R_Toe")]
    assert c.floor[[BODY["L_Ankle"], BODY["R_Ankle"]]].all()
    assert not c.floor[BODY["Head"]] and not c.floor[BODY["Pelvis"]]
    assert set(np.flatnonzero(c.floor)) <= set(feet)
    assert c.objects == {} and not c.any_object().any()
    assert 0.0 <= sim.penetration() < 0.02
    pen = sim.penetration_by_body()
    assert pen.shape == (24,) and pen[BODY["Head"]] == 0.0


def test_a_softer_seat_has_its_own_contact_time(monkeypatch):
    from kinpoly.scene import objects

    assert objects.CHAIR_CONTACT_TIME is None  # the default chair is as rigid as everything else
    monkeypatch.setattr(objects, "CHAIR_CONTACT_TIME", 0.06)
    sim = HumanoidSim(objects=(objects.make_object("chair"), objects.make_object("step_box", pos=(2.0, 0.0, 0.0))))
    names = [mujoco.mj_id2name(sim.model, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(sim.model.ngeom)]
    soft = {n for n, r in zip(names, sim.model.geom_solref) if r[0] == 0.06}
    assert soft == {"chair_0", "chair_1"}  # the seat and its back; the box, floor and body keep 20 ms
    assert np.all(sim.model.geom_solref[[names.index("step_box_0"), names.index("floor")]] == [0.02, 1.0])


def test_a_seat_on_legs_leaves_room_under_it(monkeypatch):
    from kinpoly.scene import objects

    assert objects.CHAIR_LEGS is None  # the default seat is a solid box down to the floor
    monkeypatch.setattr(objects, "CHAIR_LEGS", (0.05, 0.02))
    sim = HumanoidSim(objects=(objects.chair(seat_half=(0.25, 0.2, 0.22), back_half_height=0.0),))
    m, d = sim.model, sim.data
    chair = [i for i in range(m.ngeom) if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i).startswith("chair")]
    assert len(chair) == 5  # the slab and four legs
    tops = d.geom_xpos[chair, 2] + m.geom_size[chair, 2]
    bottoms = d.geom_xpos[chair, 2] - m.geom_size[chair, 2]
    assert tops[0] == pytest.approx(0.44) and bottoms[0] == pytest.approx(0.39)  # the slab, 5 cm thick
    assert np.allclose(bottoms[1:], 0.0) and np.allclose(tops[1:], 0.39)  # legs from the floor to the slab
    assert np.allclose(np.abs(d.geom_xpos[chair[1:], :2]), [0.23, 0.18])  # at the corners
    assert m.body_mass[m.geom_bodyid[chair[0]]] == pytest.approx(objects.CHAIR_MASS)


def test_contact_stiffness_sets_how_deep_a_landing_sinks():
    # HumanoidConfig.contact_solref: MuJoCo's default 20 ms lets a landing sink ~1 cm, 5 ms under 1 mm
    assert np.all(HumanoidSim().model.geom_solref == [0.02, 1.0])
    stiff = HumanoidConfig(contact_solref=(0.005, 1.0))
    assert np.all(HumanoidSim(config=stiff).model.geom_solref == [0.005, 1.0])
    assert landing_penetration(stiff) < 0.002
    assert landing_penetration() > 0.005


def test_a_floor_with_its_own_contact_time_wins_over_the_geoms_it_touches():
    hard = HumanoidConfig(floor_solref=(0.005, 1.0))
    sim = HumanoidSim(config=hard, objects=(make_object("step_box", pos=(2.0, 0.0, 0.0)),))
    names = [mujoco.mj_id2name(sim.model, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(sim.model.ngeom)]
    floor, box = names.index("floor"), names.index("step_box_0")
    assert np.all(sim.model.geom_solref[floor] == [0.005, 1.0]) and sim.model.geom_priority[floor] == 1
    assert np.all(sim.model.geom_solref[box] == [0.02, 1.0]) and sim.model.geom_priority[box] == 0
    assert np.all(HumanoidSim().model.geom_priority == 0)  # by default no geom's contact wins
    # the priority: a landing on the hard floor sinks as little as one with every contact at 5 ms
    assert landing_penetration(hard) == pytest.approx(landing_penetration(HumanoidConfig(contact_solref=(0.005, 1.0))))


def test_a_contact_margin_moves_the_soft_contacts_sink_outside_the_body():
    def stand(config):  # the rest pose held for a second next to a step box: penetration, root height, the box
        q0 = rest_qpos()
        sim = HumanoidSim(config=config, objects=(make_object("step_box", pos=(2.0, 0.0, 0.0)),))
        sim.reset(q0)
        depth, z = [], []
        for _ in range(30):
            residual = root_pd_residual(sim.qpos, sim.qvel, q0[:3], q0[3:7])
            residual[:3] = 0.0
            sim.step(q0[7:], residual)
            depth.append(sim.penetration())
            z.append(sim.qpos[2])
        box = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, "step_box_0")
        return np.mean(depth[15:]), np.mean(z[15:]), sim.data.geom_xpos[box, 2] - sim.model.geom_size[box, 2]

    margin = contact_physics(None, 0.005)
    assert margin.contact_margin == 0.005 and margin.floor_solref is None
    sim = HumanoidSim(config=margin, objects=(make_object("step_box", pos=(2.0, 0.0, 0.0)),))
    body = sim.layout.geom_humanoid >= 0
    assert np.all(sim.model.geom_margin[body] == 0.005) and np.all(sim.model.geom_margin[~body] == 0.0)
    assert np.all(HumanoidSim().model.geom_margin == 0.0)
    soft_depth, soft_z, soft_box = stand(None)
    depth, z, box = stand(margin)
    assert depth == 0.0 < soft_depth  # the body stands on the floor, not in it
    assert z - soft_z == pytest.approx(0.005, abs=0.001)  # the same soft contact, 5 mm out
    assert box == pytest.approx(soft_box, abs=1e-6) and abs(box) < 0.001  # the box stands on the floor
    assert landing_penetration(margin) < landing_penetration() - 0.004
    assert contact_physics(None) is None and contact_physics(None, 0.0) is None  # the model's own contacts
    assert contact_physics(0.005, 0.004) == HumanoidConfig(floor_solref=(0.005, 1.0), contact_margin=0.004)
    for bad in (-0.001, 0.05, float("nan")):
        with pytest.raises(KinpolyError, match="contact_margin"):
            contact_physics(None, bad)


def test_a_contact_margin_reaches_the_objects_too():
    # the feet 3 mm above a step box's top: in contact with a 5 mm margin, not without one
    touching = []
    for config in (None, contact_physics(None, 0.005)):
        sim = HumanoidSim(config=config, objects=(make_object("step_box", pos=(0.0, 0.0, 0.0)),))
        box = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, "step_box_0")
        top = sim.data.geom_xpos[box, 2] + sim.model.geom_size[box, 2]
        q = rest_qpos()
        q[2] += top - lowest_point(q) + 0.003
        sim.reset(q)
        touching.append(bool(contacts_from_data(sim.layout, sim.data).objects["step_box"].any()))
    assert touching == [False, True]


def test_contact_impedance_is_mujocos_unless_given():
    assert np.allclose(HumanoidSim().model.geom_solimp[:, :3], [0.9, 0.95, 0.001])
    stiff = HumanoidSim(config=HumanoidConfig(contact_solimp=(0.99, 0.99, 0.001))).model.geom_solimp
    assert np.allclose(stiff[:, :3], [0.99, 0.99, 0.001])


def test_penetration_reported_for_a_sunken_pose():
    q = rest_qpos()
    q[2] -= 0.03  # feet 3 cm into the floor
    sim = HumanoidSim()
    sim.reset(q)
    assert sim.penetration() == pytest.approx(0.03, abs=2e-3)
    q[2] += 0.2  # in the air: no contact
    sim.reset(q)
    assert sim.penetration() == 0.0 and not sim.contacts().floor.any()


def test_body_readback_matches_fk():
    from kinpoly.humanoid.fk import forward_kinematics_np

    rng = np.random.default_rng(1)
    q = rest_qpos()
    q[7:] = rng.uniform(-0.3, 0.3, size=69)
    q[2] += 0.3
    sim = HumanoidSim()
    sim.reset(q)
    sim.step(q[7:])
    pos, _ = forward_kinematics_np(sim.qpos)
    np.testing.assert_allclose(sim.body_positions(), pos, atol=1e-12)
    assert sim.body_quaternions().shape == (24, 4)


# (f) fall detection -------------------------------------------------------------------------------


def test_fall_on_nan_state():
    sim = HumanoidSim()
    assert not sim.fell()
    state = sim.get_state()
    state[3] = np.nan  # pelvis z
    sim.set_state(state)
    assert sim.fell()


def test_fall_on_divergence():
    sim = HumanoidSim()
    sim.step(rest_qpos()[7:], np.array([0.0, 0.0, 1e30, 0.0, 0.0, 0.0]))  # blows up: MuJoCo resets
    assert sim.diverged and sim.fell()
    sim.reset(rest_qpos())
    assert not sim.diverged and not sim.fell()
    with BatchedHumanoidSim(3, nthread=1) as b:
        res = np.zeros((3, 6))
        res[1, 2] = 1e30
        b.step(np.tile(rest_qpos()[7:], (3, 1)), res)
        assert b.diverged.tolist() == [False, True, False]
        assert b.fell().tolist() == [False, True, False]


def test_fall_on_collapsed_pose():
    lying = rest_qpos()
    lying[3:7] = [np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0]  # face down
    lying = on_floor(lying)
    sim = HumanoidSim()
    sim.reset(lying)
    assert sim.fell()  # pelvis below 0.3 m
    assert sim.fell(reference_qpos=rest_qpos())  # far from standing
    assert not sim.fell(reference_qpos=lying)
    with BatchedHumanoidSim(2, nthread=1) as b:
        b.reset(np.stack([rest_qpos(), lying]))
        assert b.fell().tolist() == [False, True]
        assert b.fell(reference_qpos=rest_qpos()).tolist() == [False, True]


def test_state_roundtrip():
    sim = HumanoidSim()
    rng = np.random.default_rng(2)
    targets = rest_qpos()[7:] + rng.normal(0.0, 0.2, size=(6, 69))
    for t in targets[:3]:
        sim.step(t)
    saved = sim.get_state()
    for t in targets[3:]:
        sim.step(t)
    after = sim.get_state()
    sim.set_state(saved)
    for t in targets[3:]:
        sim.step(t)
    assert np.array_equal(sim.get_state(), after)
