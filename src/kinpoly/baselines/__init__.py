"""The baselines of the Kin_poly paper's Table 1, from EgoPose (Yuan & Kitani, ECCV 2019), with the
object input the paper adds to them:

* **PoseReg** (``baselines.posereg``, kinematic): a causal GRU regresses every frame's full pose from
  the camera (heading-relative) and object features; no integration, no physics.
* **EgoPose** (``baselines.egopose``, dynamics-based): a GRU policy reads the *simulated* humanoid
  (``T_AC``) and the next inputs and outputs the controller's target pose directly; it runs in the
  loop of ``kinpoly.estimate`` with the same controller and fail-safe as Kin_poly. The original trains
  it by RL; ours is trained by behaviour cloning (see that module).

``baselines.train``: their trainer (``kinpoly baselines train``), checkpoint files (``kinpoly baselines
export``) and :func:`run_baseline`, which returns an ``estimate.EstimateResult`` so that
``estimate.result_metrics`` and ``kinpoly eval`` judge them like Kin_poly.
"""

from kinpoly.baselines.egopose import EgoPoseEstimator, EgoPoseStep, egopose_loss, run_egopose
from kinpoly.baselines.posereg import FEATURE_DIM, PoseRegNet, posereg_features, posereg_loss, run_posereg
from kinpoly.baselines.train import (METHODS, BaselineConfig, BaselineTrainer, build_model, config_from_dict,
                                     export_baseline, load_baseline, model_loss, run_baseline)

__all__ = [
    "FEATURE_DIM",
    "METHODS",
    "BaselineConfig",
    "BaselineTrainer",
    "EgoPoseEstimator",
    "EgoPoseStep",
    "PoseRegNet",
    "build_model",
    "config_from_dict",
    "egopose_loss",
    "export_baseline",
    "load_baseline",
    "model_loss",
    "posereg_features",
    "posereg_loss",
    "run_baseline",
    "run_egopose",
    "run_posereg",
]
