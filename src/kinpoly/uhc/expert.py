"""A model-based tracking controller: the teacher the learned controller is distilled from.

For each humanoid state ``(q, v)`` and next reference frame ``(q_ref, v_ref)`` it computes an action in
the imitation environment's format (PD-target residuals to ``q_ref`` and a residual root force/torque,
``kinpoly.uhc.env``) by computed-torque control with contact forces chosen to carry the body:

1. Desired acceleration over the 1/30 s control step, in MuJoCo's velocity space: a blend of the
   constant acceleration that lands exactly on the reference position and the one that lands on the
   reference velocity, ``a = alpha * 2 (dq - v dt) / dt^2 + (1 - alpha) (v_ref - v) / dt``, where ``dq``
   is ``mj_differentiatePos(q, q_ref)`` (so the free root is handled on the quaternion manifold).
2. Generalized force needed for it, ``tau = M(q) a + c(q, v)`` (``mj_mulM`` + ``qfrc_bias``).
3. Contact forces: every contact between a humanoid geom and the floor or a supporting scene object
   (detected with a small extra ``margin`` on every geom, so a foot up to 2 ``margin`` above the floor
   counts: MuJoCo adds a pair's margins; ours: plus ``body_margin`` on the humanoid's geoms, the simulated
   body's ``HumanoidConfig.contact_margin``, whose contacts carry it from that far out: docs/RESULTS.md,
   *The teacher plans with the body's margin*) gets a 4-edge friction pyramid; non-negative edge
   magnitudes are fitted by NNLS so that the contact forces provide the root's 6 rows of ``tau`` (force
   rows weight 1, torque rows ``torque_weight``). What they cannot provide is the residual root wrench;
   the hinge torques are ``tau[6:]`` minus the contacts' share.
4. Hinge torques become PD targets for MuJoCo's position actuators (``kp (target - q) - kv qdot``),
   evaluated at the predicted mid-step state: ``target = q_mid + (tau_j + kv v_mid) / kp``, at most
   1 rad from ``q_mid`` and inside the joint range; the residual is clipped per component to
   ``max_force`` / ``max_torque`` (so that the labels a policy learns from stay bounded).

With ``residual_down`` (ours; None by default, the planning above) the plan obeys the closed loop's
limit on the residual (``sim.simulator.limit_residual``): its vertical force may push the pelvis down by
at most ``residual_down`` newtons. Unconstrained, the NNLS loads the feet with more normal force than
the body's weight needs whenever that buys friction for a horizontal push, and the residual presses the
body down to pay for it; the loop then clips that press away and the plan's friction is not there. The
constrained plan adds an upward-only vertical force ``s >= 0`` as one more NNLS column and asks the
vertical row to balance exactly (weight ``_BALANCE_WEIGHT``); the residual's vertical part is then
``s - residual_down``, weighted in the fit like the other force rows.

A free object lighter than ``min_support_mass`` (the 1 kg push box) is not a support: it is moved by the
body, not leaned on. Planned as one, the NNLS asked the box's rear face for the force that brakes the
stooped walker, the hinge torques pressed the hands into it with that force, and the box flew off (in
``push-dataset-1_walk_feminine_001``, 3.9 m ahead of its ground truth 2 s after first contact; the
residual root force -640, -629, -511 N that frame): labels that taught the learned controller to fall
there (``benchmarks/push_feasibility.py``). The chair (10 kg) and the step box (40 kg) carry a sitter's or
a stepper's weight down to the floor, so they stay.

It is a teacher, not the product: it needs the full simulator state and the reference's next velocity,
does a Python loop over environments (about 1 ms each) and solves a small NNLS per step. The learned
controller (``kinpoly.uhc.distill``) maps the paper's observation to the same actions in one batched
network call. Gains were picked on 30 held-out clips (``benchmarks/uhc_expert.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import mujoco
import numpy as np
from scipy.optimize import nnls

from kinpoly.errors import KinpolyError
from kinpoly.humanoid.mjcf import SceneObject
from kinpoly.humanoid.skeleton import NQ, NV
from kinpoly.sim.simulator import (CONTROL_DT, build_sim_model, check_contact_margin, check_residual_limit,
                                   make_layout)

#: friction pyramid edge directions in the contact frame's tangent plane
_EDGES = ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0))
#: weight of the vertical balance row of the plan with ``residual_down`` (against 1 for the force rows)
_BALANCE_WEIGHT = 100.0


@dataclass(frozen=True)
class ExpertConfig:
    alpha: float = 0.4  # weight of the position-landing acceleration (the rest lands on the velocity)
    margin: float = 0.005  # m on every geom: extra contact detection distance for the force planning
    friction: float = 0.8  # pyramid friction coefficient used for the planning (MuJoCo's geoms have 1.0)
    torque_weight: float = 0.3  # weight of the root torque rows against the force rows in the NNLS
    max_force: float = 1500.0  # N per component of the residual root force (clipped)
    max_torque: float = 600.0  # N m per component of the residual root torque (clipped)
    min_support_mass: float = 5.0  # kg: lighter free objects are not planned as supports (module docstring)
    residual_down: float | None = None  # ours: N the planned residual may push the pelvis down (None: any)
    body_margin: float = 0.0  # ours: m, the simulated humanoid's contact margin (step 3 of the module docstring)

    def __post_init__(self):
        check_residual_limit(self.residual_down, "residual_down")
        check_contact_margin(self.body_margin, "body_margin")


class ComputedTorqueExpert:
    """The controller described in the module docstring, for a scene with ``objects``."""

    def __init__(self, config: ExpertConfig = ExpertConfig(), objects: Sequence[SceneObject] = ()):
        self.config = config
        self.model, _ = build_sim_model(objects)
        layout = make_layout(self.model, objects)
        self._geom_humanoid = layout.geom_humanoid >= 0
        self.model.geom_margin[:] = config.margin
        self.model.geom_margin[self._geom_humanoid] += config.body_margin  # MuJoCo adds a pair's margins
        self.data = mujoco.MjData(self.model)
        supports = np.array([not o.free or o.mass >= config.min_support_mass for o in objects] + [False])
        self._geom_support = layout.geom_floor | supports[layout.geom_object]  # geom_object -1: not an object
        self._geom_body = np.asarray(self.model.geom_bodyid)
        self.kp = np.array(self.model.actuator_gainprm[:, 0])
        self.kv = -np.array(self.model.actuator_biasprm[:, 2])
        self._row_weight = np.array([1.0] * 3 + [config.torque_weight] * 3)
        self._residual_max = np.array([config.max_force] * 3 + [config.max_torque] * 3)
        self._ctrl_low = np.array(self.model.actuator_ctrlrange[:, 0])
        self._ctrl_high = np.array(self.model.actuator_ctrlrange[:, 1])

    def planning(self, objects: Sequence[SceneObject], residual_down: float | None,
                 body_margin: float = 0.0) -> "ComputedTorqueExpert":
        """This teacher for a simulation with ``objects``, that loop's residual limit (``residual_down``) and
        the simulated body's contact margin (``body_margin``, m): itself where none changes its plan (no
        objects, the same limit and margin), else a new one."""
        plan = replace(self.config, residual_down=residual_down, body_margin=float(body_margin))
        if not objects and plan == self.config:
            return self
        return ComputedTorqueExpert(plan, objects)

    def action(self, qpos: np.ndarray, qvel: np.ndarray, target_qpos: np.ndarray,
               target_qvel: np.ndarray, scene_qpos: np.ndarray | None = None) -> np.ndarray:
        """(N, 76), (N, 75), (N, 76), (N, 75) -> (N, 75) raw action: PD-target residuals (69) to
        ``target_qpos[:, 7:]`` and the residual root force (N, world) / torque (N m, pelvis frame) (6).
        Divide the last 6 by ``kinpoly.uhc.env.RESIDUAL_SCALE`` for the environment's action units.
        ``scene_qpos`` (N, nq - 76), or (nq - 76,) for one state: where the free scene objects are now
        (``HumanoidSim.scene_qpos``; empty without free objects); without it the planning puts them at
        their initial pose (wrong once a pushed box has moved)."""
        qpos, qvel = np.atleast_2d(qpos), np.atleast_2d(qvel)
        target_qpos, target_qvel = np.atleast_2d(target_qpos), np.atleast_2d(target_qvel)
        if qpos.shape[1] != NQ or qvel.shape[1] != NV or target_qpos.shape != qpos.shape \
                or target_qvel.shape != qvel.shape:
            raise KinpolyError(f"expert inputs must be (N, 76) qpos and (N, 75) qvel, got {qpos.shape}, "
                               f"{qvel.shape}, {target_qpos.shape}, {target_qvel.shape}")
        scene = None
        if scene_qpos is not None:
            scene, k = np.asarray(scene_qpos, dtype=np.float64), self.model.nq - NQ
            if scene.shape not in ((len(qpos), k), (k,) if len(qpos) == 1 else None):
                raise KinpolyError(f"scene_qpos must be ({len(qpos)}, {k}), got {scene.shape}")
            scene = scene.reshape(len(qpos), k)
        out = np.zeros((len(qpos), 75))
        for i in range(len(qpos)):
            ctrl, residual = self._one(qpos[i], qvel[i], target_qpos[i], target_qvel[i],
                                       None if scene is None else scene[i])
            out[i, :69] = ctrl - target_qpos[i, 7:]
            out[i, 69:] = residual
        return out

    def _one(self, q, v, q_ref, v_ref, scene=None) -> tuple[np.ndarray, np.ndarray]:
        m, d, cfg, dt = self.model, self.data, self.config, CONTROL_DT
        nv = m.nv
        d.qpos[:76], d.qvel[:75] = q, v
        if scene is not None:
            d.qpos[76:] = scene
        if nv > 75:  # scene objects are planned at rest (humanoid dofs lead)
            d.qvel[75:] = 0.0
        dq = np.zeros(nv)
        full_ref = d.qpos.copy()
        full_ref[:76] = q_ref
        mujoco.mj_differentiatePos(m, dq, 1.0, d.qpos, full_ref)
        a = np.zeros(nv)
        a[:75] = cfg.alpha * 2.0 * (dq[:75] - v * dt) / dt ** 2 + (1.0 - cfg.alpha) * (v_ref - v) / dt
        mujoco.mj_forward(m, d)
        ma = np.zeros(nv)
        mujoco.mj_mulM(m, d, ma, a)
        tau = (ma + d.qfrc_bias)[:75]
        columns = self._contact_columns()
        if columns is not None:
            tau = tau - columns @ self._contact_magnitudes(columns[:6], tau[:6])
        if cfg.residual_down is not None:
            tau[2] = max(tau[2], -cfg.residual_down)  # no contact, or the balance row's last millinewtons
        v_mid = v[6:] + a[6:75] * dt / 2
        q_mid = q[7:] + v[6:] * dt / 2 + a[6:75] * dt ** 2 / 8
        # PD targets past 1 rad of error add nothing (the actuators clamp at kp * 1 rad) and targets
        # outside the joint range are clipped by the simulator: clip both here, so labels stay bounded
        ctrl = q_mid + np.clip((tau[6:] + self.kv * v_mid) / self.kp, -1.0, 1.0)
        ctrl = np.clip(ctrl, self._ctrl_low, self._ctrl_high)
        return ctrl, np.clip(tau[:6], -self._residual_max, self._residual_max)

    def _contact_magnitudes(self, root_columns: np.ndarray, root_tau: np.ndarray) -> np.ndarray:
        """(4k,) non-negative edge magnitudes whose root wrench ``root_columns @ lam`` (6, 4k) best fits
        ``root_tau`` (6,), within ``residual_down`` when it is set (module docstring)."""
        w = self._row_weight
        down = self.config.residual_down
        if down is None:
            return nnls(root_columns * w[:, None], root_tau * w)[0]
        # unknowns [lam, s]: rows 0-5 fit root_tau + down e_z with the vertical row balanced exactly
        # (weight _BALANCE_WEIGHT), row 6 fits s to down (weight 1: the residual's vertical part s - down)
        k = root_columns.shape[1]
        a = np.zeros((7, k + 1))
        a[:6, :k] = root_columns
        a[2, k] = 1.0
        a[6, k] = 1.0
        b = np.append(root_tau, down)
        b[2] += down
        rows = np.append(w, 1.0)
        rows[2] = _BALANCE_WEIGHT
        return nnls(a * rows[:, None], b * rows)[0][:k]

    def _contact_columns(self) -> np.ndarray | None:
        """(75, 4k) generalized forces on the humanoid of each friction-pyramid edge of its k support
        contacts (humanoid geom against the floor or a supporting object), or None without contacts."""
        m, d = self.model, self.data
        cols = []
        jac = np.zeros((3, m.nv))
        for i in range(d.ncon):
            c = d.contact[i]
            h1, h2 = self._geom_humanoid[c.geom1], self._geom_humanoid[c.geom2]
            if h1 == h2:
                continue  # self-contact (excluded by the model) or object against floor
            if not self._geom_support[c.geom1 if h2 else c.geom2]:
                continue  # a light free object: pushed, not leaned on
            frame = c.frame.reshape(3, 3)
            normal = frame[0] if h2 else -frame[0]  # frame[0] points from geom1 to geom2
            body = self._geom_body[c.geom2 if h2 else c.geom1]
            mujoco.mj_jac(m, d, jac, None, c.pos, body)
            jt = jac[:, :75].T
            for s1, s2 in _EDGES:
                cols.append(jt @ (normal + self.config.friction * (s1 * frame[1] + s2 * frame[2])))
        return np.array(cols).T if cols else None
