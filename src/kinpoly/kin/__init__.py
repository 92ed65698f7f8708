"""The kinematic policy (paper Sec. 3.2): what it sees, how its action becomes a pose, its networks and
its supervised training (Alg. 1).

* :mod:`kinpoly.kin.context` - ``T_AC(q_t, o_{t+1}, h_{t+1})``, the 107-D ``c_t`` of ``pi_step``, and
  the per-frame scene features of ``pi_init``.
* :mod:`kinpoly.kin.integrate` - ``T_finite`` (action (B, 144) -> next qpos, dt = 1/30 s) and its
  inverse (ground-truth actions).
* :mod:`kinpoly.kin.networks` - ``pi_init`` (GRU) and ``pi_step`` (GRU 1024 + MLP (1024, 512, 256),
  fixed-std Gaussian).
* :mod:`kinpoly.kin.supervised` - ``L_SL`` with its named terms, the autoregressive rollout, the trainer.
"""

from kinpoly.kin.context import CONTEXT_DIM, CONTEXT_TERMS, DT, INIT_CONTEXT_DIM, context, context_slices
from kinpoly.kin.integrate import ACTION_DIM, t_finite, t_finite_inverse
from kinpoly.kin.networks import INIT_OUTPUT_DIM, InitPolicy, NetworkConfig, StepPolicy, build_policies
from kinpoly.kin.supervised import (LOSS_TERMS, LossWeights, SLConfig, SupervisedTrainer, estimate_sequence,
                                    load_policies, rollout, supervised_loss)

__all__ = [
    "ACTION_DIM",
    "CONTEXT_DIM",
    "CONTEXT_TERMS",
    "DT",
    "INIT_CONTEXT_DIM",
    "INIT_OUTPUT_DIM",
    "LOSS_TERMS",
    "InitPolicy",
    "LossWeights",
    "NetworkConfig",
    "SLConfig",
    "StepPolicy",
    "SupervisedTrainer",
    "build_policies",
    "context",
    "context_slices",
    "estimate_sequence",
    "load_policies",
    "rollout",
    "supervised_loss",
    "t_finite",
    "t_finite_inverse",
]
