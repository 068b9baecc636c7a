"""Servo mode inside the device (pfh_ros/device.py), without DDS: bumpless switching both
ways, the servo's reference in the samples, voltage commands refused while it is on, targets
clamped to the stroke, a trajectory followed at its times, diagnostics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pfh_ros.config import ACTUATOR_NODE, config_path, package_parameters
from pfh_ros.device import Device
from pfh_ros.device_settings import DEVICE_SPECS, DeviceSettings
from pfh_ros.drive.diagnostics import WARN, diagnose
from pfh_ros.drive.outcome import Outcome
from pfh_ros.model.params import load_params
from pfh_ros.servo import load_servo_settings
from pfh_ros.trajectory import TrajectoryPoint

MS = 1_000_000
T0 = 1_700_000_000 * 10**9
PAPER = load_params()
REALISTIC_FILE = config_path("actuator_realistic.yaml")
REALISTIC = load_params(REALISTIC_FILE)
STROKE = PAPER.d33 * 150.0 * PAPER.stage_gains[2]


@pytest.fixture(scope="module")
def settings():
    values = package_parameters("actuator.yaml", ACTUATOR_NODE)
    return DeviceSettings.from_mapping({k: values[k] for k in DEVICE_SPECS})


def ticks(device, start, count):
    samples = []
    for k in range(start, start + count):
        samples += device.tick(T0 + k * MS)
    return samples


@pytest.mark.parametrize("params", [PAPER, REALISTIC], ids=["paper", "realistic"])
def test_switching_on_and_off_is_bumpless(settings, params):
    device = Device(params, settings, load_servo_settings())
    device.command(80.0, T0)
    before = ticks(device, 0, 300)[-1]
    device.set_servo(True)
    on = ticks(device, 300, 50)
    assert on[0].voltage == pytest.approx(before.voltage, abs=1e-6)
    assert max(abs(s.voltage - before.voltage) for s in on) < 1.0
    device.set_servo(False)
    off = ticks(device, 350, 5)
    assert off[0].voltage == pytest.approx(on[-1].voltage, abs=1e-12)


def test_a_position_target_is_reached_and_the_reference_published(settings):
    device = Device(PAPER, settings, load_servo_settings())
    ticks(device, 0, 1)
    device.set_servo(True)
    assert device.position_command(4e-3, T0) is Outcome.ACCEPTED
    last = ticks(device, 1, 300)[-1]
    assert last.reference == (4e-3, 0.0)
    assert last.position[2] == pytest.approx(4e-3, rel=1e-3)


def test_voltage_commands_are_refused_in_servo_mode(settings):
    device = Device(PAPER, settings, load_servo_settings())
    ticks(device, 0, 1)
    device.set_servo(True)
    assert device.command(100.0, T0) is Outcome.REFUSED_IN_SERVO
    assert device.counters.refused_in_servo == 1
    level, message, _ = diagnose(device.status(T0 + MS), None)
    assert level >= WARN and "refused in servo mode" in message


def test_targets_beyond_the_stroke_are_clamped_and_counted(settings):
    device = Device(PAPER, settings, load_servo_settings())
    ticks(device, 0, 1)
    assert device.position_command(1e-3, T0) is Outcome.NOT_SERVO
    device.set_servo(True)
    assert device.position_command(2 * STROKE, T0) is Outcome.CLAMPED
    assert device.position_command(math.nan, T0) is Outcome.REFUSED
    last = ticks(device, 1, 300)[-1]
    assert last.reference[0] == pytest.approx(STROKE)
    assert last.voltage <= 150.0
    c = device.counters
    assert (c.clamped_targets, c.refused_targets) == (1, 2)
    # a step to the end of the stroke asks v_max through the feed-forward and more through the
    # error: the first samples are limited, counted as they are stepped (not when looked at)
    saturations = c.servo_saturations
    assert saturations > 0
    values = dict(diagnose(device.status(T0 + 301 * MS), None)[2])
    assert values["mode"] == "servo (pha)" and values["clamped_targets"] == "1"
    assert values["servo_saturations"] == str(saturations) == str(c.servo_saturations)
    # the diagnostics say it: a WARN over the window in which it saturated
    level, message, _ = diagnose(device.status(T0 + 301 * MS), None)
    assert level >= WARN and f"servo saturated in {saturations} samples" in message
    assert values["servo_friction_compensation"] == "off"  # the paper's model: no friction


def test_the_diagnostics_say_when_friction_compensation_is_on(settings):
    realistic = config_path("actuator_realistic.yaml")
    device = Device(load_params(realistic), settings, load_servo_settings(realistic))
    ticks(device, 0, 1)
    values = dict(diagnose(device.status(T0 + MS), None)[2])
    assert values["servo_friction_compensation"] == values["servo_saturated"] == "none"
    device.set_servo(True)
    ticks(device, 1, 20)
    values = dict(diagnose(device.status(T0 + 21 * MS), None)[2])
    assert values["servo_friction_compensation"] == "on"
    assert values["servo_saturated"] == "false"


def test_a_trajectory_runs_at_its_times(settings):
    device = Device(PAPER, settings, load_servo_settings())
    ticks(device, 0, 1)
    device.set_servo(True)
    points = [TrajectoryPoint(0.2, 2e-3), TrajectoryPoint(0.4, 6e-3)]
    start = T0 + 100 * MS
    assert device.trajectory(points, start, T0) is Outcome.ACCEPTED
    samples = ticks(device, 1, 700)
    stamps = np.array([s.stamp_ns for s in samples])
    reference = np.array([s.reference[0] for s in samples])
    t = (stamps - start) / 1e9
    expected = np.interp(t, [-0.1, 0.2, 0.4], [0.0, 2e-3, 6e-3])
    np.testing.assert_allclose(reference, expected, atol=1e-12)
    position = np.array([s.position[2] for s in samples])
    assert abs(position[-1] - 6e-3) < 1e-3 * 6e-3


def test_trajectory_points_beyond_the_stroke_are_clamped_and_nan_refused(settings):
    device = Device(PAPER, settings, load_servo_settings())
    ticks(device, 0, 1)
    device.set_servo(True)
    beyond = [TrajectoryPoint(0.1, 2 * STROKE)]
    assert device.trajectory(beyond, None, T0) is Outcome.CLAMPED
    last = ticks(device, 1, 300)[-1]
    assert last.reference[0] == pytest.approx(STROKE)
    assert device.trajectory([TrajectoryPoint(0.1, math.nan)], None, T0) is Outcome.REFUSED
    backwards = [TrajectoryPoint(0.2, 0.0), TrajectoryPoint(0.1, 0.0)]
    assert device.trajectory(backwards, None, T0) is Outcome.REFUSED
    c = device.counters
    assert (c.clamped_targets, c.refused_targets) == (1, 2)


# Hostile inputs, round two (issue 21) and joint_trajectory_controller's rules (issue 20)


@pytest.mark.parametrize("params", [PAPER, REALISTIC], ids=["paper", "realistic"])
@pytest.mark.parametrize("field", ["velocity", "acceleration"])
def test_a_trajectory_of_1e308_is_refused_and_the_device_keeps_publishing(settings, params, field):
    """Two points on pha with velocities (accelerations) of 1e308: refused (counted), and the
    stage keeps holding, every sample finite; before, the cubic overflowed into the stepper."""
    device = Device(params, settings, load_servo_settings())
    ticks(device, 0, 10)
    device.set_servo(True)
    extra = (
        {"velocity": 1e308} if field == "velocity" else {"velocity": 0.0, "acceleration": 1e308}
    )
    points = [TrajectoryPoint(t, 4e-3, **extra) for t in (0.1, 0.2)]
    assert device.trajectory(points, None, T0 + 10 * MS) is Outcome.REFUSED
    samples = ticks(device, 10, 500)
    assert len(samples) == 500 and not device.model_fault
    assert all(math.isfinite(s.voltage) for s in samples)
    assert device.counters.refused_targets == 1


@pytest.mark.parametrize("params", [PAPER, REALISTIC], ids=["paper", "realistic"])
def test_a_boundary_velocity_of_1e5_is_refused_and_the_reference_stays_in_the_stroke(
    settings, params
):
    """A 4 mm target reached at 1e5 m/s (the reference went to 147 m and the stage sat at
    full stroke for 16 s): refused; a target then is reached, and the reference never leaves
    the reachable stroke."""
    servo = load_servo_settings(*([] if params is PAPER else [REALISTIC_FILE]))
    device = Device(params, settings, servo)
    ticks(device, 0, 10)
    device.set_servo(True)
    low, high = device.servo.controller.stroke
    hostile = [TrajectoryPoint(0.05, 4e-3, 1e5), TrajectoryPoint(0.1, 4e-3, 0.0)]
    assert device.trajectory(hostile, None, T0 + 10 * MS) is Outcome.REFUSED
    assert device.position_command(4e-3, T0 + 10 * MS) is Outcome.ACCEPTED
    samples = ticks(device, 10, 1500)
    assert all(low <= s.reference[0] <= high for s in samples)
    assert samples[-1].position[2] == pytest.approx(4e-3, abs=0.01 * STROKE)


def test_changing_a_gain_keeps_the_running_trajectory_and_the_servo_mode(settings):
    """servo.kp set 1 s into a 4 s move from 2 to 8 mm: the move goes on, bumplessly (no step
    in the voltage), and ends at 8 mm; before, it was aborted at 4.92 mm."""
    servo = load_servo_settings()
    device = Device(PAPER, settings, servo)
    ticks(device, 0, 1)
    device.set_servo(True)
    device.position_command(2e-3, T0)
    ticks(device, 1, 500)
    move = [TrajectoryPoint(4.0, 8e-3, 0.0)]
    assert device.trajectory(move, None, T0 + 501 * MS) is Outcome.ACCEPTED
    before = ticks(device, 501, 1000)
    device.reconfigure(servo=servo.replace(kp=0.2))
    assert device.servo.on
    after = ticks(device, 1501, 4500)
    assert abs(after[0].voltage - before[-1].voltage) < 0.5  # V, a sample's worth of motion
    assert after[-1].position[2] == pytest.approx(8e-3, abs=0.01 * STROKE)


# ros2_controllers jazzy (ed360c97) src/joint_trajectory_controller.cpp: update() lines
# 297-311 start the first segment from state_current_ (the measured state) unless
# interpolate_from_desired_state (default false, src/joint_trajectory_controller_parameters
# .yaml lines 86-92); validate_trajectory_msg lines 1715-1748 (see test_trajectory.py).


@pytest.mark.parametrize("from_desired", [False, True])
def test_the_first_segment_starts_from_the_measured_state(settings, from_desired):
    """With interpolate_from_desired_state false (JTC's default), a trajectory taken while
    the stage lags a step of the reference starts from where the stage is; true, from the
    reference."""
    servo = load_servo_settings().replace(interpolate_from_desired_state=from_desired)
    device = Device(PAPER, settings.replace(slew_rate_limit=2000.0), servo)  # a slow drive
    ticks(device, 0, 1)
    device.set_servo(True)
    device.position_command(8e-3, T0)
    lagging = ticks(device, 1, 10)[-1]  # the reference is at 8 mm, the stage far from it
    assert lagging.reference[0] == 8e-3 and lagging.position[2] < 4e-3
    device.trajectory([TrajectoryPoint(1.0, 5e-3, 0.0)], None, T0 + 10 * MS)
    first = ticks(device, 11, 1)[0].reference[0]
    to_measured, to_desired = abs(first - lagging.position[2]), abs(first - 8e-3)
    assert (to_desired < to_measured) if from_desired else (to_measured < to_desired)


@pytest.mark.parametrize(
    "stamp",
    [T0 - 8_000 * MS, T0 - 100_000 * MS, 1],
    ids=["8 s ago", "100 s ago", "1 ns"],
)
def test_a_trajectory_that_ends_in_the_past_never_steps_the_reference(settings, stamp):
    """A stamp 8 s or 100 s old, or of 1 ns: refused as JTC rejects it, the reference holds
    (before, it jumped to the last point in one sample)."""
    device = Device(PAPER, settings, load_servo_settings())
    ticks(device, 0, 1)
    device.set_servo(True)
    held = ticks(device, 1, 10)[-1].reference[0]
    points = [TrajectoryPoint(1.0, held + 5e-3, 0.0)]
    assert device.trajectory(points, stamp, T0 + 11 * MS) is Outcome.REFUSED
    assert all(s.reference[0] == held for s in ticks(device, 11, 50))


def test_a_last_point_in_motion_is_refused_by_default(settings):
    device = Device(PAPER, settings, load_servo_settings())
    ticks(device, 0, 1)
    device.set_servo(True)
    moving = [TrajectoryPoint(0.5, 4e-3, 0.0), TrajectoryPoint(1.0, 5e-3, 1e-3)]
    assert device.trajectory(moving, None, T0) is Outcome.REFUSED
    allowing = load_servo_settings().replace(allow_nonzero_velocity_at_trajectory_end=True)
    device.reconfigure(servo=allowing)
    assert device.trajectory(moving, None, T0) is Outcome.ACCEPTED


def test_a_stall_of_the_caller_counts_as_missed_samples_not_as_a_clock_jump(settings):
    """A 3 s gap between ticks: with the caller saying it stalled (its loop did not run), the
    samples of the gap are due and missed and the clock did not jump; without, it is a jump
    (a clock set forward), as before."""
    for stalled in (True, False):
        device = Device(PAPER, settings, load_servo_settings())
        ticks(device, 0, 10)
        device.tick(T0 + 3009 * MS, stalled=stalled)
        c = device.counters
        assert (c.clock_jumps, c.missed_samples) == ((0, 2999) if stalled else (1, 0))
