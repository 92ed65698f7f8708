"""Swing-foot clearance (motion.clearance): lifts only fast, low feet, by leg IK, and makes walks trackable."""

from __future__ import annotations

import numpy as np

from kinpoly.humanoid.fk import forward_kinematics_np, geom_lowest_z, rest_qpos
from kinpoly.humanoid.skeleton import MUJOCO_NAMES
from kinpoly.motion.bvh import read_bvh
from kinpoly.motion.clearance import SWING_CLEARANCE_M, swing_clearance
from kinpoly.motion.retarget import retarget_bvh
from kinpoly.uhc.evaluate import evaluate_clip, load_controller

FOOT = {s: [MUJOCO_NAMES.index(f"{s}_Ankle"), MUJOCO_NAMES.index(f"{s}_Toe")] for s in "LR"}
LEG_COLS = np.concatenate([7 + 3 * (MUJOCO_NAMES.index(n) - 1) + np.arange(3)
                           for n in ("L_Hip", "L_Knee", "L_Ankle", "R_Hip", "R_Knee", "R_Ankle")])


def foot_low(qpos: np.ndarray) -> dict:
    pos, mats = forward_kinematics_np(qpos)
    low = geom_lowest_z(pos, mats)
    return {s: low[:, b].min(axis=1) for s, b in FOOT.items()}


def gliding(speed: float, frames: int = 20) -> np.ndarray:
    """The rest pose with the knees a little bent (a straight knee is IK's singular point), moving at
    ``speed`` m/s."""
    q = np.repeat(rest_qpos()[None], frames, axis=0)
    for side in "LR":
        q[:, 7 + 3 * (MUJOCO_NAMES.index(f"{side}_Hip") - 1)] = -0.2  # the hinge order is y, x, z
        q[:, 7 + 3 * (MUJOCO_NAMES.index(f"{side}_Knee") - 1)] = 0.4
        q[:, 7 + 3 * (MUJOCO_NAMES.index(f"{side}_Ankle") - 1)] = -0.2
    q[:, 0] += speed * np.arange(frames) / 30.0
    return q


def test_a_standing_body_is_not_touched():
    q = gliding(0.0)
    out, info = swing_clearance(q, 30.0)
    assert info == {"frames": 0, "max_lift_mm": 0.0, "flight_fraction": 0.0}
    np.testing.assert_array_equal(out, q)


def test_fast_feet_at_the_stance_level_are_lifted_by_the_margin_with_the_legs_only():
    # every frame glides at 1 m/s, both feet near the stance level (the lower foot's): both "swing" too low
    q = gliding(1.0)
    out, info = swing_clearance(q, 30.0)
    assert info["frames"] == len(q) and abs(info["max_lift_mm"] - SWING_CLEARANCE_M * 1000) < 1e-6
    before, after = foot_low(q), foot_low(out)
    stance = np.minimum(before["L"], before["R"])
    for side in "LR":
        np.testing.assert_allclose(after[side], stance + SWING_CLEARANCE_M, atol=1e-3)
    others = np.setdiff1d(np.arange(q.shape[1]), LEG_COLS)
    np.testing.assert_array_equal(out[:, others], q[:, others])  # root, spine, arms, head unchanged


def test_a_run_with_flight_phases_is_left_alone():
    q = gliding(1.0, frames=40)
    q[::4, 2] += 0.05  # both feet off the floor in a quarter of the frames
    out, info = swing_clearance(q, 30.0)
    assert info["frames"] == 0 and info["flight_fraction"] == 0.25
    np.testing.assert_array_equal(out, q)


def test_a_retargeted_walk_swings_clear_and_the_teacher_needs_far_less_residual_force(data_dir):
    path = data_dir / "bandai" / "dataset-1" / "dataset-1_walk_angry_002.bvh"
    motion = read_bvh(path)
    old = retarget_bvh(motion, path=path, clearance=0.0)
    new = retarget_bvh(motion, path=path)
    assert "swing_clearance" not in old.meta and new.meta["swing_clearance"]["frames"] > 0
    # frames left alone are bit-identical; no joint but the legs' moved
    same = np.all(new.qpos == old.qpos, axis=1)
    assert same.sum() + new.meta["swing_clearance"]["frames"] == new.num_frames
    np.testing.assert_array_equal(np.delete(new.qpos, LEG_COLS, axis=1), np.delete(old.qpos, LEG_COLS, axis=1))
    # the swinging toe now passes at least ~the margin above the stance level
    pos, _ = forward_kinematics_np(old.qpos)
    low_old, low_new = foot_low(old.qpos), foot_low(new.qpos)
    stance = np.median(np.minimum(low_old["L"], low_old["R"]))
    for side, (_, toe) in FOOT.items():
        fast = np.linalg.norm(np.gradient(pos[:, toe, :2], axis=0), axis=1) * old.fps > 0.5
        assert low_old[side][fast].min() < stance  # it did dip below the stance foot
        assert low_new[side][fast].min() > stance + SWING_CLEARANCE_M - 3e-3
    teacher = load_controller("expert")
    before, after = evaluate_clip(teacher, old), evaluate_clip(teacher, new)
    assert before.residual_force_mean > 250.0 and after.residual_force_mean < 100.0  # 344 -> 45 N measured
    assert after.mpjpe_mm < 0.2 * before.mpjpe_mm  # 62.9 -> 5.1 mm
