"""The simulator: one humanoid (``HumanoidSim``) or many at once (``BatchedHumanoidSim``), 30 Hz control
steps of 15 MuJoCo physics steps with PD targets and a residual root force held in C."""

from kinpoly.sim.batched import BatchedHumanoidSim
from kinpoly.sim.simulator import (
    CONTROL_DT,
    CONTROL_SUBSTEPS,
    Contacts,
    HumanoidSim,
    joint_deviation,
    landing_penetration,
    root_pd_residual,
)

__all__ = [
    "CONTROL_DT", "CONTROL_SUBSTEPS", "BatchedHumanoidSim", "Contacts", "HumanoidSim",
    "joint_deviation", "landing_penetration", "root_pd_residual",
]
