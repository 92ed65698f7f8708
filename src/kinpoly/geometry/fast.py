"""numpy float64 mirrors of the rotation functions in :mod:`kinpoly.geometry.rotations`, for the
single-frame fast inference path (``kinpoly.kin.fast``, ``kinpoly.uhc.fast``).

Same conventions (quaternions wxyz, Hamilton product, active rotations, Z-up heading, 6D = first two
columns, intrinsic Euler angles) and the same formulas, including the small-angle branches, so each
function equals its torch reference to float64 rounding (pinned in ``tests/test_fastpath.py``). The
torch module stays the reference and the one the training code differentiates through; these exist
because a torch call on a 4-vector costs microseconds of dispatch. For the same reason they are
written for the shapes the loop has (one quaternion (4,) in Python floats; the 24 bodies' (N, 4) as a
matmul): each numpy call costs about a microsecond whatever its size. ``YawFrame`` (no torch
counterpart) turns whole trajectories about a vertical axis: the estimator's simulation frame.
"""

from __future__ import annotations

import math

import numpy as np

from kinpoly.geometry.rotations import GIMBAL_LOCK, NEAR_GIMBAL_LOCK, euler_row_tables

__all__ = [
    "EulerOrders",
    "YawFrame",
    "axis_angle_to_quat",
    "heading_matrix",
    "quat_conjugate",
    "quat_mul",
    "quat_mul_rows",
    "quat_normalize",
    "quat_standardize",
    "quat_standardize_rows",
    "quat_to_6d",
    "quat_to_axis_angle",
    "quat_yaw",
    "sixd_to_matrix",
    "wrap_angle",
]

# the torch module's thresholds
_SMALL_ANGLE_SQ = 1e-6
_EPS = 1e-12


# ---------------------------------------------------------------------------
# one quaternion (4,)
# ---------------------------------------------------------------------------


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """The unit quaternion (4,) of ``q`` (4,)."""
    w, x, y, z = q.tolist()
    n = max(math.sqrt(w * w + x * x + y * y + z * z), _EPS)
    return np.array([w / n, x / n, y / n, z / n])


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """``(w, -x, -y, -z)`` of ``q`` (4,)."""
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_standardize(q: np.ndarray) -> np.ndarray:
    """``q`` (4,) with the sign that makes ``w >= 0``."""
    return -q if q[0] < 0 else q


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` (apply b, then a) of two quaternions (4,)."""
    aw, ax, ay, az = a.tolist()
    bw, bx, by, bz = b.tolist()
    return np.array([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw])


def quat_yaw(q: np.ndarray) -> float:
    """Heading in (-pi, pi] of ``q`` (4,): the rotated x-axis' angle in the xy plane (0 when it points
    straight up or down)."""
    w, x, y, z = q.tolist()
    fy, fx = 2.0 * (x * y + w * z), w * w + x * x - y * y - z * z
    return 0.0 if fy == 0.0 and fx == 0.0 else math.atan2(fy, fx)


def heading_matrix(yaw: float) -> np.ndarray:
    """The rotation (3, 3) of ``quat_from_yaw(yaw)`` (as ``quat_apply`` rotates by it). A world vector
    ``v`` (..., 3) reads ``v @ heading_matrix(yaw)`` in the frame turned by ``yaw`` (``quat_apply_inverse``),
    and a frame vector reads ``v @ heading_matrix(yaw).T`` in the world (``quat_apply``)."""
    c, s = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    cos, sin = 1.0 - 2.0 * s * s, 2.0 * c * s
    return np.array([[cos, -sin, 0.0], [sin, cos, 0.0], [0.0, 0.0, 1.0]])


def quat_to_6d(q: np.ndarray) -> np.ndarray:
    """``matrix_to_6d(quat_to_matrix(q))`` (6,) of ``q`` (4,): the first two columns of its matrix."""
    w, x, y, z = q.tolist()
    s = 2.0 / max(w * w + x * x + y * y + z * z, _EPS)
    xx, yy, zz, xy, xz, yz = s * x * x, s * y * y, s * z * z, s * x * y, s * x * z, s * y * z
    wx, wy, wz = s * w * x, s * w * y, s * w * z
    return np.array([1.0 - yy - zz, xy + wz, xz - wy, xy - wz, 1.0 - xx - zz, yz + wx])


def axis_angle_to_quat(aa: np.ndarray) -> np.ndarray:
    """Quaternion (4,) of an axis-angle vector (3,)."""
    x, y, z = aa.tolist()
    th2 = x * x + y * y + z * z
    if th2 < _SMALL_ANGLE_SQ:
        k, w = 0.5 - th2 / 48.0 + th2 * th2 / 3840.0, 1.0 - th2 / 8.0 + th2 * th2 / 384.0
    else:
        th = math.sqrt(th2)
        k, w = math.sin(0.5 * th) / th, math.cos(0.5 * th)
    return np.array([w, k * x, k * y, k * z])


def quat_to_axis_angle(q: np.ndarray) -> np.ndarray:
    """Axis-angle vector (3,) (angle in [0, pi]) of a quaternion (4,)."""
    w, x, y, z = quat_standardize(quat_normalize(q)).tolist()
    s2 = x * x + y * y + z * z
    if s2 < _SMALL_ANGLE_SQ:
        u = s2 / (w * w)
        k = 2.0 / w * (1.0 - u / 3.0 + u * u / 5.0)
    else:
        s = math.sqrt(s2)
        k = 2.0 * math.atan2(s, w) / s
    return np.array([x * k, y * k, z * k])


# ---------------------------------------------------------------------------
# rows of quaternions (N, 4), angles, 6D
# ---------------------------------------------------------------------------

def _hamilton_table() -> np.ndarray:
    """(16, 4): entry ``[4 i + j, k]`` is the coefficient of ``a_i b_j`` in component k of ``a * b``."""
    table = np.zeros((16, 4))
    for k, terms in enumerate((((0, 0, 1), (1, 1, -1), (2, 2, -1), (3, 3, -1)),
                               ((0, 1, 1), (1, 0, 1), (2, 3, 1), (3, 2, -1)),
                               ((0, 2, 1), (1, 3, -1), (2, 0, 1), (3, 1, 1)),
                               ((0, 3, 1), (1, 2, 1), (2, 1, -1), (3, 0, 1)))):
        for i, j, sign in terms:
            table[4 * i + j, k] = sign
    return table


_HAMILTON = _hamilton_table()
_CROSS_A, _CROSS_B = [1, 2, 0], [2, 0, 1]


def quat_mul_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products ``a * b`` of rows (N, 4) (either may be one quaternion (4,)), as one matmul."""
    outer = a[..., :, None] * b[..., None, :]
    return outer.reshape(*outer.shape[:-2], 16) @ _HAMILTON


def quat_standardize_rows(q: np.ndarray) -> np.ndarray:
    """Rows (N, 4) with the sign that makes each ``w >= 0``."""
    return np.where(q[:, :1] < 0, -q, q)


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-pi, pi]."""
    out = math.pi - np.remainder(math.pi - a, 2.0 * math.pi)
    return np.where(out <= -math.pi, out + 2.0 * math.pi, out)


def _normalized(a: np.ndarray) -> np.ndarray:
    return a / np.maximum(np.sqrt((a * a).sum(-1, keepdims=True)), _EPS)


def sixd_to_matrix(x: np.ndarray) -> np.ndarray:
    """Gram-Schmidt rotation matrices (N, 3, 3) (columns ``b1, b2, b1 x b2``) of 6D rows (N, 6)."""
    a1, a2 = x[:, :3], x[:, 3:]
    b1 = _normalized(a1)
    b2 = _normalized(a2 - (b1 * a2).sum(-1, keepdims=True) * b1)
    out = np.empty((len(x), 3, 3))
    out[:, :, 0], out[:, :, 1] = b1, b2
    out[:, :, 2] = b1[:, _CROSS_A] * b2[:, _CROSS_B] - b1[:, _CROSS_B] * b2[:, _CROSS_A]  # b1 x b2
    return out


class EulerOrders:
    """Intrinsic Tait-Bryan conversions for N rows that each have their own axis order (``orders``: N
    strings of ``'xyz'`` letters), ``R = R_o0(a0) R_o1(a1) R_o2(a2)`` as ``rotations.euler_to_matrix``
    and ``rotations.matrix_to_euler``; the index tables (``rotations.euler_row_tables``) are built once."""

    def __init__(self, orders: tuple[str, ...]):
        self.n = len(orders)
        self._source, self._read, self._parity = euler_row_tables(orders)

    def to_matrix(self, angles: np.ndarray) -> np.ndarray:
        """Angles (N, 3) -> matrices (N, 3, 3)."""
        flat = angles.ravel()
        s = np.sin(flat)
        m = np.concatenate([(0.0, 1.0), np.cos(flat), s, -s])[self._source].reshape(self.n, 3, 3, 3)
        return m[:, 0] @ m[:, 1] @ m[:, 2]

    def from_matrix(self, r: np.ndarray) -> np.ndarray:
        """Matrices (N, 3, 3) -> angles (N, 3): a0, a2 in (-pi, pi], a1 in [-pi/2, pi/2]; at gimbal
        lock the third is 0."""
        rii, rij, rik, rjk, rkk, rkj, rjj = r.reshape(-1)[self._read]
        s = self._parity
        cos_b = np.sqrt(rii * rii + rij * rij)
        out = np.empty((self.n, 3))
        out[:, 0] = np.arctan2(-s * rjk, rkk)
        out[:, 1] = np.arctan2(s * rik, cos_b)
        out[:, 2] = np.arctan2(-s * rij, rii)
        near = cos_b < NEAR_GIMBAL_LOCK
        if near.any():  # as rotations._euler_from_entries: a from column j and c, c = 0 at the lock
            c = np.where(cos_b < GIMBAL_LOCK, 0.0, out[:, 2])
            a = np.arctan2(s * rkj, rjj) - np.sign(rik) * c
            out[near, 0] = np.arctan2(np.sin(a), np.cos(a))[near]
            out[near, 2] = c[near]
        return out


class YawFrame:
    """A turn by ``yaw`` (rad) about the vertical through ``pivot`` (x, y): poses (..., 7) (position +
    wxyz quaternion, or the root of a qpos) from the world into the turned frame and back."""

    def __init__(self, yaw: float, pivot) -> None:
        self.matrix = heading_matrix(yaw)
        self.quat = np.array([np.cos(0.5 * yaw), 0.0, 0.0, np.sin(0.5 * yaw)])
        self.pivot = np.array([pivot[0], pivot[1], 0.0], dtype=np.float64)

    @classmethod
    def heading(cls, camera_pose: np.ndarray, heading_deg: float) -> "YawFrame":
        """The frame in which ``camera_pose`` (7,) heads ``heading_deg`` degrees, turned about its position."""
        return cls(np.radians(heading_deg) - quat_yaw(camera_pose[3:7]), camera_pose[:2])

    def to_frame(self, poses: np.ndarray) -> np.ndarray:
        return self._turn(poses, self.matrix, self.quat)

    def to_world(self, poses: np.ndarray) -> np.ndarray:
        return self._turn(poses, self.matrix.T, quat_conjugate(self.quat))

    def _turn(self, poses: np.ndarray, matrix: np.ndarray, quat: np.ndarray) -> np.ndarray:
        out = np.array(poses, dtype=np.float64)
        flat = out.reshape(-1, out.shape[-1])
        flat[:, :3] = (flat[:, :3] - self.pivot) @ matrix.T + self.pivot
        flat[:, 3:7] = quat_standardize_rows(quat_mul_rows(quat, flat[:, 3:7]))
        return out
