"""Servo mode inside the device (pfh_ros/device.py), without DDS: bumpless switching both
ways, the servo's reference in the samples, voltage commands refused while it is on, targets
clamped to the stroke, a trajectory followed at its times, diagnostics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pfh_ros.config import ACTUATOR_NODE, config_path, package_parameters
from pfh_ros.device import DEVICE_SPECS, Device, DeviceSettings
from pfh_ros.drive.diagnostics import WARN, diagnose
from pfh_ros.drive.outcome import Outcome
from pfh_ros.model.params import load_params
from pfh_ros.servo import load_servo_settings
from pfh_ros.trajectory import TrajectoryPoint

MS = 1_000_000
T0 = 1_700_000_000 * 10**9
PAPER = load_params()
REALISTIC = load_params(config_path("actuator_realistic.yaml"))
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
