"""The servo core against independent references: the closed loop on the paper's model
against the same loop written as transfer functions (scipy.signal), anti-windup against a
plain integrator, bumpless switching, the hysteresis inverses against the forward models and
Kuhnen's analytic inverse, and the defaults stable on the paper's and the realistic model."""

import dataclasses

import numpy as np
import pytest
from scipy import signal

from pfh_ros.config import ConfigError, config_path
from pfh_ros.drive.outcome import Outcome
from pfh_ros.model.linear import ActuatorModel
from pfh_ros.model.nonideal import NonidealModel
from pfh_ros.model.nonideal.hysteresis import bouc_wen_update
from pfh_ros.model.nonideal.inverse import BoucWenInverse, PrandtlIshlinskiiInverse
from pfh_ros.model.params import load_params
from pfh_ros.servo import (
    Servo,
    ServoController,
    load_servo_settings,
    reachable_stroke,
    simulate,
    static_gain,
)
from pfh_ros.trajectory import Reference

PAPER = load_params()
REALISTIC = load_params(config_path("actuator_realistic.yaml"))
DEFAULTS = load_servo_settings()
DT = 1e-3


def pid(**changes):
    """The defaults, feedback only (the loop of the transfer-function test)."""
    return DEFAULTS.replace(**{"feedforward": "none", "inverse_dynamics": False, **changes})


def closed_loop_tf(settings, dt):
    """Y/R of the loop as transfer functions in z: the paper's plant discretised by scipy
    (ZOH), the PI on the error and the filtered derivative on the measurement, the controller's
    metres turned into volts by the plant's own DC gain."""
    model = ActuatorModel(PAPER)
    gain = PAPER.stage_gains[2]
    c = model.C[:1] * gain
    phi, gamma, c, _, _ = signal.cont2discrete(
        (model.A, model.B, c, np.zeros((1, 1))), dt, method="zoh"
    )
    # The 2x2 resolvent written out: adj(zI - Phi) = (z - tr Phi) I + Phi.
    trace = np.trace(phi)
    num = np.array([(c @ gamma)[0, 0], (c @ (phi - trace * np.eye(2)) @ gamma)[0, 0]])
    den = np.array([1.0, -trace, np.linalg.det(phi)])
    dc = np.polyval(num, 1.0) / np.polyval(den, 1.0)
    num = num / dc
    kp, ki, kd, tf = settings.kp, settings.ki, settings.kd, settings.derivative_filter
    # C_pi = kp + ki*dt*z/(z - 1) = ((kp + ki*dt) z - kp)/(z - 1)
    pi_num, pi_den = np.array([kp + ki * dt, -kp]), np.array([1.0, -1.0])
    # C_d = kd*(z - 1)/((tf + dt) z - tf)
    d_num, d_den = kd * np.array([1.0, -1.0]), np.array([tf + dt, -tf])
    # Y/R = P C_pi / (1 + P (C_pi + C_d))
    forward = np.polymul(np.polymul(num, pi_num), d_den)
    loop = np.polyadd(
        np.polymul(np.polymul(num, pi_num), d_den), np.polymul(np.polymul(num, d_num), pi_den)
    )
    closed_den = np.polyadd(np.polymul(np.polymul(den, pi_den), d_den), loop)
    return forward, closed_den


def test_step_response_matches_transfer_functions():
    settings = pid()
    n = 400
    start, step = 2e-3, 1e-3
    r = np.full(n, start + step)
    r[0] = start
    run = simulate(PAPER, settings, r, DT, 0.0, 150.0)
    num, den = closed_loop_tf(settings, DT)
    steps = np.concatenate([[0.0], np.ones(n - 1)])
    _, expected = signal.dlti(num, den, dt=DT).output(steps, np.arange(n) * DT)
    expected = start + step * np.squeeze(expected)
    np.testing.assert_allclose(run.position, expected, rtol=0, atol=1e-9 * step)
    response = (run.position - start) / step
    assert np.max(response) - 1.0 < 0.05  # overshoot below 5 %
    settled = np.nonzero(np.abs(response - 1.0) > 0.02)[0][-1] * DT
    assert settled < 0.25  # within 2 % after 250 ms
    assert abs(response[-1] - 1.0) < 1e-3  # the integrator removes the error


def test_closed_loop_poles_inside_unit_circle():
    _, den = closed_loop_tf(pid(), DT)
    assert np.max(np.abs(np.roots(den))) < 1.0


def test_anti_windup_bounds_the_overshoot():
    """A target beyond the stroke for 0.5 s, then one within it: with the integrator stopped
    in saturation the stage is back within 5 % 200 ms later; a plain integrator still holds
    it near the limit then, unwinding what it integrated beyond the stroke."""
    r = np.concatenate([np.full(500, 12e-3), np.full(500, 5e-3)])
    r[0] = 5e-3
    errors = {}
    for mode in ("reach", "conditional", "none"):
        # An integrator slow enough (20/s) that what it winds up takes longer than 200 ms to
        # unwind; the default's 700/s unwinds it in less.
        settings = pid(anti_windup=mode, kp=0.1, ki=20.0, kd=5e-4)
        run = simulate(PAPER, settings, r, DT, 0.0, 150.0)
        errors[mode] = np.max(np.abs(run.error[700:])) / 5e-3
        assert run.voltage.max() == 150.0
    assert errors["reach"] < 0.05
    assert errors["conditional"] < 0.05
    assert errors["none"] > 0.3


@pytest.mark.parametrize("hysteresis", ["none", "bouc_wen", "prandtl_ishlinskii"])
@pytest.mark.parametrize("feedforward", ["none", "static", "hysteresis"])
def test_switching_on_is_bumpless(hysteresis, feedforward):
    params = REALISTIC.replace(hysteresis_model=hysteresis)
    settings = DEFAULTS.replace(feedforward=feedforward)
    servo = Servo(settings, params, DT, 0.0, 150.0)
    voltage, position = 63.0, 4.2e-3
    servo.start(position, voltage)
    assert servo.update(position, position, Reference(position)) == pytest.approx(
        voltage, abs=1e-9
    )


def test_bouc_wen_inverse_inverts_the_model():
    model = NonidealModel(REALISTIC)
    scale, alpha, beta, gamma = model.hysteresis_params.tolist()
    t = np.linspace(0, 3, 3001)
    voltage = 75 + 70 * np.sin(2 * np.pi * t) * np.exp(-t / 2) + 5 * np.sin(2 * np.pi * 7 * t)
    h, effective = 0.0, []
    for dv in np.diff(voltage, prepend=voltage[0]):
        h = bouc_wen_update(h, dv, alpha, beta, gamma)
        effective.append(scale * (voltage[len(effective)] - h))
    inverse = BoucWenInverse(scale, alpha, beta, gamma)
    inverse.reset(voltage[0])
    recovered = []
    for u in effective:
        v = inverse.voltage_for(u)
        inverse.commit(v)
        recovered.append(v)
    np.testing.assert_allclose(recovered, voltage, atol=1e-9)


def test_prandtl_ishlinskii_inverse_equals_kuhnens():
    model = NonidealModel(REALISTIC.replace(hysteresis_model="prandtl_ishlinskii"))
    op = model.prandtl_ishlinskii
    t = np.linspace(0, 3, 3001)
    demand = 60 + 50 * np.sin(2 * np.pi * t) * np.exp(-t / 2) + 8 * np.sin(2 * np.pi * 5 * t)
    expected = op.inverse()(demand)
    inverse = PrandtlIshlinskiiInverse(op)
    inverse.reset(demand[0] / (op.w0 + op.weights.sum()))
    got = []
    for w in demand:
        v = inverse.voltage_for(w)
        inverse.commit(v)
        got.append(v)
    np.testing.assert_allclose(got, expected, atol=1e-9)
    np.testing.assert_allclose(op(np.array(got)), demand, atol=1e-9)


def test_static_gain_is_the_models():
    np.testing.assert_allclose(
        static_gain(PAPER, "pha"), ActuatorModel(PAPER).frequency_response([0.0])[0, 2].real
    )
    loaded = REALISTIC.replace(
        load_stiffness=50.0, hysteresis_model="none", creep_per_decade=0.0, leakage_clearance=0.0
    )
    model = NonidealModel(loaded)
    at_rest = model.rest_state(100.0)
    position = model.stage_signals(model.discretise(DT).record_now(at_rest)).position
    np.testing.assert_allclose(static_gain(loaded, "pha") * 100.0, position[2], rtol=1e-9)
    np.testing.assert_allclose(static_gain(loaded, "psa") * 100.0, position[0], rtol=1e-9)


@pytest.mark.parametrize(
    "files", [(), (config_path("actuator_realistic.yaml"),)], ids=["paper", "realistic"]
)
def test_defaults_settle_a_step(files):
    """The servo each file configures (actuator.yaml's, the realistic preset's own) is stable
    on its model: a 2 mm step settles within 1 %."""
    r = np.full(3000, 6e-3)
    r[:10] = 4e-3
    run = simulate(load_params(*files), load_servo_settings(*files), r, DT, 0.0, 150.0)
    assert np.all(np.isfinite(run.position))
    assert np.max(np.abs(run.error[-500:])) < 0.01 * 2e-3


def test_controller_clamps_targets_to_the_stroke():
    controller = ServoController(DEFAULTS, PAPER, DT, 0.0, 150.0)
    low, high = reachable_stroke(PAPER, "pha", 0.0, 150.0)
    assert high == pytest.approx(PAPER.d33 * 150.0 * PAPER.stage_gains[2])
    controller.start(0.0, 0.0, 0.0)
    assert controller.set_target(high * 2) is Outcome.CLAMPED
    assert controller.profile.target == high
    assert controller.set_target(float("nan")) is Outcome.REFUSED
    assert controller.profile.target == high
    assert controller.set_target(high / 2) is Outcome.ACCEPTED


def test_settings_refuse_bad_values():
    with pytest.raises(ConfigError, match="servo.stage"):
        type(DEFAULTS).from_mapping({**dataclasses.asdict(DEFAULTS), "stage": "x"}, "servo.")
    with pytest.raises(ConfigError, match="kp"):
        DEFAULTS.replace(kp=-1.0)


def test_the_anti_windup_does_not_integrate_against_a_feed_forward_saturation():
    """A reference moving down fast enough that the feed-forward alone drives the output to
    v_min, while the stage is still below the reference (error > 0): the integrator must not
    wind up against the feed-forward (it went to 2.5 m under a 1e5 m/s trajectory, issue 21);
    a plain integrator (anti_windup none) does."""
    params = load_params()
    settings = load_servo_settings()
    integrals = {}
    for anti_windup in ("reach", "conditional", "none"):
        servo = Servo(settings.replace(anti_windup=anti_windup), params, 1e-3, 0.0, 150.0)
        servo.start(4e-3, 60.0)
        start = servo.integral
        for _ in range(200):
            voltage = servo.update(4e-3, 5e-3, Reference(5e-3, -1e5, 0.0))
        integrals[anti_windup] = servo.integral - start
        assert voltage == 0.0  # saturated low throughout
    assert integrals["reach"] == integrals["conditional"] == 0.0
    assert integrals["none"] == pytest.approx(200 * settings.ki * 1e-3 * 1e-3)
