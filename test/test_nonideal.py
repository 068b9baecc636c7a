"""The non-ideal actuator, each effect against its analytic figure or published range
(docs/nonideal.md), the linear part against solve_ivp on equations written here
in physical coordinates, and the numerics: stability from 1 us to 10 ms, 1 kHz against 1 MHz."""

import math

import numpy as np
import pytest
from scipy import integrate, linalg

from pfh_ros.analysis.summary import hysteresis_width, table3
from pfh_ros.config import ConfigError, config_path
from pfh_ros.model.nonideal import NonidealModel, PrandtlIshlinskii
from pfh_ros.model.nonideal.hysteresis import plays
from pfh_ros.model.params import load_params

PAPER = load_params()
REALISTIC = load_params(config_path("actuator_realistic.yaml"))
G = PAPER.flexure_gain * PAPER.hydraulic_gain


def sine(rate, pp, frequency, cycles, offset=None):
    t = np.arange(int(round(cycles / frequency * rate)) + 1) / rate
    return t, (pp / 2 if offset is None else offset) + pp / 2 * np.sin(
        2 * np.pi * frequency * t - np.pi / 2
    )


def run(params, voltage, rate, hold="foh", start=None):
    model = NonidealModel(params)
    d = model.discretise(1.0 / rate, hold)
    return d.simulate(voltage, model.rest_state(voltage[0] if start is None else start))


def last_cycle(t, frequency):
    """The samples of the last full cycle."""
    return t >= t[-1] - 1.0 / frequency - 1e-12


@pytest.mark.parametrize(
    "params, psa, apa, pha",
    [
        (PAPER, 20.01e-6, 127.86e-6, 10.104e-3),
        (PAPER.replace(flexure_loading=True), 12.68e-6, 81.03e-6, 6.403e-3),
    ],
)
def test_every_effect_off_gives_table3(params, psa, apa, pha):
    assert params.effects == ()
    t = np.arange(20_000) / 1e4
    v = 75.0 + 75.0 * np.sin(2 * np.pi * t)
    stages = table3(v, run(params, v, 1e4).stages.position)["stages"]
    assert stages["psa"]["pp_m"] == pytest.approx(psa, rel=1e-3)
    assert stages["apa"]["pp_m"] == pytest.approx(apa, rel=1e-3)
    assert stages["pha"]["pp_m"] == pytest.approx(pha, rel=1e-3)


def bouc_wen_reference(t, v, alpha, beta, gamma, scale):
    """x/d33 from solve_ivp of the Bouc-Wen ODE in time,
    dh/dt = alpha*V' - beta*|V'|*h - gamma*V'*|h|."""
    omega = 2 * np.pi
    amp, mid = (v.max() - v.min()) / 2, (v.max() + v.min()) / 2

    def rhs(time, h):
        dv = amp * omega * np.cos(omega * time - np.pi / 2)  # d/dt of mid + amp*sin(wt - pi/2)
        return [alpha * dv - beta * abs(dv) * h[0] - gamma * dv * abs(h[0])]

    sol = integrate.solve_ivp(
        rhs, (t[0], t[-1]), [0.0], t_eval=t, method="LSODA", rtol=1e-10, atol=1e-12, max_step=1e-3
    )
    assert mid == pytest.approx(v[0] + amp)
    return scale * (v - sol.y[0])


@pytest.mark.parametrize("pp, low, high", [(150.0, 0.10, 0.15), (30.0, 0.01, 0.05)])
def test_bouc_wen_loop_width_in_the_published_range_and_against_solve_ivp(pp, low, high):
    params = PAPER.replace(hysteresis_model="bouc_wen")
    t, v = sine(2e3, pp, 1.0, 3, offset=75.0)
    traj = run(params, v, 2e3, start=v[0])
    keep = last_cycle(t, 1.0)
    width = hysteresis_width(v[keep], traj.stages.position[keep])
    assert low <= width[0] <= high
    assert width == pytest.approx(np.full(3, width[0]), rel=1e-9)  # the stages share the loop
    model = NonidealModel(params)
    reference = bouc_wen_reference(
        t,
        v,
        params.bouc_wen_alpha,
        params.bouc_wen_beta,
        params.bouc_wen_gamma,
        model.hysteresis_scale,
    )
    assert width[0] == pytest.approx(hysteresis_width(v[keep], reference[keep, None])[0], abs=2e-3)
    if pp == 150.0:  # the free stroke stays 20 um at the reference drive
        assert np.ptp(traj.stages.position[keep, 0]) == pytest.approx(PAPER.d33 * 150.0, rel=2e-3)


def test_bouc_wen_loop_shrinks_at_small_amplitude():
    params = PAPER.replace(hysteresis_model="bouc_wen")
    widths = []
    for pp in (150.0, 30.0):
        t, v = sine(2e3, pp, 1.0, 3, offset=75.0)
        keep = last_cycle(t, 1.0)
        widths.append(
            hysteresis_width(v[keep], run(params, v, 2e3, start=v[0]).stages.position[keep])[0]
        )
    assert widths[1] < 0.5 * widths[0]


def test_prandtl_ishlinskii_width_and_its_analytic_inverse():
    params = PAPER.replace(hysteresis_model="prandtl_ishlinskii")
    t, v = sine(2e3, 150.0, 1.0, 3, offset=75.0)
    keep = last_cycle(t, 1.0)
    traj = run(params, v, 2e3, start=v[0])
    assert 0.10 <= hysteresis_width(v[keep], traj.stages.position[keep])[0] <= 0.15
    assert np.ptp(traj.stages.position[keep, 0]) == pytest.approx(PAPER.d33 * 150.0, rel=2e-3)
    # The inverse undoes the operator on any history without memory at its start.
    op = NonidealModel(params).prandtl_ishlinskii
    rng = np.random.default_rng(1)
    history = 75.0 + np.cumsum(rng.normal(0.0, 4.0, 3000))
    np.testing.assert_allclose(op.inverse()(op(history)), history, atol=1e-9)
    # Feed-forward: the model driven by P^-1 of the wanted effective voltage has no loop left.
    wanted = v
    compensated = op.inverse()(wanted)
    ff = run(params, compensated, 2e3, start=compensated[0])
    assert hysteresis_width(v[keep], ff.stages.position[keep])[0] < 2e-3


def test_prandtl_ishlinskii_refuses_a_non_increasing_threshold():
    with pytest.raises(ValueError, match="thresholds"):
        PrandtlIshlinskii(1.0, np.array([2.0, 1.0]), np.array([0.1, 0.1]))


def test_creep_per_decade_of_a_held_step():
    params = PAPER.replace(creep_per_decade=0.015)
    rate = 100.0
    v = np.full(int(3600 * rate) + 1, 100.0)
    x = run(params, v, rate, hold="zoh", start=0.0).stages.position[:, 0]
    t = np.arange(v.size) / rate
    at = lambda s: x[int(round(s * rate))]  # noqa: E731
    assert at(0.1) == pytest.approx(PAPER.d33 * 100.0, rel=1e-3)  # nominal at the reference time
    per_decade = [(at(10 * s) - at(s)) / at(0.1) for s in (0.1, 1.0, 10.0, 100.0)]
    for value in per_decade:
        assert 0.01 <= value <= 0.02  # PI's published range
        assert value == pytest.approx(0.015, rel=0.1)
    assert t[-1] == pytest.approx(3600.0)


@pytest.mark.parametrize("loading", [False, True])
@pytest.mark.parametrize("fluid", [0.0, 1.5e9])
def test_reflected_mass_mode_against_the_analytic_frequency(loading, fluid):
    params = PAPER.replace(
        flexure_loading=loading, output_piston_mass=2e-3, fluid_bulk_modulus=fluid
    )
    k = PAPER.psa_stiffness + (PAPER.flexure_stiffness if loading else 0.0)
    analytic = math.sqrt(k / (2e-3 * G**2)) / (2 * math.pi)
    assert analytic == pytest.approx(63.0 if loading else 50.0, rel=0.02)  # docs/nonideal.md
    # Ring-down of the output after a voltage step, sampled at 20 kHz: period from zero crossings.
    rate = 2e4
    v = np.full(int(0.5 * rate), 10.0)
    z = run(params, v, rate, hold="zoh", start=0.0).stages.position[:, 2]
    swing = z - PAPER.d33 * 10.0 * G * (PAPER.psa_stiffness / k)
    crossings = np.nonzero(np.diff(np.sign(swing)) != 0)[0]
    frequency = (len(crossings) - 1) / 2 / ((crossings[-1] - crossings[0]) / rate)
    assert frequency == pytest.approx(analytic, rel=0.01)
    # The Bode peak of the model's small-signal response agrees.
    f = np.linspace(0.5 * analytic, 1.5 * analytic, 2001)
    peak = f[np.argmax(abs(NonidealModel(params).frequency_response(f)[:, 2]))]
    assert peak == pytest.approx(analytic, rel=0.01)


def reflected_modes(params):
    """The oscillating modes (Hz, damping ratio) of the mechanics written here in physical
    coordinates at the stack, as a quadratic eigenproblem M*s^2 + C*s + K solved by scipy:
    one body (rigid fluid) or the stack and the output on the fluid's spring (chamber sealed)."""
    p = params
    k = p.psa_stiffness + (p.flexure_stiffness if p.flexure_loading else 0.0)
    m_out, c_out, k_out = (
        (p.output_piston_mass + p.load_mass) * G**2,
        p.seal_viscous_friction * G**2,
        p.load_stiffness * G**2,
    )
    if p.fluid_bulk_modulus == 0.0:
        mass = np.array([[p.psa_mass + m_out]])
        damping = np.array([[p.psa_damping + c_out]])
        stiffness = np.array([[k + k_out]])
    else:
        volume = math.pi / 4 * p.chamber_diameter**2 * p.chamber_depth
        area = math.pi / 4 * p.input_piston_diameter**2
        kf = (p.flexure_gain * area) ** 2 * p.fluid_bulk_modulus / volume
        mass = np.diag([p.psa_mass, m_out])
        damping = np.diag([p.psa_damping, c_out])
        stiffness = np.array([[k + kf, -kf], [-kf, kf + k_out]])
    n = mass.shape[0]
    companion = np.block([[np.zeros((n, n)), np.eye(n)], [-stiffness, -damping]])
    eigenvalues = linalg.eigvals(
        companion, np.block([[np.eye(n), np.zeros((n, n))], [np.zeros((n, n)), mass]])
    )
    upper = sorted(eigenvalues[eigenvalues.imag > 0], key=abs)
    return [(abs(e) / (2 * math.pi), -e.real / abs(e)) for e in upper]


@pytest.mark.parametrize("loading", [False, True])
@pytest.mark.parametrize(
    "changes",
    [
        {},
        {"output_piston_mass": 2e-3},
        {"output_piston_mass": 2e-3, "seal_viscous_friction": 0.5, "creep_per_decade": 0.015},
        {"output_piston_mass": 2e-3, "load_mass": 1e-3, "fluid_bulk_modulus": 1.5e9},
        {"output_piston_mass": 2e-3, "fluid_bulk_modulus": 1e8, "load_stiffness": 50.0},
    ],
)
def test_the_models_modes_against_the_mechanics_solved_by_scipy(loading, changes):
    """Creep adds only decaying states; with a 2 g piston the lowest mode is docs/nonideal.md's
    reflected-mass mode (50 Hz, 63 Hz with the flexure's stiffness)."""
    params = PAPER.replace(flexure_loading=loading, **changes)
    modes = NonidealModel(params).modes()
    expected = reflected_modes(params)
    assert len(modes) == len(expected)
    for mode, (frequency, zeta) in zip(modes, expected, strict=True):
        assert mode.frequency == pytest.approx(frequency, rel=1e-6)
        assert mode.damping_ratio == pytest.approx(zeta, rel=1e-5, abs=1e-12)
    lowest = NonidealModel(params).lowest_mode()
    assert lowest == modes[0]
    if changes == {"output_piston_mass": 2e-3}:
        assert lowest.frequency == pytest.approx(63.0 if loading else 50.0, rel=0.02)


@pytest.mark.parametrize("fluid", [0.0, 1.5e9, 1e8])
@pytest.mark.parametrize("spring", [0.0, 50.0])
def test_static_gains_are_the_series_springs_without_hysteresis_or_creep(fluid, spring):
    """Per effective stack volt: the stack against k (and the load spring k_L*G^2 behind the
    fluid's k_f, in series), the output's share k_f/(k_f + k_L*G^2); hysteresis and creep
    change the DC gain, not these."""
    p = PAPER.replace(
        fluid_bulk_modulus=fluid,
        load_stiffness=spring,
        flexure_loading=True,
        output_piston_mass=2e-3,
    )
    k = p.psa_stiffness + p.flexure_stiffness
    k_out = spring * G**2
    share = 1.0
    if fluid > 0.0 and spring > 0.0:
        volume = math.pi / 4 * p.chamber_diameter**2 * p.chamber_depth
        kf = (p.flexure_gain * math.pi / 4 * p.input_piston_diameter**2) ** 2 * fluid / volume
        share = kf / (kf + k_out)
    stack = p.transformer_ratio / (k + k_out * share)
    expected = stack * np.array(p.stage_gains) * np.array([1.0, 1.0, share])
    for changes in ({}, {"hysteresis_model": "bouc_wen", "creep_per_decade": 0.015}):
        np.testing.assert_allclose(
            NonidealModel(p.replace(**changes)).static_gains(), expected, rtol=1e-12
        )


def test_static_gains_hold_at_the_creep_reference_time_after_a_step():
    """The nominal displacement: creep_start_time after a step from rest, the stack's ringing
    long gone, each stage stands at static_gains times the step."""
    params = PAPER.replace(creep_per_decade=0.015)
    rate = 1e4
    steps = int(round(params.creep_start_time * rate))
    position = run(params, np.full(steps + 1, 100.0), rate, hold="zoh", start=0.0)
    np.testing.assert_allclose(
        position.stages.position[steps],
        100.0 * NonidealModel(params).static_gains(),
        rtol=1e-6,
    )


def test_the_play_operator_against_its_closed_form():
    """A rise, a fall and a rise again from no memory: each play follows max(V - r, z) up,
    min(V + r, z) down, its value frozen inside the band of width 2r."""
    thresholds = np.array([0.5, 2.0, 5.0])
    up, down, again = np.linspace(0, 8, 81), np.linspace(8, 3, 51)[1:], np.linspace(3, 6, 31)[1:]
    z = plays(np.concatenate([up, down, again]), thresholds)
    top = np.maximum(8.0 - thresholds, 0.0)
    expected = np.concatenate(
        [
            np.maximum(up[:, None] - thresholds, 0.0),
            np.minimum(down[:, None] + thresholds, top),
            np.maximum(again[:, None] - thresholds, np.minimum(3.0 + thresholds, top)),
        ]
    )
    np.testing.assert_allclose(z, expected, atol=1e-12)


@pytest.mark.parametrize(
    "changes",
    [
        {"creep_per_decade": 0.01, "load_stiffness": 1e4},
        {"hysteresis_model": "bouc_wen", "load_stiffness": 1e4, "load_force": 5.0},
    ],
)
def test_dc_gain_agrees_with_the_frequency_response_near_dc(changes):
    model = NonidealModel(PAPER.replace(**changes))
    near_dc = model.frequency_response([1e-9])[0]
    np.testing.assert_allclose(model.dc_gain(), near_dc.real, rtol=1e-6)
    np.testing.assert_allclose(
        NonidealModel(PAPER).dc_gain(), PAPER.d33 * np.array(PAPER.stage_gains), rtol=1e-12
    )


@pytest.mark.parametrize("loading", [False, True])
def test_coulomb_friction_costs_two_fc_over_the_output_stiffness(loading):
    base = PAPER.replace(flexure_loading=loading, output_piston_mass=2e-3)
    t, v = sine(1e3, 150.0, 1.0, 2, offset=75.0)
    keep = last_cycle(t, 1.0)
    free = np.ptp(run(base, v, 1e3, start=v[0]).stages.position[keep, 2])
    stuck = np.ptp(
        run(base.replace(seal_coulomb_friction=0.2), v, 1e3, start=v[0]).stages.position[keep, 2]
    )
    k_out = (PAPER.psa_stiffness + (PAPER.flexure_stiffness if loading else 0.0)) / G**2
    assert free - stuck == pytest.approx(2 * 0.2 / k_out, rel=0.02)
    assert free - stuck == pytest.approx(
        1.29e-3 if loading else 2.04e-3, rel=0.02
    )  # docs/nonideal.md: ~1.3 mm


def energy(model, x, u):
    """Mechanical energy with the (constant) effort and load as potentials, from the physics."""
    p = model.params
    effort = p.transformer_ratio * u
    k, m_out = model.stiffness, (p.output_piston_mass + p.load_mass) * G**2
    k_load, load = p.load_stiffness * G**2, p.load_force * G
    if model.two_body:
        x_p, v_p, y, v_y, delta = x[:, 0], x[:, 1], x[:, 2], x[:, 3], x[:, 4]
        return (
            0.5 * p.psa_mass * v_p**2
            + 0.5 * m_out * v_y**2
            + 0.5 * k * x_p**2
            + 0.5 * model.fluid_stiffness * delta**2
            + 0.5 * k_load * y**2
            - effort * x_p
            - load * y
        )
    x_p, v_p = x[:, 0], x[:, 1]
    return (
        0.5 * (p.psa_mass + m_out) * v_p**2 + 0.5 * (k + k_load) * x_p**2 - (effort + load) * x_p
    )


@pytest.mark.parametrize("fluid", [0.0, 49e6])
@pytest.mark.parametrize("dt", [1e-6, 1e-3, 1e-2])
def test_friction_never_adds_energy_and_sticks_without_chatter(fluid, dt):
    params = PAPER.replace(
        output_piston_mass=2e-3,
        seal_coulomb_friction=0.2,
        seal_viscous_friction=0.0,
        fluid_bulk_modulus=fluid,
        load_stiffness=50.0,
    )
    model = NonidealModel(params)
    d = model.discretise(dt, "zoh")
    state = model.rest_state(75.0)
    state.x[model.velocity_index] = 0.02 / G  # a 20 mm/s kick at the output
    state.friction[0] = 1
    steps = min(int(0.3 / dt), 20_000)
    stepper = d.stepper(state, 75.0)
    xs, modes = [stepper.state.x.copy()], []
    for _ in range(steps):
        stepper.step(75.0)
        xs.append(stepper.state.x.copy())
        modes.append(int(stepper.state.friction[0]))
    e = energy(model, np.array(xs), 75.0)
    scale = abs(e[0]) + 0.5 * model.body_mass * (0.02 / G) ** 2
    assert np.all(np.diff(e) <= 1e-9 * scale)
    # Without friction the same kick keeps more energy (only the stack's damping takes it).
    assert e[-1] <= e[0]
    assert modes[-1] == 0, "the output ends stuck"
    switches = np.count_nonzero(np.diff(np.array(modes) != 0))
    assert switches <= 40, "no chatter"
    last_stick = len(modes) - np.argmax(np.array(modes[::-1]) != 0)
    tail = np.array(xs)[last_stick + 1 :, model.velocity_index]
    assert np.all(tail == 0.0)


def test_leakage_drift_time_constant():
    k_load, force = 1000.0, -1.0
    params = PAPER.replace(
        output_piston_mass=2e-3,
        fluid_bulk_modulus=1.5e9,
        leakage_clearance=5e-6,
        leakage_length=5e-3,
        oil_viscosity=0.03,
        load_stiffness=k_load,
        load_force=force,
    )
    rate = 2.0
    v = np.full(int(4000 * rate), 75.0)
    z = run(params, v, rate, hold="zoh").stages.position[:, 2]
    area = math.pi / 4 * 40e-3**2 / PAPER.hydraulic_gain
    volume = math.pi / 4 * 41e-3**2 * 4e-3
    conductance = math.pi * 4.5e-3 * 5e-6**3 / (12 * 0.03 * 5e-3)
    k_out = PAPER.psa_stiffness / G**2
    k_eff = 1.0 / (1.0 / k_load + 1.0 / k_out)
    tau = (area**2 / k_eff + volume / 1.5e9) / conductance
    assert tau / 60 == pytest.approx(26.2, rel=0.01)  # minutes, as docs/nonideal.md says
    final = force / k_load  # the load spring ends up carrying the load
    t = np.arange(v.size) / rate
    a, b = int(500 * rate), int(3000 * rate)
    measured = (t[b] - t[a]) / math.log((z[a] - final) / (z[b] - final))
    assert measured == pytest.approx(tau, rel=0.01)
    # A sealed chamber holds the position.
    sealed = run(params.replace(leakage_clearance=0.0), v[:200], rate, hold="zoh").stages.position[
        :, 2
    ]
    assert np.ptp(sealed) < 1e-9


def test_current_limited_slew_is_i_over_c_and_current_is_reported():
    params = PAPER.replace(drive_resistance=10.0, drive_current_limit=0.1)
    rate = 1e6
    v = np.full(3000, 150.0)
    traj = run(params, v, rate, hold="zoh", start=0.0)
    vs = traj.stack_voltage
    slope = (vs[1500] - vs[500]) / (1000 / rate)
    assert slope == pytest.approx(0.1 / PAPER.psa_capacitance, rel=1e-6)
    assert slope / 1e3 == pytest.approx(64.5, rel=1e-3)  # V/ms, docs/nonideal.md
    # i = C dV/dt + T_em dx_p/dt against the recorded voltage and velocity (below the limit).
    t, v = sine(1e5, 150.0, 100.0, 2, offset=75.0)
    traj = run(params, v, 1e5, start=v[0])
    expected = (
        PAPER.psa_capacitance * np.gradient(traj.stack_voltage, 1e-5)
        + PAPER.transformer_ratio * traj.stages.velocity[:, 0]
    )
    np.testing.assert_allclose(
        traj.current[5:-5], expected[5:-5], atol=2e-3 * np.max(abs(expected))
    )


def reference_linear(params, voltage_step, duration):
    """solve_ivp (Radau) of the compliant-fluid actuator in physical coordinates: stack x_p,
    output piston z, chamber pressure p, creep lags c_i, stack voltage behind R."""
    p = params
    model = NonidealModel(params)
    a1 = math.pi / 4 * p.input_piston_diameter**2
    a2 = a1 / p.hydraulic_gain
    v0 = math.pi / 4 * p.chamber_diameter**2 * p.chamber_depth
    air = p.entrained_air_fraction
    beta = 1.0 / ((1 - air) / p.fluid_bulk_modulus + air / p.air_pressure)
    leak = (
        math.pi
        * p.output_piston_diameter
        * p.leakage_clearance**3
        / (12 * p.oil_viscosity * p.leakage_length)
    )
    m_out = p.output_piston_mass + p.load_mass
    taus = p.creep_start_time * 10.0 ** (np.arange(5) + 0.5)
    norm = 1.0 / (1.0 + p.creep_per_decade * np.sum(1 - np.exp(-p.creep_start_time / taus)))
    rc = p.drive_resistance * p.psa_capacitance

    def rhs(t, s):
        x, v, z, w, pr, vs = s[:6]
        c = s[6:]
        force = p.transformer_ratio * norm * (vs + p.creep_per_decade * np.sum(c))
        return np.concatenate(
            [
                [
                    v,
                    (force - p.psa_stiffness * x - p.psa_damping * v - p.flexure_gain * a1 * pr)
                    / p.psa_mass,
                    w,
                    (pr * a2 - p.load_stiffness * z - p.seal_viscous_friction * w + p.load_force)
                    / m_out,
                    beta / v0 * (a1 * p.flexure_gain * v - a2 * w - leak * pr),
                    (voltage_step - vs) / rc,
                ],
                (vs - c) / taus,
            ]
        )

    rest = model.rest_state(0.0)
    z0 = rest.x[2] * G
    pr0 = model.fluid_stiffness * rest.x[4] / (p.flexure_gain * a1)
    s0 = np.concatenate([[rest.x[0], 0.0, z0, 0.0, pr0, 0.0], np.zeros(5)])
    t = np.linspace(0.0, duration, 201)
    sol = integrate.solve_ivp(
        rhs, (0.0, duration), s0, t_eval=t, method="Radau", rtol=1e-9, atol=1e-14
    )
    return t, sol.y[2]


def test_linear_part_against_solve_ivp_in_physical_coordinates():
    params = PAPER.replace(
        output_piston_mass=2e-3,
        load_mass=1e-3,
        load_stiffness=100.0,
        load_force=-0.5,
        fluid_bulk_modulus=1.5e9,
        entrained_air_fraction=0.002,
        seal_viscous_friction=0.42,
        leakage_clearance=5e-6,
        creep_per_decade=0.015,
        drive_resistance=10.0,
    )
    t_ref, z_ref = reference_linear(params, 100.0, 0.05)
    rate = 1e5
    v = np.full(int(0.05 * rate) + 1, 100.0)
    z = run(params, v, rate, hold="zoh", start=0.0).stages.position[:, 2]
    t = np.arange(v.size) / rate
    stroke = np.ptp(z_ref)
    assert np.max(np.abs(np.interp(t_ref, t, z) - z_ref)) < 2e-3 * stroke


def bounded(traj, stroke):
    x = traj.stages.position
    return np.all(np.isfinite(traj.record)) and np.max(np.abs(x[:, 2])) < 3 * stroke


@pytest.mark.parametrize("dt", [1e-6, 1e-3, 1e-2])
def test_realistic_preset_is_stable_at_any_step(dt):
    duration = 0.02 if dt == 1e-6 else 4.0
    t = np.arange(int(round(duration / dt)) + 1) * dt
    square = np.where(np.sin(2 * np.pi * 5.0 * t) >= 0, 150.0, 0.0)
    for hold in ("zoh", "foh"):
        traj = run(REALISTIC, square, 1 / dt, hold=hold, start=0.0)
        assert bounded(traj, 10e-3)
        vs = traj.stack_voltage
        assert vs.min() >= -1e-6 and vs.max() <= 150.0 + 1e-6


@pytest.mark.parametrize("frequency, cycles", [(1.0, 2), (50.0, 10)])
def test_realistic_preset_1khz_agrees_with_1mhz(frequency, cycles):
    results = []
    for rate in (1e3, 1e6):
        t, v = sine(rate, 150.0, frequency, cycles, offset=75.0)
        traj = run(REALISTIC, v, rate, start=v[0])
        results.append((t, traj.stages.position[:, 2]))
    (t1, z1), (t2, z2) = results
    stroke = np.ptp(z2)
    assert np.max(np.abs(z1 - np.interp(t1, t2, z2))) < 0.01 * stroke


@pytest.mark.parametrize(
    "load, frequency",
    [({}, 50.0), ({}, 200.0), ({}, 450.0), ({"load_mass": 5e-3, "load_stiffness": 2e4}, 150.0)],
)
def test_the_output_mass_at_a_frequency_puts_the_models_load_mode_there(load, frequency):
    """output_mass_at (series springs, the stack's mass neglected) against the lowest mode of
    the full model's eigenvalues, undamped (no viscous friction)."""
    params = REALISTIC.replace(seal_viscous_friction=0.0, **load)
    mass = NonidealModel(params).output_mass_at(frequency) - params.load_mass
    assert mass > 0
    mode = NonidealModel(params.replace(output_piston_mass=mass)).lowest_mode()
    assert mode.frequency == pytest.approx(frequency, rel=1e-3)


@pytest.mark.parametrize(
    "params, dt",
    [
        (REALISTIC, 1e-3),
        (REALISTIC, 1e-5),
        (PAPER.replace(seal_coulomb_friction=0.1, output_piston_mass=1e-3), 2e-3),
    ],
)
def test_each_substep_levels_matrices_are_scipys_expm_of_its_own_step(params, dt):
    """The levels are squared from the finest one; each against one scipy expm of the
    augmented system (Van Loan: held inputs, input 0 ramping from 0 to 1) over its own step."""
    model = NonidealModel(params)
    d = model.discretise(dt)
    sub = dt / d.n_sub
    for mode, (a, b) in enumerate([(model.A, model.B), model.stuck_matrices()]):
        n, m = b.shape
        for level in range(d.phi.shape[0]):
            h = sub / 2**level
            aug = np.zeros((n + m + 1, n + m + 1))
            aug[:n, :n], aug[:n, n : n + m], aug[n, n + m] = a * h, b * h, 1.0
            e = linalg.expm(aug)
            for got, want in (
                (d.phi[level, mode], e[:n, :n]),
                (d.gam[level, mode], e[:n, n : n + m]),
                (d.ramp[level, mode], e[:n, n + m]),
            ):
                np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-11 * np.abs(want).max())


def test_stepper_matches_the_batch_simulator_and_reports_current():
    model = NonidealModel(REALISTIC)
    d = model.discretise(1e-3, "foh")
    t, v = sine(1e3, 150.0, 5.0, 1, offset=75.0)
    batch = d.simulate(v, model.rest_state(v[0]))
    stepper = d.stepper(voltage=v[0])
    for k in range(1, v.size):
        stepper.step(v[k])
    np.testing.assert_allclose(
        stepper.signals().position, batch.stages.position[-1], rtol=1e-12, atol=1e-18
    )
    assert stepper.current == pytest.approx(batch.current[-1], rel=1e-12)
    # Catch-up steps: count steps of one held command equal count single steps.
    a, b = d.stepper(voltage=0.0), d.stepper(voltage=0.0)
    a.step(100.0, 7)
    for _ in range(7):
        b.step(100.0)
    np.testing.assert_array_equal(a.state.x, b.state.x)
    with pytest.raises(ValueError, match="voltage"):
        a.step(float("nan"))


@pytest.mark.parametrize(
    "changes, key, fragment",
    [
        (
            {"hysteresis_model": "bouc_wen", "bouc_wen_gamma": 0.02},
            "bouc_wen_gamma",
            "within +-bouc_wen_beta",
        ),
        ({"leakage_clearance": 5e-6}, "fluid_bulk_modulus", "when leakage_clearance > 0"),
        ({"fluid_bulk_modulus": 1.5e9}, "output_piston_mass", "when fluid_bulk_modulus > 0"),
        ({"creep_end_time": 0.05}, "creep_end_time", "must be > creep_start_time"),
        (
            {"hysteresis_model": "preisach"},
            "hysteresis_model",
            "one of none, bouc_wen, prandtl_ishlinskii",
        ),
        ({"entrained_air_fraction": 1.0}, "entrained_air_fraction", "must be >= 0.0 and < 1.0"),
        ({"drive_current_limit": -0.1}, "drive_current_limit", "must be >= 0.0 A"),
    ],
)
def test_bad_nonideal_values_are_refused_by_name(changes, key, fragment):
    with pytest.raises(ConfigError) as info:
        PAPER.replace(**changes)
    assert info.value.key == f"model.{key}"
    assert fragment in str(info.value)


def test_a_file_without_the_nonideal_keys_has_them_off(tmp_path):
    import yaml

    values = {
        k: v
        for k, v in PAPER.as_dict().items()
        if k
        in (
            "psa_mass",
            "psa_stiffness",
            "psa_damping",
            "psa_capacitance",
            "d33",
            "flexure_stiffness",
            "flexure_gain",
            "input_piston_diameter",
            "output_piston_diameter",
            "chamber_diameter",
            "chamber_depth",
            "flexure_loading",
        )
    }
    path = tmp_path / "paper_only.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"model": values}}}))
    assert load_params(path).effects == ()
    assert set(REALISTIC.effects) == {
        "hysteresis",
        "creep",
        "output_mass",
        "fluid",
        "friction",
        "leakage",
        "drive",
    }
