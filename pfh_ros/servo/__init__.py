"""Servo mode: the actuator as a closed-loop positioner, pure (no rclpy).

- :mod:`~pfh_ros.servo.settings`: :class:`ServoSettings` (ROS parameters ``servo.*``) and
  :func:`load_servo_settings`.
- :mod:`~pfh_ros.servo.loop`: :class:`Servo`, the PID on one stage's position with the
  reference fed forward through the inverse model; :func:`simulate`, the servo offline.
- :mod:`~pfh_ros.servo.controller`: :class:`ServoController`, the servo with its reference
  (motion profile or trajectory) and the stroke, as the device runs it.
- :mod:`pfh_ros.compensation`: what the loop adds for the realistic actuator (the seal
  friction fed forward, the mode filter).
"""

from pfh_ros.servo.controller import PreparedTrajectory, ServoController, reachable_stroke
from pfh_ros.servo.loop import Servo, ServoRun, simulate, static_gain
from pfh_ros.servo.settings import (
    ANTI_WINDUPS,
    FEEDFORWARDS,
    PREFIX,
    SECTION,
    SERVO_SPECS,
    ServoSettings,
    load_servo_settings,
)

__all__ = [
    "ANTI_WINDUPS",
    "FEEDFORWARDS",
    "PREFIX",
    "SECTION",
    "SERVO_SPECS",
    "PreparedTrajectory",
    "Servo",
    "ServoController",
    "ServoRun",
    "ServoSettings",
    "load_servo_settings",
    "reachable_stroke",
    "simulate",
    "static_gain",
]
