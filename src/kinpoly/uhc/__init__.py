"""Universal humanoid controller (UHC): its agent-centric observation and imitation reward.

* :mod:`kinpoly.uhc.observation` - the paper's 640-D ``T_AC(q_t, qdot_t, qhat_{t+1})``
  (``from kinpoly.uhc.observation import observation``; the function is not re-exported here, so the
  name ``kinpoly.uhc.observation`` stays the module).
* :mod:`kinpoly.uhc.reward` - ``0.3 r_jr + 0.55 r_jp + 0.1 r_jv + 0.05 r_res``.
"""

from kinpoly.uhc.observation import OBS_DIM, OBS_TERMS, observation_slices
from kinpoly.uhc.reward import (REWARD_TERMS, ResidualNormalization, RewardScales, RewardWeights,
                                imitation_reward)

__all__ = [
    "OBS_DIM",
    "OBS_TERMS",
    "REWARD_TERMS",
    "ResidualNormalization",
    "RewardScales",
    "RewardWeights",
    "imitation_reward",
    "observation_slices",
]
