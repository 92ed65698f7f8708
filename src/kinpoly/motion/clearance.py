"""Swing-foot clearance: lift a swinging foot that passes lower than the standing foot.

Retargeting copies the capture's joint rotations onto the mean-shape humanoid, whose feet are rigid boxes
of another length. In many retargeted walks the swinging foot then passes a few millimetres *below* the
height at which the stance foot stands (the toe dips as the leg swings through), while ground alignment
(``MotionClip.ground_aligned``) leaves the stance foot hovering 5-15 mm above the floor. In the simulator
the stance foot rests on the floor, so the whole body stands that much lower and the swinging toe strikes
the floor mid-swing: the foot stops, the humanoid trips, and tracking it takes a large residual root force
(``benchmarks/swing_clearance.py`` measures this with the model-based teacher).

``swing_clearance`` raises the foot wherever it moves fast (toe faster than ``min_speed``, i.e. swinging)
and its lowest geom is less than ``margin`` above the stance level (the median over frames of the lower
foot's lowest geom). The shortfall, spread over ``ramp`` frames either side so the lift starts and ends
smoothly, becomes a target for three points of that foot (``humanoid.ik.foot_points``) raised by it; IK
of that leg (hip, knee, ankle) reaches them. Frames whose feet already clear are
not touched, and a clip with none is returned unchanged.

Walks only: a clip with flight phases (both feet more than ``FLIGHT_M`` above the stance level in more than
``max_flight`` of its frames: runs and dashes, 3-46% of their frames against at most 1% for Bandai walks)
is returned unchanged. For runs the teacher's residual force did not fall with the edit (it rose in 11 of
13 measured run/dash clips), though it tracks them to 5-12 mm either way.
"""

from __future__ import annotations

import numpy as np

from kinpoly.humanoid.fk import forward_kinematics_np, geom_lowest_z
from kinpoly.humanoid.ik import KNEE_LIMITS, KNEE_REG, LEGS, foot_points, one_torch_thread, solve_ik, target_point
from kinpoly.humanoid.skeleton import MUJOCO_NAMES

#: default clearance (m) of a swinging foot over the stance level
SWING_CLEARANCE_M = 0.02
#: both feet this far (m) above the stance level: a flight phase
FLIGHT_M = 0.02
_FOOT = {side: (MUJOCO_NAMES.index(f"{side}_Ankle"), MUJOCO_NAMES.index(f"{side}_Toe")) for side in "LR"}


def _spread(deficit: np.ndarray, ramp: int) -> np.ndarray:
    """Each frame's lift is the largest of its neighbours' shortfalls, tapered (Hann) by distance."""
    if ramp <= 0:
        return deficit
    taper = np.hanning(2 * ramp + 3)[1:-1]
    taper /= taper.max()
    padded = np.pad(deficit, ramp)
    return np.max([taper[k] * padded[k:k + len(deficit)] for k in range(2 * ramp + 1)], axis=0)


def swing_clearance(qpos: np.ndarray, fps: float, margin: float = SWING_CLEARANCE_M, min_speed: float = 0.5,
                    ramp: int = 4, max_flight: float = 0.02) -> tuple[np.ndarray, dict]:
    """Lift low swinging feet (module doc) in qpos (T, 76) at ``fps``; returns the edited qpos and
    ``{"frames": edited frames, "max_lift_mm": largest lift, "flight_fraction": ...}``."""
    with one_torch_thread():
        return _swing_clearance(np.asarray(qpos, dtype=np.float64), fps, margin, min_speed, ramp, max_flight)


def _swing_clearance(qpos, fps, margin, min_speed, ramp, max_flight) -> tuple[np.ndarray, dict]:
    pos, mats = forward_kinematics_np(qpos)
    low = geom_lowest_z(pos, mats)
    feet = [b for pair in _FOOT.values() for b in pair]
    lower = low[:, feet].min(axis=1)
    stance = float(np.median(lower))
    flight = round(float(np.mean(lower > stance + FLIGHT_M)), 3)
    if flight > max_flight:
        return qpos.copy(), {"frames": 0, "max_lift_mm": 0.0, "flight_fraction": flight}
    lift = {}
    for side, (ankle, toe) in _FOOT.items():
        speed = np.linalg.norm(np.gradient(pos[:, toe, :2], axis=0), axis=1) * fps if len(qpos) > 1 \
            else np.zeros(len(qpos))
        height = np.minimum(low[:, ankle], low[:, toe])
        deficit = np.where(speed > min_speed, np.maximum(stance + margin - height, 0.0), 0.0)
        lift[side] = _spread(deficit, ramp)
    edited = (lift["L"] > 1e-4) | (lift["R"] > 1e-4)
    info = {"frames": int(edited.sum()), "max_lift_mm": round(float(max(lift["L"].max(), lift["R"].max())) * 1000, 1),
            "flight_fraction": flight}
    out = qpos.copy()
    for side in "LR":
        frames = np.flatnonzero(lift[side] > 1e-4)
        if not len(frames):
            continue
        targets = {}
        for key in foot_points(side):  # the other leg's IK moved no point of this foot
            body, offset = target_point(key)
            targets[key] = pos[frames, body] + mats[frames, body] @ offset
            targets[key][:, 2] += lift[side][frames]
        # one leg at a time (the other foot stays where it is); frames are independent (smooth=0: the
        # lifted ones need not be contiguous), the targets are smooth in time
        out[frames] = solve_ik(out[frames], targets, joints=[n for n in LEGS if n[0] == side],
                               reg={**KNEE_REG, "default": 1e-4}, limits=KNEE_LIMITS, smooth=0.0, iters=40)
    return out, info
