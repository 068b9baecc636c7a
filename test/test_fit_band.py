"""pfh-fit's memory: the prediction simulated chunk by chunk is the model's own simulation, and a
recording whose Jacobian would exceed ``jacobian_budget`` is fitted on the low band of its
residual, within the budget, and still finds the truth (or reports what the band cannot show)."""

import tracemalloc

import numpy as np
import pytest
from recordings import RATE
from scipy import optimize
from test_fit import STAGES, identification_drive, truth

from pfh_ros.analysis import fit as fitting
from pfh_ros.analysis.fit import problem, search
from pfh_ros.model.nonideal import NonidealModel


def test_the_prediction_in_chunks_is_the_simulation(monkeypatch):
    """Chunks of 777 steps, samples missing, two of the three stages: the positions at the
    samples are those of NonidealModel.simulate over the whole drive."""
    true = truth(hysteresis_model="bouc_wen", seal_coulomb_friction=0.1, creep_per_decade=0.01)
    voltage = identification_drive()
    index = np.sort(np.random.default_rng(1).choice(voltage.size, 4000, replace=False))
    index[0] = 0
    samples = fitting.Samples(
        voltage, index, np.zeros((index.size, 2)), ("psa", "pha"), 1.0 / RATE, "chunks"
    )
    monkeypatch.setattr(problem, "CHUNK", 777)
    model = NonidealModel(true)
    whole = model.discretise(1.0 / RATE).simulate(voltage, model.rest_state(0.0))
    expected = whole.stages.position[index][:, [0, 2]]
    np.testing.assert_array_equal(fitting.predict(true, samples, "zoh"), expected)


def noisy(true, voltage, fraction, seed):
    model = NonidealModel(true)
    positions = model.discretise(1.0 / RATE).simulate(voltage, model.rest_state(0.0))
    positions = positions.stages.position
    noise = np.random.default_rng(seed).normal(size=positions.shape)
    return fitting.Samples(
        voltage,
        np.arange(voltage.size),
        positions + noise * fraction * np.ptp(positions, axis=0),
        STAGES,
        1.0 / RATE,
        "band",
    )


@pytest.mark.parametrize("budget", [0.5, 0.15])
def test_a_recording_over_the_budget_is_fitted_on_its_low_band(budget):
    """7 s at 1 kHz of three stages, the linear model: 1.3 MB of Jacobian for every sample.
    Within 0.5 MB the band kept reaches about 190 Hz, above the chirp (82 Hz) and the load
    mode (about 47 Hz): every parameter determined, the truth inside its interval. Within
    0.15 MB it reaches about 57 Hz: the load mode (within 0.8 of the top) is not determined,
    it says so and keeps the configured values, and the static chain is still found."""
    true = truth(hysteresis_model="none")
    samples = noisy(true, identification_drive(), 2e-4, 3)
    settings = fitting.FitSettings.load().replace(starts=1, workers=1, jacobian_budget=budget)
    p = problem.Problem(samples, true, "linear", False, False, settings)
    assert p.band is not None and p.band < samples.index.size
    assert 8 * p.rows * len(STAGES) * (len(p.free) + p.offsets) <= budget * 1e6
    base = true.replace(d33=0.9 * true.d33, flexure_gain=1.1 * true.flexure_gain)
    result = fitting.fit(samples, base, "linear", settings)
    found = {e.name: e for e in result.estimates}
    assert any("of 7000 coefficients of the residual" in n for n in result.notes), result.notes
    names = ["d33", "flexure_gain", "hydraulic_gain"]
    if budget == 0.5:
        names += ["output_piston_mass", "seal_viscous_friction"]
    else:
        for name in ("output_piston_mass", "seal_viscous_friction"):
            assert "top of the band fitted" in found[name].note, found[name].note
            assert found[name].value == getattr(base, name)
    for name in names:
        e = found[name]
        assert e.determined, name
        assert e.low <= getattr(true, name) <= e.high, (name, e.value, e.low, e.high)


@pytest.mark.parametrize("budget", [24.0, 0.5])
def test_the_free_holds_residual_is_the_least_squares_over_their_levels(budget):
    """With the holds' levels free (the search's problem when the friction is fitted), the
    residual is what numpy's least squares leaves over an explicit level per hold and stage
    (the indicator columns), on every sample or on the low band; its offsets' Jacobian columns
    are those of the residual's own change with each offset (linear: exact)."""
    true = truth(hysteresis_model="bouc_wen", seal_coulomb_friction=0.1, creep_per_decade=0.01)
    samples = noisy(true, identification_drive(), 2e-4, 5)
    settings = fitting.FitSettings.load().replace(jacobian_budget=budget)
    held = problem.Problem(samples, true, "bouc_wen", True, True, settings, (), True)
    plain = problem.Problem(samples, true, "bouc_wen", True, True, settings)
    assert len(held.pieces) == 2 and plain.pieces == [] and plain.holds == held.pieces
    assert (held.band is None) == (budget == 24.0)
    x = plain.start()
    weighted = (plain.prediction(x) - samples.measured) * plain.weight
    rows = samples.index.size
    for j in range(len(STAGES)):
        design = np.zeros((rows, len(held.pieces)))
        for k, (lo, hi) in enumerate(held.pieces):
            design[lo:hi, k] = 1.0
        levels, *_ = np.linalg.lstsq(design, weighted[:, j], rcond=None)
        weighted[:, j] -= design @ levels
    expected = plain._rows(weighted)
    np.testing.assert_allclose(held.residual(x), expected, atol=1e-12 * np.abs(expected).max())
    jac = held.jacobian(x)
    n = len(held.free)
    for j in range(len(STAGES)):
        step = x.copy()
        step[n + j] += 1e-3
        change = (held.residual(step) - held.residual(x)) / 1e-3
        np.testing.assert_allclose(jac[:, n + j], change, atol=1e-9)


def test_the_jacobian_on_two_processes_is_this_processs_and_counts_its_simulations():
    """Problem.columns_on(2): the columns simulated in forked processes, forward and central
    differences, equal to the last bit those of this process, every simulation counted."""
    true = truth(hysteresis_model="bouc_wen", seal_coulomb_friction=0.1, creep_per_decade=0.01)
    samples = noisy(true, identification_drive(), 2e-4, 5)
    fit = problem.Problem(samples, true, "bouc_wen", True, True, fitting.FitSettings.load())
    x = fit.start()
    before = fit.evaluations
    here = fit.jacobian(x), fit.jacobian(x, 1e-3)
    simulations = fit.evaluations - before
    assert simulations == 3 * len(fit.free) + 1
    with fit.columns_on(2):
        forked = fit.jacobian(x), fit.jacobian(x, 1e-3)
    assert fit.evaluations - before == 2 * simulations - 1  # the residual at x cached
    for a, b in zip(here, forked, strict=True):
        np.testing.assert_array_equal(a, b)


def _solve_traced(p, x0):
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        result = search.solve(p, x0)
        return result, tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()


def test_the_solver_holds_one_jacobian_and_steps_as_scipys_least_squares():
    """search.solve lends least_squares one Jacobian, written in place at each point it asks
    for: the same steps to the last bit as scipy's least_squares given a fresh Jacobian at
    each, and (traced by tracemalloc; 7000 samples of three stages, a Jacobian eight times the
    residual) under seven Jacobians' size at its peak, the SVD's: the lent one, trf's
    J_augmented, the SVD's copy of it, its U and the previous step's, about one more of
    residuals. scipy's own copies of each Jacobian (VectorFunction.jac's astype, least_squares'
    J0, the solver's, the one being made) took 8.2 here."""
    true = truth(hysteresis_model="none")
    samples = noisy(true, identification_drive(), 2e-4, 3)
    settings = fitting.FitSettings.load().replace(max_evaluations=6)
    base = true.replace(
        d33=0.9 * true.d33,
        output_piston_mass=1.5 * true.output_piston_mass,
        seal_viscous_friction=0.7 * true.seal_viscous_friction,
    )
    p = problem.Problem(samples, base, "linear", False, False, settings)
    assert p.band is None
    x0 = p.configured()
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        result = search.solve(p, x0)
        peak = tracemalloc.get_traced_memory()[1] - before
    finally:
        tracemalloc.stop()
    low, high = p.bounds
    tol = settings.tolerance
    reference = optimize.least_squares(
        p.residual, x0, jac=p.jacobian, bounds=(low, high), method="trf", x_scale=1.0,
        xtol=tol, ftol=tol, gtol=tol, max_nfev=6,
    )  # fmt: skip
    assert result.nfev == reference.nfev and result.njev == reference.njev >= 3
    np.testing.assert_array_equal(result.x, reference.x)
    np.testing.assert_array_equal(result.fun, reference.fun)
    assert "jac" not in result
    jacobian = reference.jac.nbytes
    assert jacobian == 8 * samples.index.size * len(STAGES) * (len(p.free) + p.offsets)
    assert peak < 7.0 * jacobian, peak / jacobian
