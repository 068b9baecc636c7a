"""Position references for the servo: a velocity- and acceleration-limited motion profile
toward a target, and joint trajectories interpolated as ros2_control's
joint_trajectory_controller does. Pure (no rclpy); times in seconds, positions in metres.

:class:`MotionProfile` is computed online, one sample at a time, so a new target may come at
any instant and the profile continues from the present position and velocity.
:class:`InterpolatedTrajectory` holds the points of a trajectory_msgs/JointTrajectory (one
joint) and samples it at any time: positions only give linear segments, with velocities cubic
(Hermite) ones, with accelerations too quintic ones; the first segment starts from the state
given when the trajectory arrived, the last point is held after its time. Given the stroke, a
trajectory whose interpolation overflows or swings far beyond it is refused, and every sample
is kept inside it.

:func:`joint_points` reads one joint's points from a trajectory message, :func:`check_acceptance`
holds them to joint_trajectory_controller's acceptance rules (``validate_trajectory_msg``);
:func:`stamp_ns` and :func:`duration_s` read its times as builtin_interfaces defines them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np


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


def _coefficients(
    start: Reference, end: Reference, duration: float, order: int
) -> tuple[float, ...]:
    """The interpolating polynomial of a segment, c0 ... c5 (ascending powers of the time
    since its start): linear (order 1, positions), cubic Hermite (3, positions and velocities)
    or quintic (5, accelerations too). A segment of no duration is its end point."""
    p0, v0, a0 = start
    p1, v1, a1 = end
    T = duration
    if T <= 0.0:
        return (p1, v1, 0.5 * a1, 0.0, 0.0, 0.0)
    if order == 1:
        return (p0, (p1 - p0) / T, 0.0, 0.0, 0.0, 0.0)
    if order == 3:
        c2 = (3.0 * (p1 - p0) - (2.0 * v0 + v1) * T) / T**2
        c3 = (2.0 * (p0 - p1) + (v0 + v1) * T) / T**3
        return (p0, v0, c2, c3, 0.0, 0.0)
    h = p1 - p0 - v0 * T - 0.5 * a0 * T**2
    dv = v1 - v0 - a0 * T
    da = a1 - a0
    c3 = (20.0 * h - 8.0 * dv * T + da * T**2) / (2.0 * T**3)
    c4 = (-30.0 * h + 14.0 * dv * T - 2.0 * da * T**2) / (2.0 * T**4)
    c5 = (12.0 * h - 6.0 * dv * T + da * T**2) / (2.0 * T**5)
    return (p0, v0, 0.5 * a0, c3, c4, c5)


def _evaluate(c: tuple[float, ...], t: float) -> Reference:
    """A segment's polynomial ``c`` (see :func:`_coefficients`) at ``t``: position, velocity,
    acceleration."""
    c0, c1, c2, c3, c4, c5 = c
    return Reference(
        c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5)))),
        c1 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5))),
        2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5)),
    )


#: Samples per segment at which :class:`InterpolatedTrajectory` checks the swing of its
#: interpolation beyond the stroke (besides the points themselves).
SWING_SAMPLES = 32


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
    """A one-joint trajectory from ``start`` (the state at ``received``, s) through ``points``
    timed from ``start_time`` (s), interpolated as joint_trajectory_controller does.

    The interpolation follows what the points carry: positions only -> linear, with velocities
    -> cubic, with accelerations too -> quintic; every point must carry the same fields. Before
    ``received`` the start state holds; after the last point its position holds at rest.

    With ``stroke`` (low, high in m), the interpolation must stay finite and within one stroke's
    length of it (checked at the points and :data:`SWING_SAMPLES` instants of each segment):
    boundary velocities of 1e5 m/s, which swing it hundreds of metres away, are refused, not
    followed; and each sample is clamped into the stroke (at rest where clamped).
    """

    def __init__(
        self,
        start: Reference,
        received: float,
        start_time: float,
        points: Sequence[TrajectoryPoint],
        stroke: tuple[float, float] | None = None,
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
        self.coefficients = [
            _coefficients(a, b, t1 - t0, self.order)
            for a, b, t0, t1 in zip(
                self.states, self.states[1:], self.knots, self.knots[1:], strict=False
            )
        ]
        self.stroke = stroke
        if stroke is not None:
            self._check_swing(*stroke)
        self._segment = 0

    def rebase(self, start: Reference, received: float, shift: float = 0.0) -> None:
        """Start from ``start`` at ``received`` (s) instead, every point ``shift`` s later:
        only the first segment is worked out again (the others depend on their durations
        alone), so that a trajectory built elsewhere is installed in a few microseconds plus
        the shift. TrajectoryError if the new first segment swings beyond the stroke."""
        if shift:
            self.knots[1:] = [k + shift for k in self.knots[1:]]
        self.received = float(received)
        self.knots[0] = min(self.received, self.knots[1])
        self.states[0] = Reference(*start)
        self.coefficients[0] = _coefficients(
            self.states[0], self.states[1], self.knots[1] - self.knots[0], self.order
        )
        self._segment = 0
        if self.stroke is not None:
            self._check_swing(*self.stroke, segments=1)

    def _check_swing(self, low: float, high: float, segments: int | None = None) -> None:
        """Refuse an interpolation (its first ``segments``; default all) that is not finite
        or leaves the stroke by more than its length (TrajectoryError naming the segment)."""
        c = np.array(self.coefficients[:segments])
        durations = np.diff(np.array(self.knots[: None if segments is None else segments + 1]))
        durations = durations[:, None]
        t = durations * np.linspace(0.0, 1.0, SWING_SAMPLES)[None, :]
        with np.errstate(all="ignore"):
            x = c[:, 5:6]
            for k in range(4, -1, -1):
                x = x * t + c[:, k : k + 1]
        span = high - low
        bad = ~np.all(np.isfinite(c), axis=1) | ~np.all(np.isfinite(x), axis=1)
        bad |= (x.min(axis=1) < low - span) | (x.max(axis=1) > high + span)
        if np.any(bad):
            i = int(np.argmax(bad))
            reach = (
                "is not finite"
                if not np.all(np.isfinite(x[i]))
                else (f"reaches {x[i].min():.6g} ... {x[i].max():.6g} m")
            )
            before = "the start" if i == 0 else f"points[{i - 1}]"
            raise TrajectoryError(
                f"points[{i}]: the interpolation from {before} {reach}, beyond the stroke "
                f"[{low:.6g}, {high:.6g}] m by more than its length (velocities or "
                "accelerations too large for the segment's time)"
            )

    @property
    def end_time(self) -> float:
        """When the last point is reached (s)."""
        return self.knots[-1]

    def sample(self, t: float) -> Reference:
        """The reference at time ``t`` (s); successive calls are fastest with growing ``t``."""
        knots = self.knots
        if t <= knots[0]:
            reference = self.states[0]
        elif t >= knots[-1]:
            reference = Reference(self.states[-1].position)
        else:
            i = self._segment if knots[self._segment] <= t else 0
            while knots[i + 1] < t:
                i += 1
            self._segment = i
            reference = _evaluate(self.coefficients[i], t - knots[i])
        if self.stroke is not None:
            low, high = self.stroke
            if not low <= reference.position <= high:
                return Reference(min(max(reference.position, low), high))
        return reference


#: joint_trajectory_controller's tolerance for "zero" velocity at the last point:
#: std::numeric_limits<float>::epsilon().
FLOAT_EPSILON = float(np.finfo(np.float32).eps)
NANOSECONDS = 1_000_000_000


def duration_s(sec: int, nanosec: int, what: str) -> float:
    """A builtin_interfaces/Duration in seconds; its ``nanosec`` must lie in [0, 1e9), as the
    message defines it (TrajectoryError naming ``what`` if not)."""
    if not 0 <= nanosec < NANOSECONDS:
        raise TrajectoryError(f"{what}.nanosec: {nanosec} must be in [0, 1e9)")
    return sec + nanosec * 1e-9


def stamp_ns(sec: int, nanosec: int, what: str = "header.stamp") -> int:
    """A builtin_interfaces/Time in nanoseconds; ``nanosec`` in [0, 1e9) and the time not
    negative (rclcpp::Time refuses a negative one), else TrajectoryError."""
    if not 0 <= nanosec < NANOSECONDS:
        raise TrajectoryError(f"{what}.nanosec: {nanosec} must be in [0, 1e9)")
    if sec < 0:
        raise TrajectoryError(f"{what}: {sec} s is negative")
    return sec * NANOSECONDS + nanosec


def joint_points(
    msg: Any, joint: str, known: Sequence[str], limit: int
) -> tuple[list[TrajectoryPoint], int | None]:
    """The points of ``joint`` and the stamp (ns; None for 0 = now) of a
    trajectory_msgs/JointTrajectory ``msg`` (read by its fields); TrajectoryError if it names
    joints not in ``known`` or not ``joint``, has more than ``limit`` points (named
    ``servo.max_trajectory_points``) or times that builtin_interfaces does not allow."""
    if any(n not in known for n in msg.joint_names) or joint not in msg.joint_names:
        raise TrajectoryError(
            f"it must name {joint!r} and only joints of {', '.join(sorted(known))}"
        )
    if len(msg.points) > limit:
        raise TrajectoryError(
            f"points: {len(msg.points)}, more than servo.max_trajectory_points {limit}"
        )
    i = list(msg.joint_names).index(joint)

    def field(values: Sequence[float]) -> float | None:
        return float(values[i]) if len(values) > i else None

    points = [
        TrajectoryPoint(
            duration_s(
                p.time_from_start.sec,
                p.time_from_start.nanosec,
                f"points[{k}].time_from_start",
            ),
            float(p.positions[i]) if len(p.positions) > i else math.nan,
            field(p.velocities),
            field(p.accelerations),
        )
        for k, p in enumerate(msg.points)
    ]
    stamp = stamp_ns(msg.header.stamp.sec, msg.header.stamp.nanosec)
    return points, stamp or None


def check_acceptance(
    points: Sequence[TrajectoryPoint],
    start_ns: int,
    now_ns: int,
    allow_nonzero_velocity_at_trajectory_end: bool = False,
) -> None:
    """joint_trajectory_controller's acceptance rules (``validate_trajectory_msg``) for one
    joint's points and the message's stamp ``start_ns`` (0 = now) at ``now_ns``: the last
    point at rest (velocity within a float's epsilon of 0) unless
    ``allow_nonzero_velocity_at_trajectory_end``; with a stamp, the end not in the past.
    TrajectoryError saying why; the points' own checks are :class:`InterpolatedTrajectory`'s."""
    if not points:
        raise TrajectoryError("points: a trajectory needs at least one point")
    last = points[-1]
    if (
        not allow_nonzero_velocity_at_trajectory_end
        and last.velocity is not None
        and not abs(last.velocity) <= FLOAT_EPSILON
    ):
        raise TrajectoryError(
            f"points[{len(points) - 1}].velocities: {last.velocity!r} m/s, the last point must "
            "be at rest (allow_nonzero_velocity_at_trajectory_end is false)"
        )
    if start_ns != 0:
        end_ns = start_ns + round(last.time * NANOSECONDS)
        if end_ns < now_ns:
            raise TrajectoryError(
                f"header.stamp: the trajectory ends {(now_ns - end_ns) / 1e9:.9g} s in the past"
            )
