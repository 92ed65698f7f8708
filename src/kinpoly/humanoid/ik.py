"""Inverse kinematics on the humanoid, batched over the frames of a clip.

``solve_ik`` edits a motion (qpos (T, 76)) so that chosen points of the body reach world targets, moving
only the hinges of chosen bodies (and, optionally, the root's translation). It minimizes, over all frames
at once,

    E = sum_t sum_k w[t, k] |p_k(q_t) - g[t, k]|^2          targets: points fixed in bodies, world metres
      + sum_t sum_i reg_i (q[t, i] - q0[t, i])^2              stay close to the original pose
      + smooth sum_t sum_i (d[t+1, i] - 2 d[t, i] + d[t-1, i])^2,  d = q - q0: a smooth edit in time

subject to the model's joint limits (``humanoid.mjcf.JOINT_LIMITS_DEG``), by Levenberg-Marquardt. Positions
come from the torch forward kinematics (``humanoid.fk``); the Jacobian of a point with respect to a
hinge is ``axis x (p - joint)``, with the hinge's world axis read off the FK rotations, so it is exact
for MuJoCo's nested hinges. The smoothness term couples neighbouring frames, so each step solves one
block-pentadiagonal system over all T x n variables (by conjugate gradients preconditioned with the
per-frame blocks). Joint limits are kept by an active set: a variable at a limit that the step pushes
outward is held, and a step that would cross a limit is cut there and re-solved with that variable
held. Each frame's step is capped at half a radian (a trust region on top of the damping).

The regularization resolves redundancy (which of the allowed joints move): it biases a reachable target
only by about ``reg / |J|^2`` times the joint change, well under a millimetre at the defaults.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Mapping, Sequence

import numpy as np
import torch

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import forward_kinematics_matrices
from kinpoly.humanoid.hinges import HINGE_ORDERS
from kinpoly.humanoid.mjcf import JOINT_LIMITS_DEG
from kinpoly.humanoid.skeleton import MUJOCO_NAMES, MUJOCO_PARENTS, NQ

__all__ = ["ARMS", "KNEE_LIMITS", "KNEE_REG", "LEGS", "SPINE", "foot_points", "hinge_limits", "one_torch_thread",
           "point_positions", "solve_ik", "target_errors", "target_point"]

#: body groups whose hinges an edit typically moves
ARMS = ("L_Thorax", "L_Shoulder", "L_Elbow", "L_Wrist", "R_Thorax", "R_Shoulder", "R_Elbow", "R_Wrist")
LEGS = ("L_Hip", "L_Knee", "L_Ankle", "R_Hip", "R_Knee", "R_Ankle")
SPINE = ("Torso", "Spine", "Chest")
#: an edited knee stays a hinge: it bends forward only (no hyperextension: a leg that must shorten
#: could otherwise fold backwards) ...
KNEE_LIMITS = {f"{side}_Knee_y": (0.0, np.inf) for side in "LR"}
#: ... and hardly turns about its other two axes (a regularization weight, see ``solve_ik``)
KNEE_REG = {f"{side}_Knee_{axis}": 1e-2 for side in "LR" for axis in "xz"}


@contextmanager
def one_torch_thread():
    """Run torch on one thread inside (the caller's setting is restored after): IK and synthesis are many
    small batched products (forward kinematics, IK steps), which intra-op threads only slow down, by 4 to
    10x on two busy cores."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def hinge_limits(body: str) -> np.ndarray:
    """(3, 2) lower/upper limit (rad) of a body's three hinges, in its ``HINGE_ORDERS`` order."""
    xyz = JOINT_LIMITS_DEG[body]
    return np.deg2rad([xyz["xyz".index(a)] for a in HINGE_ORDERS[body]])


def _ancestors(body: int) -> set[int]:
    out = set()
    while body > 0:
        body = int(MUJOCO_PARENTS[body])
        out.add(body)
    return out


def _body_index(name: str, what: str) -> int:
    if name not in MUJOCO_NAMES:
        raise KinpolyError(f"unknown body {name!r} in IK {what} (bodies: {', '.join(MUJOCO_NAMES)})")
    return MUJOCO_NAMES.index(name)


def target_point(key) -> tuple[int, np.ndarray]:
    """A target key -> (body index, point in the body frame): a body name is its origin, a pair
    ``(name, (x, y, z))`` a point fixed in that body."""
    if isinstance(key, str):
        return _body_index(key, "targets"), np.zeros(3)
    name, offset = key
    offset = np.asarray(offset, dtype=np.float64)
    if offset.shape != (3,):
        raise KinpolyError(f"IK target point {key!r} needs a body name and a 3-vector")
    return _body_index(name, "targets"), offset


def point_positions(qpos: np.ndarray, keys) -> dict:
    """World positions (T, 3) of target points (body names or ``(name, offset)`` pairs, see
    ``solve_ik``) in the poses qpos (T, 76): the targets that hold those points where they are."""
    pos, mats = forward_kinematics_matrices(torch.as_tensor(np.asarray(qpos, dtype=np.float64)))
    pos, mats = pos.numpy(), mats.numpy()
    out = {}
    for key in keys:
        b, offset = target_point(key)
        out[key] = pos[:, b] + mats[:, b] @ offset
    return out


def foot_points(side: str) -> tuple:
    """Three target points that fix a foot (``side`` "L" or "R"): the ankle and toe joints and a point
    on the side of the toe (the first two alone leave the foot free to roll about the line through them)."""
    return (f"{side}_Ankle", f"{side}_Toe", (f"{side}_Toe", (0.0, 0.04, 0.0)))


class _Problem:
    """The fixed parts of one IK problem: variables, targets, weights, limits, regularization."""

    def __init__(self, qpos, targets, weights, joints, root, reg, smooth, limits):
        q0 = np.asarray(qpos, dtype=np.float64)
        if q0.ndim != 2 or q0.shape[1] != NQ or len(q0) == 0:
            raise KinpolyError(f"IK qpos must be (T, {NQ}), got {q0.shape}")
        T = len(q0)
        if not targets:
            raise KinpolyError("IK needs at least one target")
        points = [target_point(key) for key in targets]
        self.target_bodies = [b for b, _ in points]
        self.offsets = np.stack([o for _, o in points])  # (K, 3)
        goal = []
        for name in targets:
            g = np.asarray(targets[name], dtype=np.float64)
            if g.shape != (T, 3) or not np.all(np.isfinite(g)):
                raise KinpolyError(f"IK target {name!r} must be finite (T, 3) = ({T}, 3), got {g.shape}")
            goal.append(g)
        self.goal = np.stack(goal, axis=1)  # (T, K, 3)
        w = np.ones((T, len(goal)))
        for k, name in enumerate(targets):
            if weights is not None and name in weights:
                w[:, k] = np.broadcast_to(np.asarray(weights[name], dtype=np.float64), (T,))
        if np.any(w < 0) or not np.all(np.isfinite(w)):
            raise KinpolyError("IK weights must be finite and >= 0")
        self.w = w
        bodies = [_body_index(n, "joints") for n in joints]
        if any(b == 0 for b in bodies):
            raise KinpolyError("the Pelvis has no hinges: move the root with `root` instead")
        bad = set(root) - set("xyz")
        if bad:
            raise KinpolyError(f"IK root dofs are a subset of 'xyz', got {root!r}")
        # variables: 3 hinges per moving body (qpos columns), then the root translation axes
        cols, lo, hi, lam, owner = [], [], [], [], []
        limits = dict(limits or {})
        for name, b in zip(joints, bodies):
            cols += [7 + 3 * (b - 1) + i for i in range(3)]
            for axis, (a, z) in zip(HINGE_ORDERS[name], hinge_limits(name)):
                narrow = limits.get(f"{name}_{axis}", (a, z))
                lo.append(max(a, narrow[0]))
                hi.append(min(z, narrow[1]))
            lam += [_reg(reg, name, axis) for axis in HINGE_ORDERS[name]]
            owner += [b] * 3
        for axis in root:
            cols.append("xyz".index(axis))
            lo.append(-np.inf)
            hi.append(np.inf)
            lam.append(_reg(reg, "root"))
            owner.append(0)
        self.cols = np.array(cols, dtype=np.int64)
        self.bodies = bodies
        self.n_hinge = 3 * len(bodies)
        self.root_axes = ["xyz".index(a) for a in root]
        self.lo, self.hi = np.array(lo), np.array(hi)
        self.lam = np.array(lam)
        if np.any(self.lam <= 0):
            raise KinpolyError("IK regularization weights must be > 0")
        self.smooth = float(smooth)
        # which variables move which target: hinges of the body or an ancestor, and the root translation
        self.moves = np.array([[o == 0 or o == t or o in _ancestors(t) for o in owner] for t in self.target_bodies],
                              dtype=np.float64)  # (K, n)
        self.q0 = q0
        self.x0 = q0[:, self.cols]
        self.T, self.n = T, len(cols)

    def qpos(self, x: np.ndarray) -> np.ndarray:
        q = self.q0.copy()
        q[:, self.cols] = x
        return q

    def points(self, pos: torch.Tensor, mats: torch.Tensor) -> torch.Tensor:
        """World positions (T, K, 3) of the target points."""
        r = mats[:, self.target_bodies]  # (T, K, 3, 3)
        return pos[:, self.target_bodies] + (r @ torch.from_numpy(self.offsets)[..., None])[..., 0]

    def residual(self, x: np.ndarray):
        """World target errors (T, K, 3) and the FK positions/rotations of the edited pose."""
        pos, mats = forward_kinematics_matrices(torch.from_numpy(self.qpos(x)))
        return self.points(pos, mats) - torch.from_numpy(self.goal), pos, mats

    def cost(self, x: np.ndarray, r: torch.Tensor) -> float:
        d = x - self.x0
        e = float((self.w * (r.numpy() ** 2).sum(-1)).sum()) + float((self.lam * d * d).sum())
        if self.smooth > 0 and self.T >= 3:
            e += self.smooth * float((np.diff(d, n=2, axis=0) ** 2).sum())
        return e

    def jacobian(self, x: np.ndarray, pos: torch.Tensor, mats: torch.Tensor) -> np.ndarray:
        """d(target positions)/d(variables): (T, K, 3, n)."""
        axes, origins = [], []
        for j, b in enumerate(self.bodies):
            order = HINGE_ORDERS[MUJOCO_NAMES[b]]
            parent = mats[:, MUJOCO_PARENTS[b]]
            first = torch.zeros(self.T, 3, dtype=pos.dtype)
            first[:, 0] = torch.from_numpy(x[:, 3 * j])
            after_first = parent @ rot.euler_to_matrix(first, order)
            # nested hinges: the first turns about the parent's axis, the second about that axis after
            # the first turn, the third about the body's own (final) axis
            axes += [parent[..., "xyz".index(order[0])], after_first[..., "xyz".index(order[1])],
                     mats[:, b][..., "xyz".index(order[2])]]
            origins += [pos[:, b]] * 3
        targets = self.points(pos, mats)  # (T, K, 3)
        cols = []
        if axes:
            a = torch.stack(axes, dim=1)  # (T, nh, 3)
            o = torch.stack(origins, dim=1)
            lever = targets[:, :, None, :] - o[:, None, :, :]  # (T, K, nh, 3)
            cols.append(torch.cross(a[:, None].expand_as(lever), lever, dim=-1))
        for axis in self.root_axes:
            unit = torch.zeros(self.T, len(self.target_bodies), 1, 3, dtype=pos.dtype)
            unit[..., axis] = 1.0
            cols.append(unit)
        J = torch.cat(cols, dim=2).numpy() * self.moves[None, :, :, None]  # (T, K, n, 3)
        return np.swapaxes(J, 2, 3)


def _reg(reg, name: str, axis: str = "") -> float:
    if isinstance(reg, Mapping):
        return float(reg.get(f"{name}_{axis}", reg.get(name, reg.get("default", 1e-4))))
    return float(reg)


def _smooth_apply(prob: _Problem, v: np.ndarray) -> np.ndarray:
    """smooth * D2^T D2 v for v (T, n), D2 the second difference over frames."""
    if prob.smooth <= 0 or prob.T < 3:
        return np.zeros_like(v)
    a = np.diff(v, n=2, axis=0)  # (T-2, n)
    out = np.zeros_like(v)
    out[:-2] += a
    out[1:-1] -= 2.0 * a
    out[2:] += a
    return prob.smooth * out


def _smooth_diag(prob: _Problem) -> np.ndarray:
    """(T,) diagonal of smooth * D2^T D2 (each frame's weight in the second differences it is part of)."""
    if prob.smooth <= 0 or prob.T < 3:
        return np.zeros(prob.T)
    d = np.zeros(prob.T)
    for shift, c in ((0, 1.0), (1, 4.0), (2, 1.0)):
        d[shift:prob.T - 2 + shift] += c
    return prob.smooth * d


def _solve_step(prob: _Problem, blocks: np.ndarray, rhs: np.ndarray, iters: int = 100,
                rtol: float = 1e-8) -> np.ndarray:
    """Solve (blockdiag(blocks) + smooth D2^T D2 kron I) s = rhs for s (T, n) by conjugate gradients
    preconditioned with the per-frame blocks: all frames at once, in small batched products (a
    banded LAPACK solve is as fast single-threaded but slows down badly when BLAS threads compete)."""
    precond = torch.from_numpy(blocks + _smooth_diag(prob)[:, None, None] * np.eye(prob.n))
    inv = torch.cholesky_inverse(torch.linalg.cholesky(precond)).numpy()  # SPD: reg and damping > 0

    def mul(m, v):
        return np.matmul(m, v[..., None])[..., 0]

    s = mul(inv, rhs)
    if prob.smooth <= 0 or prob.T < 3:
        return s  # no coupling between frames: the blocks are the whole system
    res = rhs - mul(blocks, s) - _smooth_apply(prob, s)
    z = mul(inv, res)
    p = z.copy()
    rz = float((res * z).sum())
    stop = rtol * float((rhs * s).sum())
    for _ in range(iters):
        if rz <= stop:
            break
        hp = mul(blocks, p) + _smooth_apply(prob, p)
        alpha = rz / float((p * hp).sum())
        s += alpha * p
        res -= alpha * hp
        z = mul(inv, res)
        rz_new = float((res * z).sum())
        p = z + (rz_new / rz) * p
        rz = rz_new
    return s


def _limited_step(prob: _Problem, x: np.ndarray, JtWJ: np.ndarray, grad: np.ndarray, damping: float,
                  max_step: float) -> np.ndarray:
    """One damped Gauss-Newton step (T, n) that keeps x inside the joint limits.

    Active set: a variable at a limit that the descent direction pushes outward is held; a step that
    would cross a limit is cut at it and the rest re-solved with that variable held there. Each frame's
    step is also capped at ``max_step`` rad (a trust region: linearized steps of more than a few tenths
    of a radian overshoot into far-off configurations)."""
    eye = np.arange(prob.n)
    blocks = JtWJ.copy()
    blocks[:, eye, eye] += prob.lam + damping * (1.0 + JtWJ[:, eye, eye])
    held = ((x <= prob.lo) & (grad > 0)) | ((x >= prob.hi) & (grad < 0))
    fixed_step = np.zeros_like(x)
    for _ in range(4):
        rhs = -(grad + np.matmul(blocks, fixed_step[..., None])[..., 0] + _smooth_apply(prob, fixed_step))
        rhs[held] = 0.0
        pinned = blocks.copy()
        pinned[:, eye, eye] += np.where(held, 1e9, 0.0)
        step = fixed_step + _solve_step(prob, pinned, rhs)
        step *= np.minimum(1.0, max_step / np.maximum(np.abs(step).max(axis=1), 1e-12))[:, None]
        crossing = ~held & ((x + step < prob.lo) | (x + step > prob.hi))
        if not crossing.any():
            break
        held |= crossing
        fixed_step = np.where(crossing, np.clip(x + step, prob.lo, prob.hi) - x, fixed_step)
    return np.clip(x + step, prob.lo, prob.hi) - x


def solve_ik(qpos: np.ndarray, targets: Mapping,
             weights: Mapping | None = None,
             joints: Sequence[str] = ARMS, root: str = "", reg: float | Mapping[str, float] = 1e-4,
             smooth: float = 1e-4, iters: int = 30, tol: float = 1e-3,
             limits: Mapping[str, tuple[float, float]] | None = None) -> np.ndarray:
    """Edit ``qpos`` (T, 76) so that bodies reach ``targets``; returns the edited qpos (T, 76).

    * ``targets``: target point -> (T, 3) world positions, metres; a point is a body name
      (``skeleton.MUJOCO_NAMES``: that body's origin, its joint) or a pair ``(body name, (x, y, z))``, a
      point fixed in the body's frame.
    * ``weights``: target point -> (T,) per-frame weights (or a scalar); 0 masks a frame out. Default 1.
    * ``joints``: the bodies whose three hinges may move (any non-root bodies); others keep their angles.
    * ``root``: root translation axes that may move too (e.g. ``"z"``), regularized by ``reg["root"]``.
    * ``reg``: weight of ``(q - q0)^2`` per variable, one number or a dict hinge name (``"Torso_y"``,
      as ``hinges.hinge_axis_names``), body name or ``"root"`` -> weight, with ``"default"`` for the
      rest; relative to target errors in m^2.
    * ``smooth``: weight of the squared second time difference of the edit ``q - q0``.
    * ``limits``: hinge name -> (lo, hi) rad narrowing the model's limits for this solve (e.g. no knee
      hyperextension, so a leg that must shorten bends the right way).
    * ``iters``, ``tol``: at most ``iters`` Levenberg-Marquardt steps; stop once every weighted target
      is within ``tol`` metres and the last step changed no angle by more than 5e-3 rad (the rest of
      the regularization's redistribution among redundant joints is then below a millimetre).

    Moved hinges always end inside the model's joint limits (and ``limits``; angles of the original
    that lie outside are first clamped). Unreachable targets end as close as the limits and regularization allow.
    """
    with one_torch_thread():
        return _solve(_Problem(qpos, targets, weights, list(joints), root, reg, smooth, limits), iters, tol)


def _solve(prob: _Problem, iters: int, tol: float) -> np.ndarray:
    """Levenberg-Marquardt iterations of ``solve_ik`` on one problem."""
    x = np.clip(prob.x0, prob.lo, prob.hi)
    r, pos, mats = prob.residual(x)
    cost = prob.cost(x, r)
    damping = 1e-3
    max_step = 0.5
    active = prob.w > 0
    for _ in range(iters):
        J = prob.jacobian(x, pos, mats).reshape(prob.T, -1, prob.n)  # (T, 3K, n)
        JwT = np.swapaxes(J * np.repeat(prob.w, 3, axis=1)[:, :, None], 1, 2)  # (T, n, 3K)
        JtWJ = JwT @ J
        d = x - prob.x0
        grad = (JwT @ r.numpy().reshape(prob.T, -1, 1))[..., 0] + prob.lam * d + _smooth_apply(prob, d)
        while True:
            x_new = x + _limited_step(prob, x, JtWJ, grad, damping, max_step)
            r_new, pos_new, mats_new = prob.residual(x_new)
            cost_new = prob.cost(x_new, r_new)
            if cost_new <= cost or damping > 1e6:
                break
            damping *= 10.0
        accepted = cost_new <= cost
        moved = float(np.abs(x_new - x).max()) if accepted else 0.0
        gain = cost - cost_new if accepted else 0.0
        if accepted:
            x, r, pos, mats, cost = x_new, r_new, pos_new, mats_new, cost_new
            damping = max(damping / 10.0, 1e-4)
        err = np.linalg.norm(r.numpy(), axis=-1)
        reached = not active.any() or err[active].max() < tol
        # done: on target and settled, or stalled (no useful step left: unreachable or at the limits)
        if (reached and moved < 5e-3) or moved < 1e-6 or gain < 1e-12 * max(cost, 1e-12):
            break
    return prob.qpos(x)


def target_errors(qpos: np.ndarray, targets: Mapping) -> dict:
    """Distance (T,) in metres of each target point from its target, for qpos (T, 76)."""
    now = point_positions(qpos, list(targets))
    return {key: np.linalg.norm(now[key] - np.asarray(goal, dtype=np.float64), axis=-1)
            for key, goal in targets.items()}
