"""Position references for the servo: a velocity- and acceleration-limited motion profile
toward a target, and joint trajectories interpolated as ros2_control's
joint_trajectory_controller does. Pure (no rclpy); times in seconds, positions in metres.

:class:`MotionProfile` is computed online, one sample at a time, so a new target may come at
any instant and the profile continues from the present position and velocity.
:class:`InterpolatedTrajectory` holds the points of a trajectory_msgs/JointTrajectory (one
joint) and samples it at any time: positions only give linear segments, with velocities cubic
(Hermite) ones, with accelerations too quintic ones; the first segment starts from the
reference's state when the trajectory arrived, the last point is held after its time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple


class Reference(NamedTuple):
    """A reference sample: position (m), velocity (m/s) and acceleration (m/s^2)."""

    position: float
    velocity: float = 0.0
    acceleration: float = 0.0


class MotionProfile:
    """A reference moving toward ``target`` with ``|velocity| <= max_velocity`` and
    ``|acceleration| <= max_acceleration`` (either 0 = unlimited; both 0 = a step).

    Each :meth:`step` advances one sample of ``dt`` seconds: the velocity heads for the
    largest one from which the target can still be reached braking at ``max_acceleration``
    (the discrete braking curve, so the target is met without overshoot), changing by at
    most ``max_acceleration*dt`` per sample; the position integrates it (trapezoid rule).
    A rest-to-rest move of distance d therefore takes the time of the analytic trapezoidal
    profile, d/v_max + v_max/a_max (or 2*sqrt(d/a_max) when v_max is not reached), to within
    a few samples.
    """

    def __init__(
        self,
        dt: float,
        max_velocity: float,
        max_acceleration: float,
        position: float = 0.0,
        velocity: float = 0.0,
    ):
        self.dt = float(dt)
        self.max_velocity = float(max_velocity)
        self.max_acceleration = float(max_acceleration)
        self.state = Reference(float(position), float(velocity), 0.0)
        self.target = float(position)

    def set_target(self, target: float) -> None:
        """Head for ``target`` (m) from the present state."""
        self.target = float(target)

    def step(self) -> Reference:
        """The reference one sample later."""
        p, v, _ = self.state
        vmax, amax, dt = self.max_velocity, self.max_acceleration, self.dt
        distance = self.target - p
        if vmax == 0.0 and amax == 0.0:
            self.state = Reference(self.target)
            return self.state
        # Work along the direction of the target (away from the motion when already on it).
        direction = math.copysign(1.0, distance if distance != 0.0 else -v)
        remaining, speed = abs(distance), direction * v
        limit = math.inf if vmax == 0.0 else vmax
        if amax == 0.0:
            new_speed = min(limit, remaining / dt)
            new_p = p + direction * new_speed * dt
            reached = new_speed * dt >= remaining
        else:
            # The braking curve after this sample: the speed s' with
            # s'^2 = 2*a*(remaining - (speed + s')*dt/2), so that braking at a in whole
            # samples (trapezoid rule) ends on the target.
            a_dt = amax * dt
            left = max(remaining - 0.5 * speed * dt, 0.0)
            braking = 0.5 * (-a_dt + math.sqrt(a_dt * a_dt + 8.0 * amax * left))
            new_speed = max(speed - a_dt, min(speed + a_dt, min(limit, braking)))
            new_p = p + direction * 0.5 * (speed + new_speed) * dt
            reached = direction * (new_p - self.target) >= 0.0 and abs(new_speed) <= a_dt
        if reached:
            self.state = Reference(self.target, 0.0, -v / dt)
        else:
            new_v = direction * new_speed
            self.state = Reference(new_p, new_v, (new_v - v) / dt)
        return self.state


def _segment(start: Reference, end: Reference, duration: float, order: int, t: float) -> Reference:
    """The interpolating polynomial of a segment at ``t`` (0 ... duration): linear (order 1,
    positions), cubic Hermite (3, positions and velocities) or quintic (5, accelerations too)."""
    if duration <= 0.0:
        return end
    p0, v0, a0 = start
    p1, v1, a1 = end
    T = duration
    if order == 1:
        slope = (p1 - p0) / T
        return Reference(p0 + slope * t, slope, 0.0)
    if order == 3:
        c0, c1 = p0, v0
        c2 = (3.0 * (p1 - p0) - (2.0 * v0 + v1) * T) / T**2
        c3 = (2.0 * (p0 - p1) + (v0 + v1) * T) / T**3
        return Reference(
            c0 + t * (c1 + t * (c2 + t * c3)),
            c1 + t * (2.0 * c2 + 3.0 * c3 * t),
            2.0 * c2 + 6.0 * c3 * t,
        )
    c0, c1, c2 = p0, v0, 0.5 * a0
    h = p1 - p0 - v0 * T - 0.5 * a0 * T**2
    dv = v1 - v0 - a0 * T
    da = a1 - a0
    c3 = (20.0 * h - 8.0 * dv * T + da * T**2) / (2.0 * T**3)
    c4 = (-30.0 * h + 14.0 * dv * T - 2.0 * da * T**2) / (2.0 * T**4)
    c5 = (12.0 * h - 6.0 * dv * T + da * T**2) / (2.0 * T**5)
    return Reference(
        c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5)))),
        c1 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5))),
        2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5)),
    )


@dataclass(frozen=True)
class TrajectoryPoint:
    """One point of a trajectory: ``time`` from the trajectory's start (s), position (m) and,
    optionally, velocity (m/s) and acceleration (m/s^2)."""

    time: float
    position: float
    velocity: float | None = None
    acceleration: float | None = None


class TrajectoryError(ValueError):
    """A trajectory that cannot be followed; the message says which point and why."""


class InterpolatedTrajectory:
    """A one-joint trajectory from ``start`` (the reference's state at ``received``, s) through
    ``points`` timed from ``start_time`` (s), interpolated as joint_trajectory_controller does.

    The interpolation follows what the points carry: positions only -> linear, with velocities
    -> cubic, with accelerations too -> quintic; every point must carry the same fields. Before
    ``received`` the start state holds; after the last point its position holds at rest.
    """

    def __init__(
        self,
        start: Reference,
        received: float,
        start_time: float,
        points: Sequence[TrajectoryPoint],
    ):
        if not points:
            raise TrajectoryError("points: a trajectory needs at least one point")
        has_velocity = [p.velocity is not None for p in points]
        has_acceleration = [p.acceleration is not None for p in points]
        if len(set(has_velocity)) > 1 or len(set(has_acceleration)) > 1:
            raise TrajectoryError(
                "points: every point must give the same fields (velocities, accelerations)"
            )
        if has_acceleration[0] and not has_velocity[0]:
            raise TrajectoryError("points: accelerations need velocities too")
        self.order = 5 if has_acceleration[0] else 3 if has_velocity[0] else 1
        previous = -math.inf
        for i, p in enumerate(points):
            values = [p.time, p.position, p.velocity or 0.0, p.acceleration or 0.0]
            if not all(math.isfinite(x) for x in values):
                raise TrajectoryError(f"points[{i}]: not a finite number")
            if p.time < 0.0 or p.time <= previous:
                raise TrajectoryError(
                    f"points[{i}].time_from_start: {p.time!r} s must be >= 0 and increase"
                )
            previous = p.time
        self.received = float(received)
        self.knots = [float(received)] + [start_time + p.time for p in points]
        if self.knots[1] < self.knots[0]:
            self.knots[0] = self.knots[1]
        self.states = [Reference(*start)] + [
            Reference(p.position, p.velocity or 0.0, p.acceleration or 0.0) for p in points
        ]
        self._segment = 0

    @property
    def end_time(self) -> float:
        """When the last point is reached (s)."""
        return self.knots[-1]

    def sample(self, t: float) -> Reference:
        """The reference at time ``t`` (s); successive calls are fastest with growing ``t``."""
        knots = self.knots
        if t <= knots[0]:
            return self.states[0]
        if t >= knots[-1]:
            return Reference(self.states[-1].position)
        i = self._segment if knots[self._segment] <= t else 0
        while knots[i + 1] < t:
            i += 1
        self._segment = i
        return _segment(
            self.states[i], self.states[i + 1], knots[i + 1] - knots[i], self.order, t - knots[i]
        )
