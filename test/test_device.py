"""The device core (pfh_ros/device.py), fast and without DDS, against independent expectations:
analytic step and ramp shapes, the model core's static values, a continuous-time integrator,
and the clock arithmetic of the time lock."""

from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pfh_ros.config import ACTUATOR_NODE, ConfigError, package_parameters
from pfh_ros.device import Device
from pfh_ros.device_settings import DEVICE_SPECS, DeviceSettings
from pfh_ros.drive.diagnostics import ERROR, OK, WARN, diagnose
from pfh_ros.drive.outcome import Outcome
from pfh_ros.model.linear import ActuatorModel
from pfh_ros.model.params import load_params

MS = 1_000_000  # ns
T0 = 1_700_000_000 * 10**9  # a wall-clock-like start instant, ns


@pytest.fixture(scope="module")
def defaults():
    values = package_parameters("actuator.yaml", ACTUATOR_NODE)
    return DeviceSettings.from_mapping({k: values[k] for k in DEVICE_SPECS})


@pytest.fixture(scope="module")
def params():
    return load_params()


@pytest.fixture(scope="module")
def slow_params(params):
    """A stack loaded by a 500 kg reflected mass (docs/nonideal.md: ~50 Hz) with zeta ~ 0.47,
    so that a 1 kHz sampling resolves the step response."""
    return params.replace(psa_mass=500.0, psa_damping=1.5e5)


def at(device: Device, now_ns: int):
    """The latest sample a real-time tick at ``now_ns`` returns, or None."""
    samples = device.tick(now_ns)
    return samples[-1] if samples else None


def run(device: Device, seconds: float, start_ns: int = T0, period_ns: int = MS):
    """Tick on time every ``period_ns`` for ``seconds``; the samples returned."""
    samples = []
    for k in range(round(seconds * 1e9 / period_ns) + 1):
        samples += device.tick(start_ns + k * period_ns)
    return samples


def underdamped_step(p, volts, t):
    """x_p(t) for a voltage step at t = 0 from rest: the textbook second-order step response."""
    k = p.psa_stiffness
    wn = math.sqrt(k / p.psa_mass)
    zeta = p.psa_damping / (2 * math.sqrt(k * p.psa_mass))
    wd = wn * math.sqrt(1 - zeta**2)
    x_ss = p.d33 * volts
    t = np.asarray(t)
    return x_ss * (
        1
        - np.exp(-zeta * wn * t)
        * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    )


# -- settings -----------------------------------------------------------------------------------


def test_every_setting_has_its_default_in_the_config_file(defaults):
    assert (defaults.rate_hz, defaults.v_min, defaults.v_max) == (1000.0, 0.0, 150.0)
    assert (defaults.slew_rate_limit, defaults.command_timeout, defaults.noise) == (
        0.0,
        0.0,
        (0.0, 0.0, 0.0),
    )
    assert defaults.joint_names == ["psa", "apa", "pha"]


@pytest.mark.parametrize(
    "change, key, words",
    [
        ({"v_max": -5.0}, "v_max", "above v_min"),
        ({"v_min": 150.0}, "v_max", "above v_min"),
        ({"rate_hz": 0.0}, "rate_hz", ">= 1.0 Hz"),
        ({"rate_hz": 1000}, "rate_hz", "expected a float"),
        ({"slew_rate_limit": -1.0}, "slew_rate_limit", ">= 0.0"),
        ({"command_timeout": math.nan}, "command_timeout", "not a finite"),
        ({"timeout_action": "brake"}, "timeout_action", "one of hold, zero"),
        ({"hold": "rk4"}, "hold", "one of zoh, foh"),
        ({"noise_seed": -1}, "noise_seed", ">= 0"),
    ],
)
def test_a_bad_setting_names_the_key_and_the_allowed_range(defaults, change, key, words):
    with pytest.raises(ConfigError) as err:
        defaults.replace(**change)
    assert err.value.key == key and words in str(err.value)


def test_an_unknown_setting_is_refused(defaults):
    with pytest.raises(ConfigError, match="rate: unknown"):
        DeviceSettings.from_mapping({**dataclasses.asdict(defaults), "rate": 1.0})


# -- outputs against the model core ---------------------------------------------------------------


@pytest.mark.parametrize("loading", [False, True])
def test_steady_state_of_every_stage_is_the_static_gain(params, defaults, loading):
    p = params.replace(flexure_loading=loading)
    device = Device(p, defaults)
    device.command(100.0, T0)
    last = run(device, 0.02)[-1]
    model = ActuatorModel(p)
    expected = model.static_gain * 100.0 * np.array(p.stage_gains)
    np.testing.assert_allclose(last.position, expected, rtol=1e-9)
    np.testing.assert_allclose(last.velocity, 0.0, atol=1e-12)
    np.testing.assert_allclose(
        last.effort, [p.psa_stiffness * p.d33 * 100.0 / g for g in p.stage_gains], rtol=1e-12
    )
    # Table 3 of the paper (the first of docs/model.md's two readings): 0.1334 / 0.8524 / 67.36
    # um per volt.
    if not loading:
        np.testing.assert_allclose(
            np.array(last.position) / 100.0, [0.1334e-6, 0.8524e-6, 67.36e-6], rtol=1e-3
        )


def test_the_sampled_step_response_follows_the_analytic_second_order_step(slow_params, defaults):
    device = Device(slow_params, defaults)
    run(device, 0.0)
    device.command(150.0, T0)
    samples = run(device, 0.2, start_ns=T0 + MS)
    t = np.array([(s.stamp_ns - T0) / 1e9 for s in samples])
    x = np.array([s.position[0] for s in samples])
    np.testing.assert_allclose(
        x, underdamped_step(slow_params, 150.0, t), rtol=0, atol=1e-9 * 150 * slow_params.d33
    )
    assert x.max() > 1.1 * slow_params.d33 * 150.0  # it overshoots, as zeta ~ 0.47 must


def test_velocity_and_force_match_the_core_stage_signals(slow_params, defaults):
    device = Device(slow_params, defaults)
    device.command(80.0, T0)
    s = run(device, 0.013)[-1]
    model = ActuatorModel(slow_params)
    state = np.array([s.velocity[0] * slow_params.psa_mass, s.position[0]])
    core = model.stage_signals(state, 80.0)
    np.testing.assert_allclose(s.position, core.position, rtol=1e-12)
    np.testing.assert_allclose(s.velocity, core.velocity, rtol=1e-12)
    np.testing.assert_allclose(s.effort, core.force, rtol=1e-12)


# -- the time lock --------------------------------------------------------------------------------


def test_simulated_time_follows_the_clock_however_the_wake_ups_jitter(slow_params, defaults):
    rng = random.Random(1)
    jittery, steady = Device(slow_params, defaults), Device(slow_params, defaults)
    for d in (jittery, steady):
        at(d, T0)
        d.command(120.0, T0)
    now, late_wakes, stamps = T0, 0, [T0]
    while now < T0 + 10 * 10**9:
        # wake-ups 0.1 ... 3.5 periods apart, at arbitrary nanoseconds
        now += rng.randint(MS // 10, 7 * MS // 2)
        samples = jittery.tick(now)
        late_wakes += len(samples) > 1
        stamps += [s.stamp_ns for s in samples]
        if samples:
            assert (
                samples[-1].stamp_ns == T0 + (now - T0) // MS * MS
            )  # the latest due instant, exactly
    c = jittery.counters
    assert stamps == [
        T0 + k * MS for k in range((now - T0) // MS + 1)
    ]  # every sample, once, in order
    assert c.samples_due == c.published == len(stamps) and c.missed_samples == 0
    assert c.late_cycles == late_wakes > 0
    # the state depends on the simulated time only, not on how the wake-ups fell
    on_time = run(steady, (now - T0) // MS / 1000, start_ns=T0)[-1]
    assert jittery.simulated_ns == on_time.stamp_ns
    np.testing.assert_allclose(
        at(jittery, now + MS).position, at(steady, now + MS).position, rtol=1e-12
    )


def test_a_stalled_cycle_publishes_what_it_stepped_through_late(slow_params, defaults):
    device = Device(slow_params, defaults)
    at(device, T0)
    device.command(100.0, T0)
    burst = device.tick(T0 + 50 * MS + 300_000)  # 50 periods and 0.3 ms late
    assert [s.stamp_ns for s in burst] == [T0 + k * MS for k in range(1, 51)]
    t = np.array([(s.stamp_ns - T0) / 1e9 for s in burst])
    np.testing.assert_allclose(
        [s.position[0] for s in burst],
        underdamped_step(slow_params, 100.0, t),
        rtol=0,
        atol=1e-9 * 100 * slow_params.d33,
    )
    c = device.counters
    assert (c.late_cycles, c.late_samples, c.missed_samples, c.worst_lateness_ns) == (
        1,
        49,
        0,
        49 * MS + 300_000,
    )
    assert device.tick(T0 + 50 * MS + 400_000) == []  # early: nothing new is due
    assert device.next_deadline_ns() == T0 + 51 * MS


def test_a_stall_beyond_the_late_window_misses_the_oldest_samples(slow_params, defaults):
    device = Device(slow_params, defaults)
    at(device, T0)
    device.command(100.0, T0)
    burst = device.tick(T0 + 200 * MS)
    assert [s.stamp_ns for s in burst] == [T0 + k * MS for k in range(151, 201)]  # the last 50 ms
    np.testing.assert_allclose(
        burst[-1].position[0], underdamped_step(slow_params, 100.0, 0.2), rtol=1e-9
    )
    assert (device.counters.missed_samples, device.counters.late_samples) == (150, 49)


def test_a_non_integer_period_stays_on_its_grid(params, defaults):
    device = Device(params, defaults.replace(rate_hz=3000.0))
    grid = [T0 + round(k * 1e9 / 3000) for k in range(3001)]
    assert [at(device, t).stamp_ns for t in grid] == grid
    assert device.counters.missed_samples == 0 and grid[-1] == T0 + 10**9


def test_a_simulated_clock_in_coarse_steps_gets_every_sample(slow_params, defaults):
    device, reference = Device(slow_params, defaults), Device(slow_params, defaults)
    for d in (device, reference):
        d.tick(T0)
        d.command(100.0, T0)
    coarse = [s for k in range(1, 21) for s in device.tick(T0 + 10 * k * MS, every=True)]
    assert [s.stamp_ns for s in coarse] == [T0 + k * MS for k in range(1, 201)]
    assert [s.position for s in coarse] == [
        s.position for s in run(reference, 0.199, start_ns=T0 + MS)
    ]
    assert device.counters.missed_samples == device.counters.late_cycles == 0


def test_a_clock_jump_restarts_the_lock_instead_of_stepping_hours(params, defaults):
    device = Device(params, defaults)
    run(device, 0.01)
    forward = at(device, T0 + 3600 * 10**9)
    assert forward.stamp_ns == T0 + 3600 * 10**9 and device.counters.clock_jumps == 1
    back = at(device, T0)
    assert back.stamp_ns == T0 and device.counters.clock_jumps == 2
    assert at(device, T0 + MS).stamp_ns == T0 + MS


def test_a_new_rate_continues_from_the_current_simulated_instant(params, defaults):
    device = Device(params, defaults)
    run(device, 0.01)
    device.reconfigure(settings=defaults.replace(rate_hz=2000.0))
    assert device.next_deadline_ns() == T0 + 10 * MS + MS // 2
    assert [s.stamp_ns for s in device.tick(T0 + 11 * MS)] == [
        T0 + 10 * MS + MS // 2,
        T0 + 11 * MS,
    ]


# -- command path -------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_command_is_refused_and_the_last_valid_one_stays(params, defaults, bad):
    device = Device(params, defaults)
    assert device.command(90.0, T0) is Outcome.ACCEPTED
    assert device.command(bad, T0) is Outcome.REFUSED
    last = run(device, 0.005)[-1]
    assert last.voltage == 90.0
    assert (device.counters.refused_commands, device.counters.commands) == (1, 1)


def test_out_of_range_commands_are_clamped_and_counted(params, defaults):
    device = Device(params, defaults)
    assert device.command(200.0, T0) is Outcome.CLAMPED
    assert run(device, 0.003)[-1].voltage == 150.0
    assert device.command(-20.0, T0) is Outcome.CLAMPED
    assert at(device, T0 + 4 * MS).voltage == 0.0
    assert device.command(150.0, T0) is Outcome.ACCEPTED
    assert device.counters.clamped_commands == 2


def test_the_slew_limit_gives_the_analytic_ramp(params, defaults):
    device = Device(params, defaults.replace(slew_rate_limit=1000.0))
    at(device, T0)
    device.command(100.0, T0)
    up = run(device, 0.2, start_ns=T0 + MS)
    t = np.array([(s.stamp_ns - T0) / 1e9 for s in up])
    np.testing.assert_allclose([s.voltage for s in up], np.minimum(100.0, 1000.0 * t), atol=1e-9)
    device.command(40.0, T0)
    down = run(device, 0.1, start_ns=up[-1].stamp_ns + MS)
    t = np.array([(s.stamp_ns - up[-1].stamp_ns) / 1e9 for s in down])
    np.testing.assert_allclose(
        [s.voltage for s in down], np.maximum(40.0, 100.0 - 1000.0 * t), atol=1e-9
    )


def test_a_late_cycle_keeps_to_the_ramp(params, defaults):
    device = Device(params, defaults.replace(slew_rate_limit=500.0))
    at(device, T0)
    device.command(150.0, T0)
    assert at(device, T0 + 37 * MS + 123).voltage == pytest.approx(500.0 * 0.037)


def test_watchdog_hold_keeps_the_command_and_trips_after_the_timeout(params, defaults):
    device = Device(params, defaults.replace(command_timeout=0.25, timeout_action="hold"))
    at(device, T0)
    device.command(70.0, T0)
    run(device, 0.249, start_ns=T0 + MS)
    assert not device.status(T0 + 250 * MS).watchdog_tripped
    s = at(device, T0 + 251 * MS)
    assert s.voltage == 70.0 and device.status(T0 + 251 * MS).watchdog_tripped
    assert device.counters.watchdog_trips == 1
    device.command(60.0, T0 + 300 * MS)
    assert not device.status(T0 + 300 * MS).watchdog_tripped
    assert at(device, T0 + 301 * MS).voltage == 60.0


def test_watchdog_zero_drives_to_zero_after_the_timeout_through_the_slew_limit(params, defaults):
    device = Device(
        params,
        defaults.replace(command_timeout=0.1, timeout_action="zero", slew_rate_limit=5000.0),
    )
    at(device, T0)
    device.command(50.0, T0)
    samples = run(device, 0.2, start_ns=T0 + MS)
    volts = {(s.stamp_ns - T0) // MS: s.voltage for s in samples}
    assert volts[100] == 50.0  # age 0.100 s: not beyond the timeout yet
    assert volts[101] == 45.0 and volts[105] == 25.0 and volts[110] == 0.0 and volts[200] == 0.0


def test_the_watchdog_counts_from_start_when_no_command_ever_came(params, defaults):
    device = Device(params, defaults.replace(command_timeout=0.05))
    run(device, 0.06)
    status = device.status(T0 + 60 * MS)
    assert status.watchdog_tripped and status.command_age is None


def test_disable_drops_to_zero_volts_and_enable_resumes(params, defaults):
    device = Device(params, defaults.replace(slew_rate_limit=10000.0))
    device.command(100.0, T0)
    run(device, 0.02)
    device.set_enabled(False)
    off = at(device, T0 + 21 * MS)
    assert off.voltage == 0.0 and off.effort == (0.0, 0.0, 0.0)
    device.command(120.0, T0 + 21 * MS)
    later = run(device, 0.01, start_ns=T0 + 22 * MS)
    assert all(s.voltage == 0.0 for s in later) and abs(later[-1].position[0]) < 1e-15
    device.set_enabled(True)
    on = run(device, 0.02, start_ns=T0 + 33 * MS)
    assert [s.voltage for s in on[:3]] == [10.0, 20.0, 30.0] and on[-1].voltage == 120.0


def test_reset_brings_the_model_back_to_rest_and_keeps_it_there(slow_params, defaults):
    device = Device(slow_params, defaults)
    device.command(100.0, T0)
    run(device, 0.01)
    device.reset()
    after = run(device, 0.05, start_ns=T0 + 11 * MS)
    assert all(s.position == (0.0, 0.0, 0.0) and s.voltage == 0.0 for s in after)


# -- run-time changes ---------------------------------------------------------------------------


def test_new_parameters_continue_from_the_state_without_a_jump(slow_params, defaults):
    """Change the damping mid-transient: the trajectory is the continuous one with the
    parameters switched at that instant (integrated independently)."""
    changed = slow_params.replace(psa_damping=4.0e5)
    device = Device(slow_params, defaults)
    at(device, T0)
    device.command(100.0, T0)
    assert run(device, 0.019, start_ns=T0 + MS)[-1].stamp_ns == T0 + 20 * MS
    device.reconfigure(params=changed)
    after = run(device, 0.03, start_ns=T0 + 21 * MS)

    def rhs(p):
        e1 = p.psa_stiffness * p.d33 * 100.0
        return lambda t, x: [
            -p.psa_damping / p.psa_mass * x[0] - p.psa_stiffness * x[1] + e1,
            x[0] / p.psa_mass,
        ]

    first = solve_ivp(
        rhs(slow_params), (0, 0.02), [0.0, 0.0], method="Radau", rtol=1e-11, atol=1e-16
    )
    t = np.array([(s.stamp_ns - T0) / 1e9 - 0.02 for s in after])
    second = solve_ivp(
        rhs(changed), (0, t[-1]), first.y[:, -1], method="Radau", rtol=1e-11, atol=1e-16, t_eval=t
    )
    np.testing.assert_allclose(
        [s.position[0] for s in after], second.y[1], atol=1e-7 * 100 * slow_params.d33
    )


def test_narrower_limits_apply_to_the_command_in_force(params, defaults):
    device = Device(params, defaults)
    device.command(140.0, T0)
    run(device, 0.002)
    device.reconfigure(settings=defaults.replace(v_max=100.0))
    assert at(device, T0 + 3 * MS).voltage == 100.0


def test_foh_ramps_the_input_over_one_step(slow_params, defaults):
    device = Device(slow_params, defaults.replace(hold="foh"))
    at(device, T0)
    device.command(100.0, T0)
    s = at(device, T0 + MS)
    p = slow_params

    def ramp(t, x):
        return [
            -p.psa_damping / p.psa_mass * x[0]
            - p.psa_stiffness * x[1]
            + p.psa_stiffness * p.d33 * 100.0 * t / 1e-3,
            x[0] / p.psa_mass,
        ]

    exact = solve_ivp(ramp, (0, 1e-3), [0.0, 0.0], method="Radau", rtol=1e-12, atol=1e-18)
    assert s.position[0] == pytest.approx(exact.y[1, -1], rel=1e-7)


def test_noise_has_the_set_deviation_and_repeats_with_its_seed(params, defaults):
    noisy = defaults.replace(noise_psa=1e-9, noise_apa=0.0, noise_pha=2e-6, noise_seed=7)
    a, b = Device(params, noisy), Device(params, noisy)
    for d in (a, b):
        d.command(75.0, T0)
    sa, sb = run(a, 5.0), run(b, 5.0)
    assert [s.position for s in sa] == [s.position for s in sb]
    pos = np.array([s.position for s in sa[10:]])
    clean = ActuatorModel(params).static_gain * 75.0 * np.array(params.stage_gains)
    np.testing.assert_allclose(pos.std(axis=0)[[0, 2]], [1e-9, 2e-6], rtol=0.05)
    np.testing.assert_allclose(pos.mean(axis=0), clean, rtol=1e-4)
    np.testing.assert_allclose(pos[:, 1], clean[1], rtol=1e-9)  # no noise asked on the APA


# -- diagnostics ----------------------------------------------------------------------------------


def window(device, seconds):
    first = device.status(T0)
    run(device, seconds)
    return diagnose(device.status(T0 + round(seconds * 1e9)), first)


def test_a_healthy_window_is_ok_and_reports_the_rate(params, defaults):
    level, message, values = window(Device(params, defaults), 1.0)
    values = dict(values)
    assert level == OK and message == "running at 1001.0 Hz"
    assert (
        values["missed_samples"] == "0"
        and values["enabled"] == "true"
        and values["watchdog"] == "off"
    )


def test_diagnostics_levels_follow_the_rules(params, defaults):
    device = Device(params, defaults)
    run(device, 1.0)

    def window(stall_ms):
        """A window of 1000 samples with one stall of ``stall_ms`` in it."""
        start = device.simulated_ns
        before = device.status(start)
        at(device, start + stall_ms * MS)
        run(device, (999 - stall_ms) / 1000, start_ns=start + (stall_ms + 1) * MS)
        return diagnose(device.status(start + 1000 * MS), before)

    assert window(5)[0] == OK  # 4 of 1000 late: below 1 %
    level, message, _ = window(30)
    assert level == WARN and message == "29 of 1000 samples late"
    level, message, _ = window(60)
    assert level == WARN and message == "10 of 1000 samples missed; 49 of 1000 samples late"
    level, message, _ = window(300)
    assert level == ERROR and message.startswith("250 of 1000 samples missed")

    for action, expected, words in [
        (lambda: device.command(math.nan, T0), WARN, "1 commands refused"),
        (lambda: device.command(500.0, T0), WARN, "1 commands clamped"),
        (lambda: device.set_enabled(False), WARN, "drive disabled"),
    ]:
        now = device.simulated_ns
        before = device.status(now)
        action()
        level, message, _ = diagnose(device.status(now), before)
        assert level == expected and words in message

    device.reconfigure(settings=defaults.replace(command_timeout=0.5))
    device.set_enabled(True)
    now = device.simulated_ns
    before = device.status(now)
    run(device, 0.8, start_ns=now + MS)
    level, message, values = diagnose(device.status(now + 801 * MS), before)
    assert level == ERROR and "watchdog" in message and dict(values)["watchdog"] == "tripped"


def test_status_only_reads(params, defaults):
    """A status between ticks changes nothing: the watchdog trips at the step, not when the
    diagnostics look (status() used to trip it)."""
    device = Device(params, defaults.replace(command_timeout=0.01))
    device.command(50.0, T0)
    run(device, 0.005)
    counters = dataclasses.replace(device.counters)
    late = device.status(T0 + 500 * MS)
    assert not late.watchdog_tripped and device.counters == counters
    assert device.status(T0 + 500 * MS) == late
    assert at(device, T0 + 500 * MS).voltage == 50.0  # hold: the command stays
    assert device.status(T0 + 500 * MS).watchdog_tripped and device.counters.watchdog_trips == 1


# -- drive current and the non-ideal model --------------------------------------------------------


def test_the_drive_current_carries_the_charge_of_a_step(slow_params, defaults):
    """Over a settled step the current integrates to C*dV + T_em*dx_p (the stack's charge)."""
    device = Device(slow_params, defaults)
    at(device, T0)
    device.command(100.0, T0)
    samples = run(device, 0.5, start_ns=T0 + MS)
    charge = sum(s.current for s in samples) * 1e-3
    p = slow_params
    assert samples[0].current == pytest.approx(
        p.psa_capacitance * 100.0 / 1e-3 + p.transformer_ratio * samples[0].position[0] / 1e-3,
        rel=1e-12,
    )
    assert charge == pytest.approx(
        p.psa_capacitance * 100.0 + p.transformer_ratio * p.d33 * 100.0, rel=1e-6
    )
    assert abs(samples[-1].current) < 1e-9


@pytest.fixture(scope="module")
def loaded_params(params):
    """One non-ideal effect: a 2 g output piston, reflected to ~50 Hz at the stack
    (docs/nonideal.md)."""
    return params.replace(output_piston_mass=2e-3)


def test_with_a_non_ideal_effect_the_device_runs_the_non_ideal_model(loaded_params, defaults):
    from pfh_ros.model.nonideal import NonidealModel

    device = Device(loaded_params, defaults)
    at(device, T0)
    device.command(100.0, T0)
    samples = run(device, 0.1, start_ns=T0 + MS)
    core = NonidealModel(loaded_params).discretise(1e-3).simulate(np.full(len(samples) + 1, 100.0))
    np.testing.assert_allclose(
        [s.position for s in samples], core.stages.position[1:], rtol=1e-9, atol=1e-15
    )
    np.testing.assert_allclose(
        [s.current for s in samples], core.current[1:], rtol=1e-9, atol=1e-12
    )
    assert (
        max(s.position[2] for s in samples) > 1.5 * samples[-1].position[2]
    )  # it rings at ~50 Hz


def test_switching_an_effect_on_restarts_at_rest_under_the_applied_voltage(
    params, loaded_params, defaults
):
    device = Device(params, defaults)
    device.command(100.0, T0)
    held = run(device, 0.02)[-1].position
    device.reconfigure(params=loaded_params)
    after = run(device, 0.05, start_ns=T0 + 21 * MS)
    np.testing.assert_allclose([s.position for s in after], [held] * len(after), rtol=1e-9)
    device.reconfigure(params=params)
    np.testing.assert_allclose(at(device, T0 + 72 * MS).position, held, rtol=1e-9)
