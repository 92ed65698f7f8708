"""VIO and detection noise models: magnitudes, correlation, consistency, identity when clean."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.scene.noise import (
    DetectionNoise,
    VioNoise,
    apply_detection_noise,
    apply_vio_noise,
    drift_rms,
)

FPS = 30.0


def straight_walk(length_m: float, speed: float = 1.0, height: float = 1.6) -> np.ndarray:
    """(T, 7) camera walking along +x, looking ahead."""
    t = np.arange(int(round(length_m / speed * FPS)) + 1) / FPS
    pose = np.zeros((len(t), 7))
    pose[:, 0], pose[:, 2], pose[:, 3] = speed * t, height, 1.0
    return pose


def quat_error_angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(T, 3) rotation vectors of a^-1 b (in a's frame)."""
    return rot.quat_to_axis_angle(rot.quat_mul(rot.quat_conjugate(a), b))


def test_defaults_are_plausible():
    vio, det = VioNoise(), DetectionNoise()
    assert vio.drift_per_m == pytest.approx(0.01) and not vio.clean and not det.clean
    # a 10 m walk drifts by several cm, not by metres
    assert 0.05 < drift_rms(vio.drift_per_m, 10.0, vio.drift_corr_m) < 0.1


def test_drift_of_a_straight_walk_matches_the_model():
    noise = VioNoise(yaw_drift_deg_per_m=0.0, jitter_pos_m=0.0, jitter_rot_deg=0.0)
    walk = straight_walk(6.0)
    err = np.array([np.linalg.norm(apply_vio_noise(walk, noise, np.random.default_rng(s))[-1, :3] - walk[-1, :3])
                    for s in range(300)])
    expected = drift_rms(noise.drift_per_m, 6.0, noise.drift_corr_m)
    assert np.sqrt(np.mean(err**2)) == pytest.approx(expected, rel=0.1)
    assert expected == pytest.approx(noise.drift_per_m * 6.0, rel=0.2)  # about 1% of the distance


def test_yaw_drift_matches_the_model_and_moves_position_with_heading():
    noise = VioNoise(drift_per_m=0.0, yaw_drift_deg_per_m=2.0, jitter_pos_m=0.0, jitter_rot_deg=0.0)
    walk = straight_walk(5.0)
    finals = []
    for s in range(400):
        out = apply_vio_noise(walk, noise, np.random.default_rng(s))
        yaw = rot.quat_yaw(out[:, 3:])
        finals.append(math.degrees(yaw[-1]))
        if s < 5:  # a drifting world frame: the reported step direction follows the reported heading
            step = np.diff(out[:, :2], axis=0)
            np.testing.assert_allclose(np.arctan2(step[:, 1], step[:, 0]), yaw[:-1], atol=1e-9)
            np.testing.assert_allclose(np.linalg.norm(step, axis=1), 1.0 / FPS, rtol=1e-9)
    expected = drift_rms(noise.yaw_drift_deg_per_m, 5.0, noise.drift_corr_m)
    assert np.sqrt(np.mean(np.square(finals))) == pytest.approx(expected, rel=0.12)


def test_standing_still_does_not_drift():
    still = np.repeat(straight_walk(0.0), 90, axis=0)
    out = apply_vio_noise(still, VioNoise(jitter_pos_m=0.0, jitter_rot_deg=0.0), np.random.default_rng(3))
    np.testing.assert_allclose(out, still, atol=1e-12)


def test_jitter_std_matches():
    noise = VioNoise(drift_per_m=0.0, yaw_drift_deg_per_m=0.0, jitter_pos_m=0.004, jitter_rot_deg=0.5)
    rng = np.random.default_rng(0)
    walk = straight_walk(40.0, speed=0.5)  # 2401 frames
    yaw = rot.quat_from_yaw(np.linspace(0, 3, len(walk)))
    walk[:, 3:] = yaw
    out = apply_vio_noise(walk, noise, rng)
    np.testing.assert_allclose((out[:, :3] - walk[:, :3]).std(axis=0), 0.004, rtol=0.06)
    np.testing.assert_allclose(quat_error_angles(walk[:, 3:], out[:, 3:]).std(axis=0), math.radians(0.5), rtol=0.06)


def test_vio_clean_seeded_and_unit():
    walk = straight_walk(3.0)
    walk[:, 3:] = rot.quat_from_yaw(np.linspace(-1, 1, len(walk)))
    assert np.array_equal(apply_vio_noise(walk, VioNoise(clean=True), np.random.default_rng(0)), walk)
    a = apply_vio_noise(walk, VioNoise(), np.random.default_rng(7))
    b = apply_vio_noise(walk, VioNoise(), np.random.default_rng(7))
    c = apply_vio_noise(walk, VioNoise(), np.random.default_rng(8))
    assert np.array_equal(a, b) and not np.allclose(a, c)
    np.testing.assert_allclose(np.linalg.norm(a[:, 3:], axis=1), 1.0, atol=1e-12)
    assert np.all(a[:, 3] >= 0)
    with pytest.raises(KinpolyError, match=r"'head_pose' must be \(T, 7\)"):
        apply_vio_noise(walk[:, :6], VioNoise(), np.random.default_rng(0))


# -- detection -----------------------------------------------------------------------------------
def scene(frames: int, distance: float) -> tuple[np.ndarray, np.ndarray]:
    obj = np.zeros((frames, 7))
    obj[:, 3:] = rot.quat_from_yaw(np.full(frames, 0.7))
    cam = np.zeros((frames, 7))
    cam[:, 0], cam[:, 3] = -distance, 1.0
    return obj, cam


def test_detection_std_grows_with_distance_and_is_correlated():
    noise = DetectionNoise()
    stats = {}
    for d in (0.0, 2.0):
        obj, cam = scene(3000, d)
        errs = [apply_detection_noise(obj, cam, noise, np.random.default_rng(s)) for s in range(8)]
        dxy = np.concatenate([e[:, :2] - obj[:, :2] for e in errs])
        stats[d] = dxy.std(axis=0)
        if d == 0.0:
            x = np.stack([e[:, 0] for e in errs])
            lag1 = np.mean(x[:, 1:] * x[:, :-1]) / np.mean(x * x)
            assert lag1 == pytest.approx(math.exp(-1 / (FPS * noise.corr_time_s)), abs=0.02)
            dyaw = np.concatenate([rot.quat_yaw(e[:, 3:]) - 0.7 for e in errs])
            assert dyaw.std() == pytest.approx(math.radians(noise.yaw_std_deg), rel=0.12)
    np.testing.assert_allclose(stats[0.0], noise.pos_std_m, rtol=0.12)
    np.testing.assert_allclose(stats[2.0], 2 * noise.pos_std_m, rtol=0.12)  # doubles at distance_scale


def test_detection_keeps_objects_upright_on_the_floor():
    obj, cam = scene(200, 3.0)
    obj[:, 2] = 0.0
    out = apply_detection_noise(obj, cam, DetectionNoise(), np.random.default_rng(1))
    np.testing.assert_array_equal(out[:, 2], obj[:, 2])
    up = rot.quat_to_matrix(out[:, 3:])[:, :, 2]
    np.testing.assert_allclose(up, np.tile([0.0, 0.0, 1.0], (len(out), 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(out[:, 3:], axis=1), 1.0, atol=1e-12)


def test_detection_clean_seeded_and_checked():
    obj, cam = scene(50, 1.0)
    assert np.array_equal(apply_detection_noise(obj, cam, DetectionNoise(clean=True), np.random.default_rng(0)), obj)
    a = apply_detection_noise(obj, cam, DetectionNoise(), np.random.default_rng(4))
    b = apply_detection_noise(obj, cam, DetectionNoise(), np.random.default_rng(4))
    assert np.array_equal(a, b) and not np.array_equal(a, obj)
    with pytest.raises(KinpolyError, match="50 frames but camera_pose has 49"):
        apply_detection_noise(obj, cam[:-1], DetectionNoise(), np.random.default_rng(0))
