"""The single-environment humanoid simulator: reset, 30 Hz control steps, read-back, fall detection.

One control step is ``CONTROL_SUBSTEPS = 15`` physics steps at 450 Hz, done in one C call
(``mujoco.mj_step(model, data, nstep=15)``): the 69 PD targets go to the position actuators
(``data.ctrl``, PD inside MuJoCo with the ``implicitfast`` integrator) and the optional 6-D residual
root force/torque to ``data.qfrc_applied[:6]``; both are held over the 15 substeps. There is no Python
per physics substep.

Conventions of the residual (MuJoCo's free-joint generalised force): ``residual[:3]`` is a force (N)
in the world frame applied at the pelvis origin, ``residual[3:]`` a torque (N m) in the pelvis' local
frame (the frame of ``qvel[3:6]``). ``root_pd_residual`` computes a PD one that holds the root at a
pose.

Solver warm start: each control step starts the constraint solver cold (``qacc_warmstart = 0``), as
``mujoco.rollout`` does for each rollout; this is what makes the single and batched simulators
(``kinpoly.sim.batched``) bit-identical. Within the 15 substeps MuJoCo warm-starts as usual.

State vectors are MuJoCo's ``mjSTATE_FULLPHYSICS`` (time, qpos, qvel, act, history, plugin state;
152 numbers for the humanoid alone, + 13 per free object), as used by ``mujoco.rollout``.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import Mapping, Sequence

import mujoco
import numpy as np
import torch

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.humanoid.fk import forward_kinematics, rest_qpos
from kinpoly.humanoid.mjcf import TIMESTEP, HumanoidConfig, SceneObject, build_model, set_object_pose
from kinpoly.humanoid.skeleton import MUJOCO_NAMES, NQ, NUM_BODIES, NV

CONTROL_SUBSTEPS = 15
CONTROL_DT = CONTROL_SUBSTEPS * TIMESTEP  # 1/30 s
NU = NV - 6  # 69 actuated hinges
STATE_SPEC = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
CONTROL_SPEC = int(mujoco.mjtState.mjSTATE_CTRL) | int(mujoco.mjtState.mjSTATE_QFRC_APPLIED)
#: default threshold (m) of the mean joint-position deviation for a fall, as in the original release
FALL_THRESHOLD = 0.5
#: without a reference pose, a pelvis lower than this (m) counts as a fall
FALL_PELVIS_HEIGHT = 0.3
_BAD_STATE_WARNINGS = (int(mujoco.mjtWarning.mjWARN_BADQPOS), int(mujoco.mjtWarning.mjWARN_BADQVEL),
                       int(mujoco.mjtWarning.mjWARN_BADQACC))


# ---------------------------------------------------------------------------
# model layout shared by the single and batched simulators
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SimLayout:
    """Where the humanoid and each scene object live in a compiled model."""

    objects: tuple[SceneObject, ...]
    object_names: tuple[str, ...]
    humanoid_body_ids: np.ndarray  # (24,) MuJoCo body ids, MuJoCo order
    object_body_ids: np.ndarray  # (n_obj,)
    object_qpos_adr: tuple[int | None, ...]  # free joint qpos address per object (None: static)
    object_dof_adr: tuple[int | None, ...]
    geom_humanoid: np.ndarray  # (ngeom,) humanoid body index 0..23, or -1
    geom_object: np.ndarray  # (ngeom,) object index, or -1
    geom_floor: np.ndarray  # (ngeom,) bool, the floor plane (or any world geom)
    nstate: int
    nq: int
    nv: int

    @property
    def free_objects(self) -> tuple[int, ...]:
        return tuple(i for i, a in enumerate(self.object_qpos_adr) if a is not None)


def make_layout(model: mujoco.MjModel, objects: Sequence[SceneObject]) -> SimLayout:
    body_id = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)  # noqa: E731
    hum = np.array([body_id(n) for n in MUJOCO_NAMES], dtype=np.int64)
    if np.any(hum < 0) or model.nu != NU:
        raise KinpolyError("the model is not the kinpoly humanoid (bodies or actuators missing)")
    obj_ids, qadr, dadr = [], [], []
    for obj in objects:
        b = body_id(obj.name)
        if b < 0:
            raise KinpolyError(f"scene object {obj.name!r} is not in the model")
        obj_ids.append(b)
        jnt = model.body_jntadr[b]
        if model.body_jntnum[b] > 0 and model.jnt_type[jnt] == mujoco.mjtJoint.mjJNT_FREE:
            qadr.append(int(model.jnt_qposadr[jnt]))
            dadr.append(int(model.jnt_dofadr[jnt]))
        else:
            qadr.append(None)
            dadr.append(None)
    body_to_hum = -np.ones(model.nbody, dtype=np.int64)
    body_to_hum[hum] = np.arange(NUM_BODIES)
    body_to_obj = -np.ones(model.nbody, dtype=np.int64)
    body_to_obj[np.array(obj_ids, dtype=np.int64)] = np.arange(len(obj_ids))
    gb = np.asarray(model.geom_bodyid, dtype=np.int64)
    return SimLayout(
        objects=tuple(objects), object_names=tuple(o.name for o in objects),
        humanoid_body_ids=hum, object_body_ids=np.array(obj_ids, dtype=np.int64),
        object_qpos_adr=tuple(qadr), object_dof_adr=tuple(dadr),
        geom_humanoid=body_to_hum[gb], geom_object=body_to_obj[gb], geom_floor=gb == 0,
        nstate=int(mujoco.mj_stateSize(model, STATE_SPEC)), nq=int(model.nq), nv=int(model.nv),
    )


def build_sim_model(objects: Sequence[SceneObject] = (), config: HumanoidConfig | None = None
                    ) -> tuple[mujoco.MjModel, HumanoidConfig]:
    """Compile the humanoid with ``objects`` (or ``config.objects``; giving both is an error)."""
    cfg = HumanoidConfig() if config is None else config
    objects = tuple(objects)
    if objects:
        if cfg.objects:
            raise KinpolyError("give scene objects either as `objects` or in `config.objects`, not both")
        cfg = dataclasses.replace(cfg, objects=objects)
    names = [o.name for o in cfg.objects]
    if len(set(names)) != len(names):
        raise KinpolyError(f"scene object names must be unique, got {names}")
    clash = set(names) & set(MUJOCO_NAMES)
    if clash:
        raise KinpolyError(f"scene object names clash with humanoid bodies: {sorted(clash)}")
    return build_model(cfg), cfg


def _as_array(x, shape: tuple[int, ...], what: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != shape:
        raise KinpolyError(f"{what} must have shape {shape}, got {a.shape}")
    return a


def _normalize_quat_rows(q: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < 1e-9):
        raise KinpolyError("a quaternion in the state is zero")
    return q / n


def compose_state(layout: SimLayout, model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray | None,
                  object_states=None) -> np.ndarray:
    """Full-physics state vectors (B, nstate) at time 0 for humanoid poses ``qpos`` (B, 76).

    ``qvel`` (B, 75) defaults to zeros. Free objects start at their model pose at rest unless
    ``object_states`` gives them: a mapping ``name -> (7,)`` (pos, quat wxyz) or ``(13,)`` (+ linear
    velocity in world, angular velocity in the object's frame), with an optional leading batch axis
    (B, 7|13); or an array (B, n_free, 7|13) / (n_free, 7|13) in the order of the free objects.
    Static objects cannot be moved.
    """
    b = qpos.shape[0]
    qpos = np.array(qpos, dtype=np.float64)
    qvel = np.zeros((b, NV)) if qvel is None else np.asarray(qvel, dtype=np.float64)
    if not (np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel))):
        raise KinpolyError("reset pose/velocity is not finite")
    qpos[:, 3:7] = _normalize_quat_rows(qpos[:, 3:7])
    full_q = np.tile(np.asarray(model.qpos0, dtype=np.float64), (b, 1))
    full_v = np.zeros((b, layout.nv))
    full_q[:, :NQ] = qpos
    full_v[:, :NV] = qvel
    free = layout.free_objects
    per_obj: dict[int, np.ndarray] = {}
    if object_states is not None:
        if isinstance(object_states, Mapping):
            for name, st in object_states.items():
                if name not in layout.object_names:
                    raise KinpolyError(f"unknown scene object {name!r} (have {list(layout.object_names)})")
                i = layout.object_names.index(name)
                if layout.object_qpos_adr[i] is None:
                    raise KinpolyError(f"scene object {name!r} is static; its pose is fixed in the model")
                per_obj[i] = np.asarray(st, dtype=np.float64)
        else:
            arr = np.asarray(object_states, dtype=np.float64)
            if arr.ndim == 2:
                arr = np.broadcast_to(arr, (b, *arr.shape))
            if arr.ndim != 3 or arr.shape[:2] != (b, len(free)) or arr.shape[2] not in (7, 13):
                raise KinpolyError(f"object_states must have shape ({b}, {len(free)}, 7 or 13), got "
                                   f"{np.asarray(object_states).shape}")
            for k, i in enumerate(free):
                per_obj[i] = arr[:, k]
    for i, st in per_obj.items():
        st = np.broadcast_to(st, (b, st.shape[-1])) if st.ndim == 1 else st
        if st.shape not in ((b, 7), (b, 13)) or not np.all(np.isfinite(st)):
            raise KinpolyError(f"state of object {layout.object_names[i]!r} must be finite, shape (7,) or "
                               f"(13,) (optionally with a batch axis of {b}), got {st.shape}")
        qa, da = layout.object_qpos_adr[i], layout.object_dof_adr[i]
        full_q[:, qa:qa + 3] = st[:, :3]
        full_q[:, qa + 3:qa + 7] = _normalize_quat_rows(st[:, 3:7])
        if st.shape[1] == 13:
            full_v[:, da:da + 6] = st[:, 7:13]
    state = np.zeros((b, layout.nstate))
    # FULLPHYSICS layout: time, qpos, qvel, act (none), history (none), plugin state (none)
    state[:, 1:1 + layout.nq] = full_q
    state[:, 1 + layout.nq:1 + layout.nq + layout.nv] = full_v
    return state


# ---------------------------------------------------------------------------
# read-back helpers on one MjData
# ---------------------------------------------------------------------------


@dataclass
class Contacts:
    """Which humanoid bodies (MuJoCo order, 24) touch the floor and each scene object."""

    floor: np.ndarray  # (24,) bool
    objects: dict[str, np.ndarray]  # object name -> (24,) bool
    object_floor: dict[str, bool]  # object name -> whether the object touches the floor

    def any_object(self) -> np.ndarray:
        """(24,) bool: the body touches any scene object."""
        out = np.zeros(NUM_BODIES, dtype=bool)
        for v in self.objects.values():
            out |= v
        return out


def _contact_pairs(layout: SimLayout, data: mujoco.MjData):
    n = data.ncon
    if n == 0:
        e = np.zeros(0, dtype=np.int64)
        return e, e, np.zeros(0)
    geom = np.asarray(data.contact.geom[:n], dtype=np.int64)
    dist = np.asarray(data.contact.dist[:n], dtype=np.float64)
    return geom[:, 0], geom[:, 1], dist


def contacts_from_data(layout: SimLayout, data: mujoco.MjData) -> Contacts:
    """Contacts of the collision pass last run on ``data`` (call ``mj_fwdPosition`` first)."""
    g1, g2, _ = _contact_pairs(layout, data)
    floor = np.zeros(NUM_BODIES, dtype=bool)
    objs = {name: np.zeros(NUM_BODIES, dtype=bool) for name in layout.object_names}
    obj_floor = {name: False for name in layout.object_names}
    for a, b in ((g1, g2), (g2, g1)):
        ha, ob, fb = layout.geom_humanoid[a], layout.geom_object[b], layout.geom_floor[b]
        sel = (ha >= 0) & fb
        floor[ha[sel]] = True
        sel = (ha >= 0) & (ob >= 0)
        for h, o in zip(ha[sel], ob[sel]):
            objs[layout.object_names[o]][h] = True
        oa = layout.geom_object[a]
        for o in oa[(oa >= 0) & fb]:
            obj_floor[layout.object_names[o]] = True
    return Contacts(floor=floor, objects=objs, object_floor=obj_floor)


def penetration_by_body_from_data(layout: SimLayout, data: mujoco.MjData) -> np.ndarray:
    """(24,) deepest penetration (m, >= 0) of each humanoid body into the floor or a scene object."""
    g1, g2, dist = _contact_pairs(layout, data)
    out = np.zeros(NUM_BODIES)
    depth = np.maximum(-dist, 0.0)
    for a, b in ((g1, g2), (g2, g1)):
        ha = layout.geom_humanoid[a]
        scene = layout.geom_floor[b] | (layout.geom_object[b] >= 0)
        sel = (ha >= 0) & scene
        np.maximum.at(out, ha[sel], depth[sel])
    return out


#: ours: the most (N) the controller's residual root force may push the pelvis down in the closed loops of
#: ``kinpoly estimate`` and of the dynamics-regulated training (None: no limit, the paper's residual; see
#: :func:`limit_residual`). In those loops the learned controllers and the model-based teacher press the
#: body down (a mean vertical residual of -185 to -411 N per action on EGO12/val) - a push that also gives
#: the feet friction no real body has - and the simulated pelvis sags below its targets; with 0 the
#: residual may hold the body up or push it sideways, never down (docs/RESULTS.md: *A residual that holds up but
#: never presses down*). The controllers' own imitation (``uhc eval``, ``data validate``) is unlimited.
DEFAULT_RESIDUAL_DOWN: float | None = 0.0


def check_residual_limit(value: float | None, name: str) -> None:
    """A :func:`limit_residual` limit (``cap`` or ``down``): None or a finite number >= 0, else an error naming
    it as ``name``."""
    if value is not None and not (np.isfinite(value) and value >= 0):
        raise KinpolyError(f"{name} must be a finite number >= 0 or None, got {value}")


def limit_residual(residual: np.ndarray, cap: float | None = None, down: float | None = None) -> np.ndarray:
    """The residual (..., 6) - force (first 3, N, world frame), torque (last 3, N m) - with the force and
    the torque each scaled down to a size of at most ``cap`` (their directions kept), then the force's
    vertical component raised to at least ``-down``: a residual that may hold the body up but push it
    down by no more than ``down`` newtons. None: no such limit (the paper's residual)."""
    out = np.array(residual, dtype=np.float64)
    if cap is not None:
        for part in (slice(0, 3), slice(3, 6)):
            size = np.linalg.norm(out[..., part], axis=-1, keepdims=True)
            out[..., part] *= np.minimum(1.0, cap / np.maximum(size, 1e-300))
    if down is not None:
        out[..., 2] = np.maximum(out[..., 2], -down)
    return out


def root_pd_residual(qpos, qvel, target_pos, target_quat, kp_pos: float = 3000.0, kd_pos: float = 300.0,
                     kp_rot: float = 1000.0, kd_rot: float = 25.0, max_force: float | None = None,
                     max_torque: float | None = None) -> np.ndarray:
    """A PD residual root force/torque (..., 6) holding the pelvis at ``target_pos``/``target_quat``.

    ``force = kp_pos (p* - p) - kd_pos v`` (world frame) and ``torque = kp_rot e - kd_rot w`` in the
    pelvis frame, with ``e`` the rotation vector taking the current root orientation to the target,
    expressed in the pelvis frame (``q e^ = q*``), and ``w = qvel[3:6]``. Vectorised over leading axes;
    numpy only (a few microseconds per call). Optional norm clamps ``max_force`` / ``max_torque``.
    """
    qpos = np.asarray(qpos, dtype=np.float64)
    qvel = np.asarray(qvel, dtype=np.float64)
    p, q, v, w = qpos[..., :3], qpos[..., 3:7], qvel[..., :3], qvel[..., 3:6]
    t = np.broadcast_to(np.asarray(target_quat, dtype=np.float64), q.shape)
    # e = log(conj(q) * t): the error rotation in the current root frame, shortest way round
    err = rot.quat_to_axis_angle(rot.quat_standardize(rot.quat_mul(rot.quat_conjugate(q), t)))
    force = kp_pos * (np.asarray(target_pos, dtype=np.float64) - p) - kd_pos * v
    torque = kp_rot * err - kd_rot * w
    if max_force is not None:
        n = np.linalg.norm(force, axis=-1, keepdims=True)
        force = force * np.minimum(1.0, max_force / np.maximum(n, 1e-12))
    if max_torque is not None:
        n = np.linalg.norm(torque, axis=-1, keepdims=True)
        torque = torque * np.minimum(1.0, max_torque / np.maximum(n, 1e-12))
    return np.concatenate([force, torque], axis=-1)


def joint_deviation(qpos: np.ndarray, reference_qpos: np.ndarray) -> np.ndarray:
    """Mean over the 24 joints of the world joint-position distance (m) between two pose batches."""
    a, _ = forward_kinematics(torch.as_tensor(np.asarray(qpos, dtype=np.float64)))
    b, _ = forward_kinematics(torch.as_tensor(np.asarray(reference_qpos, dtype=np.float64)))
    return torch.linalg.norm(a - b, dim=-1).mean(dim=-1).numpy()


def fall_mask(qpos: np.ndarray, qvel: np.ndarray, diverged: np.ndarray, reference_qpos=None,
              threshold: float = FALL_THRESHOLD, min_pelvis_height: float = FALL_PELVIS_HEIGHT) -> np.ndarray:
    """(B,) bool: diverged, non-finite, or fallen (see ``HumanoidSim.fell``)."""
    bad = np.asarray(diverged, dtype=bool) | ~np.all(np.isfinite(qpos), axis=-1) \
        | ~np.all(np.isfinite(qvel), axis=-1)
    out = bad.copy()
    ok = ~bad
    if not np.any(ok):
        return out
    if reference_qpos is None:
        out[ok] = qpos[ok, 2] < min_pelvis_height
    else:
        ref = np.broadcast_to(np.asarray(reference_qpos, dtype=np.float64), qpos.shape)
        if not np.all(np.isfinite(ref)):
            raise KinpolyError("reference pose is not finite")
        out[ok] = joint_deviation(qpos[ok], ref[ok]) > threshold
    return out


@functools.cache
def humanoid_weight_n() -> float:
    """The humanoid's weight in newtons (its bodies' masses times g, no scene objects): the scale of the
    residual root force."""
    model = build_sim_model((), None)[0]
    return float(np.sum(model.body_mass[1:]) * -model.opt.gravity[2])


# ---------------------------------------------------------------------------
# the simulator
# ---------------------------------------------------------------------------


class HumanoidSim:
    """One simulated humanoid (and its scene objects), stepped at 30 Hz with PD targets + residual force.

    ``objects``: ``SceneObject`` s (``kinpoly.scene``); ``config``: ``HumanoidConfig`` for the rest.
    Starts in the standing rest pose; call ``reset`` to start elsewhere.
    """

    def __init__(self, objects: Sequence[SceneObject] = (), config: HumanoidConfig | None = None):
        self.model, self.config = build_sim_model(objects, config)
        self.data = mujoco.MjData(self.model)
        self.layout = make_layout(self.model, self.config.objects)
        self.ctrl_low = np.array(self.model.actuator_ctrlrange[:, 0], dtype=np.float64)
        self.ctrl_high = np.array(self.model.actuator_ctrlrange[:, 1], dtype=np.float64)
        self._state_buf = np.zeros(self.layout.nstate)
        self._synced = False
        self._expected_time = 0.0
        self._diverged = False
        self.reset(rest_qpos())

    # -- state --------------------------------------------------------------------------------------

    def reset(self, qpos, qvel=None, object_states=None) -> None:
        """Set the humanoid to ``qpos`` (76,) / ``qvel`` (75,) (default zeros), time 0, objects at rest
        in their model pose unless ``object_states`` says otherwise (see ``compose_state``)."""
        q = _as_array(qpos, (NQ,), "qpos")[None]
        v = None if qvel is None else _as_array(qvel, (NV,), "qvel")[None]
        state = compose_state(self.layout, self.model, q, v, object_states)[0]
        mujoco.mj_resetData(self.model, self.data)
        self._set(state)
        self._object_start = self.object_positions().copy()

    def _set(self, state: np.ndarray) -> None:
        mujoco.mj_setState(self.model, self.data, np.ascontiguousarray(state, dtype=np.float64), STATE_SPEC)
        self.data.qacc_warmstart[:] = 0.0
        self.data.ctrl[:] = 0.0
        self.data.qfrc_applied[:] = 0.0
        self.data.xfrc_applied[:] = 0.0
        self._expected_time = float(self.data.time)
        self._diverged = False
        for w in _BAD_STATE_WARNINGS:
            self.data.warning[w].number = 0
        with np.errstate(all="ignore"):
            mujoco.mj_forward(self.model, self.data)
        self._synced = True

    def get_state(self) -> np.ndarray:
        """The ``mjSTATE_FULLPHYSICS`` state vector (nstate,) (what ``mujoco.rollout`` takes)."""
        mujoco.mj_getState(self.model, self.data, self._state_buf, STATE_SPEC)
        return self._state_buf.copy()

    def set_state(self, state) -> None:
        """Restore a state from ``get_state`` (object displacement keeps its reset origin)."""
        self._set(_as_array(state, (self.layout.nstate,), "state"))

    # -- stepping -----------------------------------------------------------------------------------

    def step(self, target, residual=None) -> tuple[np.ndarray, np.ndarray]:
        """One 30 Hz control step: 15 physics steps with PD ``target`` (69,) hinge angles (clamped to
        the actuators' ranges) and the optional root ``residual`` (6,) held; returns (qpos, qvel)."""
        d = self.data
        t = np.asarray(target, dtype=np.float64)
        if t.shape != (NU,):
            raise KinpolyError(f"target must have shape ({NU},), got {t.shape}")
        np.clip(t, self.ctrl_low, self.ctrl_high, out=d.ctrl)
        if residual is None:
            d.qfrc_applied[:6] = 0.0
        else:
            r = np.asarray(residual, dtype=np.float64)
            if r.shape != (6,):
                raise KinpolyError(f"residual must have shape (6,), got {r.shape}")
            d.qfrc_applied[:6] = r
        d.qacc_warmstart[:] = 0.0
        mujoco.mj_step(self.model, d, CONTROL_SUBSTEPS)
        self._expected_time += CONTROL_DT
        if abs(d.time - self._expected_time) > 1e-6 * CONTROL_DT or any(
                d.warning[w].number for w in _BAD_STATE_WARNINGS):
            self._diverged = True  # MuJoCo met a bad qpos/qvel/qacc and reset the data
            self._expected_time = float(d.time)
        self._synced = False
        return d.qpos[:NQ].copy(), d.qvel[:NV].copy()

    def _sync(self) -> None:
        """Positions, orientations and contacts of the *current* state (mj_step's are one substep old)."""
        if not self._synced:
            mujoco.mj_fwdPosition(self.model, self.data)
            self._synced = True

    # -- read-back ----------------------------------------------------------------------------------

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def qpos(self) -> np.ndarray:
        """Humanoid qpos (76,)."""
        return self.data.qpos[:NQ].copy()

    @property
    def qvel(self) -> np.ndarray:
        """Humanoid qvel (75,)."""
        return self.data.qvel[:NV].copy()

    @property
    def scene_qpos(self) -> np.ndarray:
        """qpos of the free scene objects (nq - 76,), after the humanoid's (what the teacher plans with)."""
        return self.data.qpos[NQ:].copy()

    @property
    def diverged(self) -> bool:
        """MuJoCo hit a bad state (NaN/inf qpos, qvel or qacc) and reset itself since the last reset."""
        return self._diverged

    def body_positions(self) -> np.ndarray:
        """World positions (24, 3) of the humanoid bodies (= joints), MuJoCo order."""
        self._sync()
        return self.data.xpos[self.layout.humanoid_body_ids].copy()

    def body_quaternions(self) -> np.ndarray:
        """World orientations (24, 4) wxyz of the humanoid bodies, MuJoCo order."""
        self._sync()
        return self.data.xquat[self.layout.humanoid_body_ids].copy()

    def object_positions(self) -> np.ndarray:
        """World positions (n_obj, 3) of the scene objects' frames (their floor pivots)."""
        self._sync()
        return self.data.xpos[self.layout.object_body_ids].copy().reshape(-1, 3)

    def object_quaternions(self) -> np.ndarray:
        """World orientations (n_obj, 4) wxyz of the scene objects."""
        self._sync()
        return self.data.xquat[self.layout.object_body_ids].copy().reshape(-1, 4)

    def object_poses(self) -> dict[str, np.ndarray]:
        """name -> (7,) position + quaternion of each scene object."""
        p, q = self.object_positions(), self.object_quaternions()
        return {n: np.concatenate([p[i], q[i]]) for i, n in enumerate(self.layout.object_names)}

    def place_object(self, index: int, pose) -> None:
        """Move scene object ``index`` to ``pose`` (7,) (position + wxyz quaternion), at rest; a free
        object through its joint, a static one (welded to the world) in the model. Its displacement
        (``object_displacement``) counts from here."""
        p = np.array(_as_array(pose, (7,), "object pose"))
        p[3:] = _normalize_quat_rows(p[None, 3:])[0]
        set_object_pose(self.model, self.data, int(self.layout.object_body_ids[index]), p)
        dof = self.layout.object_dof_adr[index]
        if dof is not None:
            self.data.qvel[dof:dof + 6] = 0.0
        self._synced = False
        self._object_start[index] = p[:3]

    def object_displacement(self) -> dict[str, float]:
        """name -> distance (m) each object's frame moved since the last ``reset``."""
        d = np.linalg.norm(self.object_positions() - self._object_start, axis=-1)
        return {n: float(d[i]) for i, n in enumerate(self.layout.object_names)}

    def contacts(self) -> Contacts:
        """Humanoid-floor and humanoid-object contacts at the current state."""
        self._sync()
        return contacts_from_data(self.layout, self.data)

    def penetration_by_body(self) -> np.ndarray:
        """(24,) deepest penetration (m) of each humanoid body into the floor or an object."""
        self._sync()
        return penetration_by_body_from_data(self.layout, self.data)

    def penetration(self) -> float:
        """Deepest humanoid-scene penetration (m, >= 0) at the current state (from contact ``dist``)."""
        return float(self.penetration_by_body().max())

    def fell(self, reference_qpos=None, threshold: float = FALL_THRESHOLD,
             min_pelvis_height: float = FALL_PELVIS_HEIGHT) -> bool:
        """True on divergence (NaN/inf state, or MuJoCo reset itself), or when the mean world joint-position
        distance to ``reference_qpos`` (76,) exceeds ``threshold`` (m), or - without a reference - when
        the pelvis is below ``min_pelvis_height`` (m)."""
        ref = None if reference_qpos is None else _as_array(reference_qpos, (NQ,), "reference_qpos")[None]
        return bool(fall_mask(self.data.qpos[None, :NQ], self.data.qvel[None, :NV],
                              np.array([self._diverged]), ref, threshold, min_pelvis_height)[0])


#: the largest ``contact_physics`` margin (m): a few times the 20 ms floor's sink, far below a body's size
MAX_CONTACT_MARGIN = 0.02
#: ours: how far outside the humanoid's geoms (m) its contacts start in the closed loops of ``kinpoly estimate``
#: and of the dynamics-regulated training (``HumanoidConfig.contact_margin``; 0: the model's contacts).
#: MuJoCo's soft contact (20 ms) lets a standing foot sink ~4 mm into the floor and a walk's feet ~5 mm (the
#: loop's PT, 4.5 mm on EGO12/val); with the margin the same soft contact builds up outside the body's surface,
#: as in a compliant skin and sole of that thickness, on the floor, a seat or a box alike: PT 1.0 mm on
#: EGO12/val, 1.2-1.3 on the test splits, FS 18-19% lower (docs/RESULTS.md: *A floor that pushes from above*;
#: chosen on EGO12/val by a rule written before the runs). The controllers' own imitation (``uhc``, ``data
#: validate``) keeps the model's contacts.
DEFAULT_CONTACT_MARGIN = 0.006


def check_contact_margin(value: float, name: str) -> None:
    """A contact margin (m) in [0, ``MAX_CONTACT_MARGIN``], else an error naming it as ``name``."""
    if not 0.0 <= value <= MAX_CONTACT_MARGIN:
        raise KinpolyError(f"{name} must be in [0, {MAX_CONTACT_MARGIN}] metres, got {value}")


def contact_physics(contact_time: float | None, margin: float = 0.0) -> HumanoidConfig | None:
    """The model whose floor has the contact time constant ``contact_time`` (s, critical damping; ours:
    ``HumanoidConfig.floor_solref``, which wins over the geoms it touches; None: the model's own, 20 ms)
    and whose humanoid's contacts start ``margin`` (m, ours: ``HumanoidConfig.contact_margin``) outside its
    geoms; None for neither (the model's own contacts)."""
    if contact_time is not None and not 0.0 < contact_time < 1.0:
        raise KinpolyError(f"floor_contact_time must be in (0, 1) seconds, got {contact_time}")
    check_contact_margin(margin, "contact_margin")
    if contact_time is None and not margin:
        return None
    return HumanoidConfig(floor_solref=None if contact_time is None else (float(contact_time), 1.0),
                          contact_margin=float(margin))


def landing_penetration(config: HumanoidConfig | None = None, height: float = 0.02, speed: float = 1.0,
                        seconds: float = 0.5) -> float:
    """Deepest floor penetration (m) within ``seconds`` after the humanoid lands on its feet from ``height``
    (m, above standing) at ``speed`` (m/s, downward): the PD holds the rest pose and the residual
    (``root_pd_residual``'s torque only, no force) keeps it upright, so the feet take the impact and the
    whole weight. How soft the model's contacts are (``HumanoidConfig.contact_solref``) in one number."""
    q0 = rest_qpos()
    q = q0.copy()
    q[2] += height
    sim = HumanoidSim(config=config)
    sim.reset(q, np.r_[0.0, 0.0, -speed, np.zeros(NV - 3)])
    deepest = 0.0
    for _ in range(int(round(seconds / CONTROL_DT))):
        residual = root_pd_residual(sim.qpos, sim.qvel, q0[:3], q0[3:7])
        residual[:3] = 0.0
        sim.step(q0[7:], residual)
        deepest = max(deepest, sim.penetration())
    return deepest
