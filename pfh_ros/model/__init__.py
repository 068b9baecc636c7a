"""The actuator's physics, pure (no rclpy).

- :mod:`~pfh_ros.model.params`: the parameters of the paper's Tables 1 and 2 and of the
  non-ideal effects, their schema (:data:`~pfh_ros.model.params.MODEL_SPECS`) and loader.
- :mod:`~pfh_ros.model.names`: the stages' and the holds' names (imports nothing).
- :mod:`~pfh_ros.model.protocol`: what every model offers (rest state, discretisation,
  simulation into one trajectory type, a real-time stepper, DC gain and frequency response).
- :mod:`~pfh_ros.model.factory`: :func:`~pfh_ros.model.factory.make_model`, which picks the
  model the parameters call for.
- :mod:`~pfh_ros.model.linear`: the paper's bond graph as a state space, its exact
  discretisation, a real-time stepper and a batch simulator.
- :mod:`~pfh_ros.model.nonideal`: the same chain with hysteresis, creep, load, fluid, friction,
  leakage and drive electronics.
"""
