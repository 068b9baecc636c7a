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
