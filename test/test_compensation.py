"""The servo's compensations against cases worked out by hand and against scipy: a Coulomb
plant with the exact friction feed-forward tracks a ramp without steady error (and misses by
c*F_c without it, c worked out from the stiffness and the gains), the adaptive feed-forward
learns a friction unlike the configured one, the anti-windup ``reach`` holds the stage where
the drive's limit leaves it against the friction (worked out by hand) and tracks again when the
reference returns, the mode filter against scipy's bilinear transform and lfilter."""

import math

import numpy as np
import pytest
from scipy import signal

from pfh_ros.compensation import (
    ADAPT_LIMIT,
    Biquad,
    CoulombFeedforward,
    mode_filter_coefficients,
    output_compliance,
)
from pfh_ros.config import config_path
from pfh_ros.model.params import load_params
from pfh_ros.servo import Servo, load_servo_settings, simulate, static_gain

PAPER = load_params()
#: One body on the stack: the paper's model with a 2 g output piston, its seal's Coulomb and
#: viscous friction (rigid fluid, no hysteresis, creep, drive or leakage): a second-order plant
#: whose only mode the inverse dynamics inverts exactly.
COULOMB_PLANT = PAPER.replace(
    output_piston_mass=2.0e-3, seal_coulomb_friction=0.2, seal_viscous_friction=0.42
)
DT = 1e-3
#: Feed-forward only: the steady error is what the feed-forward leaves.
OPEN = load_servo_settings().replace(
    kp=0.0,
    ki=0.0,
    kd=0.0,
    feedforward="static",
    friction="none",
    friction_adaptation=0.0,
    friction_error_gain=0.0,
    mode_filter_damping=0.0,
)
COULOMB = OPEN.replace(friction="coulomb", friction_velocity_band=1e-4)


def by_hand_shift(params) -> float:
    """c*F_c for the one-body plant: F_c at the output is G*F_c at the stack, which gives
    G*F_c/k_p there and G^2*F_c/k_p at the output (G = AF_f*AF_h)."""
    g = params.flexure_gain * params.hydraulic_gain
    return g * g * params.seal_coulomb_friction / params.psa_stiffness


def ramp(speed: float, seconds: float = 0.4, start: float = 2e-3) -> np.ndarray:
    return start + speed * np.arange(int(round(seconds / DT))) * DT


def test_the_compliance_is_the_stiffness_seen_through_the_gains():
    c = output_compliance(COULOMB_PLANT, "pha")
    assert c * COULOMB_PLANT.seal_coulomb_friction == pytest.approx(
        by_hand_shift(COULOMB_PLANT), rel=1e-9
    )


@pytest.mark.parametrize("speed", [5e-3, 20e-3, -20e-3])
def test_a_coulomb_plant_with_the_exact_feedforward_tracks_a_ramp(speed):
    # With a first-order hold the drive is linear between samples, so the feed-forward of
    # r(t + dt) + (2*zeta/w_n)*v + c*F_c*sign(v), applied one sample late, is exactly the
    # input under which the sliding one-body plant sits on the ramp: no steady error.
    reference = ramp(speed)
    run = simulate(COULOMB_PLANT, COULOMB, reference, DT, -1e3, 1e3, hold="foh")
    steady = run.error[-100:]
    assert np.max(np.abs(steady)) < 1e-8 * abs(speed) / 1e-3
    # Without the friction's share the stage lags by c*F_c along the motion.
    bare = simulate(COULOMB_PLANT, OPEN, reference, DT, -1e3, 1e3, hold="foh")
    assert np.mean(bare.error[-100:]) == pytest.approx(
        math.copysign(by_hand_shift(COULOMB_PLANT), speed), rel=1e-4
    )


@pytest.mark.parametrize("scale", [0.5, 1.5])
def test_the_adaptive_feedforward_learns_another_friction(scale):
    # The servo is configured with 0.2 N; the plant has 0.1 N or 0.3 N.
    plant = COULOMB_PLANT.replace(seal_coulomb_friction=scale * 0.2)
    learning = COULOMB.replace(friction_adaptation=30.0)
    reference = ramp(20e-3, seconds=1.5)
    run = simulate(COULOMB_PLANT, learning, reference, DT, -1e3, 1e3, hold="foh", plant=plant)
    fixed = simulate(COULOMB_PLANT, COULOMB, reference, DT, -1e3, 1e3, hold="foh", plant=plant)
    missed = abs(scale - 1.0) * by_hand_shift(COULOMB_PLANT)
    assert np.max(np.abs(fixed.error[-100:])) == pytest.approx(missed, rel=1e-4)
    assert np.max(np.abs(run.error[-100:])) < 1e-6 * missed


def test_beyond_the_reach_the_loop_holds_it_and_tracks_again_when_the_reference_returns():
    # The one-body Coulomb plant driven up to v_max comes to rest at K*v_max - c*F_c (the
    # lower edge of the friction band: the stage slides up against F_c and sticks). A 1 Hz
    # sine whose top is 0.2 mm beyond that: the stage can only stand there while the
    # reference is above, and track the reference again once it has come back.
    settings = load_servo_settings(config_path("actuator_realistic.yaml")).replace(
        feedforward="static", friction_adaptation=0.0
    )
    shift = by_hand_shift(COULOMB_PLANT)
    top = static_gain(COULOMB_PLANT, "pha") * 150.0 - shift
    t = np.arange(3000) * DT
    bottom, peak = 3e-3, top + 0.2e-3
    reference = bottom + 0.5 * (peak - bottom) * (1.0 - np.cos(2 * np.pi * t))
    beyond = np.nonzero(reference > top)[0]
    beyond = beyond[beyond > 1000]  # the second top
    back = slice(beyond[-1] + 20, None)  # from 20 ms after the reference came back
    error = {}
    for anti_windup in ("reach", "conditional"):
        run = simulate(
            COULOMB_PLANT, settings.replace(anti_windup=anti_windup), reference, DT, 0.0, 150.0
        )
        assert run.voltage.max() == 150.0
        # standing at the edge of the band while the reference is beyond it
        assert np.max(np.abs(run.position[beyond] - top)) < 0.02 * shift
        error[anti_windup] = np.max(np.abs(run.error[back]))
    assert error["reach"] < 0.05 * shift
    # conditional: the integrator winds up against the friction feed-forward's reversal while
    # the reference, turned back, is still beyond the reach; the stage sticks, then lags
    assert error["conditional"] > 0.2 * shift


def test_the_adaptation_stays_within_its_limit():
    ff = CoulombFeedforward(0.2, 5e-3, 1e-3, adaptation=1e6)
    for _ in range(100):
        ff.learn(1.0, 1.0, DT)
    assert ff.shift == ADAPT_LIMIT * ff.nominal
    for _ in range(100):
        ff.learn(-1.0, 1.0, DT)
    assert ff.shift == 0.0


def test_no_friction_compensation_where_none_is_configured():
    realistic = load_params(config_path("actuator_realistic.yaml"))
    assert Servo(COULOMB, realistic, DT, 0.0, 150.0).friction_on
    assert not Servo(OPEN, realistic, DT, 0.0, 150.0).friction_on
    assert not Servo(COULOMB, PAPER, DT, 0.0, 150.0).friction_on
    # The realistic preset's own servo section switches it on.
    assert load_servo_settings(config_path("actuator_realistic.yaml")).friction == "coulomb"


@pytest.mark.parametrize("frequency_hz, damping, target", [(48.0, 0.35, 0.7), (200.0, 0.05, 1.0)])
def test_the_mode_filter_is_scipys_prewarped_bilinear_transform(frequency_hz, damping, target):
    w = 2 * math.pi * frequency_hz
    b, a = mode_filter_coefficients(w, damping, target, DT)
    # scipy: the analog filter at fs, with the frequency prewarped so that w maps onto w.
    fs = w / (2.0 * math.tan(w * DT / 2.0))
    bz, az = signal.bilinear([1.0, 2 * damping * w, w * w], [1.0, 2 * target * w, w * w], fs)
    assert np.allclose(b / a[0], bz / az[0], rtol=1e-10, atol=1e-12)
    assert np.allclose(a / a[0], az / az[0], rtol=1e-10, atol=1e-12)
    # At the mode the filter's gain is the ratio of the dampings (analog |N(jw)|).
    _, h = signal.freqz(bz, az, worN=[w * DT])
    assert abs(h[0]) == pytest.approx(damping / target, rel=1e-9)
    rng = np.random.default_rng(7)
    x = rng.normal(size=500) + 3.0
    section = Biquad(b, a)
    section.prime(3.0)
    zi = signal.lfilter_zi(bz, az) * 3.0
    expected, _ = signal.lfilter(bz, az, x, zi=zi)
    assert np.allclose([section(v) for v in x], expected, rtol=1e-10, atol=1e-12)
