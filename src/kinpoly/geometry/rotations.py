"""Rotation utilities: quaternions, rotation matrices, axis-angle, 6D, Euler angles.

Conventions (used everywhere in kinpoly):

* Quaternions are ``(w, x, y, z)`` -- scalar first, MuJoCo's order -- and are
  multiplied with the Hamilton product. ``quat_mul(a, b)`` applies ``b`` first,
  then ``a`` (like ``R_a @ R_b``).
* Rotations are *active*: they rotate vectors, not frames. Rotation matrices act
  on column vectors, ``v_world = R @ v_local``; a body's orientation quaternion
  ``q`` maps body-frame vectors to world-frame vectors (``quat_apply(q, v)``).
* The world is Z-up; "yaw" / "heading" is rotation about world +Z.
* Axis-angle vectors are ``angle * unit_axis`` (radians), angle in ``[0, pi]``
  when produced by this module.
* The 6D representation is the first two *columns* of ``R`` concatenated:
  ``[R[:, 0], R[:, 1]]`` (shape ``(..., 6)``); it is mapped back with
  Gram-Schmidt.
* Euler angles are *intrinsic* Tait-Bryan angles (radians) for an order string of
  three distinct letters of ``'xyz'`` (case-insensitive): ``angles[..., i]`` is
  the angle about axis ``order[i]`` and
  ``R = R_{order[0]}(a0) @ R_{order[1]}(a1) @ R_{order[2]}(a2)``. This equals
  MuJoCo's ``mju_euler2Quat`` with a lowercase sequence, and it is what a MuJoCo
  body with three hinges about x, y, z (in that XML order) produces -- see the
  ``hinge_xyz_*`` aliases.

Every function is batched over arbitrary leading dimensions (``(..., 4)``,
``(..., 3, 3)``, ...) and accepts either torch tensors or numpy arrays. The
implementation is written once, in differentiable torch; numpy (and Python
scalars / lists) are converted to float64 tensors and the result converted back
to numpy, float32 if every numpy input was float32 (or float16), float64
otherwise. Inputs are never modified in place. Functions stay finite, including
their gradients, at the identity / zero rotation.
"""

from __future__ import annotations

import functools
import inspect
import math
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numpy as np
import torch

__all__ = [
    "EulerRows",
    "axis_angle_to_matrix",
    "axis_angle_to_quat",
    "euler_to_matrix",
    "euler_row_tables",
    "euler_to_quat",
    "hinge_xyz_to_matrix",
    "hinge_xyz_to_quat",
    "matrix_to_6d",
    "matrix_to_axis_angle",
    "matrix_to_euler",
    "matrix_to_hinge_xyz",
    "matrix_to_quat",
    "quat_angle_between",
    "quat_apply",
    "quat_apply_inverse",
    "quat_conjugate",
    "quat_distance",
    "quat_from_yaw",
    "quat_identity",
    "quat_inverse",
    "quat_mul",
    "quat_normalize",
    "quat_slerp",
    "quat_standardize",
    "quat_to_angular_velocity",
    "quat_to_axis_angle",
    "quat_to_euler",
    "quat_to_hinge_xyz",
    "quat_to_matrix",
    "quat_yaw",
    "remove_yaw",
    "sixd_to_matrix",
    "wrap_angle",
    "yaw_quat",
]

F = TypeVar("F", bound=Callable[..., Any])

# Below this squared angle the Taylor expansions are used (angle < ~1e-3 rad);
# the first dropped term is then ~angle^6 ~ 1e-18, below float64 epsilon.
_SMALL_ANGLE_SQ = 1e-6
_EPS = 1e-12
# matrix_to_euler: cos(middle angle) below which the third angle is 0, and below which the first is
# found from the third (see _euler_from_entries)
GIMBAL_LOCK = 1e-12
NEAR_GIMBAL_LOCK = 1e-6


# ---------------------------------------------------------------------------
# numpy <-> torch dispatch
# ---------------------------------------------------------------------------


def _numpy_out_dtype(values: Sequence[Any]) -> np.dtype:
    dtypes = [np.asarray(v).dtype for v in values if isinstance(v, (np.ndarray, np.generic))]
    if dtypes and all(d in (np.float32, np.float16) for d in dtypes):
        return np.dtype(np.float32)
    return np.dtype(np.float64)


def _to_numpy(out: Any, dtype: np.dtype) -> Any:
    if isinstance(out, torch.Tensor):
        return out.detach().cpu().numpy().astype(dtype, copy=False)
    if isinstance(out, tuple):
        return tuple(_to_numpy(o, dtype) for o in out)
    if isinstance(out, list):
        return [_to_numpy(o, dtype) for o in out]
    return out


def _np64(v: Any) -> np.ndarray:
    """A contiguous float64 array torch can wrap (a copy when the input is read-only, e.g. a broadcast)."""
    a = np.ascontiguousarray(v, dtype=np.float64)
    return a if a.flags.writeable else a.copy()


def _dual(*array_params: str) -> Callable[[F], F]:
    """Make a torch function accept numpy too; ``array_params`` name its array arguments.

    If any array argument is a torch tensor, the other array arguments are converted
    to tensors of its dtype/device and the result is returned as torch. Otherwise all
    array arguments become float64 tensors and the result is converted back to numpy.
    """

    def deco(fn: F) -> F:
        params = list(inspect.signature(fn).parameters)
        slots = [(params.index(name), name) for name in array_params]

        @functools.wraps(fn)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            args = list(args)
            values = []
            for pos, name in slots:
                if pos < len(args):
                    values.append(args[pos])
                elif name in kwargs:
                    values.append(kwargs[name])
            ref = next((v for v in values if isinstance(v, torch.Tensor)), None)
            if ref is not None:
                dtype = ref.dtype if ref.is_floating_point() else torch.get_default_dtype()
                device = ref.device

                def conv(v: Any) -> Any:
                    if isinstance(v, torch.Tensor):
                        return v if v.is_floating_point() else v.to(dtype)
                    return torch.as_tensor(_np64(v), dtype=dtype, device=device)

                out_dtype = None
            else:

                def conv(v: Any) -> Any:
                    return torch.as_tensor(_np64(v))

                out_dtype = _numpy_out_dtype(values)
            for pos, name in slots:
                if pos < len(args):
                    if args[pos] is not None:
                        args[pos] = conv(args[pos])
                elif name in kwargs and kwargs[name] is not None:
                    kwargs[name] = conv(kwargs[name])
            out = fn(*args, **kwargs)
            return out if out_dtype is None else _to_numpy(out, out_dtype)

        return wrapper  # type: ignore[return-value]

    return deco


# ---------------------------------------------------------------------------
# small torch helpers
# ---------------------------------------------------------------------------


def _check_last(x: torch.Tensor, n: int, name: str) -> None:
    if x.ndim < 1 or x.shape[-1] != n:
        raise ValueError(f"{name} must have shape (..., {n}), got {tuple(x.shape)}")


def _check_mat(x: torch.Tensor, name: str = "R") -> None:
    if x.ndim < 2 or tuple(x.shape[-2:]) != (3, 3):
        raise ValueError(f"{name} must have shape (..., 3, 3), got {tuple(x.shape)}")


def _safe_sqrt(x: torch.Tensor) -> torch.Tensor:
    """sqrt(max(x, 0)) with zero (not inf/nan) gradient where x <= 0."""
    pos = x > 0
    return torch.where(pos, torch.sqrt(torch.where(pos, x, torch.ones_like(x))), torch.zeros_like(x))


def _safe_norm(x: torch.Tensor, keepdim: bool = False) -> torch.Tensor:
    """Euclidean norm over the last dim; gradient 0 (not nan) at the zero vector."""
    return _safe_sqrt((x * x).sum(-1, keepdim=keepdim))


def _safe_atan2(y: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """atan2 whose value and gradient are 0 (not nan) at y = x = 0."""
    zero = (y == 0) & (x == 0)
    return torch.where(zero, torch.zeros_like(y), torch.atan2(y, torch.where(zero, torch.ones_like(x), x)))


def _unbind4(q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    w, x, y, z = q.unbind(-1)
    return w, x, y, z


# ---------------------------------------------------------------------------
# quaternion basics
# ---------------------------------------------------------------------------


def quat_identity(shape: int | Sequence[int] = (), like: Any = None) -> Any:
    """Identity quaternions of shape ``(*shape, 4)``; numpy float64, or torch matching ``like``."""
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    if isinstance(like, torch.Tensor):
        dtype = like.dtype if like.is_floating_point() else torch.get_default_dtype()
        q = torch.zeros(*shape, 4, dtype=dtype, device=like.device)
        q[..., 0] = 1.0
        return q
    q = np.zeros((*shape, 4), dtype=np.float64 if like is None else _numpy_out_dtype([like]))
    q[..., 0] = 1.0
    return q


@_dual("q")
def quat_normalize(q: torch.Tensor) -> torch.Tensor:
    """Unit quaternion ``(..., 4) -> (..., 4)``."""
    _check_last(q, 4, "q")
    return q / torch.linalg.vector_norm(q, dim=-1, keepdim=True).clamp_min(_EPS)


@_dual("q")
def quat_conjugate(q: torch.Tensor) -> torch.Tensor:
    """Conjugate ``(w, -x, -y, -z)``: ``(..., 4) -> (..., 4)``."""
    _check_last(q, 4, "q")
    return torch.cat([q[..., :1], -q[..., 1:]], dim=-1)


@_dual("q")
def quat_inverse(q: torch.Tensor) -> torch.Tensor:
    """Inverse ``conj(q) / |q|^2`` (equals the conjugate for unit q): ``(..., 4) -> (..., 4)``."""
    _check_last(q, 4, "q")
    return quat_conjugate(q) / (q * q).sum(-1, keepdim=True).clamp_min(_EPS)


@_dual("a", "b")
def quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product ``a * b`` (apply b, then a); ``(..., 4), (..., 4) -> (..., 4)``, broadcasting."""
    _check_last(a, 4, "a")
    _check_last(b, 4, "b")
    aw, ax, ay, az = _unbind4(a)
    bw, bx, by, bz = _unbind4(b)
    return torch.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        dim=-1,
    )


@_dual("q", "v")
def quat_apply(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate 3-vectors by unit quaternions: ``(..., 4), (..., 3) -> (..., 3)``, broadcasting."""
    _check_last(q, 4, "q")
    _check_last(v, 3, "v")
    w = q[..., :1]
    u = q[..., 1:]
    u, v = torch.broadcast_tensors(u, v)
    t = 2.0 * torch.linalg.cross(u, v, dim=-1)
    return v + w * t + torch.linalg.cross(u, t, dim=-1)


@_dual("q", "v")
def quat_apply_inverse(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate 3-vectors by the inverse of unit quaternions (world -> local): ``(..., 4), (..., 3) -> (..., 3)``."""
    return quat_apply(quat_conjugate(q), v)


@_dual("q")
def quat_standardize(q: torch.Tensor) -> torch.Tensor:
    """Pick the sign with ``w >= 0`` (same rotation): ``(..., 4) -> (..., 4)``."""
    _check_last(q, 4, "q")
    return torch.where(q[..., :1] < 0, -q, q)


@_dual("a", "b")
def quat_angle_between(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Geodesic angle in ``[0, pi]`` (radians) between unit-quaternion rotations: ``(..., 4), (..., 4) -> (...)``."""
    r = quat_mul(quat_conjugate(a), b)
    return 2.0 * torch.atan2(_safe_norm(r[..., 1:]), r[..., 0].abs())


quat_distance = quat_angle_between


# ---------------------------------------------------------------------------
# quaternion <-> matrix
# ---------------------------------------------------------------------------


@_dual("q")
def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Rotation matrix of a quaternion (normalised implicitly): ``(..., 4) -> (..., 3, 3)``."""
    _check_last(q, 4, "q")
    w, x, y, z = _unbind4(q)
    s = 2.0 / (q * q).sum(-1).clamp_min(_EPS)
    xx, yy, zz = s * x * x, s * y * y, s * z * z
    xy, xz, yz = s * x * y, s * x * z, s * y * z
    wx, wy, wz = s * w * x, s * w * y, s * w * z
    rows = [
        torch.stack([1.0 - yy - zz, xy - wz, xz + wy], dim=-1),
        torch.stack([xy + wz, 1.0 - xx - zz, yz - wx], dim=-1),
        torch.stack([xz - wy, yz + wx, 1.0 - xx - yy], dim=-1),
    ]
    return torch.stack(rows, dim=-2)


@_dual("R")
def matrix_to_quat(R: torch.Tensor) -> torch.Tensor:
    """Unit quaternion (``w >= 0``) of a rotation matrix, robust for all angles: ``(..., 3, 3) -> (..., 4)``."""
    _check_mat(R)
    r00, r01, r02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    r10, r11, r12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    r20, r21, r22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    # 4 w^2, 4 x^2, 4 y^2, 4 z^2 from the diagonal.
    sq = torch.stack(
        [
            1.0 + r00 + r11 + r22,
            1.0 + r00 - r11 - r22,
            1.0 - r00 + r11 - r22,
            1.0 - r00 - r11 + r22,
        ],
        dim=-1,
    )
    two_abs = _safe_sqrt(sq)  # 2|w|, 2|x|, 2|y|, 2|z|
    # Row k = 4 q_k * (w, x, y, z); dividing by 4|q_k| gives +-q. The largest |q_k|
    # (always >= 1/2) gives the best-conditioned row (Shepperd's choice), selected
    # without branches.
    cands = torch.stack(
        [
            torch.stack([sq[..., 0], r21 - r12, r02 - r20, r10 - r01], dim=-1),
            torch.stack([r21 - r12, sq[..., 1], r10 + r01, r02 + r20], dim=-1),
            torch.stack([r02 - r20, r10 + r01, sq[..., 2], r12 + r21], dim=-1),
            torch.stack([r10 - r01, r02 + r20, r21 + r12, sq[..., 3]], dim=-1),
        ],
        dim=-2,
    )
    # Clamp the denominator so unselected rows stay finite (their gradient is zero anyway).
    cands = cands / (2.0 * two_abs.clamp_min(0.1)).unsqueeze(-1)
    best = two_abs.argmax(dim=-1, keepdim=True)  # (..., 1)
    idx = best.unsqueeze(-1).expand(*best.shape[:-1], 1, 4)
    q = torch.gather(cands, -2, idx).squeeze(-2)
    return quat_standardize(quat_normalize(q))


# ---------------------------------------------------------------------------
# axis-angle
# ---------------------------------------------------------------------------


@_dual("aa")
def axis_angle_to_quat(aa: torch.Tensor) -> torch.Tensor:
    """Quaternion of an axis-angle vector (``angle * axis``): ``(..., 3) -> (..., 4)``."""
    _check_last(aa, 3, "aa")
    th2 = (aa * aa).sum(-1, keepdim=True)
    small = th2 < _SMALL_ANGLE_SQ
    th = torch.sqrt(torch.where(small, torch.ones_like(th2), th2))
    half = 0.5 * th
    # sin(th/2)/th and cos(th/2), with Taylor series near zero.
    k_big = torch.sin(half) / th
    k_small = 0.5 - th2 / 48.0 + th2 * th2 / 3840.0
    w_big = torch.cos(half)
    w_small = 1.0 - th2 / 8.0 + th2 * th2 / 384.0
    k = torch.where(small, k_small, k_big)
    w = torch.where(small, w_small, w_big)
    return torch.cat([w, aa * k], dim=-1)


@_dual("q")
def quat_to_axis_angle(q: torch.Tensor) -> torch.Tensor:
    """Axis-angle vector (angle in ``[0, pi]``) of a quaternion: ``(..., 4) -> (..., 3)``."""
    _check_last(q, 4, "q")
    q = quat_standardize(quat_normalize(q))
    w = q[..., :1]
    v = q[..., 1:]
    s2 = (v * v).sum(-1, keepdim=True)
    small = s2 < _SMALL_ANGLE_SQ
    s = torch.sqrt(torch.where(small, torch.ones_like(s2), s2))
    ratio_big = 2.0 * torch.atan2(s, w) / s
    # 2 atan(s/w)/s = (2/w) (1 - u/3 + u^2/5), u = (s/w)^2; w ~ 1 here.
    w_safe = torch.where(small, w, torch.ones_like(w))
    u = s2 / (w_safe * w_safe)
    ratio_small = 2.0 / w_safe * (1.0 - u / 3.0 + u * u / 5.0)
    return v * torch.where(small, ratio_small, ratio_big)


def _skew(v: torch.Tensor) -> torch.Tensor:
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack(
        [torch.stack([o, -z, y], -1), torch.stack([z, o, -x], -1), torch.stack([-y, x, o], -1)], dim=-2
    )


@_dual("aa")
def axis_angle_to_matrix(aa: torch.Tensor) -> torch.Tensor:
    """Rotation matrix of an axis-angle vector (Rodrigues): ``(..., 3) -> (..., 3, 3)``."""
    _check_last(aa, 3, "aa")
    th2 = (aa * aa).sum(-1)[..., None, None]
    small = th2 < _SMALL_ANGLE_SQ
    th2_safe = torch.where(small, torch.ones_like(th2), th2)
    th = torch.sqrt(th2_safe)
    a = torch.where(small, 1.0 - th2 / 6.0 + th2 * th2 / 120.0, torch.sin(th) / th)
    b = torch.where(small, 0.5 - th2 / 24.0 + th2 * th2 / 720.0, (1.0 - torch.cos(th)) / th2_safe)
    K = _skew(aa)
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device)
    return eye + a * K + b * (K @ K)


@_dual("R")
def matrix_to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    """Axis-angle vector (angle in ``[0, pi]``) of a rotation matrix: ``(..., 3, 3) -> (..., 3)``."""
    return quat_to_axis_angle(matrix_to_quat(R))


# ---------------------------------------------------------------------------
# 6D
# ---------------------------------------------------------------------------


@_dual("R")
def matrix_to_6d(R: torch.Tensor) -> torch.Tensor:
    """First two columns of R, concatenated ``[R[:, 0], R[:, 1]]``: ``(..., 3, 3) -> (..., 6)``."""
    _check_mat(R)
    return torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)


@_dual("x")
def sixd_to_matrix(x: torch.Tensor) -> torch.Tensor:
    """Rotation matrix from 6D ``[c0, c1]`` by Gram-Schmidt (columns ``c0``, ``c1``, ``c0 x c1``): ``(..., 6) -> (..., 3, 3)``."""
    _check_last(x, 6, "x")
    a1, a2 = x[..., :3], x[..., 3:]
    b1 = a1 / torch.linalg.vector_norm(a1, dim=-1, keepdim=True).clamp_min(_EPS)
    a2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = a2 / torch.linalg.vector_norm(a2, dim=-1, keepdim=True).clamp_min(_EPS)
    b3 = torch.linalg.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


# ---------------------------------------------------------------------------
# Euler angles (intrinsic Tait-Bryan)
# ---------------------------------------------------------------------------


def _parse_order(order: str) -> tuple[int, int, int]:
    if not isinstance(order, str) or len(order) != 3:
        raise ValueError(f"Euler order must be a 3-letter string from 'xyz', got {order!r}")
    low = order.lower()
    if set(low) != {"x", "y", "z"}:
        raise ValueError(
            f"Euler order must use three distinct axes from 'xyz' (Tait-Bryan), got {order!r}"
        )
    i, j, k = ("xyz".index(c) for c in low)
    return i, j, k


def _parity(i: int, j: int, k: int) -> float:
    """+1 if (i, j, k) is a cyclic permutation of (0, 1, 2), else -1."""
    return 1.0 if (j - i) % 3 == 1 else -1.0


def _axis_quat(angle: torch.Tensor, axis: int) -> torch.Tensor:
    half = 0.5 * angle
    c, s = torch.cos(half), torch.sin(half)
    z = torch.zeros_like(angle)
    comps = [c, z, z, z]
    comps[1 + axis] = s
    return torch.stack(comps, dim=-1)


def _axis_matrix(angle: torch.Tensor, axis: int) -> torch.Tensor:
    c, s = torch.cos(angle), torch.sin(angle)
    o, l = torch.zeros_like(angle), torch.ones_like(angle)
    if axis == 0:
        rows = [[l, o, o], [o, c, -s], [o, s, c]]
    elif axis == 1:
        rows = [[c, o, s], [o, l, o], [-s, o, c]]
    else:
        rows = [[c, -s, o], [s, c, o], [o, o, l]]
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)


@_dual("angles")
def euler_to_matrix(angles: torch.Tensor, order: str) -> torch.Tensor:
    """Intrinsic Euler angles to matrix, ``R = R_o0(a0) R_o1(a1) R_o2(a2)``: ``(..., 3) -> (..., 3, 3)``."""
    _check_last(angles, 3, "angles")
    axes = _parse_order(order)
    R = _axis_matrix(angles[..., 0], axes[0])
    R = R @ _axis_matrix(angles[..., 1], axes[1])
    return R @ _axis_matrix(angles[..., 2], axes[2])


@_dual("R")
def matrix_to_euler(R: torch.Tensor, order: str) -> torch.Tensor:
    """Intrinsic Euler angles (a0, a2 in ``(-pi, pi]``, a1 in ``[-pi/2, pi/2]``) of a matrix: ``(..., 3, 3) -> (..., 3)``.

    At gimbal lock (``cos a1 < GIMBAL_LOCK``) the third angle is set to 0. Within ``NEAR_GIMBAL_LOCK``
    of it the first angle is found from the third, so that the angles give back the matrix to float
    precision there too.
    """
    _check_mat(R)
    i, j, k = _parse_order(order)
    pairs = ((i, i), (i, j), (i, k), (j, k), (k, k), (k, j), (j, j))
    return _euler_from_entries(*(R[..., a, b] for a, b in pairs), _parity(i, j, k))


def _euler_from_entries(rii, rij, rik, rjk, rkk, rkj, rjj, s) -> torch.Tensor:
    """``matrix_to_euler`` from the seven entries it reads (each (...)) and the order's parity ``s``
    (+-1, a float or a tensor that broadcasts)."""
    # For R = R_i(a) R_j(b) R_k(c):
    #   R[i,k] = s sin b,  R[i,i] = cos b cos c,  R[i,j] = -s cos b sin c,
    #   R[k,k] = cos a cos b,  R[j,k] = -s sin a cos b.
    cos_b = _safe_sqrt(rii ** 2 + rij ** 2)
    b = torch.atan2(s * rik, cos_b)
    near = cos_b < NEAR_GIMBAL_LOCK
    a_free = _safe_atan2(-s * rjk, rkk)
    c_free = _safe_atan2(-s * rij, rii)
    # Near the lock a_free (from entries of size cos b) loses precision, but column j,
    # (R[j,j], s R[k,j]) = (cos, sin)(a + sign(R[i,k]) c) + O(cos^2 b), fixes a from c; c is 0 at the lock.
    c_near = torch.where(cos_b < GIMBAL_LOCK, torch.zeros_like(c_free), c_free)
    a_sum = _safe_atan2(s * rkj, rjj) - torch.sign(rik) * c_near
    a_near = torch.atan2(torch.sin(a_sum), torch.cos(a_sum))
    a = torch.where(near, a_near, a_free)
    c = torch.where(near, c_near, c_free)
    return torch.stack([a, b, c], dim=-1)


def euler_row_tables(orders: Sequence[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Index tables for Euler conversions of N rows that each have their own order (``orders``: N order
    strings), shared by :class:`EulerRows` and its numpy mirror ``geometry.fast.EulerOrders``:

    * ``source`` (N * 27,): row r's three elementary matrices, (N, 3, 3, 3) flattened, as indices into
      ``[0, 1, cos(a), sin(a), -sin(a)]`` with ``a`` the (N * 3,) flattened angles;
    * ``read`` (7, N): the entries ``R[i,i], R[i,j], R[i,k], R[j,k], R[k,k], R[k,j], R[j,j]`` that
      ``matrix_to_euler`` reads, as indices into the flattened (N, 3, 3);
    * ``parity`` (N,): +1 where the order is a cyclic permutation of ``xyz``, else -1.
    """
    axes = np.array([_parse_order(o) for o in orders])  # (N, 3)
    n = len(orders)
    # the elementary matrix of slot m (= 3 row + hinge) about axis k: 1 at (k, k), cos at (k1, k1) and
    # (k2, k2), -sin at (k1, k2), sin at (k2, k1), with (k, k1, k2) cyclic
    m = np.arange(3 * n)
    k = axes.ravel()
    k1, k2 = (k + 1) % 3, (k + 2) % 3
    source = np.zeros((3 * n, 3, 3), dtype=np.int64)
    source[m, k, k] = 1
    source[m, k1, k1] = source[m, k2, k2] = 2 + m
    source[m, k2, k1] = 2 + 3 * n + m
    source[m, k1, k2] = 2 + 6 * n + m
    i, j, kk = axes.T
    pairs = ((i, i), (i, j), (i, kk), (j, kk), (kk, kk), (kk, j), (j, j))
    read = np.stack([np.arange(n) * 9 + 3 * a + b for a, b in pairs])
    parity = np.where((j - i) % 3 == 1, 1.0, -1.0)
    return source.ravel(), read, parity


class EulerRows:
    """``euler_to_matrix`` / ``matrix_to_euler`` for N rows that each have their own order (``orders``:
    N order strings), batched over leading dimensions: ``(..., N, 3) <-> (..., N, 3, 3)``, the same
    values as calling those functions once per order. The entries are gathered by the index tables of
    :func:`euler_row_tables`, built once, so a call costs a fixed number of torch ops whatever N and the
    mix of orders (the humanoid's 23 rows in three orders: 61 ops for ``to_matrix`` against 574 by a loop
    over the orders and a stack of the rows; forward and backward of both directions 3.7x faster,
    ``benchmarks/kin_train_speed.py``)."""

    def __init__(self, orders: Sequence[str]):
        self.n = len(orders)
        source, read, parity = euler_row_tables(orders)
        self._source, self._read = torch.as_tensor(source), torch.as_tensor(read.ravel())
        self._parity = torch.as_tensor(parity)

    @_dual("angles")
    def to_matrix(self, angles: torch.Tensor) -> torch.Tensor:
        """Angles (..., N, 3), row r in ``orders[r]`` -> matrices (..., N, 3, 3)."""
        if angles.shape[-2:] != (self.n, 3):
            raise ValueError(f"angles must end in ({self.n}, 3), got {tuple(angles.shape)}")
        lead = angles.shape[:-2]
        flat = angles.reshape(*lead, 3 * self.n)
        c, s = torch.cos(flat), torch.sin(flat)
        const = torch.tensor([0.0, 1.0], dtype=flat.dtype, device=flat.device).expand(*lead, 2)
        values = torch.cat([const, c, s, -s], dim=-1)
        e = values.index_select(-1, self._source.to(flat.device)).reshape(*lead, self.n, 3, 3, 3)
        return e[..., 0, :, :] @ e[..., 1, :, :] @ e[..., 2, :, :]

    @_dual("R")
    def to_euler(self, R: torch.Tensor) -> torch.Tensor:
        """Matrices (..., N, 3, 3) -> angles (..., N, 3) as ``matrix_to_euler`` of each row's order."""
        if R.shape[-3:] != (self.n, 3, 3):
            raise ValueError(f"rotations must end in ({self.n}, 3, 3), got {tuple(R.shape)}")
        lead = R.shape[:-3]
        entries = R.reshape(*lead, 9 * self.n).index_select(-1, self._read.to(R.device))
        parity = self._parity.to(dtype=R.dtype, device=R.device)
        return _euler_from_entries(*entries.reshape(*lead, 7, self.n).unbind(-2), parity)


@_dual("angles")
def euler_to_quat(angles: torch.Tensor, order: str) -> torch.Tensor:
    """Intrinsic Euler angles to quaternion, ``q = q_o0(a0) q_o1(a1) q_o2(a2)``: ``(..., 3) -> (..., 4)``."""
    _check_last(angles, 3, "angles")
    axes = _parse_order(order)
    q = quat_mul(_axis_quat(angles[..., 0], axes[0]), _axis_quat(angles[..., 1], axes[1]))
    return quat_mul(q, _axis_quat(angles[..., 2], axes[2]))


@_dual("q")
def quat_to_euler(q: torch.Tensor, order: str) -> torch.Tensor:
    """Intrinsic Euler angles of a quaternion (see ``matrix_to_euler``): ``(..., 4) -> (..., 3)``."""
    return matrix_to_euler(quat_to_matrix(q), order)


@_dual("angles")
def hinge_xyz_to_quat(angles: torch.Tensor) -> torch.Tensor:
    """Quaternion of MuJoCo hinges x, y, z (XML order) = intrinsic 'xyz': ``(..., 3) -> (..., 4)``."""
    return euler_to_quat(angles, "xyz")


@_dual("q")
def quat_to_hinge_xyz(q: torch.Tensor) -> torch.Tensor:
    """Hinge angles (x, y, z in XML order) of a local rotation = intrinsic 'xyz': ``(..., 4) -> (..., 3)``."""
    return quat_to_euler(q, "xyz")


@_dual("angles")
def hinge_xyz_to_matrix(angles: torch.Tensor) -> torch.Tensor:
    """Matrix ``R_x(a) R_y(b) R_z(c)`` of MuJoCo hinges x, y, z (XML order): ``(..., 3) -> (..., 3, 3)``."""
    return euler_to_matrix(angles, "xyz")


@_dual("R")
def matrix_to_hinge_xyz(R: torch.Tensor) -> torch.Tensor:
    """Hinge angles (x, y, z in XML order) of a local rotation matrix: ``(..., 3, 3) -> (..., 3)``."""
    return matrix_to_euler(R, "xyz")


# ---------------------------------------------------------------------------
# interpolation, velocities, angles
# ---------------------------------------------------------------------------


@_dual("a", "b", "t")
def quat_slerp(a: torch.Tensor, b: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Shortest-path slerp from a (t=0) to b (t=1); t broadcasts with the leading dims: ``(..., 4), (..., 4), (...) -> (..., 4)``."""
    _check_last(a, 4, "a")
    _check_last(b, 4, "b")
    a = quat_normalize(a)
    rel = quat_mul(quat_conjugate(a), quat_normalize(b))  # standardised inside axis-angle
    step = quat_to_axis_angle(rel) * t.unsqueeze(-1)
    return quat_mul(a, axis_angle_to_quat(step))


@_dual("q0", "q1", "dt")
def quat_to_angular_velocity(
    q0: torch.Tensor, q1: torch.Tensor, dt: torch.Tensor, frame: str = "world"
) -> torch.Tensor:
    """Constant angular velocity taking q0 to q1 in time dt (shortest path), world or local/body frame: ``(..., 4), (..., 4), (...) -> (..., 3)``.

    world: ``axis_angle(q1 * q0^-1) / dt``; local/body: ``axis_angle(q0^-1 * q1) / dt``
    (the latter matches ``mju_subQuat(res, q1, q0) / dt``).
    """
    if frame == "world":
        rel = quat_mul(q1, quat_inverse(q0))
    elif frame in ("local", "body"):
        rel = quat_mul(quat_inverse(q0), q1)
    else:
        raise ValueError(f"frame must be 'world' or 'local', got {frame!r}")
    return quat_to_axis_angle(rel) / dt.unsqueeze(-1)


@_dual("a")
def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Wrap angles (radians) to ``(-pi, pi]``: ``(...) -> (...)``."""
    out = math.pi - torch.remainder(math.pi - a, 2.0 * math.pi)
    return torch.where(out <= -math.pi, out + 2.0 * math.pi, out)


# ---------------------------------------------------------------------------
# heading (yaw about world +Z)
# ---------------------------------------------------------------------------


@_dual("q")
def quat_yaw(q: torch.Tensor) -> torch.Tensor:
    """Heading in ``(-pi, pi]``: angle of the rotated x-axis projected on the xy plane: ``(..., 4) -> (...)``.

    Returns 0 when the rotated x-axis points straight up or down.
    """
    _check_last(q, 4, "q")
    w, x, y, z = _unbind4(q)
    # Rotated x-axis (first matrix column, up to the positive factor |q|^2).
    fx = w * w + x * x - y * y - z * z
    fy = 2.0 * (x * y + w * z)
    return _safe_atan2(fy, fx)


@_dual("yaw")
def quat_from_yaw(yaw: torch.Tensor) -> torch.Tensor:
    """Quaternion of a rotation by ``yaw`` about world +Z: ``(...) -> (..., 4)``."""
    return _axis_quat(yaw, 2)


@_dual("q")
def yaw_quat(q: torch.Tensor) -> torch.Tensor:
    """Pure-yaw (about +Z) part of q, as a unit quaternion with ``w >= 0``: ``(..., 4) -> (..., 4)``."""
    return quat_from_yaw(quat_yaw(q))


@_dual("q")
def remove_yaw(q: torch.Tensor) -> torch.Tensor:
    """q with its heading removed, ``yaw_quat(q)^-1 * q`` (rotated x-axis then has no y part): ``(..., 4) -> (..., 4)``."""
    return quat_mul(quat_conjugate(yaw_quat(q)), q)
