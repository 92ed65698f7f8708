"""Push sequences: real walking edited into pushing the push box (hands on its rear face, box carried)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import forward_kinematics_np
from kinpoly.humanoid.skeleton import BODIES, MUJOCO_NAMES, NQ
from kinpoly.metrics.interaction import push_success
from kinpoly.motion.io import load_motion
from kinpoly.scene.objects import PUSH_BOX_HALF
from kinpoly.sim.simulator import HumanoidSim, contacts_from_data, penetration_by_body_from_data
from kinpoly.synth.common import SynthSkip
from kinpoly.humanoid.ik import ARMS, LEGS, SPINE, hinge_limits
from kinpoly.synth.push import box_surface_distance, synth_push

CLIP = "dataset-2_walk_normal_001"  # 9 s at 1.08 m/s: slowed to 1 m/s
HANDS = ("L_Hand", "R_Hand")
#: the bodies allowed to touch the box: the hands and the forearm ends next to them
ARM_ENDS = {MUJOCO_NAMES.index(n) for n in ("L_Hand", "R_Hand", "L_Wrist", "R_Wrist")}


def _bandai(data_dir, name):
    return load_motion(data_dir / "bandai" / name.split("_")[0] / f"{name}.bvh")


@pytest.fixture(scope="module")
def pushed(data_dir):
    clip = _bandai(data_dir, CLIP)
    return clip, synth_push(clip, np.random.default_rng(0))


def test_labelled_synthetic_push_with_the_release_box(pushed):
    _, seq = pushed
    assert seq.action == "push" and seq.object_class == "push_box" and seq.synthetic
    assert seq.meta["synthetic"] is True
    np.testing.assert_allclose(seq.object_size, PUSH_BOX_HALF)
    assert 1.0 <= seq.meta["time_stretch"] <= 1.4
    for key in ("fs_mm", "pt_mm", "max_accel", "source_fs_mm", "source_pt_mm", "source_max_accel",
                "hand_contact_gap_mm"):
        assert key in seq.meta["checks"]


def test_hands_touch_the_rear_face_over_every_contact_frame(pushed):
    _, seq = pushed
    first, stop = seq.meta["contact_frames"]
    assert stop == seq.num_frames and first > 0
    pos, _ = forward_kinematics_np(seq.qpos)
    box = seq.object_pose
    for name in HANDS:
        k = MUJOCO_NAMES.index(name)
        gap = box_surface_distance(pos[first:, k], box[first:]) - BODIES[k].geom_size[0]
        assert np.abs(gap).max() <= 0.02, f"{name} up to {np.abs(gap).max() * 1000:.1f} mm off the box"
        assert np.median(np.abs(gap)) <= 0.002
        # on the rear face (the one towards the walker): behind the box centre along its x axis
        local = rot.quat_apply_inverse(box[first:, 3:], pos[first:, k] - box[first:, :3])
        assert np.all(local[:, 0] < -PUSH_BOX_HALF[0]) and np.all(np.abs(local[:, 1]) < PUSH_BOX_HALF[1])
        assert np.all((local[:, 2] > 0) & (local[:, 2] < 2 * PUSH_BOX_HALF[2]))
        recorded = seq.meta["checks"]["hand_contact_gap_mm"][name]
        assert recorded["max"] == pytest.approx(gap.max() * 1000, abs=0.01)


def test_box_waits_then_moves_with_the_walker_on_the_floor(pushed):
    _, seq = pushed
    first, _ = seq.meta["contact_frames"]
    box = seq.object_pose
    np.testing.assert_allclose(box[:first + 1], box[:1].repeat(first + 1, 0), atol=1e-12)  # at rest until contact
    assert np.all(box[:, 2] == 0.0)
    np.testing.assert_allclose(rot.remove_yaw(box[:, 3:]), np.tile([1.0, 0, 0, 0], (len(box), 1)), atol=1e-9)
    moved = np.linalg.norm(box[:, :2] - box[0, :2], axis=1)
    assert seq.meta["box_displacement_m"] == pytest.approx(moved.max(), abs=1e-3)
    assert moved.max() >= 0.10
    assert push_success(box[:, :3], fell=False)
    # smooth: the box's speed grows steadily from rest (no jump at the contact, no overshoot), a
    # 1 kg box accelerated by a few newtons; its yaw turns slowly
    speed = np.linalg.norm(np.diff(box[:, :2], axis=0), axis=1) * seq.fps
    absorb = int(round(0.3 * seq.fps))
    assert speed[first] < 0.05 and np.all(np.diff(speed[first:first + absorb]) > 0)
    assert np.linalg.norm(np.diff(box[:, :2], n=2, axis=0), axis=1).max() * seq.fps ** 2 < 10.0
    yaw_rate = np.abs(rot.wrap_angle(np.diff(rot.quat_yaw(box[:, 3:])))) * seq.fps
    assert yaw_rate.max() < 1.0
    # it is carried along the direction of travel: ahead of the pelvis
    ahead = rot.quat_apply_inverse(box[first:, 3:], seq.qpos[first:, :3] - box[first:, :3])[:, 0]
    assert np.all(ahead < -PUSH_BOX_HALF[0])


def test_only_the_hands_touch_the_box_and_nothing_sinks_into_it(pushed):
    _, seq = pushed
    sim = HumanoidSim(objects=(seq.scene_object(),))
    adr = sim.layout.object_qpos_adr[0]
    deepest = 0.0
    for t in range(seq.num_frames):
        sim.data.qpos[:NQ] = seq.qpos[t]
        sim.data.qpos[adr:adr + 7] = seq.object_pose[t]
        mujoco.mj_fwdPosition(sim.model, sim.data)
        touching = set(np.flatnonzero(contacts_from_data(sim.layout, sim.data).objects["push_box"]))
        assert touching <= ARM_ENDS, f"frame {t}: {[MUJOCO_NAMES[k] for k in touching - ARM_ENDS]} touch the box"
        deepest = max(deepest, penetration_by_body_from_data(sim.layout, sim.data)[sorted(ARM_ENDS)].max())
    assert deepest < 0.003


def test_plausibility_and_smoothness_against_the_source(pushed):
    _, seq = pushed
    c = seq.meta["checks"]
    assert c["fs_mm"] <= 1.2 * c["source_fs_mm"] + 1.0
    assert c["pt_mm"] <= c["source_pt_mm"] + 1.0
    assert c["max_accel"] <= 1.5 * c["source_max_accel"]  # synth_push skips anything rougher


def test_moved_hinges_stay_inside_the_joint_limits(pushed):
    _, seq = pushed
    for body in ARMS + SPINE + LEGS + ("Head",):
        k = 7 + 3 * (MUJOCO_NAMES.index(body) - 1)
        lim = hinge_limits(body)
        h = seq.qpos[seq.meta["contact_frames"][0]:, k:k + 3]  # every hinge here comes from an IK solve
        assert np.all(h >= lim[:, 0] - 1e-9) and np.all(h <= lim[:, 1] + 1e-9), body
    for side in "LR":  # the shoulders' middle hinge keeps off its gimbal lock
        col = 7 + 3 * (MUJOCO_NAMES.index(f"{side}_Shoulder") - 1) + 1
        assert np.abs(seq.qpos[seq.meta["contact_frames"][0]:, col]).max() <= np.deg2rad(70.0) + 1e-9


def test_unsuitable_clips_are_skipped(data_dir):
    rng = np.random.default_rng(0)
    with pytest.raises(SynthSkip, match="shorter than"):
        synth_push(_bandai(data_dir, "dataset-1_walk_normal_002"), rng)  # 1 s
    with pytest.raises(SynthSkip, match="too fast"):
        synth_push(_bandai(data_dir, "dataset-1_walk_angry_001"), rng)  # 1.8 m/s
    with pytest.raises(SynthSkip, match="not walking forward"):
        synth_push(_bandai(data_dir, "dataset-1_walk-back_active_001"), rng)
