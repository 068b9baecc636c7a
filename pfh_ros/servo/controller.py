"""The servo as the device runs it, pure: :class:`ServoController` adds to the loop of
:mod:`pfh_ros.servo.loop` the reference (a :class:`~pfh_ros.trajectory.MotionProfile` toward a
position target or a :class:`~pfh_ros.trajectory.InterpolatedTrajectory`), targets clamped to
the stroke the stage reaches between the drive's limits (:func:`reachable_stroke`) and the
error it keeps; :class:`PreparedTrajectory` is a trajectory interpolated by another thread,
ready to be installed."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

from pfh_ros.drive.outcome import Outcome
from pfh_ros.model.params import ActuatorParams
from pfh_ros.servo.loop import Servo, static_gain
from pfh_ros.servo.settings import ServoSettings
from pfh_ros.trajectory import InterpolatedTrajectory, MotionProfile, Reference, TrajectoryPoint


@dataclass
class PreparedTrajectory:
    """A trajectory interpolated ahead of its installation (:meth:`ServoController.prepare`):
    whether a point was clamped, the start it was timed from (s), whether that start is the
    instant of installation (``now``) and the servo's time base it was prepared on."""

    trajectory: InterpolatedTrajectory
    clamped: bool
    start_time: float
    now: bool
    origin_ns: int = 0


class ServoController:
    """The servo with its reference, as the device runs it: one :meth:`step` per sample.

    The reference is a :class:`~pfh_ros.trajectory.MotionProfile` toward the last position
    target (:meth:`set_target`) or the last :class:`~pfh_ros.trajectory.InterpolatedTrajectory`
    (:meth:`set_trajectory`), each replacing the other from the present reference. Targets
    outside the stroke the stage reaches between v_min and v_max (through the static gain)
    are clamped; non-finite ones refused (the device counts both).
    """

    def __init__(
        self,
        settings: ServoSettings,
        params: ActuatorParams,
        dt: float,
        v_min: float,
        v_max: float,
        slew_rate_limit: float = 0.0,
    ):
        self.settings = settings
        self.servo = Servo(settings, params, dt, v_min, v_max, slew_rate_limit)
        self.stroke = reachable_stroke(params, settings.stage, v_min, v_max)
        self.dt = float(dt)
        self.profile = MotionProfile(dt, settings.max_velocity, settings.max_acceleration)
        self.trajectory: InterpolatedTrajectory | None = None
        self.reference = Reference(0.0)
        self.time = 0.0
        self.error = 0.0

    def clamp(self, position: float) -> tuple[float, bool]:
        """``position`` limited to the reachable stroke, and whether it was outside."""
        low, high = self.stroke
        clamped = min(max(position, low), high)
        return clamped, clamped != position

    def start(
        self,
        position: float,
        voltage: float,
        time: float,
        resume: ServoController | None = None,
    ) -> None:
        """Switch on at the measured ``position`` (m) with ``voltage`` applied at ``time`` (s):
        the reference holds the position; or, given the controller of the old settings
        (``resume``), the motion goes on from where it is (:meth:`resume`), without a step."""
        self.time = float(time)
        self.reference = Reference(float(position))
        self.profile = MotionProfile(
            self.dt, self.settings.max_velocity, self.settings.max_acceleration, position
        )
        self.trajectory = None
        self.error = 0.0
        if resume is not None:
            self.resume(resume)
        self.servo.start(position, voltage, self.reference)

    def resume(self, other: ServoController) -> None:
        """Take over the motion of ``other`` (a controller of the old settings) where it is:
        its reference, target or trajectory and time, the limits of these settings applied
        from here on."""
        self.time = other.time
        self.reference = other.reference
        self.trajectory = other.trajectory
        self.profile = MotionProfile(
            self.dt,
            self.settings.max_velocity,
            self.settings.max_acceleration,
            other.profile.state.position,
            other.profile.state.velocity,
        )
        self.profile.set_target(self.clamp(other.profile.target)[0])
        if self.trajectory is not None:
            self.trajectory.stroke = self.stroke

    def set_target(self, position: float) -> Outcome:
        """A new position target (m): accepted, clamped (to the stroke) or refused (not
        finite)."""
        if not math.isfinite(position):
            return Outcome.REFUSED
        target, clamped = self.clamp(float(position))
        self.profile = MotionProfile(
            self.dt,
            self.settings.max_velocity,
            self.settings.max_acceleration,
            self.reference.position,
            self.reference.velocity,
        )
        self.profile.set_target(target)
        self.trajectory = None
        return Outcome.CLAMPED if clamped else Outcome.ACCEPTED

    def set_trajectory(
        self,
        start_time: float | None,
        points: Sequence[TrajectoryPoint],
        measured: Reference | None = None,
    ) -> Outcome:
        """A new trajectory; ``start_time`` (s on the controller's clock) None = now. It starts
        from the ``measured`` state of the stage (joint_trajectory_controller's default), or
        from the present reference with ``interpolate_from_desired_state`` (or no
        measurement): accepted, or clamped (a point beyond the stroke); a trajectory that
        cannot be followed (its interpolation not finite or swinging far beyond the stroke)
        raises TrajectoryError. Every reference it gives lies in the stroke. The same as
        :meth:`prepare` then :meth:`install`."""
        start = self.time if start_time is None else start_time
        return self.install(self.prepare(start, points, start_time is None), measured)

    def prepare(
        self, start_time: float, points: Sequence[TrajectoryPoint], now: bool = False
    ) -> PreparedTrajectory:
        """The work of a trajectory that does not depend on the present state, for another
        thread to do: the points clamped into the stroke and interpolated, timed from
        ``start_time`` (s on the controller's clock; ``now``: the instant it is installed
        instead). Changes nothing here; TrajectoryError as :meth:`set_trajectory`."""
        clamped_any = False
        kept = []
        for p in points:
            position, clamped = self.clamp(p.position)
            if clamped and math.isfinite(p.position):  # NaN goes on to be refused
                clamped_any = True
                p = dataclasses.replace(p, position=position)
            kept.append(p)
        placeholder = Reference(kept[0].position if kept else 0.0)
        trajectory = InterpolatedTrajectory(placeholder, start_time, start_time, kept, self.stroke)
        return PreparedTrajectory(trajectory, clamped_any, start_time, now)

    def install(self, prepared: PreparedTrajectory, measured: Reference | None = None) -> Outcome:
        """Follow a :meth:`prepare` d trajectory from now (a few microseconds: only its first
        segment is worked out, from the measured state or the reference as
        :meth:`set_trajectory` says)."""
        origin = self.reference
        if measured is not None and not self.settings.interpolate_from_desired_state:
            origin = Reference(self.clamp(measured.position)[0], measured.velocity)
        trajectory = prepared.trajectory
        trajectory.stroke = self.stroke
        shift = self.time - prepared.start_time if prepared.now else 0.0
        trajectory.rebase(origin, self.time, shift)
        self.trajectory = trajectory
        return Outcome.CLAMPED if prepared.clamped else Outcome.ACCEPTED

    def _next_reference(self, time: float) -> Reference:
        if self.trajectory is not None:
            return self.trajectory.sample(time)
        return self.profile.step()

    def step(self, position: float, ahead_time: float | None = None) -> float:
        """One sample: from the measured ``position`` (m) now, the voltage (V) for the next
        step; the reference moves on to the next sample (:attr:`reference`), at
        ``ahead_time`` (s; default one step on)."""
        ahead_time = self.time + self.dt if ahead_time is None else ahead_time
        ahead = self._next_reference(ahead_time)
        self.error = self.reference.position - position
        voltage = self.servo.update(position, self.reference.position, ahead)
        self.reference = ahead
        self.time = ahead_time
        return voltage


def reachable_stroke(
    params: ActuatorParams, stage: str, v_min: float, v_max: float
) -> tuple[float, float]:
    """The stage's positions at v_min and v_max through the static gain (m), low first."""
    gain = static_gain(params, stage)
    ends = sorted((gain * v_min, gain * v_max))
    return ends[0], ends[1]
