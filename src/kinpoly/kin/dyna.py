"""Dynamics-regulated training of the kinematic policy (paper Alg. 2, Eq. ``ft_reward``).

``pi_step`` acts in the simulator with the trained controller in the loop: at frame t it reads
``c_t = T_AC(q_t, ...)`` of the *simulated* pose ``q_t``, samples an action (std 0.04), ``T_finite`` turns
it into the kinematic target ``q~_{t+1}``, the controller drives the humanoid towards it for one 1/30 s
step, and the simulated ``q_{t+1}`` is the next input. Each iteration collects ``num_envs x steps``
such transitions, then

* **RL** (``rl=True``): PPO (the shared ``rl.ppo``) on the reward of :data:`REWARD_TERMS`;
* **SL**: ``L_SL`` (``kin.supervised.supervised_loss``) of ``T_finite(q_t, mean pi_step(c_t))`` against
  the ground truth ``q^_{t+1}`` on the same collected states - the paper's data augmentation by
  simulation. With ``rl=False`` only this runs: the paper's ablation "dynamics-regulated without RL".

Choices where the paper leaves room (ours):

* Episodes start either as test time (and Alg. 2) does - frame 0 of a random training sequence, the
  humanoid at rest in ``pi_init``'s pose, fraction ``init_start_prob`` - or at a random frame in the
  ground-truth state (pose, finite-difference velocity, the object at its true pose there, or with
  ``object_placement="average"`` where test time puts it, :data:`TRAIN_PLACEMENTS`), with
  ``pi_step``'s GRU state warmed up on the ground-truth contexts of the up to
  :attr:`DynaConfig.warmup_frames` frames before it. They end
  (terminal) when the simulated pose drifts from the ground truth (mean joint distance >
  ``terminate_gt_m``), when the test-time fail-safe would fire (simulated vs kinematic > ``failsafe_m``,
  pelvis below ``fall_height``, diverged physics), or at the sequence's end; they are cut (bootstrapped
  with the value) after ``max_episode`` frames.
* The recurrent policy in PPO: each sample stores its GRU input state; the new log-probability and the
  SL loss are computed one step from that stored state (gradients do not flow through earlier steps).
  The value net reads the normalized context and the GRU state.
* ``pi_init`` is not trained here (Alg. 2's SL step also updates it; ours keeps the warm start's).
* The SL target from a simulated state is the paper's, the next ground-truth pose (``sl_correction`` = 1).
  From a simulated pose far from the truth it asks for the whole gap in one 1/30 s step, and it wears the
  policy's *kinematic* estimate down (pi_step fed its own poses: Alg. 1 loss on training windows 1.5 -> 10
  after one iteration; kinematic-only MPJPE on training sequences 103 -> 263-315 mm in 150 iterations)
  while the closed loop improves. Two options soften it, off by default because within our budget they
  slowed the closed loop's progress (fail-safe resets on the check fell 138 -> 65-94 per sequence in 100
  iterations, against 138 -> 10 with the defaults): ``sl_correction`` < 1 (:func:`sl_target`: the ground
  truth's own motion of that frame applied to the simulated pose, plus that fraction of the remaining
  gap) and ``rollout_updates`` (Alg. 1 steps on ground-truth windows each iteration, which hold the
  kinematic estimate).
* Reward errors: ``r = sum_k w_k exp(-s_k e_k)`` with the paper's weights and scales; the joint-rotation
  and joint-position errors are per-body *means* of squared angles (rad^2) / distances (m^2) over the
  24 bodies (world frame, FK), the camera errors squared distance (m^2) / angle (rad^2) between the
  simulated head camera and the input camera, the velocity error the UHC's ``|qvel - qvel^|^2``.
  ``jp_gt`` (ours, weight 0 by default) adds the simulated world joint positions against the ground
  truth's; the paper's terms compare them with the truth only by rotation and velocity.
* The closed-loop check that picks ``best.pt`` runs on ``check_data``'s sequences when it is set (a
  validation split, ``kinpoly data synth --val-fraction``), else on training sequences.

The environments are stepped in this process (per-environment MuJoCo models, since each sequence has its
own object, and the controller batched over all of them), or on Ray actors (``workers``, ``ray_address``),
each owning ``num_envs`` of them, the learner gathering their batches. Run folder and resume as the SL
trainer's.
"""

from __future__ import annotations

import copy
import json
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
from torch import nn

from kinpoly.errors import KinpolyError
from kinpoly.geometry import rotations as rot
from kinpoly.geometry.fast import YawFrame
from kinpoly.humanoid.fk import forward_kinematics
from kinpoly.humanoid.skeleton import NQ
from kinpoly.kin.check import check_sequences, closed_loop_check, improved_best
from kinpoly.kin.context import CONTEXT_DIM, DT, context, object_static
from kinpoly.kin.integrate import keep_root_momentum, t_finite, t_finite_inverse
from kinpoly.kin.networks import NetworkConfig, StepPolicy, build_policies
from kinpoly.kin.supervised import (DYNA_FORMAT, LossWeights, SequenceBank, checkpoint_file, fit_normalizers,
                                    load_checkpoint, network_config, supervised_loss, window_loss)
from kinpoly.motion.clip import forward_differences
from kinpoly.motion.fileio import atomic_path
from kinpoly.rl.networks import MLP
from kinpoly.rl.ppo import PPO, PPOConfig, compute_gae
from kinpoly.scene.camera import DEFAULT_START, check_start, head_camera_from_bodies, place_start
from kinpoly.scene.objects import make_object
from kinpoly.scene.sequence import EgoSequence, load_sequences
from kinpoly.scene.tracking import OBJECT_INPUTS, STAYS_PUT, averaged_detections, check_choice
from kinpoly.sim.simulator import (DEFAULT_CONTACT_MARGIN, DEFAULT_RESIDUAL_DOWN, FALL_PELVIS_HEIGHT, HumanoidSim,
                                   contact_physics, humanoid_weight_n, limit_residual)
from kinpoly.training import TrainingLoop, float_state, open_run, update_weight_average
from kinpoly.uhc.env import reference_fk
from kinpoly.uhc.evaluate import control, controller_for, load_controllers, policy_control
from kinpoly.uhc.expert import ComputedTorqueExpert
from kinpoly.uhc.reward import joint_position_error, joint_rotation_error, joint_velocity_error, prepare_reward_inputs

__all__ = ["DYNA_FORMAT", "DynaConfig", "DynaEnvs", "DynaRewardScales", "DynaRewardWeights", "DynaTrainer",
           "REWARD_TERMS", "dyna_reward"]

NUM_BODIES = 24
#: where training's simulated object stands (``DynaConfig.object_placement``): ``truth``, the true pose
#: (the paper's); ``average`` (ours), as test time's ``EstimateConfig.object_placement="average"``: an
#: object that stays put (``scene.tracking.STAYS_PUT``) at the average of the detections up to the
#: frame, moved there every frame until a humanoid body first touches it
TRAIN_PLACEMENTS = ("truth", "average")


@dataclass
class DynaRewardWeights:
    """The paper's weights (they sum to 1), ``jp_gt`` and ``res`` (ours, 0 by default)."""

    hp: float = 0.15  # camera position vs the input camera
    hq: float = 0.15  # camera orientation
    jv_gt: float = 0.1  # qvel vs the ground truth's
    jr_gt: float = 0.2  # body rotations vs the ground truth's
    jr_dyna: float = 0.2  # body rotations vs the kinematic target's (dynamics self-supervision)
    jp_dyna: float = 0.2  # joint positions vs the kinematic target's
    jp_gt: float = 0.0  # ours: world joint positions vs the ground truth's (feet on the box, pelvis on the seat)
    res: float = 0.0  # ours: the controller's residual root force and torque (small: the joints carry the motion)


@dataclass
class DynaRewardScales:
    """The paper's exponent scales (``jp_gt``: as ``jp_dyna``; ``res``: a residual force of the body's
    weight, or a torque of weight x 1 m, gives exp(-2))."""

    hp: float = 45.0
    hq: float = 45.0
    jv_gt: float = 0.005
    jr_gt: float = 50.0
    jr_dyna: float = 50.0
    jp_dyna: float = 50.0
    jp_gt: float = 50.0
    res: float = 2.0


REWARD_TERMS = tuple(f.name for f in fields(DynaRewardWeights))
assert REWARD_TERMS == tuple(f.name for f in fields(DynaRewardScales))


def dyna_reward(sim_qpos: torch.Tensor, sim_qvel: torch.Tensor, sim_fk, camera_input: torch.Tensor,
                gt_qpos: torch.Tensor, gt_qvel: torch.Tensor, gt_fk, kin_qpos: torch.Tensor, kin_fk,
                weights: DynaRewardWeights = DynaRewardWeights(),
                scales: DynaRewardScales = DynaRewardScales(),
                residual: torch.Tensor | None = None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Eq. ``ft_reward`` for N environments after a step: the simulated state ``sim_qpos`` (N, 76),
    ``sim_qvel`` (N, 75) with its FK ``sim_fk`` (positions (N, 24, 3), quaternions (N, 24, 4)); the input
    camera of that frame (N, 7); the ground truth's pose, velocity and FK; the kinematic target
    ``kin_qpos`` (N, 76) and its FK; the residual root force and torque the controller applied in the
    step, ``residual`` (N, 6) in N and N m (None: the ``res`` term is 1). Returns
    ``(total (N,), {term: r_term (N,) in (0, 1]})``."""
    cam = head_camera_from_bodies(sim_fk[0], sim_fk[1]).to(sim_qpos.dtype)
    camera_input = camera_input.to(sim_qpos.dtype)
    zeros = torch.zeros(sim_qpos.shape[0], 6, dtype=sim_qpos.dtype)
    gt = prepare_reward_inputs(sim_qpos, sim_qvel, gt_qpos, gt_qvel, zeros, sim_fk=sim_fk, target_fk=gt_fk)
    kin = prepare_reward_inputs(sim_qpos, sim_qvel, kin_qpos, sim_qvel, zeros, sim_fk=sim_fk, target_fk=kin_fk)
    errors = {
        "hp": (cam[:, :3] - camera_input[:, :3]).square().sum(-1),
        "hq": rot.quat_angle_between(cam[:, 3:], camera_input[:, 3:]).square(),
        "jv_gt": joint_velocity_error(gt),
        "jr_gt": joint_rotation_error(gt) / NUM_BODIES,
        "jr_dyna": joint_rotation_error(kin) / NUM_BODIES,
        "jp_dyna": joint_position_error(kin) / NUM_BODIES,
        "jp_gt": joint_position_error(gt) / NUM_BODIES,
        "res": residual_error(residual, sim_qpos.shape[0], sim_qpos.dtype),
    }
    terms = {k: torch.exp(-getattr(scales, k) * e) for k, e in errors.items()}
    return sum(getattr(weights, k) * r for k, r in terms.items()), terms


def residual_error(residual: torch.Tensor | None, n: int, dtype) -> torch.Tensor:
    """(N,) the squared size of the residual force over the humanoid's weight plus that of the torque over
    weight x 1 m, from ``residual`` (N, 6) in N and N m; zeros when it is None."""
    if residual is None:
        return torch.zeros(n, dtype=dtype)
    w = humanoid_weight_n()
    residual = torch.as_tensor(residual, dtype=dtype)
    return residual.square().sum(-1) / w ** 2  # (force^2 + torque^2 / 1 m^2) / W^2


@dataclass
class DynaConfig:
    """Dynamics-regulated training; defaults are the paper's where it gives them (PPO: gamma 0.95, value
    lr 3e-4, clip 0.2, 10 epochs; its batch is 10,000 samples, ours ``num_envs * steps`` = 2,048 for two
    CPU cores). Ours: the PPO policy lr is 1e-5 with an approx-KL stop at 0.05 - at the paper's 5e-4 one
    minibatch moved the mean by many stds (approx-KL ~10^3 with std 0.04 in 144 dimensions) - and the SL
    update has its own Adam at ``sl_lr``."""

    num_envs: int = 32
    steps: int = 64  # steps per environment per iteration
    iterations: int = 1000
    rl: bool = True  # False: SL on the simulated states only (the paper's "without RL" ablation)
    sl_epochs: int = 10  # SL passes over each batch (Alg. 2; 0: PPO alone)
    sl_weight: float = 1.0  # scale of L_SL in its update
    sl_minibatch: int = 512
    sl_correction: float = 1.0  # SL target: the ground truth's own motion plus this fraction of the gap (1: the paper's)
    rollout_updates: int = 0  # Alg. 1 updates (kinematic rollouts of ground-truth windows) per iteration
    rollout_lr: float = 2e-4  # their Adam (its own optimizer)
    rollout_batch: int = 16  # windows per such update
    rollout_window: tuple[int, int] = (60, 120)  # their length range (frames)
    max_episode: int = 300  # frames before an episode is cut (bootstrapped)
    warmup_frames: int = 30  # ground-truth contexts run through the GRU before an episode's first step
    init_start_prob: float = 0.5  # episodes that start as test time does: frame 0, pi_init's pose at rest
    terminate_gt_m: float = 0.5  # mean joint distance from the ground truth that ends an episode
    failsafe_m: float = 0.5  # mean joint distance simulated vs kinematic that ends it (test-time fail-safe)
    fall_height: float = FALL_PELVIS_HEIGHT
    value_hidden: tuple[int, ...] = (512, 256)
    grad_clip: float = 1.0  # SL update's gradient norm clip
    checkpoint_minutes: float = 5.0
    weight_average: float = 0.0  # ours: decay per iteration of pi_step's weight average in average.pt (0: none)
    validate_every: int = 20  # iterations between closed-loop checks (0: never)
    validate_sequences: int = 16  # training sequences of the check (spread over actions; 8 was too noisy)
    check_data: str | None = None  # ours: the check's sequences from this folder (a validation split) instead
    sim_heading: float | None = None  # ours: each sequence turned so its first input camera heads this (degrees)
    start: str = DEFAULT_START  # where episodes from pi_init's pose start (scene.camera.place_start), as EstimateConfig.start
    residual_down: float | None = DEFAULT_RESIDUAL_DOWN  # ours: EstimateConfig.residual_down, in training and check
    object_input: str = "detection"  # ours: the object pose pi_step reads in training (EstimateConfig.object_input)
    object_placement: str = "truth"  # ours: TRAIN_PLACEMENTS, where the simulated object stands in training
    root_momentum: float = 0.0  # ours: EstimateConfig.root_momentum, in training and check
    floor_contact_time: float | None = None  # ours: EstimateConfig.floor_contact_time, in training and check
    contact_margin: float = DEFAULT_CONTACT_MARGIN  # ours: EstimateConfig.contact_margin, in training and check
    seed: int = 0
    workers: int = 0  # Ray rollout actors, each with num_envs environments (0: in this process)
    ray_address: str | None = None  # Ray cluster for the actors (None: a local Ray)
    uhc: str = "checkpoints/uhc/uhc_scene.pt"  # controller checkpoint, or "expert"
    uhc_for: dict[str, str] = field(default_factory=dict)  # ours: object class -> the controller of its scenes
    init: str | None = None  # SL checkpoint to start from (Alg. 2's optional warm start)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    loss: LossWeights = field(default_factory=LossWeights)
    sl_lr: float = 2e-4  # Adam of the SL update (its own optimizer; the SL run used 5e-4)
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig(policy_lr=1e-5, value_lr=3e-4, batch_size=2048,
                                                              num_epochs=10, minibatch_size=512, target_kl=0.05))
    reward_weights: DynaRewardWeights = field(default_factory=DynaRewardWeights)
    reward_scales: DynaRewardScales = field(default_factory=DynaRewardScales)


def dyna_config_from_dict(d: dict) -> DynaConfig:
    """Inverse of ``dataclasses.asdict`` for :class:`DynaConfig`; unknown keys are an error."""
    d = dict(d)
    d.setdefault("residual_down", None)  # runs from before the option simulated the paper's residual
    d.setdefault("contact_margin", 0.0)  # and the model's contacts
    net = {k: tuple(v) if isinstance(v, list) else v for k, v in d.pop("network", {}).items()}
    try:
        return DynaConfig(network=NetworkConfig(**net), loss=LossWeights(**d.pop("loss", {})),
                          ppo=PPOConfig(**d.pop("ppo", {})),
                          reward_weights=DynaRewardWeights(**d.pop("reward_weights", {})),
                          reward_scales=DynaRewardScales(**d.pop("reward_scales", {})),
                          value_hidden=tuple(d.pop("value_hidden", (512, 256))),
                          rollout_window=tuple(d.pop("rollout_window", (60, 120))), **d)
    except TypeError as exc:
        raise KinpolyError(f"not a dynamics-regulated training config ({exc})") from None


def _load(data, sim_heading: float | None, empty: str) -> list[EgoSequence]:
    """The sequences of ``data`` (a folder or sequences), turned into ``sim_heading``'s frame if it is set
    (the simulation frame test time uses, ``EstimateConfig.sim_heading``)."""
    seqs = load_sequences(data)
    if not seqs:
        raise KinpolyError(empty, data if isinstance(data, (str, Path)) else None)
    if sim_heading is not None:
        seqs = [s.turned(YawFrame.heading(s.head_pose_input[0], sim_heading)) for s in seqs]
    return seqs


class _Track:
    """One training sequence as the environments read it (float64 numpy, torch FK cached)."""

    def __init__(self, seq: EgoSequence, first_pose: np.ndarray | None = None, object_input: str = "detection",
                 object_placement: str = "truth"):
        self.seq = seq
        self.first_pose = first_pose  # pi_init's estimate of frame 0 (76,), where test time starts
        self.qpos = seq.qpos
        self.qvel = seq.clip().qvel()
        self.fk = reference_fk(seq.qpos)
        rest = np.tile([0.0, 0, 0, 1, 0, 0, 0], (seq.num_frames, 1))
        self.camera = seq.head_pose_input
        detections = rest if seq.object_pose_input is None else seq.object_pose_input
        wanted = bool(seq.object_class) and "average" in (object_input, object_placement)
        average = averaged_detections(detections, self.camera, seq.object_class) if wanted else detections
        self.object_input = average if object_input == "average" else detections  # EstimateConfig.object_input
        self.object_true = rest if seq.object_pose is None else seq.object_pose
        # where the simulated object stands (DynaConfig.object_placement); None: at the truth, never moved
        self.placement = average if object_placement == "average" and seq.object_class in STAYS_PUT else None
        self.static = object_static(seq.object_class, seq.object_size if seq.object_class else None)

    def __len__(self) -> int:
        return len(self.qpos)

    def objects(self, frame: int) -> tuple:
        if not self.seq.object_class:
            return ()
        pose = (self.object_true if self.placement is None else self.placement)[frame]
        return (make_object(self.seq.object_class, pos=pose[:3], quat=pose[3:], size=self.seq.object_size),)


class DynaEnvs:
    """``num_envs`` copies of Alg. 2's inner loop (see the module docstring), stepped together.

    ``contexts()`` gives ``c_t`` (N, 107) of the current simulated poses and ``hidden`` (N, H) the GRU
    states; ``step(actions, next_hidden)`` applies one sampled ``pi_step`` action per environment and
    returns the rewards and what the SL loss needs; ended episodes restart at once.
    """

    def __init__(self, tracks: Sequence[_Track], step_policy: StepPolicy, controller, config: DynaConfig,
                 rng: np.random.Generator):
        if not tracks:
            raise KinpolyError("no training sequences")
        self.tracks, self.policy, self.controller, self.cfg, self.rng = list(tracks), step_policy, controller, config, rng
        n = config.num_envs
        self.eligible = np.flatnonzero([len(tr) >= 3 for tr in self.tracks])
        if self.eligible.size == 0:
            raise KinpolyError("every training sequence is shorter than 3 frames")
        self.sims: list[HumanoidSim | None] = [None] * n
        self.experts: list = [None] * n
        self.track = np.zeros(n, dtype=int)
        self.t = np.zeros(n, dtype=int)
        self.length = np.zeros(n, dtype=int)
        self.kin_prev = np.zeros((n, NQ))
        self.touched = np.zeros(n, dtype=bool)  # the humanoid has touched the object (object_placement)
        self.hidden = step_policy.initial_hidden(n)
        self.episode_return = np.zeros(n)
        self.finished: list[dict] = []  # episodes ended since the last call to ``pop_finished``
        for i in range(n):
            self._reset(i)

    # -- episodes ---------------------------------------------------------------------------------
    def _reset(self, i: int) -> None:
        k = int(self.rng.choice(self.eligible))
        tr = self.tracks[k]
        from_init = tr.first_pose is not None and self.rng.random() < self.cfg.init_start_prob
        t0 = 0 if from_init else int(self.rng.integers(0, len(tr) - 2))
        objects = tr.objects(t0)
        sim = HumanoidSim(objects=objects, config=contact_physics(self.cfg.floor_contact_time,
                                                                          self.cfg.contact_margin))
        if from_init:  # as at test time: pi_init's first pose, at rest
            sim.reset(tr.first_pose)
        else:
            sim.reset(tr.qpos[t0], tr.qvel[t0])
        self.sims[i] = sim
        self.track[i], self.t[i], self.length[i], self.touched[i] = k, t0, 0, False
        controller = self._controller(i)
        if isinstance(controller, ComputedTorqueExpert):  # the teacher plans with the scene's object,
            self.experts[i] = controller.planning(objects, self.cfg.residual_down,  # the loop's residual limit
                                                  self.cfg.contact_margin)  # and its body's contact margin
        self.kin_prev[i] = sim.qpos
        self.hidden[i] = self._warm_hidden(tr, t0)[0]
        self.episode_return[i] = 0.0

    def _controller(self, i: int):
        """The controller of environment ``i``'s scene (``uhc.evaluate.controller_for``)."""
        return controller_for(self.controller, self.tracks[self.track[i]].seq.object_class)

    def _control(self, q_sim, v_sim, q_kin, sim_fk, kin_fk) -> tuple[np.ndarray, np.ndarray]:
        """PD targets (N, 69) and residuals (N, 6) of every environment's controller, each learned one
        batched over its environments."""
        pd, residual = np.zeros((len(q_sim), q_sim.shape[1] - 7)), np.zeros((len(q_sim), 6))
        groups: dict[int, list[int]] = {}
        for i in range(len(q_sim)):
            groups.setdefault(id(self._controller(i)), []).append(i)
        for rows in groups.values():
            controller = self._controller(rows[0])
            if isinstance(controller, ComputedTorqueExpert):
                for i in rows:
                    vel = forward_differences(np.stack([self.kin_prev[i], q_kin[i]]), DT)[0]
                    pd[i], residual[i] = control(self.experts[i], q_sim[i], v_sim[i], q_kin[i], vel,
                                                 scene_qpos=self.sims[i].scene_qpos)
            else:
                pd[rows], residual[rows] = policy_control(controller, q_sim[rows], v_sim[rows], q_kin[rows],
                                                          tuple(x[rows] for x in sim_fk), tuple(x[rows] for x in kin_fk))
        return pd, residual

    @torch.no_grad()
    def _warm_hidden(self, tr: _Track, t0: int) -> torch.Tensor:
        h = self.policy.initial_hidden(1)
        s = max(0, t0 - self.cfg.warmup_frames)
        if t0 > s:
            frames = np.arange(s, t0)
            c = _contexts([tr], np.zeros(len(frames), dtype=int), frames, torch.as_tensor(tr.qpos[s:t0]))
            for row in c.to(h.dtype):
                h = self.policy.gru(self.policy.norm(row[None]), h)
        return h

    def pop_finished(self) -> list[dict]:
        out, self.finished = self.finished, []
        return out

    # -- stepping ---------------------------------------------------------------------------------
    def qpos(self) -> np.ndarray:
        return np.array([s.qpos for s in self.sims])

    def _sim_fk(self) -> tuple[torch.Tensor, torch.Tensor]:
        """MuJoCo's body positions (N, 24, 3) and quaternions (N, 24, 4) of the simulated humanoids."""
        return (torch.as_tensor(np.array([s.body_positions() for s in self.sims])),
                torch.as_tensor(np.array([s.body_quaternions() for s in self.sims])))

    def contexts(self) -> torch.Tensor:
        """``c_t`` (N, 107) float32 of each environment's simulated pose and its sequence's inputs."""
        return _contexts(self.tracks, self.track, self.t, torch.as_tensor(self.qpos())).float()

    @torch.no_grad()
    def step(self, actions: torch.Tensor, next_hidden: torch.Tensor) -> dict:
        """One control step of every environment with ``actions`` (N, 144) and the GRU states after
        them. Returns per environment: ``reward`` (N,), ``terms`` {name: (N,)}, ``terminated`` /
        ``truncated`` (N,) bool, ``final_context`` (N, 107; for truncated ones, the state they were cut
        in), ``q_input`` (N, 76) the simulated pose the action was taken from, ``gt_next`` (N, 76),
        ``object_next`` (N, 7) the true object pose and ``object_present`` (N,) for the SL loss."""
        cfg = self.cfg
        q_sim = self.qpos()
        v_sim = np.array([s.qvel for s in self.sims])
        q_from = torch.as_tensor(q_sim)
        q_kin = keep_root_momentum(t_finite(q_from, actions.double(), DT), q_from, torch.as_tensor(v_sim),
                                   cfg.root_momentum)
        kin_fk = forward_kinematics(q_kin)
        q_kin_np = q_kin.numpy()
        pd, residual = self._control(q_sim, v_sim, q_kin_np, self._sim_fk(), kin_fk)
        residual = limit_residual(residual, down=cfg.residual_down)
        nxt = self.t + 1
        placing = [i for i, k in enumerate(self.track) if self.tracks[k].placement is not None and not self.touched[i]]
        for i in placing:
            self.sims[i].place_object(0, self.tracks[self.track[i]].placement[nxt[i]])
        for i, sim in enumerate(self.sims):
            sim.step(pd[i], residual[i])
        for i in placing:
            self.touched[i] = self.sims[i].contacts().any_object().any()
        q_next = torch.as_tensor(self.qpos())
        v_next = torch.as_tensor(np.array([s.qvel for s in self.sims]))
        sim_fk = self._sim_fk()
        trs = [self.tracks[k] for k in self.track]
        gt_q = torch.as_tensor(np.array([tr.qpos[t] for tr, t in zip(trs, nxt)]))
        gt_v = torch.as_tensor(np.array([tr.qvel[t] for tr, t in zip(trs, nxt)]))
        gt_fk = (torch.stack([tr.fk[0][t] for tr, t in zip(trs, nxt)]), torch.stack([tr.fk[1][t] for tr, t in zip(trs, nxt)]))
        cam = torch.as_tensor(np.array([tr.camera[t] for tr, t in zip(trs, nxt)]))
        reward, terms = dyna_reward(q_next, v_next, sim_fk, cam, gt_q, gt_v, gt_fk, q_kin, kin_fk,
                                    cfg.reward_weights, cfg.reward_scales, residual)
        d_gt = torch.linalg.norm(sim_fk[0] - gt_fk[0], dim=-1).mean(-1).numpy()
        d_kin = torch.linalg.norm(sim_fk[0] - kin_fk[0], dim=-1).mean(-1).numpy()
        diverged = np.array([s.diverged for s in self.sims])
        failed = (diverged | ~(d_gt <= cfg.terminate_gt_m) | ~(d_kin <= cfg.failsafe_m)
                  | (q_next[:, 2].numpy() < cfg.fall_height))
        at_end = nxt >= np.array([len(tr) - 1 for tr in trs])
        terminated = failed | at_end
        truncated = ~terminated & (self.length + 1 >= cfg.max_episode)
        out = {"reward": reward.float(), "terms": {k: v.float() for k, v in terms.items()},
               "terminated": torch.as_tensor(terminated), "truncated": torch.as_tensor(truncated),
               "q_input": torch.as_tensor(q_sim), "gt_next": gt_q,
               "gt_now": torch.as_tensor(np.array([tr.qpos[t] for tr, t in zip(trs, self.t)])),
               "object_next": torch.as_tensor(np.array([tr.object_true[t] for tr, t in zip(trs, nxt)])),
               "object_present": torch.as_tensor(np.array([tr.static[0] for tr in trs]))}
        self.t, self.length = nxt, self.length + 1
        self.kin_prev = q_kin_np
        self.hidden = next_hidden.clone()
        self.episode_return += reward.numpy()
        out["final_context"] = _contexts(self.tracks, self.track, np.minimum(nxt, [len(tr) - 1 for tr in trs]),
                                         q_next).float()
        for i in np.flatnonzero(terminated | truncated):
            self.finished.append({"length": int(self.length[i]), "return": float(self.episode_return[i]),
                                  "failed": bool(failed[i]), "action": trs[i].seq.action})
            self._reset(i)
        return out


@torch.no_grad()
def sl_target(q_input: torch.Tensor, gt_now: torch.Tensor, gt_next: torch.Tensor, correction: float) -> torch.Tensor:
    """The SL target pose (B, 76) from a simulated pose ``q_input``: ``T_finite`` of the ground truth's own
    action from ``gt_now`` to ``gt_next`` plus ``correction`` times the rest of the way to ``gt_next``
    (in action space); ``correction`` = 1 is ``gt_next`` itself (the paper's loss)."""
    if correction >= 1.0:
        return gt_next
    q_input, gt_now, gt_next = q_input.double(), gt_now.double(), gt_next.double()
    own = t_finite_inverse(gt_now, gt_next, DT)
    full = t_finite_inverse(q_input, gt_next, DT)
    return t_finite(q_input, own + correction * (full - own), DT)


def _contexts(tracks: Sequence[_Track], which: np.ndarray, frames: np.ndarray, qpos: torch.Tensor) -> torch.Tensor:
    """``c_t`` (B, 107) float64 of poses ``qpos`` (B, 76) at frame ``frames[b]`` of track ``which[b]``
    (a track's last frame has no next input: its own is used)."""
    rows = [(tracks[k], t, min(t + 1, len(tracks[k]) - 1)) for k, t in zip(which, frames)]
    gather = lambda name, nxt: torch.as_tensor(np.array([getattr(tr, name)[n if nxt else t] for tr, t, n in rows]))  # noqa: E731
    static = torch.as_tensor(np.array([tr.static for tr, _, _ in rows]))
    return context(qpos.double(), gather("camera", False), gather("camera", True), gather("object_input", True),
                   static, DT)


def collect(envs: DynaEnvs, step_policy: StepPolicy, value: nn.Module, steps: int, gamma: float,
            gae_lambda: float) -> tuple[dict, dict, dict, list[dict]]:
    """``steps`` sampled transitions of every environment: the PPO batch (flat: ``obs`` = [c_t, h_t],
    actions, log-probs, values, GAE advantages and returns), the SL batch (``obs``, the simulated input
    pose, the next ground truth and object), mean reward statistics, and the episodes that ended."""
    keys = ("obs", "actions", "log_probs", "values", "rewards", "terminated", "truncated", "final_values",
            "q_input", "gt_now", "gt_next", "object_next", "object_present")
    buf = {k: [] for k in keys}
    term_sums = {k: 0.0 for k in REWARD_TERMS}
    for _ in range(steps):
        c, h = envs.contexts(), envs.hidden
        with torch.no_grad():
            dist, h_next = step_policy.distribution(c, h)
            action = dist.sample()
            obs = torch.cat([c, h], dim=-1)
            v = value(obs)
        out = envs.step(action, h_next)
        with torch.no_grad():
            final_values = value(torch.cat([out["final_context"], h_next], dim=-1))
        for k, x in (("obs", obs), ("actions", action), ("log_probs", dist.log_prob(action).sum(-1)),
                     ("values", v), ("rewards", out["reward"]), ("terminated", out["terminated"]),
                     ("truncated", out["truncated"]), ("final_values", final_values)):
            buf[k].append(x)
        for k in ("q_input", "gt_now", "gt_next", "object_next", "object_present"):
            buf[k].append(out[k])
        for k in REWARD_TERMS:
            term_sums[k] += float(out["terms"][k].mean())
    with torch.no_grad():
        last = value(torch.cat([envs.contexts(), envs.hidden], dim=-1))
    stacked = {k: torch.stack(x) for k, x in buf.items()}
    adv, ret = compute_gae(stacked["rewards"], stacked["values"], stacked["terminated"], last, gamma, gae_lambda,
                           stacked["truncated"], stacked["final_values"])
    flat = lambda x: x.reshape(-1, *x.shape[2:])  # noqa: E731
    ppo_batch = {k: flat(stacked[k]) for k in ("obs", "actions", "log_probs", "values")}
    ppo_batch.update(advantages=flat(adv), returns=flat(ret))
    sl_batch = {k: flat(stacked[k]) for k in ("obs", "q_input", "gt_now", "gt_next", "object_next", "object_present")}
    stats = {"reward": float(stacked["rewards"].mean()), **{f"r_{k}": x / steps for k, x in term_sums.items()}}
    return ppo_batch, sl_batch, stats, envs.pop_finished()


class DynaWorker:
    """A Ray actor's side: its own environments (``num_envs`` of them), controller and network copies;
    ``collect(weights)`` loads the learner's weights and returns :func:`collect`'s output as numpy."""

    def __init__(self, sequences: Sequence[EgoSequence], first_poses: Sequence[np.ndarray], config: DynaConfig,
                 seed: int):
        torch.set_num_threads(1)
        torch.manual_seed(seed)
        _, self.step_policy = build_policies(config.network)
        self.value = _Value(self.step_policy, config.value_hidden)
        self.config = config
        self.envs = DynaEnvs([_Track(s, q, config.object_input, config.object_placement) for s, q in zip(sequences, first_poses)], self.step_policy,
                             load_controllers(config.uhc, config.uhc_for), config, np.random.default_rng(seed))

    def ready(self) -> bool:
        return True

    def collect(self, weights: dict) -> tuple:
        self.step_policy.load_state_dict(weights["step_policy"])
        self.value.load_state_dict(weights["value"])
        cfg = self.config
        ppo_batch, sl_batch, stats, episodes = collect(self.envs, self.step_policy, self.value, cfg.steps,
                                                       cfg.ppo.gamma, cfg.ppo.gae_lambda)
        numpy = lambda b: {k: v.numpy() for k, v in b.items()}  # noqa: E731
        return numpy(ppo_batch), numpy(sl_batch), stats, episodes


class DynaRayCollector:
    """``workers`` :class:`DynaWorker` actors on a local Ray (or the cluster at ``address``; ``workers`` 0
    there: one per CPU). Actor ``w`` seeds its environments with ``seed + 1 + w``."""

    def __init__(self, sequences: Sequence[EgoSequence], first_poses: Sequence[np.ndarray], config: DynaConfig,
                 workers: int, address: str | None = None):
        from kinpoly.rl.ray_workers import start_ray

        ray, self._owns_ray, workers = start_ray(workers, address)
        self._ray = ray
        refs = ray.put(list(sequences)), ray.put(list(first_poses)), ray.put(config)
        actor = ray.remote(DynaWorker).options(num_cpus=1)
        self.actors = [actor.remote(*refs, config.seed + 1 + w) for w in range(workers)]
        ray.get([a.ready.remote() for a in self.actors])

    def collect(self, step_policy: StepPolicy, value: nn.Module) -> tuple[dict, dict, dict, list[dict]]:
        ray = self._ray
        weights = ray.put({"step_policy": step_policy.state_dict(), "value": value.state_dict()})
        results = ray.get([a.collect.remote(weights) for a in self.actors])
        cat = lambda i: {k: torch.from_numpy(np.concatenate([r[i][k] for r in results])) for k in results[0][i]}  # noqa: E731
        stats = {k: float(np.mean([r[2][k] for r in results])) for k in results[0][2]}  # equal samples per actor
        return cat(0), cat(1), stats, [e for r in results for e in r[3]]

    def close(self) -> None:
        for a in self.actors:
            self._ray.kill(a)
        self.actors = []
        if self._owns_ray:
            self._ray.shutdown()
            self._owns_ray = False


class _PPOView(nn.Module):
    """``pi_step`` as ``rl.ppo`` sees a policy: ``obs`` = [c_t (107), GRU state (H)]."""

    def __init__(self, step_policy: StepPolicy):
        super().__init__()
        self.step_policy = step_policy

    def log_prob(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return self.step_policy.log_prob(obs[:, :CONTEXT_DIM], actions, obs[:, CONTEXT_DIM:])[0]

    def entropy(self) -> torch.Tensor:
        return self.step_policy.entropy()


class _Value(nn.Module):
    """V([c_t, h_t]) (S,): an MLP on pi_step's normalized context and its GRU state."""

    def __init__(self, step_policy: StepPolicy, hidden: tuple[int, ...]):
        super().__init__()
        self.net = MLP(CONTEXT_DIM + step_policy.hidden_size, tuple(hidden), 1, nn.SiLU)
        self._norm = [step_policy.norm]  # shared, frozen; a list keeps it out of this module's state

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        c = self._norm[0](obs[:, :CONTEXT_DIM])
        return self.net(torch.cat([c, obs[:, CONTEXT_DIM:]], dim=-1)).squeeze(-1)


def _load_dyna(path: Path) -> dict:
    saved = load_checkpoint(path)
    if saved.get("format") != DYNA_FORMAT:
        raise KinpolyError("holds a supervised run, not a dynamics-regulated one (resume it with --mode sl)", path)
    return saved


class DynaTrainer:
    """Alg. 2 on a folder (or list) of EgoSequences (``workers`` / ``ray_address`` replace the config's);
    run folder: ``config.json``, ``checkpoint.pt``
    (format ``kinpoly-kin-dyna``: both policies, the value net, both optimizers, the iteration, samples,
    the random state and the best check so far; ``kin.supervised.load_policies`` reads it), ``best.pt``
    (the iteration with the highest S_inter in the closed-loop check, then the lowest MPJPE),
    ``average.pt`` with ``weight_average`` > 0 (ours: an exponential moving average of pi_step's weights,
    updated every iteration and written with every checkpoint; the closed-loop check does not see it) and
    ``tb/`` (TensorBoard: reward and each term, episode length and failures, PPO diagnostics, L_SL and
    its terms, samples/s, the check's numbers)."""

    def __init__(self, data: str | Path | Sequence[EgoSequence], run_dir: str | Path,
                 config: DynaConfig | None = None, resume: bool = False, progress: bool = True,
                 workers: int | None = None, ray_address: str | None = None):
        self.run_dir = Path(run_dir)
        self.progress = progress
        saved = open_run(self.run_dir, resume, _load_dyna)
        if saved is not None:
            config = dyna_config_from_dict(saved["config"])
        cfg = config or DynaConfig()
        if workers is not None:  # a resumed run may move to another number of actors or another cluster
            cfg.workers = workers
        if ray_address is not None:
            cfg.ray_address = ray_address
        check_start(cfg.start)
        contact_physics(cfg.floor_contact_time, cfg.contact_margin)  # (a clear error for a bad time or margin)
        check_choice("object_input", cfg.object_input, OBJECT_INPUTS)
        check_choice("object_placement", cfg.object_placement, TRAIN_PLACEMENTS)
        if not 0.0 <= cfg.weight_average < 1.0:
            raise KinpolyError(f"weight_average must be in [0, 1), got {cfg.weight_average}", self.run_dir)
        if cfg.sl_epochs < 0 or (cfg.sl_epochs == 0 and not cfg.rl):
            raise KinpolyError(f"sl_epochs must be >= 0, and > 0 without RL (got {cfg.sl_epochs}, rl={cfg.rl})",
                               self.run_dir)
        seqs = _load(data, cfg.sim_heading, "no training sequences")
        warm = None
        if saved is None and cfg.init:
            warm = load_checkpoint(checkpoint_file(cfg.init))
            cfg.network = network_config(warm)
        self.config = cfg
        torch.manual_seed(cfg.seed)
        self.init_policy, self.step_policy = build_policies(cfg.network)
        source = saved or warm
        if source is not None:
            self.init_policy.load_state_dict(float_state(source["init_policy"]))
            self.step_policy.load_state_dict(float_state(source["step_policy"]))
        else:
            fit_normalizers(self.init_policy, self.step_policy, SequenceBank(seqs))
        self.controller = load_controllers(cfg.uhc, cfg.uhc_for)
        self.rng = np.random.default_rng(cfg.seed)
        self.value = _Value(self.step_policy, cfg.value_hidden)
        self.ppo = PPO(_PPOView(self.step_policy), self.value, cfg.ppo)
        self.sl_optimizer = torch.optim.Adam(self.step_policy.parameters(), lr=cfg.sl_lr)
        self.rollout_optimizer = torch.optim.Adam(self.step_policy.parameters(), lr=cfg.rollout_lr)
        self.iteration, self.samples, self.best = 0, 0, None
        if saved is not None:
            self.value.load_state_dict(saved["value"])
            self.ppo.policy_optimizer.load_state_dict(saved["policy_optimizer"])
            self.ppo.value_optimizer.load_state_dict(saved["value_optimizer"])
            self.sl_optimizer.load_state_dict(saved["sl_optimizer"])
            if "rollout_optimizer" in saved:
                self.rollout_optimizer.load_state_dict(saved["rollout_optimizer"])
            self.rng.bit_generator.state = saved["rng_state"]
            self.iteration, self.samples, self.best = int(saved["step"]), int(saved["samples"]), saved.get("best")
        self.average = None  # pi_step's weight average (weight_average > 0), from the starting weights
        if cfg.weight_average > 0:
            self.average = copy.deepcopy(self.step_policy)
            if saved is not None and "step_policy_average" in saved:
                self.average.load_state_dict(saved["step_policy_average"])
        check = seqs if cfg.check_data is None else _load(cfg.check_data, cfg.sim_heading, "no sequences to check on")
        self.validation = check_sequences(check, cfg.validate_sequences)
        self.sequences, self.envs, self.collector = seqs, None, None  # built at the first collection
        self._bank = None  # the sequences as windows for rollout_update, built at its first call
        self.run_dir.mkdir(parents=True, exist_ok=True)
        with atomic_path(self.run_dir / "config.json") as tmp:
            tmp.write_text(json.dumps(asdict(cfg), indent=1))

    # -- checkpoints --------------------------------------------------------------------------------
    def _payload(self) -> dict:
        return {"format": DYNA_FORMAT, "config": asdict(self.config), "step": self.iteration, "samples": self.samples,
                "init_policy": self.init_policy.state_dict(), "step_policy": self.step_policy.state_dict(),
                "value": self.value.state_dict(), "policy_optimizer": self.ppo.policy_optimizer.state_dict(),
                "value_optimizer": self.ppo.value_optimizer.state_dict(),
                "sl_optimizer": self.sl_optimizer.state_dict(),
                "rollout_optimizer": self.rollout_optimizer.state_dict(), "rng_state": self.rng.bit_generator.state,
                "best": self.best,
                **({} if self.average is None else {"step_policy_average": self.average.state_dict()})}

    def save(self, name: str = "checkpoint.pt") -> Path:
        """``name`` in the run folder; with a weight average, every ``checkpoint.pt`` also writes
        ``average.pt``: the averaged pi_step in the checkpoint's format, without the training state
        (``load_policies``, ``kin export`` and ``eval --checkpoint`` read it)."""
        path = self.run_dir / name
        payload = self._payload()
        with atomic_path(path) as tmp:
            torch.save(payload, tmp)
        if self.average is not None and name == "checkpoint.pt":
            keep = ("format", "config", "step", "samples", "init_policy")
            with atomic_path(self.run_dir / "average.pt") as tmp:
                torch.save({**{k: payload[k] for k in keep}, "step_policy": payload["step_policy_average"],
                            "weight_average": self.config.weight_average}, tmp)
        return path

    # -- one iteration ------------------------------------------------------------------------------
    def collect(self) -> tuple[dict, dict, dict, list[dict]]:
        """One iteration's transitions: in this process, or from every Ray actor (concatenated; each
        actor computed GAE along its own environments' time axis, which is exact)."""
        cfg = self.config
        if cfg.workers or cfg.ray_address:
            if self.collector is None:
                self.collector = DynaRayCollector(self.sequences, self._first_poses(), cfg, cfg.workers,
                                                  cfg.ray_address)
            return self.collector.collect(self.step_policy, self.value)
        if self.envs is None:
            tracks = [_Track(s, q, cfg.object_input, cfg.object_placement) for s, q in zip(self.sequences, self._first_poses())]
            self.envs = DynaEnvs(tracks, self.step_policy, self.controller, cfg, self.rng)
        return collect(self.envs, self.step_policy, self.value, cfg.steps, cfg.ppo.gamma, cfg.ppo.gae_lambda)

    @torch.no_grad()
    def _first_poses(self) -> list[np.ndarray]:
        """pi_init's first-frame pose of every training sequence (pi_init is not trained here), placed as
        test time places it (``start``)."""
        out = []
        for seq in self.sequences:
            w = SequenceBank([seq]).window([0], [0], min(seq.num_frames, self.init_policy.frames))
            q = self.init_policy.qpos(w.camera, w.object_input, w.object_static, DT)[0].double().numpy()
            out.append(place_start(q, seq.head_pose_input[0], self.config.start))
        return out

    def sl_update(self, batch: dict) -> dict:
        """``sl_epochs`` passes of ``L_SL`` over the collected states (one step from each stored GRU
        state): the mean action from the simulated pose integrated, against the next ground truth."""
        cfg = self.config
        opt = self.sl_optimizer
        n = batch["obs"].shape[0]
        totals, steps = {}, 0
        for _ in range(cfg.sl_epochs):
            for idx in torch.randperm(n).split(cfg.sl_minibatch):
                obs = batch["obs"][idx]
                mean, _ = self.step_policy.mean(obs[:, :CONTEXT_DIM], obs[:, CONTEXT_DIM:])
                q_input = batch["q_input"][idx]
                pred = t_finite(q_input.float(), mean, DT)
                target = sl_target(q_input, batch["gt_now"][idx], batch["gt_next"][idx], cfg.sl_correction)
                loss, terms = supervised_loss(pred, target.float(), batch["object_next"][idx].float(),
                                              batch["object_present"][idx].float(), cfg.loss)
                opt.zero_grad(set_to_none=True)
                (cfg.sl_weight * loss).backward()
                grad = nn.utils.clip_grad_norm_(self.step_policy.parameters(), cfg.grad_clip)
                if torch.isfinite(grad):
                    opt.step()
                for k, v in {"sl_loss": loss, **{f"sl_{k}": t for k, t in terms.items()}}.items():
                    totals[k] = totals.get(k, 0.0) + float(v.detach())
                steps += 1
        return {k: v / steps for k, v in totals.items()}

    def rollout_update(self) -> dict:
        """``rollout_updates`` steps of Alg. 1's loss (``kin.supervised.window_loss``: pi_step fed its own
        poses through ground-truth windows), on pi_step only: keeps the kinematic estimate that the
        one-step corrections learned from simulated states would otherwise wear away."""
        cfg = self.config
        if self._bank is None:
            self._bank = SequenceBank(self.sequences)
        totals = {}
        for _ in range(cfg.rollout_updates):
            lo, hi = cfg.rollout_window
            length = min(int(self.rng.integers(lo, hi + 1)), int(self._bank.lengths.max()))
            loss, _ = window_loss(self.init_policy, self.step_policy, self._bank.sample(self.rng, cfg.rollout_batch,
                                                                                        length), cfg.loss)
            self.rollout_optimizer.zero_grad(set_to_none=True)
            loss.backward()
            grad = nn.utils.clip_grad_norm_(self.step_policy.parameters(), cfg.grad_clip)
            if torch.isfinite(grad):
                self.rollout_optimizer.step()
            totals["rollout_loss"] = totals.get("rollout_loss", 0.0) + loss.item() / cfg.rollout_updates
        self.init_policy.zero_grad(set_to_none=True)
        return totals

    def update(self) -> dict:
        t0 = time.perf_counter()
        self.step_policy.train()
        ppo_batch, sl_batch, stats, episodes = self.collect()
        t_collect = time.perf_counter() - t0
        if self.config.rl:
            stats.update(self.ppo.update(ppo_batch))
        t_rl = time.perf_counter() - t0 - t_collect
        stats.update(self.sl_update(sl_batch))
        stats.update(self.rollout_update())
        if self.average is not None:
            update_weight_average(self.average, self.step_policy, self.config.weight_average)
        stats.update(collect_s=t_collect, rl_s=t_rl, sl_s=time.perf_counter() - t0 - t_collect - t_rl)
        n = ppo_batch["obs"].shape[0]
        self.samples += n
        self.iteration += 1
        if episodes:
            stats.update(episode_length=float(np.mean([e["length"] for e in episodes])),
                         episode_failed=float(np.mean([e["failed"] for e in episodes])))
        elapsed = time.perf_counter() - t0
        stats.update(step=self.iteration, samples=self.samples, samples_per_s=n / elapsed,
                     collect_samples_per_s=n / t_collect)
        if self.config.validate_every and self.iteration % self.config.validate_every == 0:
            stats.update(self.validate())
        return stats

    def validate(self) -> dict:
        """The closed-loop check (``kin.check``) on the check's sequences; writes ``best.pt`` when it
        improves."""
        check = closed_loop_check(self.init_policy, self.step_policy, self.controller, self.validation,
                                  self.config.failsafe_m, self.config.fall_height, start=self.config.start,
                                  residual_down=self.config.residual_down, root_momentum=self.config.root_momentum,
                                  floor_contact_time=self.config.floor_contact_time,
                                  contact_margin=self.config.contact_margin)
        best = improved_best(self.best, check, self.iteration)
        if best is not None:
            self.best = best
            self.save("best.pt")
        return check

    def train(self, iterations: int | None = None, max_minutes: float | None = None) -> list[dict]:
        cfg = self.config
        stop = cfg.iterations if iterations is None else min(cfg.iterations, self.iteration + iterations)
        with TrainingLoop(self.run_dir, "kin_dyna", self.save, self.iteration, stop, cfg.checkpoint_minutes,
                          max_minutes, self.progress, "kin dyna", "it") as loop:
            try:
                while loop.running():
                    row = self.update()
                    sl = f"{row['sl_loss']:.3f}" if "sl_loss" in row else "-"  # none with sl_epochs = 0
                    loop.record(self.iteration, row, reward=f"{row['reward']:.3f}", sl=sl,
                                sps=f"{row['samples_per_s']:.0f}")
            finally:
                if self.collector is not None:
                    self.collector.close()
                    self.collector = None
        return loop.history
