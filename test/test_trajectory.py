"""Position references against independent ones: the motion profile against the analytic
trapezoidal profile, trajectory interpolation against numpy and scipy.interpolate
(np.interp, CubicHermiteSpline, BPoly.from_derivatives)."""

import math

import numpy as np
import pytest
from scipy import interpolate

from pfh_ros.trajectory import (
    InterpolatedTrajectory,
    MotionProfile,
    Reference,
    TrajectoryError,
    TrajectoryPoint,
    check_acceptance,
    duration_s,
    stamp_ns,
)

DT = 1e-3


def run_profile(distance, vmax, amax, samples=5000):
    profile = MotionProfile(DT, vmax, amax)
    profile.set_target(distance)
    states = np.array([profile.step() for _ in range(samples)])
    return states


@pytest.mark.parametrize(
    "distance, vmax, amax",
    [(5e-3, 0.02, 0.2), (5e-3, 0.05, 0.2), (-3e-3, 0.01, 1.0), (2e-3, 0.01, 0.0)],
)
def test_profile_is_the_trapezoid(distance, vmax, amax):
    states = run_profile(distance, vmax, amax)
    d = abs(distance)
    if amax == 0.0:
        duration = d / vmax
    elif vmax * vmax / amax < d:
        duration = d / vmax + vmax / amax
    else:
        duration = 2.0 * math.sqrt(d / amax)
    reached = np.nonzero(states[:, 0] == distance)[0][0] + 1
    assert abs(reached * DT - duration) <= 3 * DT
    assert np.all(np.abs(states[:, 1]) <= vmax * (1 + 1e-12))
    if amax:
        assert np.all(np.abs(np.diff(states[:, 1])) <= amax * DT * (1 + 1e-9))
    assert np.all(np.sign(distance) * states[:, 0] <= d)  # no overshoot
    np.testing.assert_array_equal(states[reached:, 0], distance)


def test_profile_zero_limits_is_a_step():
    states = run_profile(4e-3, 0.0, 0.0, samples=3)
    np.testing.assert_array_equal(states[:, 0], 4e-3)


def test_profile_turns_around_from_motion():
    profile = MotionProfile(DT, 0.02, 0.5, position=0.0, velocity=0.02)
    profile.set_target(0.0)
    states = np.array([profile.step() for _ in range(2000)])
    assert np.max(states[:, 0]) == pytest.approx(0.02**2 / (2 * 0.5), rel=0.05)
    assert states[-1, 0] == 0.0 and states[-1, 1] == 0.0


POINTS_T = np.array([0.1, 0.25, 0.5, 0.8])
POINTS_P = np.array([1e-3, 4e-3, 2e-3, 6e-3])
POINTS_V = np.array([0.01, -0.005, 0.02, 0.0])
POINTS_A = np.array([0.1, 0.0, -0.3, 0.0])
START = Reference(0.5e-3, 0.002, 0.01)


def times(end):
    return np.linspace(-0.05, end + 0.1, 2001)


def sample(trajectory, t):
    return np.array([trajectory.sample(x) for x in t])


def test_linear_with_positions_only():
    points = [TrajectoryPoint(t, p) for t, p in zip(POINTS_T, POINTS_P, strict=True)]
    traj = InterpolatedTrajectory(START, 0.0, 0.0, points)
    t = times(0.8)
    got = sample(traj, t)
    knots = np.concatenate([[0.0], POINTS_T])
    values = np.concatenate([[START.position], POINTS_P])
    np.testing.assert_allclose(got[:, 0], np.interp(t, knots, values), atol=1e-15)


def test_cubic_with_velocities():
    points = [
        TrajectoryPoint(t, p, v) for t, p, v in zip(POINTS_T, POINTS_P, POINTS_V, strict=True)
    ]
    traj = InterpolatedTrajectory(START, 0.0, 0.0, points)
    knots = np.concatenate([[0.0], POINTS_T])
    spline = interpolate.CubicHermiteSpline(
        knots,
        np.concatenate([[START.position], POINTS_P]),
        np.concatenate([[START.velocity], POINTS_V]),
    )
    t = np.linspace(0.0, 0.8, 1601)
    got = sample(traj, t)
    np.testing.assert_allclose(got[:, 0], spline(t), atol=1e-14)
    np.testing.assert_allclose(got[:, 1], spline(t, 1), atol=1e-12)
    # the acceleration jumps at the knots, where either side is right
    inside = ~np.isin(np.round(t, 9), np.round(np.concatenate([[0.0], POINTS_T]), 9))
    np.testing.assert_allclose(got[inside, 2], spline(t[inside], 2), atol=1e-9)


def test_quintic_with_accelerations_and_a_later_start():
    points = [
        TrajectoryPoint(t, p, v, a)
        for t, p, v, a in zip(POINTS_T, POINTS_P, POINTS_V, POINTS_A, strict=True)
    ]
    received, start = 1.0, 1.2
    traj = InterpolatedTrajectory(START, received, start, points)
    knots = np.concatenate([[received], start + POINTS_T])
    derivatives = [list(START)] + [
        [p, v, a] for p, v, a in zip(POINTS_P, POINTS_V, POINTS_A, strict=True)
    ]
    poly = interpolate.BPoly.from_derivatives(knots, derivatives)
    t = np.linspace(received, start + 0.8, 2001)
    got = sample(traj, t)
    np.testing.assert_allclose(got[:, 0], poly(t), atol=1e-13)
    np.testing.assert_allclose(got[:, 1], poly(t, 1), atol=1e-10)
    np.testing.assert_allclose(got[:, 2], poly(t, 2), atol=1e-7)
    before, after = traj.sample(0.5), traj.sample(5.0)
    assert before == START
    assert after == Reference(POINTS_P[-1])


@pytest.mark.parametrize(
    "points, field",
    [
        ([], "points"),
        ([TrajectoryPoint(0.1, 0.0, 1.0), TrajectoryPoint(0.2, 0.0)], "same fields"),
        ([TrajectoryPoint(0.2, 0.0), TrajectoryPoint(0.1, 0.0)], r"points\[1\]"),
        ([TrajectoryPoint(0.1, float("nan"))], r"points\[0\]"),
        ([TrajectoryPoint(0.1, 0.0, None, 1.0)], "velocities too"),
    ],
)
def test_bad_trajectories_refused(points, field):
    with pytest.raises(TrajectoryError, match=field):
        InterpolatedTrajectory(START, 0.0, 0.0, points)


# Hostile trajectories (issue 21) and joint_trajectory_controller's acceptance rules (issue 20)

STROKE = (0.0, 10e-3)  # m, about the PHA's reachable stroke


@pytest.mark.parametrize("field", ["velocity", "acceleration"])
def test_velocities_or_accelerations_of_1e308_are_refused(field):
    """Two points on pha with 1e308 m/s (or m/s^2): the cubic (quintic) overflows; refused,
    where before NaN reached the stepper and stopped the node."""
    values = {"velocity": 1e308, "acceleration": 1e308 if field == "acceleration" else None}
    if field == "acceleration":
        values["velocity"] = 0.0
    points = [TrajectoryPoint(t, 4e-3, **values) for t in (1.0, 2.0)]
    with pytest.raises(TrajectoryError, match="points"):
        InterpolatedTrajectory(Reference(2e-3), 0.0, 0.0, points, stroke=STROKE)


def test_a_boundary_velocity_of_1e5_m_per_s_is_refused():
    """A 4 mm target reached at 1e5 m/s: the cubic swings to 147 m (the reference went there
    and wound the integrator up); refused with the reach in the message."""
    points = [TrajectoryPoint(0.5, 4e-3, 1e5), TrajectoryPoint(1.0, 4e-3, 0.0)]
    with pytest.raises(TrajectoryError, match="beyond the stroke"):
        InterpolatedTrajectory(Reference(2e-3), 0.0, 0.0, points, stroke=STROKE)


def test_every_sample_lies_in_the_stroke_and_follows_the_spline_inside_it():
    """A seeded matrix of cubic trajectories whose velocities swing the interpolation up to a
    few mm past the stroke's ends: every sample is inside the stroke; where scipy's
    CubicHermiteSpline is inside it, the sample equals it; where it is outside, the sample is
    the nearer end, at rest."""
    rng = np.random.default_rng(21)
    low, high = STROKE
    outside = 0
    for _ in range(40):
        n = int(rng.integers(2, 6))
        times = np.cumsum(rng.uniform(0.05, 0.3, n))
        positions = rng.uniform(low, high, n)
        velocities = np.append(rng.uniform(-0.08, 0.08, n - 1), 0.0)
        points = [
            TrajectoryPoint(t, p, v) for t, p, v in zip(times, positions, velocities, strict=True)
        ]
        start = Reference(float(rng.uniform(low, high)))
        traj = InterpolatedTrajectory(start, 0.0, 0.0, points, stroke=STROKE)
        spline = interpolate.CubicHermiteSpline(
            np.concatenate([[0.0], times]),
            np.concatenate([[start.position], positions]),
            np.concatenate([[0.0], velocities]),
        )
        t = np.linspace(0.0, times[-1], 2001)
        got = np.array([traj.sample(x) for x in t])
        want = spline(t)
        assert np.all((got[:, 0] >= low) & (got[:, 0] <= high))
        inside = (want >= low) & (want <= high)
        outside += int(np.sum(~inside))
        np.testing.assert_allclose(got[inside, 0], want[inside], atol=1e-15)
        np.testing.assert_allclose(got[~inside, 0], np.clip(want[~inside], low, high))
        assert np.all(got[~inside, 1] == 0.0)
    assert outside > 100  # the matrix does reach beyond the stroke


# joint_trajectory_controller, ros-controls/ros2_controllers branch jazzy (ed360c97),
# src/joint_trajectory_controller.cpp, validate_trajectory_msg:
#   lines 1715-1729: with allow_nonzero_velocity_at_trajectory_end false (its default,
#     src/joint_trajectory_controller_parameters.yaml lines 129-133), a last point whose
#     |velocity| > std::numeric_limits<float>::epsilon() is rejected;
#   lines 1731-1748: a non-zero header.stamp whose stamp + last time_from_start is before
#     now is rejected ("ends in the past"); a zero stamp means now.
# rclcpp (src/rclcpp/time.cpp, Time(const builtin_interfaces::msg::Time &)) throws on a
# negative sec; builtin_interfaces/msg/Duration.msg and Time.msg: nanosec in [0, 1e9).
NOW = 1_797_000_000 * 1_000_000_000
AT_REST = [TrajectoryPoint(1.0, 4e-3, 0.0), TrajectoryPoint(2.0, 6e-3, 0.0)]


@pytest.mark.parametrize(
    "stamp, refused",
    [
        (0, False),  # now
        (NOW - 8 * 1_000_000_000, True),  # all points 8 s ago
        (NOW - 100 * 1_000_000_000, True),
        (1, True),  # 1 ns after the epoch
        (NOW - 1_500_000_000, False),  # ends 0.5 s from now: taken, as JTC takes it
    ],
)
def test_a_trajectory_that_ends_in_the_past_is_rejected(stamp, refused):
    if refused:
        with pytest.raises(TrajectoryError, match="in the past"):
            check_acceptance(AT_REST, stamp, NOW)
    else:
        check_acceptance(AT_REST, stamp, NOW)


def test_a_last_point_in_motion_is_rejected_unless_allowed():
    moving = [TrajectoryPoint(1.0, 4e-3, 0.0), TrajectoryPoint(2.0, 6e-3, 1e-3)]
    with pytest.raises(TrajectoryError, match="allow_nonzero_velocity_at_trajectory_end"):
        check_acceptance(moving, 0, NOW)
    check_acceptance(moving, 0, NOW, allow_nonzero_velocity_at_trajectory_end=True)
    almost = [TrajectoryPoint(1.0, 4e-3, 0.0), TrajectoryPoint(2.0, 6e-3, 1e-8)]
    check_acceptance(almost, 0, NOW)  # within a float's epsilon of 0, as JTC reads it
    check_acceptance(AT_REST[:1] + [TrajectoryPoint(2.0, 6e-3)], 0, NOW)  # positions only


def test_times_are_read_as_builtin_interfaces_defines_them():
    assert duration_s(1, 500_000_000, "t") == 1.5
    assert stamp_ns(3, 7) == 3_000_000_007
    with pytest.raises(TrajectoryError, match="nanosec"):
        duration_s(0, 4_000_000_000, "points[0].time_from_start")
    with pytest.raises(TrajectoryError, match="nanosec"):
        stamp_ns(1, 1_000_000_000)
    with pytest.raises(TrajectoryError, match="negative"):
        stamp_ns(-5, 0)


def test_a_rebased_trajectory_is_the_one_built_from_its_new_start():
    """Prepared with a placeholder start, then rebased onto the real start state 0.3 s later
    (the loop's install): the samples are scipy's CubicHermiteSpline through the real start
    and the points shifted by 0.3 s."""
    points = [
        TrajectoryPoint(t, p, v) for t, p, v in zip(POINTS_T, POINTS_P, POINTS_V, strict=True)
    ]
    traj = InterpolatedTrajectory(Reference(POINTS_P[0]), 0.0, 0.0, points, stroke=(-1.0, 1.0))
    traj.rebase(START, 0.3, shift=0.3)
    knots = np.concatenate([[0.3], np.asarray(POINTS_T) + 0.3])
    spline = interpolate.CubicHermiteSpline(
        knots,
        np.concatenate([[START.position], POINTS_P]),
        np.concatenate([[START.velocity], POINTS_V]),
    )
    t = np.linspace(0.3, knots[-1], 1601)
    np.testing.assert_allclose(sample(traj, t)[:, 0], spline(t), atol=1e-14)
