"""MotionClip: validation, velocities, resampling, grounding and editing."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import quat_close_up_to_sign, random_qpos
from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.motion.clip import MotionClip


def _quat_mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def _quat_angle(a, b):
    """Geodesic angle between unit quaternions (..., 4)."""
    return 2.0 * np.arccos(np.clip(np.abs(np.sum(a * b, axis=-1)), 0.0, 1.0))


def _rest(n: int) -> np.ndarray:
    q = np.zeros((n, 76))
    q[:, 3] = 1.0
    q[:, 2] = 0.95
    return q


# -- validation ---------------------------------------------------------------------------------
@pytest.mark.parametrize("bad", [np.zeros((5, 75)), np.zeros(76), np.zeros((2, 5, 76)), np.zeros((0, 76))])
def test_wrong_shape_raises(bad):
    with pytest.raises(KinpolyError):
        MotionClip(bad)


def test_nan_and_inf_raise_with_frame():
    q = _rest(4)
    q[2, 10] = np.nan
    with pytest.raises(KinpolyError, match="frame 2"):
        MotionClip(q, source_path="walk.npz")
    q = _rest(4)
    q[1, 0] = np.inf
    with pytest.raises(KinpolyError, match="walk.npz"):
        MotionClip(q, source_path="walk.npz")


def test_zero_quaternion_and_bad_fps_raise():
    q = _rest(3)
    q[1, 3:7] = 0.0
    with pytest.raises(KinpolyError, match="quaternion"):
        MotionClip(q)
    for fps in (0.0, -30.0, np.nan):
        with pytest.raises(KinpolyError):
            MotionClip(_rest(3), fps=fps)


def test_root_quaternion_normalized_and_standardized():
    q = _rest(2)
    q[:, 3:7] = [[-2.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 3.0]]
    clip = MotionClip(q)
    np.testing.assert_allclose(clip.qpos[:, 3:7], [[1, 0, 0, 0], [0, 0, 0, 1]])
    assert clip.num_frames == 2 and clip.duration_s == pytest.approx(2 / 30)


# -- velocities ---------------------------------------------------------------------------------
def test_qvel_root_angular_velocity_is_local_and_linear_by_differences():
    fps, n, omega = 30.0, 40, 1.7
    dt = 1.0 / fps
    # A tilted start, so that the local and world frames differ.
    q0 = rot.axis_angle_to_quat(np.array([0.6, -0.3, 0.2]))
    step = np.array([np.cos(omega * dt / 2), 0.0, 0.0, np.sin(omega * dt / 2)])  # about local z
    quats = [q0]
    for _ in range(n - 1):
        quats.append(_quat_mul(quats[-1], step))
    q = _rest(n)
    q[:, 3:7] = np.array(quats)
    t = np.arange(n) * dt
    q[:, 0] = 0.8 * t
    q[:, 1] = 0.3 * t ** 2
    q[:, 2] = 0.9 + 0.05 * np.sin(t)
    v = MotionClip(q, fps=fps).qvel()
    assert v.shape == (n, 75)
    np.testing.assert_allclose(v[:, 3:6], np.tile([0.0, 0.0, omega], (n, 1)), atol=1e-9)
    expected_lin = np.diff(q[:, :3], axis=0) / dt
    np.testing.assert_allclose(v[:-1, :3], expected_lin, atol=1e-9)
    np.testing.assert_allclose(v[-1], v[-2])
    np.testing.assert_allclose(v[:, 6:], 0.0, atol=1e-12)
    # The world-frame angular velocity is not the same vector (tilted start): the test can tell them apart.
    world = rot.quat_to_angular_velocity(q[:-1, 3:7], q[1:, 3:7], dt, frame="world")
    assert np.abs(world - [0, 0, omega]).max() > 0.1


def test_qvel_hinge_wraps_across_pi():
    q = _rest(3)
    q[:, 7] = [3.1, -3.1, -2.9]  # crosses +pi -> -pi: a small positive step, then another
    v = MotionClip(q, fps=10.0).qvel()
    np.testing.assert_allclose(v[0, 6], (2 * np.pi - 6.2) * 10.0, atol=1e-9)
    np.testing.assert_allclose(v[1, 6], 0.2 * 10.0, atol=1e-9)
    assert np.abs(v[:, 6]).max() < 3.0
    assert MotionClip(_rest(1)).qvel().shape == (1, 75)


# -- resampling ---------------------------------------------------------------------------------
def _wrapped(a):
    return rot.wrap_angle(a)


def test_resample_120_to_30_keeps_every_fourth_frame():
    rng = np.random.default_rng(3)
    n = 41
    q = random_qpos(rng, n, hinge_max=1.0)
    q[:, :3] = np.cumsum(rng.normal(scale=0.01, size=(n, 3)), axis=0)
    src = MotionClip(q, fps=120.0)
    out = src.resampled(30.0)
    assert out.fps == 30.0 and out.num_frames == 11
    for k in range(out.num_frames):
        np.testing.assert_allclose(out.qpos[k, :3], src.qpos[4 * k, :3], atol=1e-9)
        assert quat_close_up_to_sign(out.qpos[k, 3:7], src.qpos[4 * k, 3:7], 1e-9)
        np.testing.assert_allclose(_wrapped(out.qpos[k, 7:] - src.qpos[4 * k, 7:]), 0.0, atol=1e-9)


def test_resample_slerps_between_frames():
    rng = np.random.default_rng(4)
    q = random_qpos(rng, 9, hinge_max=0.8)
    src = MotionClip(q, fps=120.0)
    out = src.resampled(48.0)  # output frame k sits at source time 2.5 k
    assert out.num_frames == 4  # t = 0, 2.5, 5, 7.5
    qs, qo = src.joint_quaternions(), out.joint_quaternions()
    for k, t in enumerate([0.0, 2.5, 5.0, 7.5]):
        i0 = int(np.floor(t))
        w = t - i0
        np.testing.assert_allclose(out.qpos[k, :3], (1 - w) * q[i0, :3] + w * q[min(i0 + 1, 8), :3], atol=1e-9)
        a, b, m = qs[i0], qs[min(i0 + 1, 8)], qo[k]
        # On the shortest arc, at fraction w of the way: d(a, m) = w d(a, b) and d(m, b) = (1 - w) d(a, b).
        total = _quat_angle(a, b)
        np.testing.assert_allclose(_quat_angle(a, m), w * total, atol=1e-6)
        np.testing.assert_allclose(_quat_angle(m, b), (1 - w) * total, atol=1e-6)


def test_resample_single_hinge_ramp_is_linear():
    q = _rest(9)
    q[:, 7 + 4] = np.linspace(0.0, 0.8, 9)  # L_Knee y hinge only: slerp is linear in the angle
    out = MotionClip(q, fps=120.0).resampled(48.0)
    np.testing.assert_allclose(out.qpos[:, 7 + 4], [0.0, 0.25, 0.5, 0.75], atol=1e-9)
    np.testing.assert_allclose(np.delete(out.qpos[:, 7:], 4, axis=1), 0.0, atol=1e-9)


def test_resample_nearly_same_rate_keeps_frames():
    rng = np.random.default_rng(5)
    q = random_qpos(rng, 17)
    src = MotionClip(q, fps=30.00003)
    out = src.resampled(30.0)
    assert out.num_frames == 17 and out.fps == 30.0
    np.testing.assert_array_equal(out.qpos, src.qpos)


# -- grounding and editing ----------------------------------------------------------------------
def test_ground_aligned_puts_the_lowest_foot_of_the_first_second_on_floor():
    rng = np.random.default_rng(6)
    q = random_qpos(rng, 40, hinge_max=0.3)
    q[:, 3:7] = [1, 0, 0, 0]
    q[:, 2] = 1.3
    q[:6, 2] = [1.3, 1.2, 1.4, 1.1, 1.0, 1.3]  # the first frame is "mid-air"
    clip = MotionClip(q)
    before = clip.foot_lowest_z()
    assert abs(before[0]) > 0.1
    g = clip.ground_aligned()
    after = g.foot_lowest_z()
    assert after[:30].min() == pytest.approx(0.0, abs=1e-9)  # the lowest foot of the first second
    assert after[0] > 0.01
    np.testing.assert_allclose(after - after[0], before - before[0], atol=1e-9)  # one shift for all frames
    np.testing.assert_allclose(g.qpos[:, [0, 1]], clip.qpos[:, [0, 1]])
    assert np.all(g.lowest_z() <= g.foot_lowest_z() + 1e-12)
    first_frame = clip.ground_aligned(window_s=0.0)
    assert first_frame.foot_lowest_z()[0] == pytest.approx(0.0, abs=1e-9)


def test_rest_pose_stands_on_its_feet():
    clip = MotionClip(_rest(1)).ground_aligned()
    # In the rest pose the lowest geom of the whole body is a foot, and the pelvis is at ~0.9 m.
    assert clip.lowest_z()[0] == pytest.approx(0.0, abs=1e-9)
    assert 0.8 < clip.qpos[0, 2] < 1.05


def test_trimmed():
    rng = np.random.default_rng(7)
    clip = MotionClip(random_qpos(rng, 10), name="c")
    t = clip.trimmed(2, 5)
    assert t.num_frames == 3
    np.testing.assert_array_equal(t.qpos, clip.qpos[2:5])
    assert clip.num_frames == 10  # the source is unchanged
    with pytest.raises(KinpolyError):
        clip.trimmed(8, 8)
    with pytest.raises(KinpolyError):
        clip.trimmed(20)


def test_rotated_turns_every_joint_and_the_object_about_the_vertical():
    rng = np.random.default_rng(3)
    clip = MotionClip(random_qpos(rng, 6), name="c", meta={"object_pos": [1.0, 0.0, 0.2],
                                                            "object_quat": [1.0, 0.0, 0.0, 0.0]})
    turned = clip.rotated(np.pi / 2)
    rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(turned.joint_positions(), clip.joint_positions() @ rz.T, atol=1e-12)
    np.testing.assert_array_equal(turned.qpos[:, 7:], clip.qpos[:, 7:])  # hinges unchanged
    np.testing.assert_allclose(turned.meta["object_pos"], [0.0, 1.0, 0.2], atol=1e-12)
    yaw = rot.quat_from_yaw(np.array([np.pi / 2]))[0]
    assert quat_close_up_to_sign(np.array(turned.meta["object_quat"]), yaw, 1e-12)
    assert clip.meta["object_pos"] == [1.0, 0.0, 0.2]  # the source is unchanged
    np.testing.assert_allclose(clip.rotated(0.4).rotated(-0.4).qpos, clip.qpos, atol=1e-12)


def test_concatenate_continuous_continues_root_xy():
    rng = np.random.default_rng(8)
    a = MotionClip(random_qpos(rng, 5), name="a")
    b = MotionClip(random_qpos(rng, 4), name="b")
    plain = MotionClip.concatenate([a, b])
    assert plain.num_frames == 9 and plain.name == "a+b"
    np.testing.assert_array_equal(plain.qpos[5:], b.qpos)
    cont = MotionClip.concatenate([a, b], continuous=True)
    np.testing.assert_allclose(cont.qpos[5, :2], a.qpos[-1, :2])
    np.testing.assert_allclose(cont.qpos[5:, 2:], b.qpos[:, 2:])  # heights and rotations untouched
    np.testing.assert_allclose(cont.qpos[5:, :2] - cont.qpos[5, :2], b.qpos[:, :2] - b.qpos[0, :2])
    with pytest.raises(KinpolyError):
        MotionClip.concatenate([])
    with pytest.raises(KinpolyError):
        MotionClip.concatenate([a, MotionClip(b.qpos, fps=60.0)])


def test_joint_positions_and_quaternions_shapes():
    rng = np.random.default_rng(9)
    clip = MotionClip(random_qpos(rng, 7))
    p = clip.joint_positions()
    assert p.shape == (7, 24, 3)
    np.testing.assert_allclose(p[:, 0], clip.qpos[:, :3])
    assert clip.joint_quaternions().shape == (7, 24, 4)
    info = clip.info()
    assert info == {"frames": 7, "fps": 30.0, "duration_s": round(7 / 30, 4), "source_format": "kinpoly"}
