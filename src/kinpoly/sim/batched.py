"""N humanoids stepped together with ``mujoco.rollout`` - arrays in, arrays out.

Each control step is one call of a persistent ``mujoco.rollout.Rollout`` (its thread pool lives as
long as the simulator): initial states (N, nstate) (``mjSTATE_FULLPHYSICS``), controls
(N, 15, nu + nv) under the control spec ``mjSTATE_CTRL | mjSTATE_QFRC_APPLIED`` - the PD targets and
the residual root force/torque repeated for the 15 substeps, so they are held in C - and an explicit
zero warm start. Input and output buffers are allocated once and reused; shape checks happen in
Python once per call and rollout's own checks are skipped.

The result is bit-identical to ``HumanoidSim`` for the same inputs (same state layout, same
composition of reset states, same target clamping, cold solver start at each control step).

Threads: ``nthread=1`` steps on the calling thread; ``nthread=k > 1`` uses a pool of k threads,
each with its own ``MjData`` (as rollout requires). ``None`` means ``min(n, os.cpu_count())``.

If MuJoCo meets a bad state (NaN/inf) in one environment, rollout stops that environment for the rest of
the control step and MuJoCo resets its data; ``diverged`` flags it (its time no longer advances with the
others) and ``fell`` reports it.
"""

from __future__ import annotations

import os
from typing import Sequence

import mujoco
import mujoco.rollout
import numpy as np
import torch

from kinpoly.errors import KinpolyError
from kinpoly.humanoid.fk import forward_kinematics, rest_qpos
from kinpoly.humanoid.mjcf import HumanoidConfig, SceneObject
from kinpoly.humanoid.skeleton import NQ, NV
from kinpoly.sim.simulator import (
    CONTROL_DT,
    CONTROL_SPEC,
    CONTROL_SUBSTEPS,
    FALL_PELVIS_HEIGHT,
    FALL_THRESHOLD,
    NU,
    STATE_SPEC,
    Contacts,
    build_sim_model,
    compose_state,
    contacts_from_data,
    fall_mask,
    make_layout,
    penetration_by_body_from_data,
)


class BatchedHumanoidSim:
    """``n`` independent copies of the humanoid + scene, stepped per 30 Hz control step in parallel."""

    def __init__(self, n: int, objects: Sequence[SceneObject] = (), nthread: int | None = None,
                 config: HumanoidConfig | None = None, chunk_size: int | None = None):
        if int(n) < 1:
            raise KinpolyError(f"need at least one environment, got n={n}")
        self.n = int(n)
        self.model, self.config = build_sim_model(objects, config)
        self.layout = make_layout(self.model, self.config.objects)
        if nthread is None:
            nthread = min(self.n, os.cpu_count() or 1)
        if int(nthread) < 1:
            raise KinpolyError(f"nthread must be >= 1, got {nthread}")
        self.nthread = int(nthread)
        pool = 0 if self.nthread == 1 else self.nthread  # 0: rollout runs on the calling thread
        self._rollout = mujoco.rollout.Rollout(nthread=pool)
        self._datas = [mujoco.MjData(self.model) for _ in range(self.nthread)]
        self._models = [self.model] * self.n
        if chunk_size is None:
            # contiguous chunks, a few per thread: few hand-offs, still balanced when envs differ in cost
            chunk_size = max(1, self.n // (8 * self.nthread)) if self.nthread > 1 else self.n
        self.chunk_size = int(chunk_size)
        nstate, nctrl = self.layout.nstate, int(mujoco.mj_stateSize(self.model, CONTROL_SPEC))
        self.ctrl_low = np.array(self.model.actuator_ctrlrange[:, 0], dtype=np.float64)
        self.ctrl_high = np.array(self.model.actuator_ctrlrange[:, 1], dtype=np.float64)
        self._state = np.zeros((self.n, nstate))
        self._out = np.zeros((self.n, CONTROL_SUBSTEPS, nstate))
        self._control = np.zeros((self.n, CONTROL_SUBSTEPS, nctrl))
        self._warmstart = np.zeros((self.n, self.layout.nv))
        self._targets = np.zeros((self.n, NU))
        self._expected_time = np.zeros(self.n)
        self._diverged = np.zeros(self.n, dtype=bool)
        self._scratch = mujoco.MjData(self.model)
        # slices of the FULLPHYSICS vector: time, qpos, qvel
        nq, nv = self.layout.nq, self.layout.nv
        self._q = slice(1, 1 + nq)
        self._v = slice(1 + nq, 1 + nq + nv)
        self.reset(np.broadcast_to(rest_qpos(), (self.n, NQ)))

    def close(self) -> None:
        """Stop the thread pool (also done when the object is garbage collected)."""
        if self._rollout is not None:
            self._rollout.close()
            self._rollout = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- state --------------------------------------------------------------------------------------

    def reset(self, qpos, qvel=None, object_states=None) -> None:
        """Set all environments: ``qpos`` (N, 76), ``qvel`` (N, 75) (default zeros), time 0; objects as
        in ``kinpoly.sim.simulator.compose_state``."""
        q = np.asarray(qpos, dtype=np.float64)
        if q.shape != (self.n, NQ):
            raise KinpolyError(f"qpos must have shape ({self.n}, {NQ}), got {q.shape}")
        if qvel is not None and np.shape(qvel) != (self.n, NV):
            raise KinpolyError(f"qvel must have shape ({self.n}, {NV}), got {np.shape(qvel)}")
        self.set_state(compose_state(self.layout, self.model, q, qvel, object_states))
        self._object_start = self.object_positions()

    def get_state(self) -> np.ndarray:
        """(N, nstate) ``mjSTATE_FULLPHYSICS`` state vectors (a copy)."""
        return self._state.copy()

    def set_state(self, state) -> None:
        """Set all environments from (N, nstate) state vectors (e.g. ``HumanoidSim.get_state`` rows)."""
        s = np.asarray(state, dtype=np.float64)
        if s.shape != self._state.shape:
            raise KinpolyError(f"state must have shape {self._state.shape}, got {s.shape}")
        self._state[:] = s
        self._expected_time[:] = s[:, 0]
        self._diverged[:] = False

    # -- stepping -----------------------------------------------------------------------------------

    def step(self, targets, residual=None) -> tuple[np.ndarray, np.ndarray]:
        """One control step of all environments: PD ``targets`` (N, 69) (clamped to the actuator ranges)
        and the optional root ``residual`` (N, 6) held for 15 physics steps; returns qpos (N, 76) and
        qvel (N, 75)."""
        if self._rollout is None:
            raise KinpolyError("the batched simulator was closed")
        t = np.asarray(targets, dtype=np.float64)
        if t.shape != (self.n, NU):
            raise KinpolyError(f"targets must have shape ({self.n}, {NU}), got {t.shape}")
        np.clip(t, self.ctrl_low, self.ctrl_high, out=self._targets)
        c = self._control
        c[:, :, :NU] = self._targets[:, None, :]
        if residual is None:
            c[:, :, NU:NU + 6] = 0.0
        else:
            r = np.asarray(residual, dtype=np.float64)
            if r.shape != (self.n, 6):
                raise KinpolyError(f"residual must have shape ({self.n}, 6), got {r.shape}")
            c[:, :, NU:NU + 6] = r[:, None, :]
        self._rollout.rollout(
            self._models, self._datas, self._state, c, control_spec=CONTROL_SPEC, skip_checks=True,
            nstep=CONTROL_SUBSTEPS, initial_warmstart=self._warmstart, state=self._out,
            chunk_size=self.chunk_size,
        )
        self._state[:] = self._out[:, -1, :]
        self._expected_time += CONTROL_DT
        bad = np.abs(self._state[:, 0] - self._expected_time) > 1e-6 * CONTROL_DT
        if np.any(bad):
            self._diverged |= bad
            self._expected_time[bad] = self._state[bad, 0]
        return self.qpos, self.qvel

    # -- read-back ----------------------------------------------------------------------------------

    @property
    def time(self) -> np.ndarray:
        return self._state[:, 0].copy()

    @property
    def qpos(self) -> np.ndarray:
        """Humanoid qpos (N, 76)."""
        return self._state[:, self._q][:, :NQ].copy()

    @property
    def qvel(self) -> np.ndarray:
        """Humanoid qvel (N, 75)."""
        return self._state[:, self._v][:, :NV].copy()

    @property
    def full_qpos(self) -> np.ndarray:
        """qpos of the whole model (N, nq): humanoid, then the free objects."""
        return self._state[:, self._q].copy()

    @property
    def diverged(self) -> np.ndarray:
        """(N,) bool: MuJoCo hit a bad state in that environment since its last reset."""
        return self._diverged.copy()

    def body_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions (N, 24, 3) and quaternions wxyz (N, 24, 4) of the humanoid bodies, by batched
        torch forward kinematics (equal to MuJoCo's ``xpos``/``xquat`` to ~1e-15)."""
        pos, quat = forward_kinematics(torch.from_numpy(self.qpos))
        return pos.numpy(), quat.numpy()

    def body_positions(self) -> np.ndarray:
        """World positions (N, 24, 3) of the humanoid bodies (= joints), MuJoCo order."""
        return self.body_transforms()[0]

    def object_positions(self) -> np.ndarray:
        """World positions (N, n_obj, 3) of the scene objects' frames."""
        out = np.zeros((self.n, len(self.layout.objects), 3))
        for i, adr in enumerate(self.layout.object_qpos_adr):
            if adr is None:
                out[:, i] = self.model.body_pos[self.layout.object_body_ids[i]]
            else:
                out[:, i] = self._state[:, 1 + adr:1 + adr + 3]
        return out

    def object_quaternions(self) -> np.ndarray:
        """World orientations (N, n_obj, 4) wxyz of the scene objects."""
        out = np.zeros((self.n, len(self.layout.objects), 4))
        for i, adr in enumerate(self.layout.object_qpos_adr):
            if adr is None:
                out[:, i] = self.model.body_quat[self.layout.object_body_ids[i]]
            else:
                out[:, i] = self._state[:, 1 + adr + 3:1 + adr + 7]
        return out

    def object_displacement(self) -> np.ndarray:
        """(N, n_obj) distance (m) each object moved since the last ``reset``."""
        return np.linalg.norm(self.object_positions() - self._object_start, axis=-1)

    def _load(self, i: int) -> mujoco.MjData:
        d = self._scratch
        mujoco.mj_setState(self.model, d, self._state[i], STATE_SPEC)
        mujoco.mj_fwdPosition(self.model, d)
        return d

    def contacts(self, i: int) -> Contacts:
        """Contacts of environment ``i`` at its current state (one collision pass on a scratch MjData)."""
        return contacts_from_data(self.layout, self._load(i))

    def penetration(self) -> np.ndarray:
        """(N,) deepest humanoid-scene penetration (m) of each environment (a collision pass each)."""
        return np.array([penetration_by_body_from_data(self.layout, self._load(i)).max()
                         for i in range(self.n)])

    def fell(self, reference_qpos=None, threshold: float = FALL_THRESHOLD,
             min_pelvis_height: float = FALL_PELVIS_HEIGHT) -> np.ndarray:
        """(N,) bool, as ``HumanoidSim.fell``; ``reference_qpos`` is (N, 76) or (76,)."""
        ref = None
        if reference_qpos is not None:
            ref = np.asarray(reference_qpos, dtype=np.float64)
            if ref.shape not in ((NQ,), (self.n, NQ)):
                raise KinpolyError(f"reference_qpos must be ({NQ},) or ({self.n}, {NQ}), got {ref.shape}")
        return fall_mask(self.qpos, self.qvel, self._diverged, ref, threshold, min_pelvis_height)
