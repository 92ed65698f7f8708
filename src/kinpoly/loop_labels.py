"""The teacher's labels on the closed loop's states (ours), for distilling the controller where it is used.

``uhc.distill`` teaches the controller on states near a ground-truth motion: its target is the next
frame of a clip. In ``kinpoly estimate`` its target is the kinematic policy's next pose, computed from
the *simulated* one: a target that is always one frame ahead of wherever the humanoid is, and that
pulls it towards the camera. The two differ most where the body must rise onto a step box: on the
val split with the shipped policy (3 repeats), the model-based teacher as the loop's controller stepped
up 88% of the time, the learned controllers 64% (``uhc_scene.pt``) and 27-42% (``uhc_scene2.pt``),
most failures with a foot on the box and the root never up (docs/RESULTS.md, "Controller labels from the
closed loop").

:class:`LoopLabeller` runs that loop (``estimate.StreamingEstimator``: a given kinematic policy, the
fail-safe, the scene object simulated) on training sequences, one after another in a random order, with
the student controller acting (its mean plus N(0, ``noise``) action units), and labels the observation
of every frame with the teacher's action (``uhc.expert``, planning with the sequence's object and the
loop's body margin) for the same state, target and target velocity: DAgger on the closed loop's own
states. ``uhc.distill`` adds those labels to its buffer (``DistillConfig.loop_frames`` per iteration).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Sequence

import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.estimate import EstimateConfig, StreamingEstimator, _FastPath, check_inputs, estimate_sequence_inputs
from kinpoly.kin.supervised import load_policies
from kinpoly.scene.sequence import EgoSequence
from kinpoly.uhc import fast as uhc_fast
from kinpoly.uhc.env import RESIDUAL_SCALE
from kinpoly.uhc.expert import ComputedTorqueExpert, ExpertConfig

NU = 69  # hinge PD targets; the last 6 action entries are the residual root force/torque


class _LabellingPath(_FastPath):
    """The estimator's fast per-frame calls, with a control step that records (observation, teacher
    label) and executes the student's noisy mean instead of the estimator's controller."""

    def __init__(self, expert: ExpertConfig, noise: float, rng: np.random.Generator):
        self.expert, self.noise, self.rng = expert, noise, rng
        self.student = None  # uhc_fast.controller_mean of the policy being trained (set per collection)
        self.teacher: ComputedTorqueExpert | None = None
        self.obs: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []

    @staticmethod
    def controller(controller):
        return controller  # unused: the control step acts with ``student``

    def start(self, sim) -> None:
        super().start(sim)
        self.teacher = ComputedTorqueExpert(replace(self.expert, body_margin=sim.config.contact_margin),
                                            sim.config.objects)

    def control(self, controller, q_sim, qvel, q_kin, target_vel, sim_fk, kin_fk, scene_qpos):
        obs = uhc_fast.observation(q_sim, qvel, q_kin, sim_fk, kin_fk)
        label = self.teacher.action(q_sim, qvel, q_kin, target_vel, scene_qpos)[0]
        label[NU:] /= RESIDUAL_SCALE  # the environment's action units, as uhc.distill's labels
        self.obs.append(obs)
        self.labels.append(label)
        action = self.student(obs).astype(np.float64)
        if self.noise > 0:
            action = action + self.noise * self.rng.standard_normal(action.shape)
        return q_kin[7:] + action[:NU], action[NU:] * RESIDUAL_SCALE


class LoopLabeller:
    """Teacher-labelled states of the closed loop (module docstring) on ``sequences`` with the kinematic
    policy of ``kin_checkpoint``. An episode runs one sequence from its first frame to its last and
    carries over from one :meth:`collect` to the next."""

    def __init__(self, sequences: Sequence[EgoSequence], kin_checkpoint, expert: ExpertConfig = ExpertConfig(),
                 noise: float = 0.1, seed: int = 0, config: EstimateConfig = EstimateConfig()):
        self.sequences = list(sequences)
        if not self.sequences:
            raise KinpolyError("the closed-loop labels need at least one egocentric sequence")
        self.init_policy, self.step_policy, _ = load_policies(kin_checkpoint)
        self.rng = np.random.default_rng(seed)
        self.path = _LabellingPath(expert, noise, self.rng)
        self.config = config
        self.episodes = 0
        self._est: StreamingEstimator | None = None
        self._camera = self._objects = None
        self._t = 0

    def _begin(self) -> None:
        seq = self.sequences[int(self.rng.integers(len(self.sequences)))]
        inputs = estimate_sequence_inputs(seq)
        self._camera, self._objects = check_inputs(inputs["camera"], inputs["object_class"], inputs["object_pose"])
        self._est = StreamingEstimator(self.init_policy, self.step_policy, None, inputs["object_class"],
                                       inputs["object_size"], self.config, path=self.path)
        self._t = 0
        self.episodes += 1

    def collect(self, policy, frames: int) -> tuple[np.ndarray, np.ndarray, dict]:
        """About ``frames`` (at least that many) labelled frames with the student ``policy`` (a
        ``GaussianPolicy``, its current weights) acting: observations (n, 640) and teacher actions (n, 75),
        and stats (``loop_resets_per_1000``: fail-safe resets per 1000 frames, ``loop_episodes``)."""
        self.path.student = uhc_fast.controller_mean(policy)
        self.path.obs, self.path.labels = [], []
        resets = 0
        while len(self.path.labels) < frames:
            if self._est is None or self._t >= len(self._camera):
                self._begin()
            before = len(self._est.resets)
            self._est.push(self._camera[self._t], None if self._objects is None else self._objects[self._t])
            resets += len(self._est.resets) - before
            self._t += 1
        n = len(self.path.labels)
        stats = {"loop_resets_per_1000": 1000.0 * resets / n, "loop_episodes": self.episodes}
        return np.array(self.path.obs), np.array(self.path.labels), stats
