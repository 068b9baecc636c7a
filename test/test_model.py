"""The model and its discretisation against independent references: docs/model.md's figures, the
analytic second-order system, scipy's cont2discrete, and solve_ivp at tight tolerance."""

import math

import numpy as np
import pytest
from scipy import integrate, signal

from pfh_ros.analysis.summary import table3
from pfh_ros.model.linear import ActuatorModel
from pfh_ros.model.params import load_params

PAPER = load_params()
LOADED = PAPER.replace(flexure_loading=True)


@pytest.fixture(scope="module")
def model():
    return ActuatorModel(PAPER)


def reference(model, voltage, dt, hold, x0):
    """States at every sample from solve_ivp (LSODA, rtol 1e-10), one segment per sample,
    the input held (zoh) or linear between samples (foh) as the discretisation assumes.

    The integration runs in scaled units (time in 1/omega_n, displacement in d33 * 100 V,
    momentum to match) so that one tolerance suits both states.
    """
    w = 2 * np.pi * model.natural_frequency
    x_ref = model.static_gain * 100.0
    scale = np.array([model.params.psa_mass * w * x_ref, x_ref])
    a = model.A * scale[None, :] / scale[:, None] / w
    b = model.B[:, 0] / scale / w
    states = [np.asarray(x0, dtype=float) / scale]
    for k in range(len(voltage) - 1):
        u0 = voltage[k]
        slope = (voltage[k + 1] - u0) / (dt * w) if hold == "foh" else 0.0
        sol = integrate.solve_ivp(
            lambda t, x, u0=u0, slope=slope: a @ x + b * (u0 + slope * t),
            (0.0, dt * w),
            states[-1],
            method="LSODA",
            rtol=1e-10,
            atol=1e-12,
        )
        states.append(sol.y[:, -1])
    return np.array(states) * scale


@pytest.mark.parametrize(
    "params, f_n, zeta, eigen",
    [
        (PAPER, 18256.0, 0.1721, -19736.8 + 112997.1j),
        (LOADED, 22934.0, 0.1370, -19736.8 + 142738.9j),
    ],
)
def test_dynamics_match_model_md(params, f_n, zeta, eigen):
    m = ActuatorModel(params)
    assert m.natural_frequency == pytest.approx(f_n, rel=1e-4)
    assert m.damping_ratio == pytest.approx(zeta, abs=1e-4)
    eig = np.linalg.eigvals(m.A)
    assert eig[np.argmax(eig.imag)] == pytest.approx(eigen, abs=0.1)
    (mode,) = m.modes()
    assert m.lowest_mode() == mode
    assert mode.frequency == pytest.approx(f_n, rel=1e-4)
    assert mode.damping_ratio == pytest.approx(zeta, abs=1e-4)
    assert mode.angular_frequency == pytest.approx(abs(eigen), rel=1e-6)


def test_an_overdamped_stack_has_no_mode():
    critical = 2.0 * math.sqrt(PAPER.psa_stiffness * PAPER.psa_mass)
    model = ActuatorModel(PAPER.replace(psa_damping=1.01 * critical))
    assert model.modes() == () and model.lowest_mode() is None


def test_static_gain_is_d33_exactly_or_loaded_by_the_flexure(model):
    assert model.static_gain == pytest.approx(PAPER.d33, rel=1e-15)
    loaded = ActuatorModel(LOADED).static_gain
    assert loaded == pytest.approx(
        PAPER.psa_stiffness * PAPER.d33 / (PAPER.psa_stiffness + PAPER.flexure_stiffness)
    )
    # DC of the transfer function agrees with the equilibrium.
    h0 = model.frequency_response([1e-3])[0]
    assert h0.real == pytest.approx(PAPER.d33 * np.array(PAPER.stage_gains), rel=1e-9)


def test_dc_gain_of_each_stage_is_d33_times_the_stage_gain(model):
    np.testing.assert_allclose(
        model.dc_gain(), PAPER.d33 * np.array(PAPER.stage_gains), rtol=1e-15
    )
    np.testing.assert_allclose(
        model.static_gains(), PAPER.d33 * np.array(PAPER.stage_gains), rtol=1e-15
    )


@pytest.mark.parametrize("hold", ["zoh", "foh"])
def test_current_of_a_slow_ramp_is_the_charge_rate_of_the_stack(model, hold):
    # Quasi-static: x_p = d33*V, so i = (C + T_em*d33)*dV/dt once the mode has settled.
    rate, slope = 10_000.0, 1000.0
    voltage = slope * np.arange(2001) / rate
    discrete = model.discretise(1.0 / rate, hold)
    trajectory = discrete.simulate(voltage)
    expected = (PAPER.psa_capacitance + PAPER.transformer_ratio * PAPER.d33) * slope
    assert trajectory.current[-1] == pytest.approx(expected, rel=1e-6)
    assert trajectory.current[0] == 0.0
    stepper = discrete.stepper()
    for v in voltage[1:] if hold == "foh" else voltage[:-1]:
        stepper.step(v)
    assert stepper.current == pytest.approx(trajectory.current[-1], rel=1e-9)


def test_5khz_amplitude_ratio_against_the_analytic_transfer_function(model):
    f = 5000.0
    r = f / model.natural_frequency
    analytic = 1.0 / abs(1 - r**2 + 2j * model.damping_ratio * r)
    h = model.frequency_response([f])[0]
    assert abs(h[0]) / PAPER.d33 == pytest.approx(analytic, rel=1e-9)
    assert abs(h[0]) / PAPER.d33 == pytest.approx(1.0755, abs=1e-4)
    # Every stage has the stack's phase; magnitudes scale with the gains.
    assert np.angle(h) == pytest.approx(np.full(3, np.angle(h[0])))
    assert abs(h[2]) / abs(h[0]) == pytest.approx(6.39 * 79.02)
    # At the natural frequency the phase is -90 degrees.
    assert np.degrees(
        np.angle(model.frequency_response([model.natural_frequency])[0, 0])
    ) == pytest.approx(-90.0)


@pytest.mark.parametrize("hold", ["zoh", "foh"])
def test_discretisation_equals_scipy_cont2discrete(model, hold):
    dt = 1e-4
    d = model.discretise(dt, hold)
    ad, bd, _, dd, _ = signal.cont2discrete(
        (model.A, model.B, np.eye(2), np.zeros((2, 1))), dt, method=hold
    )
    np.testing.assert_allclose(d.Phi, ad, rtol=1e-12, atol=1e-300)
    # cont2discrete's foh state is x - Gamma2 u: its D is Gamma2 and its B is
    # Gamma1 + (Phi - I) Gamma2.
    np.testing.assert_allclose(d.Gamma2, dd, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(d.Gamma1 + (d.Phi - np.eye(2)) @ d.Gamma2, bd, rtol=1e-10)


def test_step_response_against_the_analytic_second_order_system(model):
    dt, v = 1e-6, 150.0
    traj = model.discretise(dt).simulate(np.full(400, v))
    t = traj.time
    wn, zeta = 2 * np.pi * model.natural_frequency, model.damping_ratio
    wd = wn * np.sqrt(1 - zeta**2)
    x_static = PAPER.d33 * v
    analytic = x_static * (
        1
        - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * t))
    )
    x = traj.record[:, 1]
    assert np.max(np.abs(x - analytic)) < 1e-9 * x_static
    overshoot = x.max() / x_static - 1
    assert overshoot == pytest.approx(np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2)), abs=2e-3)
    assert overshoot == pytest.approx(0.578, abs=2e-3)


@pytest.mark.parametrize(
    "name, frequency, rate, samples, hold",
    [
        ("step", None, 1e5, 300, "zoh"),
        ("sine 1 Hz", 1.0, 1e3, 200, "zoh"),
        ("sine 1 Hz foh", 1.0, 1e3, 200, "foh"),
        ("sine 5 kHz", 5e3, 2e5, 400, "zoh"),
        ("sine 5 kHz foh", 5e3, 2e5, 400, "foh"),
    ],
)
def test_batch_simulation_against_solve_ivp(model, name, frequency, rate, samples, hold):
    t = np.arange(samples) / rate
    voltage = (
        np.full(samples, 150.0)
        if frequency is None
        else 75.0 + 75.0 * np.sin(2 * np.pi * frequency * t)
    )
    x0 = np.zeros(2)
    traj = model.discretise(1.0 / rate, hold).simulate(voltage, x0)
    ref = reference(model, voltage, 1.0 / rate, hold, x0)
    stroke = np.ptp(ref[:, 1])
    assert np.max(np.abs(traj.record[:, 1] - ref[:, 1])) < 1e-6 * stroke, name


def test_stepper_against_solve_ivp_including_catch_up_steps(model):
    dt = 1e-4
    stepper = model.discretise(dt).stepper()
    commands = [150.0, 150.0, 0.0, 75.0, 75.0, 75.0, 20.0]
    counts = [1, 3, 1, 2, 1, 5, 1]
    held = np.repeat(commands, counts)
    expected = reference(model, np.append(held, held[-1]), dt, "zoh", np.zeros(2))
    k = 0
    for command, count in zip(commands, counts, strict=True):
        stepper.step(command, count)
        k += count
        assert stepper.q3 == pytest.approx(expected[k, 1], abs=1e-6 * 20e-6)
    assert stepper.steps == sum(counts)


def test_stepper_refuses_non_finite_voltage_and_keeps_its_state(model):
    stepper = model.discretise(1e-3).stepper()
    stepper.step(100.0)
    before = stepper.state.copy()
    with pytest.raises(ValueError, match="voltage"):
        stepper.step(float("nan"))
    np.testing.assert_array_equal(stepper.state, before)


def test_rebind_keeps_the_state_and_settles_to_the_new_equilibrium(model):
    stepper = model.discretise(1e-3).stepper(x0=model.rest_state(100.0), voltage=100.0)
    before = stepper.signals().position.copy()
    loaded = ActuatorModel(LOADED)
    stepper.rebind(loaded.discretise(1e-4))
    np.testing.assert_array_equal(stepper.signals().position, before)
    stepper.step(100.0, 200)
    assert stepper.q3 == pytest.approx(loaded.static_gain * 100.0, rel=1e-9)


@pytest.mark.parametrize("rate", [1e3, 1e4, 1e5])
def test_zoh_stays_bounded_and_settles_at_the_static_value(model, rate):
    samples = int(0.01 * rate)
    traj = model.discretise(1.0 / rate).simulate(np.full(samples, 150.0))
    x = traj.record[:, 1]
    assert np.all(np.isfinite(traj.record))
    static = PAPER.d33 * 150.0
    assert np.max(np.abs(x)) < 2.0 * static
    assert x[-1] == pytest.approx(static, rel=1e-9)


def test_foh_removes_the_zoh_half_sample_lag(model):
    rate, f = 1e3, 1.0
    t = np.arange(int(rate)) / rate
    voltage = 75.0 + 75.0 * np.sin(2 * np.pi * f * t)
    quasi_static = PAPER.d33 * voltage
    x0 = model.rest_state(voltage[0])
    zoh = model.discretise(1 / rate, "zoh").simulate(voltage, x0).record[:, 1]
    foh = model.discretise(1 / rate, "foh").simulate(voltage, x0).record[:, 1]
    stroke = np.ptp(quasi_static)
    # docs/model.md (discretisation): the ZOH lags by half a sample, about 0.3 % of the stroke
    # at 1 kHz.
    assert np.max(np.abs(zoh - quasi_static)) / stroke == pytest.approx(np.pi * f / rate, rel=0.05)
    assert np.max(np.abs(foh - quasi_static)) / stroke < 1e-5


@pytest.mark.parametrize(
    "params, psa_pp, apa_pp, pha_pp, sens",
    [
        (PAPER, 20.01e-6, 127.86e-6, 10.104e-3, (0.1334e-6, 0.8524e-6, 67.36e-6)),
        (LOADED, 12.68e-6, 81.03e-6, 6.403e-3, (0.0845e-6, 0.5402e-6, 42.68e-6)),
    ],
)
def test_table3_in_both_readings(params, psa_pp, apa_pp, pha_pp, sens):
    m = ActuatorModel(params)
    rate = 1e4
    t = np.arange(int(2 * rate)) / rate
    voltage = 75.0 + 75.0 * np.sin(2 * np.pi * t)
    traj = m.discretise(1 / rate).simulate(voltage, m.rest_state(voltage[0]))
    summary = table3(voltage, traj.stages.position)
    stages = summary["stages"]
    assert stages["psa"]["pp_m"] == pytest.approx(psa_pp, rel=5e-4)
    assert stages["apa"]["pp_m"] == pytest.approx(apa_pp, rel=5e-4)
    assert stages["pha"]["pp_m"] == pytest.approx(pha_pp, rel=5e-4)
    for name, s in zip(("psa", "apa", "pha"), sens, strict=True):
        assert stages[name]["sensitivity_m_per_v"] == pytest.approx(s, rel=1e-3)
    assert stages["psa"]["offset_m"] == pytest.approx(psa_pp / 2, rel=5e-4)
    assert stages["apa"]["amplification"] == pytest.approx(6.39)
    assert stages["pha"]["amplification"] == pytest.approx(79.02)
    assert summary["voltage"] == pytest.approx({"pp_v": 150.0, "offset_v": 75.0}, rel=1e-6)


def test_stage_signals_forces_and_velocities(model):
    state = np.array([3.8e-3 * 0.5, 10e-6])  # momentum for 0.5 m/s, 10 um
    s = model.stage_signals(state, 150.0)
    gains = np.array([1.0, 6.39, 6.39 * 79.02])
    np.testing.assert_allclose(s.position, 10e-6 * gains)
    np.testing.assert_allclose(s.velocity, 0.5 * gains)
    np.testing.assert_allclose(s.force, 1000.5 / gains)


def test_bad_steps_are_refused(model):
    with pytest.raises(ValueError, match="dt"):
        model.discretise(0.0)
    with pytest.raises(ValueError, match="hold"):
        model.discretise(1e-3, "cubic")
    with pytest.raises(ValueError, match="voltage"):
        model.discretise(1e-3).simulate(np.array([1.0, np.nan]))
