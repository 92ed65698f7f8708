"""Imitation environments in the egocentric sequences' scenes: sitting on the chair, pushing the box,
stepping onto the box, walking round the obstacle.

``VecImitationEnv`` imitates motion clips on an empty floor with one batched model. Here each
environment imitates the ground-truth motion of an egocentric sequence (``kinpoly.scene.sequence``) in a
simulator that holds the sequence's object, placed at its pose of the episode's start frame (a pushed
box where the ground truth has it then); the humanoid starts in the ground-truth state of that frame.
Every episode has its own MuJoCo model (the objects differ; building one takes about 12 ms). Actions,
observation, reward, termination and truncation are ``VecImitationEnv``'s: the controller does not see
the object; it has to act on what the target pose implies.

The model-based teacher plans with the same scene: ``expert_action`` labels each environment's state
with a ``ComputedTorqueExpert`` built for its objects, told where they are now.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from kinpoly.errors import KinpolyError
from kinpoly.scene.sequence import EgoSequence
from kinpoly.sim.simulator import HumanoidSim
from kinpoly.uhc.env import RESIDUAL_SCALE, EnvConfig, VecImitationEnv
from kinpoly.uhc.expert import ComputedTorqueExpert, ExpertConfig


class _Sims:
    """N single simulators behind ``BatchedHumanoidSim``'s ``step`` / ``diverged``."""

    def __init__(self, n: int):
        self.sims: list[HumanoidSim | None] = [None] * n

    def step(self, targets: np.ndarray, residual: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        out = [sim.step(targets[i], residual[i]) for i, sim in enumerate(self.sims)]
        return np.array([q for q, _ in out]), np.array([v for _, v in out])

    @property
    def diverged(self) -> np.ndarray:
        return np.array([sim.diverged for sim in self.sims])

    def close(self) -> None:
        self.sims = [None] * len(self.sims)


class SceneImitationEnv(VecImitationEnv):
    """N imitation environments over egocentric sequences, each in its sequence's scene (module doc)."""

    def __init__(self, sequences: Sequence[EgoSequence], n: int, config: EnvConfig = EnvConfig(),
                 seed: int = 0, expert: ExpertConfig = ExpertConfig()):
        self.sequences = [s for s in sequences if s.num_frames >= 2]
        if not self.sequences:
            raise KinpolyError("no egocentric sequences of 2 frames or more to imitate")
        self.expert_config = expert
        self._plain_expert = ComputedTorqueExpert(expert)
        self.experts: list[ComputedTorqueExpert] = [self._plain_expert] * n
        super().__init__([s.clip() for s in self.sequences], n, config, seed)

    def _make_sim(self) -> _Sims:
        return _Sims(self.n)

    def _place(self, idx: np.ndarray, starts: np.ndarray) -> None:
        for i, start in zip(idx, starts):
            k = int(self.refs.clip_of_frame[start])
            obj = self.sequences[k].scene_object(frame=int(start - self.refs.clip_start[k]))
            objects = () if obj is None else (obj,)
            sim = HumanoidSim(objects=objects)
            sim.reset(self._qpos[i], self._qvel[i])
            self.sim.sims[i] = sim
            self.experts[i] = ComputedTorqueExpert(self.expert_config, objects) if objects else self._plain_expert

    def sequence_index(self) -> np.ndarray:
        """(N,) the sequence each environment imitates now."""
        return self.refs.clip_of_frame[self.frame]

    def expert_action(self) -> np.ndarray:
        """(N, 75) the teacher's action for every environment's current state, planned in its scene, in
        action units (the residual divided by ``RESIDUAL_SCALE``)."""
        qpos, qvel, target, target_vel = self.tracking_state()
        raw = np.concatenate([e.action(qpos[i], qvel[i], target[i], target_vel[i], self.sim.sims[i].scene_qpos)
                              for i, e in enumerate(self.experts)])
        raw[:, 69:] /= RESIDUAL_SCALE
        return raw
