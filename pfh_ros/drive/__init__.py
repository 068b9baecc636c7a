"""The parts of :class:`pfh_ros.device.Device`, each pure and small (no rclpy, no settings
class: each takes the values it acts on).

- :mod:`~pfh_ros.drive.outcome`: what became of a command (:class:`~.outcome.Outcome`);
- :mod:`~pfh_ros.drive.timelock`: simulated time locked to a clock (:class:`~.timelock.TimeLock`);
- :mod:`~pfh_ros.drive.path`: the voltage command path, clamp, slew limit, watchdog and enable
  (:class:`~.path.DrivePath`);
- :mod:`~pfh_ros.drive.servo_switch`: servo mode on and off, and its targets
  (:class:`~.servo_switch.ServoSwitch`);
- :mod:`~pfh_ros.drive.output`: the published sample and its noise (:class:`~.output.Sample`,
  :class:`~.output.Noise`);
- :mod:`~pfh_ros.drive.diagnostics`: the one set of counters, the status snapshot and the
  OK/WARN/ERROR rules (:class:`~.diagnostics.Counters`, :func:`~.diagnostics.diagnose`).

This package imports none of its modules, so that :mod:`pfh_ros.servo` can take the outcome
without importing the device.
"""
