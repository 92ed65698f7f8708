"""Evaluation metrics of the Kin_poly paper (appendix, "Evaluation Metrics Definition").

Pure functions over numpy arrays -- no simulator object: the simulator layer measures contacts,
penetration depths and foot heights and passes arrays in. Units: inputs in metres (world Z-up,
quaternions wxyz, 30 Hz frames); position metrics are reported in millimetres, E_acc in mm/frame^2,
E_root and E_cam unitless, S_inter as bools per sequence and a fraction (0..1) in :func:`summary`.

Scalar metrics (also in the :data:`METRICS` registry, keyed by their row names):

=============  ==========================  =========================================================
row key        function                    definition
=============  ==========================  =========================================================
``e_root``     :func:`root_error`          mean_t ||I - M_t Mhat_t^-1||_F, 4x4 root transforms
``mpjpe_mm``   :func:`mpjpe_mm`            root-relative mean per-joint position error, mm
``e_acc``      :func:`accel_error_mm`      mean per-joint error of 2nd differences, mm/frame^2
``fs_mm``      :func:`foot_sliding_mm`     sum over feet, mean over frame pairs of d (2 - 2^(h/H))
``pt_mm``      :func:`penetration_mm`      mean over frames of the deepest penetration, mm
``e_cam``      :func:`camera_error`        E_root on camera poses (T, 7)
=============  ==========================  =========================================================

Interaction success (S_inter): :func:`sit_success`, :func:`push_success`, :func:`step_success`,
:func:`avoid_success`, :func:`loco_success`, dispatched by :func:`interaction_success`.
Aggregation: :func:`sequence_metrics` (one row per sequence) and :func:`summary` (the table row).
Every invalid input raises :class:`kinpoly.errors.KinpolyError`.
"""

from kinpoly.metrics.aggregate import METRICS, SCALAR_KEYS, sequence_metrics, summary
from kinpoly.metrics.interaction import (
    ACTIONS,
    avoid_success,
    interaction_success,
    loco_success,
    push_success,
    sit_success,
    step_success,
)
from kinpoly.metrics.physics import FOOT_HEIGHT_THRESHOLD, foot_sliding_mm, penetration_mm
from kinpoly.metrics.pose import accel_error_mm, camera_error, mpjpe_mm, pose_transforms, root_error

__all__ = [
    "ACTIONS",
    "FOOT_HEIGHT_THRESHOLD",
    "METRICS",
    "SCALAR_KEYS",
    "accel_error_mm",
    "avoid_success",
    "camera_error",
    "foot_sliding_mm",
    "interaction_success",
    "loco_success",
    "mpjpe_mm",
    "penetration_mm",
    "pose_transforms",
    "push_success",
    "root_error",
    "sequence_metrics",
    "sit_success",
    "step_success",
    "summary",
]
