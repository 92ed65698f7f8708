"""kinpoly.metrics: each metric on small hand-made cases whose answer is worked out in the comments."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import random_qpos
from kinpoly import metrics as M
from kinpoly.errors import KinpolyError
from kinpoly.motion.clip import MotionClip

H = 0.033


def _poses(pos, quat, n=1):
    """(n, 7) poses all equal to position ``pos`` and quaternion ``quat`` (wxyz)."""
    return np.tile(np.concatenate([np.asarray(pos, float), np.asarray(quat, float)]), (n, 1))


YAW90 = [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]  # 90 degrees about +z
IDENT = [1.0, 0.0, 0.0, 0.0]


# ---------------------------------------------------------------------------------------------
# E_root / E_cam
# ---------------------------------------------------------------------------------------------


def test_root_error_identical_is_zero():
    q = random_qpos(np.random.default_rng(0), 6)
    assert M.root_error(q, q) == pytest.approx(0.0, abs=1e-12)


def test_root_error_pure_translation_is_its_length():
    # M = [I, p + e], Mhat^-1 = [I, -p]  =>  M Mhat^-1 = [I, e]  =>  I - M Mhat^-1 has only the column
    # -e in its top right, so ||.||_F = |e| = 1 m per frame.
    gt = _poses([0.3, -0.2, 0.9], IDENT, 4)
    pred = gt.copy()
    pred[:, 0] += 1.0
    assert M.root_error(pred, gt) == pytest.approx(1.0, abs=1e-12)
    # a 3-4-5 offset: |e| = 5
    pred = gt.copy()
    pred[:, :2] += [3.0, 4.0]
    assert M.root_error(pred, gt) == pytest.approx(5.0, abs=1e-12)


def test_root_error_90_degree_yaw_at_origin():
    # Both at the origin; R = Rz(90) = [[0,-1,0],[1,0,0],[0,0,1]], so I - R = [[1,1,0],[-1,1,0],[0,0,0]]:
    # ||I - R||_F = sqrt(1 + 1 + 1 + 1) = 2 (in general sqrt(4 - 4 cos theta)).
    pred = _poses([0, 0, 0], YAW90, 3)
    gt = _poses([0, 0, 0], IDENT, 3)
    assert M.root_error(pred, gt) == pytest.approx(2.0, abs=1e-12)


def test_root_error_90_degree_yaw_away_from_origin():
    # Both at p = (1, 0, 0): M Mhat^-1 = [R, p - R p] with p - R p = (1,0,0) - (0,1,0) = (1,-1,0), so the
    # translation column adds 1 + 1: ||.||_F = sqrt(4 + 2) = sqrt(6).
    pred = _poses([1, 0, 0], YAW90)
    gt = _poses([1, 0, 0], IDENT)
    assert M.root_error(pred, gt) == pytest.approx(math.sqrt(6.0), abs=1e-12)
    assert M.root_error(gt, pred) == pytest.approx(math.sqrt(6.0), abs=1e-12)  # symmetric


def test_root_error_rotation_formula_and_symmetry():
    # A rotation error of angle theta at the origin: ||I - R||_F^2 = 6 - 2 tr R = 4 - 4 cos theta.
    theta = 0.7
    pred = _poses([0, 0, 0], [math.cos(theta / 2), 0.0, math.sin(theta / 2), 0.0])
    assert M.root_error(pred, _poses([0, 0, 0], IDENT)) == pytest.approx(math.sqrt(4 - 4 * math.cos(theta)))
    rng = np.random.default_rng(5)
    a, b = random_qpos(rng, 8), random_qpos(rng, 8)
    assert M.root_error(a, b) == pytest.approx(M.root_error(b, a))


def test_root_error_is_mean_over_frames_and_reads_only_the_root():
    gt = np.zeros((2, 76))
    gt[:, 3] = 1.0
    pred = gt.copy()
    pred[1, 2] += 1.0  # frame 0: 0, frame 1: 1 m  ->  mean 0.5
    pred[:, 7:] = 0.7  # hinge angles do not enter E_root
    assert M.root_error(pred, gt) == pytest.approx(0.5, abs=1e-12)


def test_root_error_normalises_quaternions():
    # (2, 0, 0, 0) is the identity rotation once normalised
    assert M.root_error(_poses([0, 0, 1], [2, 0, 0, 0]), _poses([0, 0, 1], IDENT)) == pytest.approx(0, abs=1e-12)


def test_camera_error_180_about_x():
    # R = Rx(180) = diag(1, -1, -1): I - R = diag(0, 2, 2), ||.||_F = sqrt(8); both at the origin.
    pred = _poses([0, 0, 0], [0, 1, 0, 0], 2)
    gt = _poses([0, 0, 0], IDENT, 2)
    assert M.camera_error(pred, gt) == pytest.approx(math.sqrt(8.0), abs=1e-12)
    assert M.camera_error(gt, gt) == 0.0


# ---------------------------------------------------------------------------------------------
# MPJPE
# ---------------------------------------------------------------------------------------------


def test_mpjpe_is_root_relative():
    rng = np.random.default_rng(1)
    gt = rng.normal(size=(5, 24, 3))
    pred = gt + np.array([1.0, 2.0, 3.0])  # the whole body shifted: root-relative error 0
    assert M.mpjpe_mm(pred, gt) == pytest.approx(0.0, abs=1e-9)


def test_mpjpe_one_joint_moved_10cm():
    # J = 4, joint 2 off by 0.1 m in every frame: distances [0, 0, 100, 0] mm -> mean 100 / 4 = 25 mm.
    gt = np.random.default_rng(2).normal(size=(3, 4, 3))
    pred = gt.copy()
    pred[:, 2, 1] += 0.1
    assert M.mpjpe_mm(pred, gt) == pytest.approx(100.0 / 4)
    # Moving the root joint instead moves the 3 other joints by 10 cm relative to it: 3 * 100 / 4 = 75 mm.
    pred = gt.copy()
    pred[:, 0, 2] += 0.1
    assert M.mpjpe_mm(pred, gt) == pytest.approx(300.0 / 4)


def test_mpjpe_on_real_clip_translation():
    # A MotionClip moved 1 m: MPJPE 0 (root-relative), E_root = 1 (pure translation).
    clip = MotionClip(random_qpos(np.random.default_rng(3), 4))
    moved = clip.translated([1.0, 0.0, 0.0])
    assert M.mpjpe_mm(moved.joint_positions(), clip.joint_positions()) == pytest.approx(0.0, abs=1e-9)
    assert M.root_error(moved.qpos, clip.qpos) == pytest.approx(1.0, abs=1e-9)


# ---------------------------------------------------------------------------------------------
# E_acc
# ---------------------------------------------------------------------------------------------


def test_accel_constant_velocity_vs_static_is_zero():
    t = np.arange(6, dtype=float)[:, None, None]
    static = np.zeros((6, 3, 3))
    moving = static + t * np.array([0.05, -0.02, 0.01])  # x[t+1] - 2 x[t] + x[t-1] = 0
    assert M.accel_error_mm(moving, static) == pytest.approx(0.0, abs=1e-9)


def test_accel_quadratic():
    # x_t = a t^2 / 2 with a = 0.002 m/frame^2: the second difference is a (t+1)^2/2 - a t^2 + a (t-1)^2/2 = a
    # exactly, i.e. 2 mm/frame^2 at every interior frame, for every joint -> E_acc = 2.
    t = np.arange(7, dtype=float)
    static = np.zeros((7, 2, 3))
    quad = static.copy()
    quad[:, :, 0] = 0.5 * 0.002 * t[:, None] ** 2
    assert M.accel_error_mm(quad, static) == pytest.approx(2.0)
    # only one of the two joints accelerates: mean over joints (2 + 0) / 2 = 1
    quad[:, 1, 0] = 0.0
    assert M.accel_error_mm(quad, static) == pytest.approx(1.0)
    # per frame, not per second: resampling to another rate is not rescaled (3 frames is the minimum)
    assert M.accel_error_mm(quad[:3], static[:3]) == pytest.approx(1.0)


# ---------------------------------------------------------------------------------------------
# Foot sliding
# ---------------------------------------------------------------------------------------------


def _sliding_foot(z, step=(0.01, 0.0), frames=5):
    """(frames, 1, 3): one foot moving ``step`` metres per frame in xy at height(s) ``z``."""
    t = np.arange(frames, dtype=float)
    p = np.zeros((frames, 1, 3))
    p[:, 0, 0] = t * step[0]
    p[:, 0, 1] = t * step[1]
    p[:, 0, 2] = z
    return p


def test_foot_sliding_on_floor():
    # h = 0: weight 2 - 2^0 = 1, d = 10 mm per frame pair -> 10 mm (mean over the 4 pairs)
    assert M.foot_sliding_mm(_sliding_foot(0.0)) == pytest.approx(10.0)
    # two feet doing the same: summed over feet -> 20 mm
    two = np.concatenate([_sliding_foot(0.0), _sliding_foot(0.0)], axis=1)
    assert M.foot_sliding_mm(two) == pytest.approx(20.0)
    # a 3-4-5 step (3 mm, 4 mm): d = 5 mm
    assert M.foot_sliding_mm(_sliding_foot(0.0, step=(0.003, 0.004))) == pytest.approx(5.0)


def test_foot_sliding_height_weights():
    # h >= H: no contribution
    assert M.foot_sliding_mm(_sliding_foot(H)) == 0.0
    assert M.foot_sliding_mm(_sliding_foot(0.2)) == 0.0
    # h = H / 2: 10 * (2 - 2^(1/2)) = 10 * 0.585786... = 5.857864 mm
    assert M.foot_sliding_mm(_sliding_foot(H / 2)) == pytest.approx(10.0 * (2.0 - math.sqrt(2.0)))
    # a foot below the floor weighs like one on it (h clipped at 0): 10 mm
    assert M.foot_sliding_mm(_sliding_foot(-0.01)) == pytest.approx(10.0)
    # another threshold: h = 0.05 with H = 0.1 -> 10 * (2 - sqrt 2)
    assert M.foot_sliding_mm(_sliding_foot(0.05), H=0.1) == pytest.approx(10.0 * (2.0 - math.sqrt(2.0)))


def test_foot_sliding_uses_the_higher_of_two_frames():
    # heights 0, H, 0, H, 0: every pair has one frame at H -> h = max = H -> 0
    assert M.foot_sliding_mm(_sliding_foot(np.array([0, H, 0, H, 0]))) == 0.0
    # heights 0, 0, H, H (3 pairs): only pair (0, 1) counts -> 10 mm / 3 pairs
    assert M.foot_sliding_mm(_sliding_foot(np.array([0, 0, H, H]), frames=4)) == pytest.approx(10.0 / 3)


def test_foot_sliding_ignores_vertical_motion():
    p = np.zeros((4, 1, 3))
    p[:, 0, 2] = [0.0, 0.01, 0.0, 0.01]  # up and down on the spot: d = 0
    assert M.foot_sliding_mm(p) == 0.0


# ---------------------------------------------------------------------------------------------
# Penetration
# ---------------------------------------------------------------------------------------------


def test_penetration_mean():
    # (0 + 10 + 20 + 2) mm / 4 = 8 mm
    assert M.penetration_mm(np.array([0.0, 0.01, 0.02, 0.002])) == pytest.approx(8.0)
    assert M.penetration_mm(np.zeros(3)) == 0.0


# ---------------------------------------------------------------------------------------------
# Interaction success
# ---------------------------------------------------------------------------------------------


def test_sit_success():
    no = np.zeros(4, bool)
    pelvis = np.array([0, 0, 1, 0], bool)
    left = np.array([1, 1, 0, 0], bool)
    right = np.array([0, 1, 0, 0], bool)
    right_other = np.array([0, 0, 0, 1], bool)
    assert M.sit_success(pelvis, no, no, fell=False)
    assert M.sit_success(no, left, right, fell=False)  # both hips at frame 1
    assert not M.sit_success(no, left, right_other, fell=False)  # hips never at the same frame
    assert not M.sit_success(no, left, no, fell=False)
    assert not M.sit_success(no, no, no, fell=False)
    assert not M.sit_success(pelvis, left, right, fell=True)
    assert M.sit_success([0, 1], [0, 0], [0, 0], fell=np.array([False, False]))  # 0/1 and per-frame fell
    assert not M.sit_success([0, 1], [0, 0], [0, 0], fell=np.array([False, True]))


def test_push_success():
    p = np.zeros((5, 3))
    p[:, 0] = [0.0, 0.02, 0.05, 0.08, 0.09]  # at most 9 cm
    assert not M.push_success(p, fell=False)
    p[4] = [0.06, 0.06, 0.06]  # 3-D distance 6 sqrt(3) = 10.39 cm > 10 cm
    assert M.push_success(p, fell=False)
    assert not M.push_success(p, fell=True)
    assert not M.push_success(p, fell=False, min_displacement=0.2)
    # "more than": exactly the limit (binary-exact 0.125) does not count
    assert not M.push_success([[0, 0, 0], [0.125, 0, 0]], fell=False, min_displacement=0.125)
    q = np.zeros((3, 3))
    q[1, 0] = 0.15  # pushed away and back: counts (the maximum over frames)
    assert M.push_success(q, fell=False)


def test_step_success():
    z = np.array([0.90, 0.95, 1.00, 1.05])  # rises 15 cm
    foot = np.array([0, 0, 1, 1], bool)
    assert M.step_success(z, foot, fell=False)
    assert not M.step_success(z, np.zeros(4, bool), fell=False)  # never touched the box
    assert not M.step_success(np.array([0.9, 0.95, 0.99, 0.97]), foot, fell=False)  # rose 9 cm
    # "at least": a rise exactly equal to min_rise counts (binary-exact 0.125), contact at another frame
    assert M.step_success(np.array([0.5, 0.625]), [1, 0], fell=False, min_rise=0.125)
    assert not M.step_success(z, foot, fell=True)


def test_avoid_success():
    no = np.zeros(5, bool)
    touched = np.array([0, 0, 1, 0, 0], bool)
    # end 0.3 m from the ground-truth end horizontally (z differs by 2 m, ignored): success
    assert M.avoid_success(no, [1.0, 2.0, 2.9], [1.3, 2.0, 0.9], fell=False)
    assert M.avoid_success(no, [1.0, 2.0], [1.3, 2.0], fell=False)
    # (0.36, 0.48) off: sqrt(0.1296 + 0.2304) = 0.6 m >= 0.5 m: drifted too far
    assert not M.avoid_success(no, [0.0, 0.0], [0.36, 0.48], fell=False)
    assert M.avoid_success(no, [0.0, 0.0], [0.36, 0.48], fell=False, max_end_error=0.7)
    # exactly at the limit is not "less than": 0.5 m (binary-exact 0.5) with the 0.5 m limit
    assert not M.avoid_success(no, [0.0, 0.0], [0.5, 0.0], fell=False)
    assert not M.avoid_success(touched, [1.0, 2.0], [1.0, 2.0], fell=False)  # touched the obstacle
    assert not M.avoid_success(no, [1.0, 2.0], [1.0, 2.0], fell=True)


def test_loco_and_dispatch():
    assert M.loco_success(False)
    assert not M.loco_success(True)
    assert M.interaction_success("loco", fell=False)
    assert M.interaction_success("push", object_pos=[[0, 0, 0], [0.2, 0, 0]], fell=False)
    # a superset of measurements is accepted; only the rule's own arguments are used
    assert M.interaction_success("step", root_z=[0.9, 1.1], foot_on_box=[0, 1], object_pos=np.zeros((2, 3)),
                                 fell=False)
    with pytest.raises(KinpolyError, match="unknown action"):
        M.interaction_success("dance", fell=False)
    with pytest.raises(KinpolyError, match="needs object_pos"):
        M.interaction_success("push", fell=False)
    with pytest.raises(KinpolyError, match="unknown argument"):
        M.interaction_success("loco", fell=False, feel=True)


# ---------------------------------------------------------------------------------------------
# Rows, summary, registry
# ---------------------------------------------------------------------------------------------


def test_sequence_metrics_row():
    clip = MotionClip(random_qpos(np.random.default_rng(4), 5))
    j = clip.joint_positions()
    row = M.sequence_metrics(clip.qpos, clip.qpos, j, j, foot_pos=_sliding_foot(0.0), depths=[0.0, 0.004],
                             action="sit", success=True)
    assert set(row) == {"e_root", "mpjpe_mm", "e_acc", "fs_mm", "pt_mm", "e_cam", "s_inter", "action"}
    assert row["e_root"] == pytest.approx(0.0, abs=1e-12)
    assert row["mpjpe_mm"] == pytest.approx(0.0, abs=1e-9)
    assert row["e_acc"] == pytest.approx(0.0, abs=1e-9)
    assert row["fs_mm"] == pytest.approx(10.0)
    assert row["pt_mm"] == pytest.approx(2.0)
    assert row["e_cam"] is None
    assert row["s_inter"] is True and row["action"] == "sit"
    # two frames: E_acc (needs 3) and nothing else given -> None
    short = M.sequence_metrics(clip.qpos[:2], clip.qpos[:2], j[:2], j[:2])
    assert short["e_acc"] is None and short["fs_mm"] is None and short["pt_mm"] is None
    assert short["s_inter"] is None and short["mpjpe_mm"] == pytest.approx(0.0, abs=1e-9)
    cam = M.sequence_metrics(None, None, None, None, pred_cam=_poses([1, 0, 0], IDENT, 2),
                             gt_cam=_poses([0, 0, 0], IDENT, 2))
    assert cam["e_cam"] == pytest.approx(1.0) and cam["e_root"] is None


def test_summary_three_rows():
    rows = [
        {"e_root": 0.1, "mpjpe_mm": 30.0, "e_acc": 6.0, "fs_mm": 3.0, "pt_mm": 1.0, "s_inter": True, "action": "sit"},
        {"e_root": 0.3, "mpjpe_mm": 50.0, "e_acc": 8.0, "fs_mm": None, "pt_mm": 2.0, "s_inter": False,
         "action": "push"},
        {"e_root": 0.2, "mpjpe_mm": 40.0, "e_acc": 7.0, "fs_mm": 5.0, "pt_mm": None, "s_inter": False,
         "action": "sit"},
    ]
    s = M.summary(rows)
    assert s["count"] == 3
    assert s["e_root"] == pytest.approx(0.2)  # (0.1 + 0.3 + 0.2) / 3
    assert s["mpjpe_mm"] == pytest.approx(40.0)
    assert s["e_acc"] == pytest.approx(7.0)
    assert s["fs_mm"] == pytest.approx(4.0)  # (3 + 5) / 2, the row without FS is left out
    assert s["pt_mm"] == pytest.approx(1.5)
    assert s["e_cam"] is None
    assert s["s_inter"] == pytest.approx(1 / 3)
    assert s["per_action"] == {"sit": {"s_inter": 0.5, "count": 2}, "push": {"s_inter": 0.0, "count": 1}}
    empty = M.summary([])
    assert empty["count"] == 0 and empty["s_inter"] is None and empty["per_action"] == {}
    # rows from sequence_metrics feed summary directly
    row = M.sequence_metrics(None, None, None, None, depths=[0.01], action="loco", success=True)
    assert M.summary([row])["per_action"] == {"loco": {"s_inter": 1.0, "count": 1}}


def test_registry():
    assert set(M.METRICS) == {"e_root", "mpjpe_mm", "e_acc", "fs_mm", "pt_mm", "e_cam"}
    assert M.METRICS["e_root"] is M.root_error
    assert M.METRICS["fs_mm"] is M.foot_sliding_mm
    for fn in M.METRICS.values():  # each documents its shapes
        assert fn.__doc__ and "(T" in fn.__doc__
    assert M.ACTIONS == ("sit", "push", "step", "avoid", "loco")


# ---------------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------------


def test_errors():
    q = _poses([0, 0, 1], IDENT, 4)
    j = np.zeros((4, 3, 3))
    with pytest.raises(KinpolyError, match="same shape"):
        M.root_error(q, q[:3])
    with pytest.raises(KinpolyError, match="at least 7 columns"):
        M.camera_error(q[:, :6], q[:, :6])
    with pytest.raises(KinpolyError, match="zero-length quaternion"):
        M.root_error(np.zeros((2, 7)), np.zeros((2, 7)))
    with pytest.raises(KinpolyError, match=r"\(T, J, 3\)"):
        M.mpjpe_mm(np.zeros((4, 3, 2)), np.zeros((4, 3, 2)))
    with pytest.raises(KinpolyError, match="same shape"):
        M.mpjpe_mm(j, j[:, :2])
    with pytest.raises(KinpolyError, match="at least 3 frame"):
        M.accel_error_mm(j[:2], j[:2])
    bad = j.copy()
    bad[1, 2, 0] = np.nan
    with pytest.raises(KinpolyError, match="NaN"):
        M.mpjpe_mm(bad, j)
    with pytest.raises(KinpolyError, match="NaN"):
        M.root_error(np.full((2, 7), np.nan), np.full((2, 7), np.nan))
    with pytest.raises(KinpolyError, match="at least 2 frame"):
        M.foot_sliding_mm(np.zeros((1, 2, 3)))
    with pytest.raises(KinpolyError, match="H must be positive"):
        M.foot_sliding_mm(np.zeros((3, 2, 3)), H=0.0)
    with pytest.raises(KinpolyError, match=">= 0"):
        M.penetration_mm([0.0, -0.01])
    with pytest.raises(KinpolyError, match=r"\(T,\)"):
        M.penetration_mm(np.zeros((3, 1)))
    with pytest.raises(KinpolyError, match="same number of frames"):
        M.sit_success(np.zeros(3, bool), np.zeros(4, bool), np.zeros(4, bool), fell=False)
    with pytest.raises(KinpolyError, match="bool"):
        M.step_success([0.9, 1.0], [0.5, 1.0], fell=False)
    with pytest.raises(KinpolyError, match="fell"):
        M.loco_success(None)
    with pytest.raises(KinpolyError, match=r"\(2,\) or \(3,\)"):
        M.avoid_success([False], [1.0, 2.0, 3.0, 4.0], [0.0, 0.0], fell=False)
    with pytest.raises(KinpolyError, match="unknown action"):
        M.sequence_metrics(None, None, None, None, action="jump")
    with pytest.raises(KinpolyError, match="together"):
        M.sequence_metrics(q, None, None, None)
    with pytest.raises(KinpolyError, match="NaN"):
        M.summary([{"e_root": float("nan")}])
    with pytest.raises(KinpolyError, match="s_inter"):
        M.summary([{"s_inter": 0.5}])
