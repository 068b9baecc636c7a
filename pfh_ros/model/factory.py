"""The model a parameter set calls for. Nothing in :mod:`pfh_ros.model` imports this module,
so it may import every model."""

from __future__ import annotations

from pfh_ros.model.params import ActuatorParams
from pfh_ros.model.protocol import Model


def make_model(params: ActuatorParams) -> Model:
    """The model the parameters call for: :class:`~pfh_ros.model.linear.ActuatorModel` when
    no non-ideal effect is on (the paper's, exact and fastest), else
    :class:`~pfh_ros.model.nonideal.NonidealModel` (imported only then: it compiles its
    kernel with numba)."""
    if params.effects:
        from pfh_ros.model.nonideal import NonidealModel

        return NonidealModel(params)
    from pfh_ros.model.linear import ActuatorModel

    return ActuatorModel(params)
