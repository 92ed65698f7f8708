"""Test time (paper Sec. 3.3): from a head-mounted camera trajectory and the object of interest to the
wearer's simulated, physically plausible motion.

The closed loop, one frame at a time and causal:

1. ``pi_init`` reads the first ``K`` input frames (camera pose, detected object pose; ``K`` = the
   policy's ``init_frames``, 1 s by default) and estimates the first pose; the simulated humanoid starts
   there at rest, the object at its first detected pose (``object_placement="first"``) or, ours and the
   default, at the distance-weighted average of the detections so far (``scene.tracking``), where it is
   put again every frame, the average updated, until a humanoid body first touches it: the first
   detection, taken farthest away, is 6.8-13.0 cm off on EGO12/val (medians by action), the average
   3.0-5.6 cm when the wearer arrives (``benchmarks/object_placement.py``). Ours, on by default (``EstimateConfig.start``,
   ``scene.camera.place_start``): that pose is first moved, keeping its joints and orientation, so that its
   head camera is above the first input camera and its lowest geom on the floor. The shipped ``pi_init``s
   put their head camera 6-25 cm from the input camera and sit-downs' feet 12-17 cm in the air (medians
   per action on the training split, ``benchmarks/start_pose.py``); the simulation then starts with a
   drop, or with the feet in the floor. ``"pi_init"`` keeps the paper's start.
2. For each next frame, ``pi_step`` reads ``T_AC`` of the *simulated* pose (dynamics-regulated; with
   ``regulated=False`` its own kinematic pose - the ablation "SL + controller as post-processing"), the
   next camera and object pose, and ``T_finite`` turns its mean action into the next kinematic pose.
   The object pose it reads is the detection (``object_input="detection"``, the paper's) or, ours and the
   default, for a chair, step box or obstacle the same running average (a push box's detection as it is:
   it moves). Ours, on by default (``EstimateConfig.root_momentum``, ``DEFAULT_ROOT_MOMENTUM``): the
   target root's horizontal step is half ``T_finite``'s and half the simulated root's own velocity
   (``kin.integrate.keep_root_momentum``), so the controller is not asked to change the body's momentum
   within one frame wherever pi_step's velocity differs from it (the residual force that does it fell
   from 707 to 413 N on EGO4/test with the policy fine-tuned so; docs/RESULTS.md, *A target that keeps
   the body's momentum*); 0 is the paper's target.
3. The controller (the learned UHC, or the model-based teacher) drives the simulated humanoid towards
   that pose for one 1/30 s control step; the object moves as the physics says. Ours, on by default
   (``EstimateConfig.residual_down``, ``sim.simulator.DEFAULT_RESIDUAL_DOWN``): the controller's residual
   root force may hold the body up but not press it down (``residual_cap`` also caps its size).
4. Fail-safe (EgoPose's, as the paper evaluates): when the mean joint-position distance between the
   simulated and the kinematic pose exceeds ``failsafe_m``, or the simulated pelvis drops below
   ``fall_height`` (with ``regulated`` the kinematic pose follows the simulated one, so a fall alone would
   not separate them), the simulation is reset to the kinematic pose (velocity from the last two
   kinematic poses); resets are counted and their frames listed.
5. Retries (ours, off by default: ``EstimateConfig.retries``): the loop is chaotic - a 1 mm change of
   the start turns a reset into a success or back - so before a fail-safe reset it can go back up to
   ``retry_window`` frames (the simulator's full state, the GRU state and the recorded frames kept per
   frame) and simulate them again with N(0, ``retry_noise``) rad on the kinematic targets' joint angles,
   up to ``retries`` times per failure; only then does it reset. The output is still one continuous
   simulation; a streaming caller gets each frame ``retry_window`` frames late (:attr:`frames_final`).
6. The simulation's frame (ours: ``EstimateConfig.sim_heading``): the world's heading is arbitrary and
   the physics does not depend on it, but a learned controller does (the paper's observation has
   world-frame terms and the motion clips it learns from mostly face one way). So the loop simulates in
   a frame turned about the vertical through the first camera position, so that the first camera
   frame heads ``sim_heading`` degrees there; inputs are turned into that frame as they arrive and
   :meth:`StreamingEstimator.finish` turns the result back into the input's world. ``None``: the
   input's own world frame (the paper's loop).

The per-frame calls of steps 2 and 3 run by default on their numpy mirrors (``kin.fast``, ``uhc.fast``:
the same formulas on one frame, without torch's per-call overhead; MuJoCo's kinematics for the
kinematic pose's body positions); ``EstimateConfig(fast=False)`` runs the torch reference modules.
The two agree to float32 rounding per call and, on the demo sequence, to 5e-5 with the same resets
(``tests/test_fastpath.py``); a simulation that runs long without a reset amplifies such differences
chaotically on either path, as it does a 1e-7 perturbation of the torch path itself.

``StreamingEstimator`` is the loop with one ``push`` per camera frame (it returns the frames it could
finish: none until ``K`` frames have arrived, then every frame up to the newest); ``estimate`` runs it
over whole arrays (``stream`` does that for any streaming estimator: the EgoPose baseline,
``kinpoly.baselines.egopose``, subclasses it with another policy and keeps the control and the
fail-safe). ``kinematic_result`` wraps a kinematic-only estimate (no physics) so that
``result_metrics`` judges it too. Results are written as AMASS-style npz (``EstimateResult.save``).
"""

from __future__ import annotations

import copy
import json
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import torch

from kinpoly.errors import KinpolyError
from kinpoly.geometry.fast import YawFrame
from kinpoly.humanoid.fk import forward_kinematics
from kinpoly.kin import fast as kin_fast
from kinpoly.kin.context import DT, context, object_static
from kinpoly.kin.integrate import keep_root_momentum, t_finite
from kinpoly.kin.networks import InitPolicy, StepEnsemble, StepPolicy
from kinpoly.metrics import accel_error_mm, mpjpe_mm, root_error, sequence_metrics
from kinpoly.motion.amass import qpos_to_smpl_pose
from kinpoly.motion.clip import MotionClip, forward_differences
from kinpoly.motion.fileio import atomic_save_npz
from kinpoly.scene.camera import DEFAULT_START, check_start, head_camera_pose, place_start
from kinpoly.scene.objects import make_object
from kinpoly.scene.sequence import EgoSequence
from kinpoly.scene.tracking import (DEFAULT_OBJECT_INPUT, DEFAULT_OBJECT_PLACEMENT, DISTANCE_SCALE, OBJECT_INPUTS,
                                    OBJECT_PLACEMENTS, STAYS_PUT, DetectionAverage, check_choice)
from kinpoly.sim.replay import kinematic_replay
from kinpoly.sim.simulator import (DEFAULT_CONTACT_MARGIN, DEFAULT_RESIDUAL_DOWN, FALL_PELVIS_HEIGHT, HumanoidSim,
                                  check_residual_limit, contact_physics, limit_residual)
from kinpoly.uhc import fast as uhc_fast
from kinpoly.uhc.evaluate import control
from kinpoly.uhc.expert import ComputedTorqueExpert
from kinpoly.threads import one_blas_thread
from kinpoly.uhc.validate import interaction_outcome

_IDENTITY_POSE = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])


#: ours, the loop's default since 2026-12-24 (stop 42): the target root's horizontal step is half pi_step's,
#: half the simulated body's own velocity (``kin.integrate.keep_root_momentum``; 0: the paper's target)
DEFAULT_ROOT_MOMENTUM = 0.5


@dataclass(frozen=True)
class EstimateConfig:
    regulated: bool = True  # pi_step reads the simulated pose (the paper); False: its own kinematic pose
    failsafe_m: float = 0.5  # mean joint distance (m) between simulated and kinematic pose that resets
    fall_height: float = FALL_PELVIS_HEIGHT  # a simulated pelvis below this (m) is a fall: it resets too
    fast: bool = True  # per-frame calls by the numpy mirrors (kin.fast, uhc.fast); False: the torch modules
    start_jitter: float = 0.0  # the simulated start perturbed: root position N(0, s) m per axis, joints N(0, s) rad
    seed: int = 0  # of that perturbation and of the retries' noise
    retries: int = 0  # ours: re-simulations of the last frames tried before a fail-safe reset (0: the paper's loop)
    retry_window: int = 30  # frames a retry goes back (1 s; chosen on training sequences); also the final frames' lag
    retry_noise: float = 0.01  # rad: N(0, s) on the kinematic targets' joint angles in a retry's frames
    sim_heading: float | None = None  # ours: degrees the first camera frame heads in the simulation's frame
    start: str = DEFAULT_START  # ours: where the first pose is placed (scene.camera.place_start; "pi_init": the paper)
    residual_cap: float | None = None  # ours: the residual root force's size capped at this (N), its torque's (N m)
    residual_down: float | None = DEFAULT_RESIDUAL_DOWN  # ours: N the residual may push the pelvis down (None: any)
    object_placement: str = DEFAULT_OBJECT_PLACEMENT  # ours: the simulated object until first touched (scene.tracking)
    object_input: str = DEFAULT_OBJECT_INPUT  # ours: the object pose pi_step reads (scene.tracking)
    object_distance_scale: float = DISTANCE_SCALE  # ours: the average's distance weights (m; inf: uniform)
    root_momentum: float = DEFAULT_ROOT_MOMENTUM  # ours: share of the simulated root's own horizontal velocity in the target's step
    floor_contact_time: float | None = None  # ours: the floor's contact time constant (s); None: the model's (20 ms)
    contact_margin: float = DEFAULT_CONTACT_MARGIN  # ours: m outside the body's geoms where its contacts start

    def __post_init__(self):
        if self.retries < 0 or self.retry_window < 1 or not self.retry_noise >= 0:
            raise KinpolyError(f"retries must be >= 0, retry_window >= 1 and retry_noise >= 0, got "
                               f"{self.retries}, {self.retry_window} and {self.retry_noise}")
        check_residual_limit(self.residual_cap, "residual_cap")
        check_residual_limit(self.residual_down, "residual_down")
        if self.sim_heading is not None and not np.isfinite(self.sim_heading):
            raise KinpolyError(f"sim_heading must be a finite number of degrees or None, got {self.sim_heading}")
        check_choice("object_placement", self.object_placement, OBJECT_PLACEMENTS)
        check_choice("object_input", self.object_input, OBJECT_INPUTS)
        DetectionAverage(self.object_distance_scale)  # (a clear error for a scale that is not > 0)
        if not 0.0 <= self.root_momentum <= 1.0:
            raise KinpolyError(f"root_momentum must be in [0, 1], got {self.root_momentum}")
        check_start(self.start)
        contact_physics(self.floor_contact_time, self.contact_margin)  # (a clear error for a bad time or margin)


@dataclass
class EstimateResult:
    """Per frame: simulated qpos (T, 76), kinematic qpos (T, 76), the object's simulated pose (T, 7) and
    which humanoid bodies touch it (T, 24) (None without an object); the fail-safe resets' frames; and
    the size of the residual root force (N) and torque (N m) the controller applied in the step that made
    each frame (T,) and the force's vertical component (N, up positive), 0 at the first frame (ours; None
    for a kinematic result: no physics)."""

    sim_qpos: np.ndarray
    kin_qpos: np.ndarray
    object_class: str | None = None
    object_size: tuple | None = None
    object_pose: np.ndarray | None = None
    object_contact: np.ndarray | None = None
    resets: list[int] = field(default_factory=list)
    seconds: float = 0.0  # wall time of the loop
    retried: list[int] = field(default_factory=list)  # frames where a would-be reset sent the loop back (retries)
    residual_force: np.ndarray | None = None  # (T,) N
    residual_torque: np.ndarray | None = None  # (T,) N m
    residual_vertical: np.ndarray | None = None  # (T,) N, + up (the world z of the force)

    @property
    def num_frames(self) -> int:
        return len(self.sim_qpos)

    def scene_object(self):
        """The object as a simulator ``SceneObject`` at its first-frame pose (None without an object)."""
        return None if self.object_pose is None else _scene_object(self.object_class, self.object_pose[0],
                                                                     self.object_size)

    @property
    def fps(self) -> float:
        return self.num_frames / self.seconds if self.seconds > 0 else float("nan")

    def save(self, path) -> None:
        """AMASS-style npz of the simulated motion (``poses`` (T, 72) axis-angle, ``trans`` (T, 3),
        ``mocap_framerate``, ``gender`` neutral, ``betas`` zeros: the mean shape) plus ``kin_poses``/
        ``kin_trans`` (the kinematic policy's motion), ``sim_qpos``/``kin_qpos`` (our qpos), the object's
        pose and contacts, and ``meta`` (JSON: resets, retries, object class, frames). Written atomically."""
        poses, trans = qpos_to_smpl_pose(self.sim_qpos)
        kin_poses, kin_trans = qpos_to_smpl_pose(self.kin_qpos)
        arrays = {"poses": poses.reshape(len(poses), 72), "trans": trans, "mocap_framerate": np.float64(1.0 / DT),
                  "gender": np.str_("neutral"), "betas": np.zeros(10), "surface_model_type": np.str_("smpl"),
                  "kin_poses": kin_poses.reshape(len(kin_poses), 72), "kin_trans": kin_trans,
                  "sim_qpos": self.sim_qpos, "kin_qpos": self.kin_qpos}
        if self.object_pose is not None:
            arrays.update(object_pose=self.object_pose, object_contact=self.object_contact)
        if self.residual_force is not None:
            arrays.update(residual_force=self.residual_force, residual_torque=self.residual_torque,
                          residual_vertical=self.residual_vertical)
        meta = {"format": "kinpoly-estimate", "frames": self.num_frames, "resets": self.resets,
                "retried": self.retried, "object_class": self.object_class}
        atomic_save_npz(path, **arrays, meta=np.str_(json.dumps(meta)))


class _TorchPath:
    """The loop's controller-side calls by the reference modules (torch, batch of one): the target
    velocity, the target's FK and the control step."""

    @staticmethod
    def controller(controller):
        """What :meth:`control` takes for a controller: the controller itself."""
        return controller

    def start(self, sim: HumanoidSim) -> None:
        """Ready for a new simulation (nothing to prepare here)."""

    @staticmethod
    def velocity(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        """The humanoid velocity (75,) that moves ``q0`` to ``q1`` in one frame."""
        return forward_differences(np.stack([q0, q1]), DT)[0]

    @staticmethod
    def fk(qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Body positions (24, 3) and quaternions (24, 4) of a pose (76,)."""
        pos, quat = forward_kinematics(torch.as_tensor(qpos[None]))
        return pos[0].numpy(), quat[0].numpy()

    @staticmethod
    def control(controller, q_sim, qvel, q_kin, target_vel, sim_fk, kin_fk, scene_qpos
                ) -> tuple[np.ndarray, np.ndarray]:
        """PD targets (69,) and residual (6,): ``uhc.evaluate.control``."""
        fk = lambda x: (torch.as_tensor(x[0][None]), torch.as_tensor(x[1][None]))  # noqa: E731
        return control(controller, q_sim, qvel, q_kin, target_vel, fk(sim_fk), fk(kin_fk), scene_qpos)


class _FastPath:
    """The same calls by their numpy mirrors (``kin.fast``, ``uhc.fast``), FK by MuJoCo's kinematics."""

    @staticmethod
    def controller(controller):
        """The teacher itself or the numpy mirror of a learned policy's mean (``uhc.fast.controller_mean``)."""
        return uhc_fast.controller_mean(controller)

    def start(self, sim: HumanoidSim) -> None:
        """FK of the targets by MuJoCo's kinematics on a scratch copy of the simulation's model."""
        self.fk = uhc_fast.BodyKinematics(sim.model, sim.layout.humanoid_body_ids)

    @staticmethod
    def velocity(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        return kin_fast.forward_difference(q0, q1, DT)

    @staticmethod
    def control(controller, q_sim, qvel, q_kin, target_vel, sim_fk, kin_fk, scene_qpos
                ) -> tuple[np.ndarray, np.ndarray]:
        return uhc_fast.control(controller, q_sim, qvel, q_kin, target_vel, sim_fk, kin_fk, scene_qpos)


class StreamingEstimator:
    """The closed loop of the module docstring, fed one camera frame at a time. Its per-frame lists
    (``sim_qpos``, ``kin_qpos``, ``object_pose``) are in the simulation's frame (``config.sim_heading``;
    :meth:`to_world` turns them back); :meth:`finish` returns the result in the input's world."""

    def __init__(self, init_policy: InitPolicy, step_policy: StepPolicy | StepEnsemble, controller,
                 object_class: str | None = None, object_size=None, config: EstimateConfig = EstimateConfig(),
                 path=None):
        self.init_policy, self.step_policy, self.controller = init_policy.eval(), step_policy.eval(), controller
        self.config = config
        self.object_class, self.object_size = object_class, object_size
        self._object_static = np.asarray(object_static(object_class, object_size if object_class else None))
        self._static = torch.as_tensor(self._object_static[None], dtype=torch.float32)
        # the per-frame calls (``path``: ours, for training, e.g. ``loop_labels``' labelling ones)
        self._path = path or (_FastPath() if config.fast else _TorchPath())
        self._controller = self._path.controller(controller)  # what the path's control step takes
        # pi_step's numpy mirror (a StepPolicy's or StepEnsemble's only: another policy runs as it is)
        self._step_mean = kin_fast.step_mean(self.step_policy) if config.fast else None
        self._camera: list[np.ndarray] = []
        self._object: list[np.ndarray] = []
        self._average = DetectionAverage(config.object_distance_scale)
        self._object_average: list[np.ndarray] = []  # per frame: the average of the detections up to it
        self._touched: int | None = None  # the first frame a humanoid body touched the object
        self._placed_from = 0  # the newest detection the start could use (set by _start: pi_init's frames)
        self.sim: HumanoidSim | None = None
        self._hidden = None
        self.sim_qpos: list[np.ndarray] = []
        self.kin_qpos: list[np.ndarray] = []
        self.object_pose: list[np.ndarray] = []
        self.object_contact: list[np.ndarray] = []
        self.residual: list[tuple] = []  # (|force| N, |torque| N m, vertical force N) of each frame's step
        self.resets: list[int] = []
        self.retried: list[int] = []
        self._snapshots: deque = deque(maxlen=config.retry_window)
        self._failure: tuple[int, int] | None = None  # (frame, attempts) of the failure being retried
        self.frame: YawFrame | None = None  # world -> the simulation's frame, set by the first camera pose
        self.seconds = 0.0

    @property
    def frames_done(self) -> int:
        return len(self.sim_qpos)

    @property
    def frames_final(self) -> int:
        """Frames no retry can change any more: all done ones without retries, else all but the last
        ``retry_window``."""
        if not self.config.retries:
            return self.frames_done
        return max(0, self.frames_done - self.config.retry_window)

    def push(self, camera_pose, object_pose=None) -> int:
        """Add one input frame (camera pose (7,) = position + wxyz quaternion, world, z up; the detected
        object pose (7,) when there is an object). Returns how many frames are finished now (with
        ``retries``, :attr:`frames_final`: the newest ``retry_window`` may still be simulated again)."""
        cam = np.asarray(camera_pose, dtype=np.float64).reshape(-1)
        if cam.shape != (7,) or not np.all(np.isfinite(cam)):
            raise KinpolyError(f"a camera pose must be 7 finite numbers (x y z qw qx qy qz), got {cam.shape}")
        if self.object_class and object_pose is None:
            raise KinpolyError(f"the scene has a {self.object_class}: each frame needs its detected pose")
        obj = _IDENTITY_POSE if object_pose is None else np.array(object_pose, dtype=np.float64).reshape(7)
        if self.config.sim_heading is not None:
            if self.frame is None:
                self.frame = YawFrame.heading(cam, self.config.sim_heading)
            cam = self.frame.to_frame(cam)
            obj = obj if object_pose is None else self.frame.to_frame(obj)
        self._camera.append(cam)
        self._object.append(obj)
        if self.object_class:
            self._average.add(obj, cam)
            self._object_average.append(self._average.pose)
        start = time.perf_counter()
        with one_blas_thread():  # the same rounding on any machine (kinpoly.threads)
            if self.sim is None and len(self._camera) >= self.init_policy.frames:
                self._start()
            if self.sim is not None:
                while self.frames_done < len(self._camera):
                    self._step()
        self.seconds += time.perf_counter() - start
        return self.frames_final

    def finish(self) -> EstimateResult:
        """Finish every frame pushed so far (a sequence shorter than ``K`` frames starts from what there
        is) and return the result."""
        if not self._camera:
            raise KinpolyError("no camera frames were given")
        start = time.perf_counter()
        with one_blas_thread():
            if self.sim is None:
                self._start()
            while self.frames_done < len(self._camera):
                self._step()
        self.seconds += time.perf_counter() - start
        has_obj = bool(self.object_class)
        return EstimateResult(self.to_world(self.sim_qpos), self.to_world(self.kin_qpos), self.object_class,
                              self.object_size if has_obj else None,
                              self.to_world(self.object_pose) if has_obj else None,
                              np.array(self.object_contact) if has_obj else None, list(self.resets), self.seconds,
                              list(self.retried), *np.array(self.residual, dtype=np.float64).reshape(-1, 3).T)

    def to_world(self, poses) -> np.ndarray:
        """Poses (..., 7) or qpos (..., 76) of the simulation's frame (e.g. ``est.sim_qpos[:n]`` while
        streaming) in the input's world: turned back when ``config.sim_heading`` is set, else as they are."""
        return np.array(poses, dtype=np.float64) if self.frame is None else self.frame.to_world(poses)

    # -- the loop ---------------------------------------------------------------------------------
    def _first_pose(self) -> np.ndarray:
        """The first pose (76,): ``pi_init`` on the frames pushed so far."""
        cams = torch.as_tensor(np.array(self._camera)[None], dtype=torch.float32)
        objs = torch.as_tensor(np.array(self._object)[None], dtype=torch.float32)
        return self.init_policy.qpos(cams, objs, self._static, DT)[0].double().numpy()

    def _next_target(self, t: int) -> np.ndarray:
        """The kinematic pose (76,) of frame ``t + 1``: ``T_finite`` of ``pi_step``'s mean action on
        ``T_AC`` of the simulated pose (``regulated``) or of its own kinematic pose of frame ``t``.
        (A subclass with another policy overrides this; the control and the fail-safe stay. Its
        ``self._hidden`` starts as ``step_policy.initial_hidden(1)``.)"""
        if not self.config.regulated:
            return self._target_from(self.kin_qpos[-1], t)
        q_sim = self.sim.qpos
        return keep_root_momentum(self._target_from(q_sim, t), q_sim, self.sim.qvel, self.config.root_momentum)

    def _target_from(self, q_in: np.ndarray, t: int) -> np.ndarray:
        """``T_finite`` of ``pi_step``'s mean action on ``T_AC`` of the pose ``q_in`` (76,) at frame ``t``."""
        if self._step_mean is not None:
            q = q_in.astype(np.float32).astype(np.float64)  # the pose pi_step reads, as on the torch path
            c = kin_fast.context(q, self._camera[t], self._camera[t + 1], self._object_input(t + 1),
                                 self._object_static, DT)
            action, self._hidden = self._step_mean(c, self._hidden)
            return kin_fast.t_finite(q, action, DT)
        q = torch.as_tensor(q_in[None], dtype=torch.float32)
        cam = torch.as_tensor(np.array(self._camera[t:t + 2]), dtype=torch.float32)
        obj = torch.as_tensor(self._object_input(t + 1)[None], dtype=torch.float32)
        c = context(q, cam[:1], cam[1:], obj, self._static, DT)
        action, self._hidden = self.step_policy.mean(c, self._hidden)
        return t_finite(q.double(), action.double(), DT)[0].numpy()

    @torch.no_grad()
    def _start(self) -> None:
        q0 = place_start(self._first_pose(), self._camera[0], self.config.start)
        objects = ()
        self._placed_from = len(self._camera) - 1  # the detections the start may use (pi_init's)
        if self.object_class:
            objects = (_scene_object(self.object_class, self._object_placement(0), self.object_size),)
        if isinstance(self.controller, ComputedTorqueExpert):  # plan with the object, the loop's limit and margin
            self.controller = self._controller = self.controller.planning(objects, self.config.residual_down,
                                                                          self.config.contact_margin)
        self.sim = HumanoidSim(objects=objects, config=contact_physics(self.config.floor_contact_time,
                                                                           self.config.contact_margin))
        q_start = start_perturbed(q0, self.config.start_jitter, self.config.seed)
        self.sim.reset(q_start)
        self._path.start(self.sim)
        fast_step = self._step_mean
        self._hidden = self.step_policy.initial_hidden(1) if fast_step is None else fast_step.initial_hidden()
        self._record(q_start, q0)

    @torch.no_grad()
    def _step(self) -> None:
        t = self.frames_done - 1  # the newest finished frame; this step makes t + 1
        if self.config.retries:
            self._snapshots.append((self.frames_done, self.sim.get_state(), copy.deepcopy(self._hidden)))
        path, sim = self._path, self.sim
        if self.object_class and self.config.object_placement == "average" and self._touched is None:
            sim.place_object(0, self._object_placement(t + 1))
        q_sim, q_kin_prev = sim.qpos, self.kin_qpos[-1]
        q_kin = self._retry_noise(self._next_target(t), t + 1)
        target_vel = path.velocity(q_kin_prev, q_kin)
        kin_fk = path.fk(q_kin)
        sim_fk = (sim.body_positions(), sim.body_quaternions())  # MuJoCo's own, of the current state
        pd, residual = path.control(self._controller, q_sim, sim.qvel, q_kin, target_vel, sim_fk, kin_fk,
                                    sim.scene_qpos)
        residual = limit_residual(residual, self.config.residual_cap, self.config.residual_down)
        sim.step(pd, residual)
        q_next = sim.qpos
        distance = np.linalg.norm(sim.body_positions() - kin_fk[0], axis=-1).mean()
        fallen = q_next[2] < self.config.fall_height
        if sim.diverged or fallen or not distance <= self.config.failsafe_m:
            if self._go_back(t + 1):
                return
            self.resets.append(t + 1)
            sim.reset(q_kin, target_vel, object_states=_object_states(sim))
            self._snapshots.clear()  # a retry never goes back across a reset
            q_next = sim.qpos
        self._record(q_next, q_kin, residual)

    # -- retries (ours) -----------------------------------------------------------------------------
    def _go_back(self, frame: int) -> bool:
        """Before a fail-safe reset at ``frame``: return to the oldest kept snapshot (up to
        ``retry_window`` frames back) and drop the frames after it, unless this failure (a failure within
        ``retry_window`` frames of the one retried last) has had its ``retries`` already. True when it
        went back; the frames are then simulated again with :meth:`_retry_noise` on their targets."""
        if not self.config.retries or not self._snapshots:
            return False
        if self._failure is not None and frame <= self._failure[0] + self.config.retry_window:
            attempts = self._failure[1] + 1
        else:
            attempts = 1
        if attempts > self.config.retries:
            self._failure = None
            return False
        self._failure = (max(frame, self._failure[0]) if attempts > 1 else frame, attempts)
        self.retried.append(frame)
        done, state, hidden = self._snapshots[0]
        self._snapshots.clear()
        self.sim.set_state(state)
        self._hidden = hidden
        for frames in (self.sim_qpos, self.kin_qpos, self.object_pose, self.object_contact, self.residual):
            del frames[done:]  # (no reset among them: a reset clears the snapshots)
        if self._touched is not None and self._touched >= done:
            self._touched = None
        return True

    def _object_input(self, frame: int) -> np.ndarray:
        """The object pose the policy reads for ``frame`` (config ``object_input``): its detection, or
        for an object that stays put (``scene.tracking.STAYS_PUT``) the average of the detections up to
        it (never fewer than the start used)."""
        if self.config.object_input == "average" and self.object_class in STAYS_PUT:
            return self._average_at(frame)
        return self._object[frame]

    def _object_placement(self, frame: int) -> np.ndarray:
        """Where the simulated object goes at ``frame`` (config ``object_placement``): the first detection,
        or the average of the detections up to this frame (never fewer than the start used)."""
        if self.config.object_placement == "first":
            return self._object[0]
        return self._average_at(frame)

    def _average_at(self, frame: int) -> np.ndarray:
        """The average of the detections up to ``frame``, never of fewer than the start used."""
        return self._object_average[max(frame, self._placed_from)]

    def _retry_noise(self, q_kin: np.ndarray, frame: int) -> np.ndarray:
        """The kinematic target of ``frame``, with N(0, ``retry_noise``) on its joint angles when the
        frame is being simulated again (up to the failure that sent the loop back); seeded by the
        config's seed, the failure's frame and the attempt."""
        failure = self._failure
        if failure is None or frame > failure[0] or not self.config.retry_noise:
            return q_kin
        rng = np.random.default_rng((self.config.seed, failure[0], failure[1], frame))
        out = np.array(q_kin, dtype=np.float64)
        out[7:] += rng.normal(0.0, self.config.retry_noise, len(out) - 7)
        return out

    def _record(self, q_sim: np.ndarray, q_kin: np.ndarray, residual: np.ndarray | None = None) -> None:
        """One finished frame; ``residual`` (6,): the root force/torque of the step that made it (none
        for the start frame)."""
        self.sim_qpos.append(np.array(q_sim))
        self.kin_qpos.append(np.array(q_kin))
        r = np.zeros(6) if residual is None else np.asarray(residual, dtype=np.float64)
        self.residual.append((float(np.linalg.norm(r[:3])), float(np.linalg.norm(r[3:])), float(r[2])))
        if self.object_class:
            name = self.sim.layout.object_names[0]
            self.object_pose.append(np.concatenate([self.sim.object_positions()[0], self.sim.object_quaternions()[0]]))
            self.object_contact.append(self.sim.contacts().objects[name])
            if self._touched is None and self.object_contact[-1].any():
                self._touched = len(self.object_contact) - 1


def start_perturbed(qpos: np.ndarray, sigma: float, seed: int) -> np.ndarray:
    """``qpos`` (76,) with N(0, ``sigma``) added to the root position (m, each axis) and to every joint
    angle (rad); the root orientation is kept. ``sigma`` = 0 returns it unchanged. For measuring how much
    a closed-loop result owes to chance: a 1e-3 perturbation is far below what any input resolves, yet
    a chaotic simulation can end elsewhere from it (``evaluation.evaluate``'s repeats)."""
    if sigma == 0:
        return qpos
    rng = np.random.default_rng(seed)
    out = np.array(qpos, dtype=np.float64)
    out[:3] += rng.normal(0.0, sigma, 3)
    out[7:] += rng.normal(0.0, sigma, len(out) - 7)
    return out


def _scene_object(cls: str, pose: np.ndarray, size=None):
    return make_object(cls, pos=pose[:3], quat=pose[3:], size=size)


def _object_states(sim: HumanoidSim) -> dict[str, np.ndarray]:
    """Each free object's current state (13,): pose and velocity, to carry it over a fail-safe reset."""
    d, lay = sim.data, sim.layout
    return {name: np.concatenate([d.qpos[qa:qa + 7], d.qvel[da:da + 6]])
            for name, qa, da in zip(lay.object_names, lay.object_qpos_adr, lay.object_dof_adr) if qa is not None}


def check_inputs(camera, object_class: str | None = None,
                 object_pose=None) -> tuple[np.ndarray, np.ndarray | None]:
    """A whole input checked: camera poses (T >= 2, 7) as float64 and, with an object, its detected
    poses (T, 7) (one pose (7,) is broadcast: a static object); None without an object."""
    camera = np.asarray(camera, dtype=np.float64)
    if camera.ndim != 2 or camera.shape[1] != 7 or len(camera) < 2:
        raise KinpolyError(f"the camera trajectory must be (T >= 2, 7) poses, got {camera.shape}")
    if not object_class:
        return camera, None
    if object_pose is None:
        raise KinpolyError(f"a {object_class} needs its pose (--object-pose)")
    return camera, np.broadcast_to(np.asarray(object_pose, dtype=np.float64), (len(camera), 7))


def stream(estimator: StreamingEstimator, camera: np.ndarray, object_pose: np.ndarray | None = None) -> EstimateResult:
    """Push a whole input (see :func:`check_inputs`) through a streaming estimator frame by frame."""
    camera, objects = check_inputs(camera, estimator.object_class, object_pose)
    for t in range(len(camera)):
        estimator.push(camera[t], None if objects is None else objects[t])
    return estimator.finish()


def estimate(init_policy: InitPolicy, step_policy: StepPolicy | StepEnsemble, controller, camera: np.ndarray,
             object_class: str | None = None, object_size=None, object_pose: np.ndarray | None = None,
             config: EstimateConfig = EstimateConfig()) -> EstimateResult:
    """The closed loop over a whole input: camera poses (T, 7) and, with an object, its detected poses
    (T, 7) (or one pose (7,) for a static object)."""
    est = StreamingEstimator(init_policy, step_policy, controller, object_class, object_size, config)
    return stream(est, camera, object_pose)


def kinematic_result(qpos: np.ndarray, object_class: str | None = None, object_size=None,
                     object_pose: np.ndarray | None = None, seconds: float = 0.0) -> EstimateResult:
    """A kinematic-only estimate (poses (T, 76), no physics) as an :class:`EstimateResult`, so that
    :func:`result_metrics` judges it like the closed loop: its poses are both the "simulated" and the
    kinematic motion; the object stays at its first detected pose and touches the bodies a kinematic
    replay finds overlapping it (so a kinematic method may sit or step, but never moves a box)."""
    qpos = np.asarray(qpos, dtype=np.float64)
    if not object_class:
        return EstimateResult(qpos, qpos, seconds=seconds)
    if object_pose is None:
        raise KinpolyError(f"a {object_class} needs its pose")
    pose = np.repeat(np.asarray(object_pose, dtype=np.float64).reshape(-1, 7)[:1], len(qpos), axis=0)
    obj = _scene_object(object_class, pose[0], object_size)
    contact = kinematic_replay(MotionClip(qpos), (obj,)).object_contact[obj.name]
    return EstimateResult(qpos, qpos, object_class, object_size, pose, contact, [], seconds)


def estimate_sequence_inputs(seq: EgoSequence) -> dict:
    """The estimator's inputs from an egocentric sequence: its input camera, object class/size and
    detected object poses (keyword arguments of ``estimate``)."""
    return {"camera": seq.head_pose_input, "object_class": seq.object_class or None,
            "object_size": seq.object_size if seq.object_class else None,
            "object_pose": seq.object_pose_input if seq.object_class else None}


def residual_metrics(result: EstimateResult) -> dict:
    """``residual_force_n`` / ``residual_torque_nm``: the mean size of the residual root force (N) and
    torque (N m) over the simulated steps (frames 1..T-1), ``residual_vertical_n`` the force's mean
    vertical component (N, up positive: negative where it pressed the body down); None for a kinematic
    result or one frame."""
    if result.residual_force is None or len(result.residual_force) < 2:
        return {"residual_force_n": None, "residual_torque_nm": None, "residual_vertical_n": None}
    return {"residual_force_n": float(np.mean(result.residual_force[1:])),
            "residual_torque_nm": float(np.mean(result.residual_torque[1:])),
            "residual_vertical_n": float(np.mean(result.residual_vertical[1:]))}


def result_metrics(seq: EgoSequence, result: EstimateResult) -> dict:
    """The paper's per-sequence metrics of an estimate against the sequence's ground truth: S_inter (a
    sequence that needed a fail-safe reset, or whose simulated pelvis ever dropped below 0.3 m, counts
    as failed), E_root, E_mpjpe (mm), E_acc, FS and PT (mm, on the simulated motion; PT by kinematic
    replay with the object where the simulation had it in each frame), E_cam, and the resets; and the
    kinematic targets' own E_root, E_mpjpe and E_acc (``target_*``: the poses the controller was given,
    so the difference to the simulated pose is what the controller loses; the same for a kinematic result)."""
    if result.num_frames != seq.num_frames:
        raise KinpolyError(f"the estimate has {result.num_frames} frames, the sequence {seq.num_frames}", seq.path)
    sim = MotionClip(result.sim_qpos, fps=seq.fps)
    fell = bool(result.resets) or bool(np.any(result.sim_qpos[:, 2] < FALL_PELVIS_HEIGHT))
    has_obj = result.object_pose is not None
    success, _ = interaction_outcome(seq, result.sim_qpos, result.object_pose[:, :3] if has_obj else None,
                                     result.object_contact if has_obj else None, fell)
    obj = result.scene_object()
    replay = kinematic_replay(sim, () if obj is None else (obj,), None if obj is None else {obj.name: result.object_pose})
    gt_joints = seq.clip().joint_positions()
    row = sequence_metrics(result.sim_qpos, seq.qpos, sim.joint_positions(), gt_joints,
                           foot_pos=replay.toe_pos, depths=replay.penetration, action=seq.action,
                           success=success, pred_cam=head_camera_pose(result.sim_qpos), gt_cam=seq.head_pose)
    target = MotionClip(result.kin_qpos, fps=seq.fps).joint_positions()
    targets = {"target_e_root": root_error(result.kin_qpos, seq.qpos), "target_mpjpe_mm": mpjpe_mm(target, gt_joints),
               "target_e_acc": accel_error_mm(target, gt_joints) if len(target) >= 3 else None}
    targets.update(residual_metrics(result))
    return {"sequence": seq.name, "frames": result.num_frames, **row, **targets, "resets": len(result.resets),
            "retried": len(result.retried),
            "fps": round(result.fps, 1)}
