"""The non-ideal actuator: hysteresis, creep, output load, fluid compliance, seal friction,
leakage and drive electronics on top of the paper's model (see :mod:`.model`)."""
from .hysteresis import PrandtlIshlinskii
from .model import (OUTPUTS, NonidealDiscrete, NonidealModel, NonidealState, NonidealStepper,
                    NonidealTrajectory, make_model)

__all__ = ["OUTPUTS", "NonidealDiscrete", "NonidealModel", "NonidealState", "NonidealStepper",
           "NonidealTrajectory", "PrandtlIshlinskii", "make_model"]
