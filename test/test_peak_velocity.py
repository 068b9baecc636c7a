"""The models' peak_velocity (the L1 norm of each stage velocity's impulse response, per volt of
drive amplitude) against scipy.signal: the paper's model against the textbook second-order
system m x'' + c x' + k x = k_p d33 V (docs/model.md) over a seeded sample of parameter sets,
the non-ideal model against scipy's impulse response of its mechanical part filtered through
the drive's RC by scipy's lsim; both integrated on uniform grids fine for the fastest mode."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate, signal

from pfh_ros.model.linear import ActuatorModel
from pfh_ros.model.nonideal import NonidealModel
from pfh_ros.model.params import load_params

PAPER = load_params()


def l1(system, end: float, dt: float) -> float:
    """The integral of |h| over [0, end] of a scipy system's impulse response."""
    t = np.arange(0.0, end, dt)
    _, h = signal.impulse(system, T=t)
    return float(integrate.trapezoid(np.abs(h), t))


def paper_sample(seed: int):
    """A parameter set around the paper's: mass, damping and stiffness each within x0.5..x2,
    the flexure loading the stack or not."""
    rng = np.random.default_rng(seed)
    factor = lambda: float(np.exp(rng.uniform(np.log(0.5), np.log(2.0))))  # noqa: E731
    return PAPER.replace(
        psa_mass=PAPER.psa_mass * factor(),
        psa_damping=PAPER.psa_damping * factor(),
        psa_stiffness=PAPER.psa_stiffness * factor(),
        flexure_loading=bool(rng.integers(2)),
    )


@pytest.mark.parametrize("seed", range(8))
def test_the_paper_models_peak_velocity_is_scipys_impulse_response_norm(seed):
    p = paper_sample(seed)
    k = p.psa_stiffness + (p.flexure_stiffness if p.flexure_loading else 0.0)
    denominator = [p.psa_mass, p.psa_damping, k]
    poles = np.roots(denominator)
    end = 40.0 / np.min(-poles.real)
    dt = 1.0 / (200.0 * np.max(np.abs(poles)))
    got = ActuatorModel(p).peak_velocity()
    for stage, gain in enumerate(p.stage_gains):
        system = signal.lti([p.psa_stiffness * p.d33 * gain, 0.0], denominator)
        assert got[stage] == pytest.approx(l1(system, end, dt), rel=1e-4)


@pytest.mark.parametrize("drive_resistance", [0.0, 10.0])
def test_the_nonideal_models_peak_velocity_is_scipys_with_the_drives_rc(drive_resistance):
    """The realistic preset's output mass on its fluid, the seal's viscous friction and the
    leakage (config/actuator_realistic.yaml), with and without its drive's 10 ohm; hysteresis,
    creep and Coulomb friction left out (a small signal does not see them)."""
    p = PAPER.replace(
        output_piston_mass=2.0e-3,
        fluid_bulk_modulus=1.5e9,
        entrained_air_fraction=0.002,
        seal_viscous_friction=0.42,
        leakage_clearance=5.0e-6,
        drive_resistance=drive_resistance,
    )
    model = NonidealModel(p)
    got = model.peak_velocity()
    rc = p.drive_resistance * p.psa_capacitance
    values = np.linalg.eigvals(model.A)
    values = values[values.real < -1e-9]  # the output's position (no spring) does not decay
    fast = np.abs(values) > 1e4  # the stack's mode, beside the load's at 48 Hz
    # scipy's responses on two uniform grids: fine while the fast modes (and the RC) decay,
    # then coarse from the state reached; 20 points per radian of the fastest mode in each
    split = 40.0 * max(1.0 / np.min(-values[fast].real), rc)
    fine = np.linspace(0.0, split, round(split * 20.0 * np.max(np.abs(values))) + 1)
    end = 40.0 / np.min(-values.real)
    coarse = np.linspace(split, end, round((end - split) * 20.0 * np.max(np.abs(values[~fast]))))
    # the velocity states: the stack's (1) and the output's (3), through the stages' gains
    for stage, (state, gain) in enumerate(zip((1, 1, 3), p.stage_gains, strict=True)):
        c = np.zeros((1, model.A.shape[0]))
        c[0, state] = gain
        mechanical = signal.StateSpace(model.A, model.B[:, :1], c, 0.0)
        _, h1, x1 = signal.lsim(mechanical, np.zeros(fine.size), fine, X0=model.B[:, 0])
        _, h2, _ = signal.lsim(mechanical, np.zeros(coarse.size), coarse - split, X0=x1[-1])
        if rc > 0.0:
            drive = signal.StateSpace([[-1.0 / rc]], [[1.0 / rc]], [[1.0]], [[0.0]])
            _, h1, r1 = signal.lsim(drive, h1, fine)
            _, h2, _ = signal.lsim(drive, h2, coarse - split, X0=r1[-1])
        want = integrate.trapezoid(np.abs(h1), fine) + integrate.trapezoid(np.abs(h2), coarse)
        assert got[stage] == pytest.approx(want, rel=1e-3)
