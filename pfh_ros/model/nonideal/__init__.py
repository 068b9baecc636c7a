"""The non-ideal actuator: hysteresis, creep, output load, fluid compliance, seal friction,
leakage and drive electronics on top of the paper's model (see :mod:`.model`)."""

from pfh_ros.model.nonideal.hysteresis import PrandtlIshlinskii
from pfh_ros.model.nonideal.model import (
    OUTPUTS,
    NonidealDiscrete,
    NonidealModel,
    NonidealState,
    NonidealStepper,
)

__all__ = [
    "OUTPUTS",
    "NonidealDiscrete",
    "NonidealModel",
    "NonidealState",
    "NonidealStepper",
    "PrandtlIshlinskii",
]
