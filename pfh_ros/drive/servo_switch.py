"""Servo mode switched on and off, and the targets given to it: one place that counts them.

:class:`ServoSwitch` holds the :class:`~pfh_ros.servo.ServoController` while servo mode is on
(None while off), its time base (the clock instant it started at) and counts the targets and
trajectories it is given, taken, clamped or refused, and the samples whose output was limited.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from pfh_ros.drive.diagnostics import Counters
from pfh_ros.drive.outcome import Outcome
from pfh_ros.drive.path import Limits
from pfh_ros.model.params import ActuatorParams
from pfh_ros.servo import PreparedTrajectory, ServoController, ServoSettings
from pfh_ros.trajectory import Reference, TrajectoryError, TrajectoryPoint, check_acceptance


class ServoSwitch:
    """Servo mode of the device; ``settings`` None = no servo available."""

    def __init__(self, settings: ServoSettings | None, counters: Counters):
        self.settings = settings
        self.counters = counters
        self.controller: ServoController | None = None
        #: The clock instant (ns) of the servo's time 0.
        self.origin_ns = 0
        #: Why the last trajectory was refused ("" if it was not).
        self.refusal = ""

    @property
    def on(self) -> bool:
        """Whether the servo drives the stage."""
        return self.controller is not None

    def start(
        self,
        params: ActuatorParams,
        limits: Limits,
        origin_ns: int,
        position: float,
        voltage: float,
        resume: bool = False,
    ) -> None:
        """(Re)start the servo on the model of ``params`` within the drive's ``limits``,
        bumplessly at the measured ``position`` (m) with ``voltage`` (V) applied, its time 0
        at the clock's ``origin_ns``, holding the position; with ``resume`` (new settings
        while on), its motion goes on from where it is, on its time base."""
        dt, v_min, v_max = 1.0 / limits.rate_hz, limits.v_min, limits.v_max
        old = self.controller if resume else None
        self.controller = ServoController(
            self.settings, params, dt, v_min, v_max, limits.slew_rate_limit
        )
        if old is None:
            self.origin_ns = origin_ns
        self.controller.start(position, voltage, 0.0 if old is None else old.time, old)

    def stop(self) -> None:
        """Servo mode off."""
        self.controller = None

    def seconds(self, stamp_ns: int) -> float:
        """A clock instant on the servo's time base (s since it started)."""
        return (stamp_ns - self.origin_ns) / 1e9

    def step(self, position: float, stamp_ns: int) -> float:
        """The voltage (V) for the step to the sample at ``stamp_ns`` from the measured
        ``position`` (m); a sample whose output was limited is counted."""
        controller = self.controller
        voltage = controller.step(position, self.seconds(stamp_ns))
        if controller.servo.saturated:
            self.counters.servo_saturations += 1
        return voltage

    def target(self, position: float) -> Outcome:
        """A position target (m); counted."""
        if self.controller is None:
            return self._count(Outcome.NOT_SERVO)
        return self._count(self.controller.set_target(position))

    def trajectory(
        self,
        points: Sequence[TrajectoryPoint],
        start_ns: int | None,
        now_ns: int,
        measured: Reference | None = None,
    ) -> Outcome:
        """A trajectory from ``start_ns`` (None = now) received at ``now_ns``, starting from
        the ``measured`` state (see :meth:`ServoController.set_trajectory`), held to
        joint_trajectory_controller's acceptance rules and to ``max_trajectory_points``;
        counted, the reason of a refusal in :attr:`refusal`."""
        self.refusal = ""
        if self.controller is None:
            return self._count(Outcome.NOT_SERVO)
        try:
            prepared = self.prepare(points, start_ns, now_ns)
        except TrajectoryError as exc:
            self.refusal = str(exc)
            return self._count(Outcome.REFUSED)
        return self.install(prepared, measured)

    def prepare(
        self, points: Sequence[TrajectoryPoint], start_ns: int | None, now_ns: int
    ) -> PreparedTrajectory:
        """The checks and the interpolation of a trajectory (see :meth:`trajectory`), for a
        thread other than the loop's: it only reads the servo. TrajectoryError saying why it
        is refused (not counted: :meth:`refuse` it)."""
        controller = self.controller
        if controller is None:
            raise TrajectoryError("servo mode is off")
        s = controller.settings
        if len(points) > s.max_trajectory_points:
            raise TrajectoryError(
                f"points: {len(points)}, more than servo.max_trajectory_points "
                f"{s.max_trajectory_points}"
            )
        check_acceptance(points, start_ns or 0, now_ns, s.allow_nonzero_velocity_at_trajectory_end)
        start = self.seconds(start_ns if start_ns is not None else now_ns)
        prepared = controller.prepare(start, points, now=start_ns is None)
        prepared.origin_ns = self.origin_ns
        return prepared

    def install(self, prepared: PreparedTrajectory, measured: Reference | None = None) -> Outcome:
        """Follow a :meth:`prepare` d trajectory from the ``measured`` state; counted."""
        self.refusal = ""
        if self.controller is None:
            return self._count(Outcome.NOT_SERVO)
        try:
            if prepared.origin_ns != self.origin_ns:
                raise TrajectoryError("the servo started again while it was prepared")
            outcome = self.controller.install(prepared, measured)
        except TrajectoryError as exc:
            self.refusal = str(exc)
            outcome = Outcome.REFUSED
        return self._count(outcome)

    def refuse(self) -> None:
        """Count a target refused before it reached the servo (e.g. an unknown joint)."""
        self.counters.refused_targets += 1

    def _count(self, outcome: Outcome) -> Outcome:
        c = self.counters
        if outcome in (Outcome.REFUSED, Outcome.NOT_SERVO):
            c.refused_targets += 1
        else:
            c.position_commands += 1
            if outcome is Outcome.CLAMPED:
                c.clamped_targets += 1
        return outcome

    def status(self) -> dict[str, Any]:
        """The servo's part of the device's status (empty while off)."""
        servo = self.controller
        if servo is None:
            return {}
        target = servo.profile.target if servo.trajectory is None else servo.reference.position
        return dict(
            servo=True,
            servo_stage=servo.settings.stage,
            servo_target=target,
            servo_error=servo.error,
            servo_friction=servo.servo.friction_on,
            servo_saturated=servo.servo.saturated,
        )
