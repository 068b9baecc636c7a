"""The solver: bounded least squares, the covariance and intervals, the undetermined
parameters put back and the rest fitted again, the derived quantities."""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import optimize, stats
from threadpoolctl import threadpool_limits

from pfh_ros.analysis.fit import diagnosis, search
from pfh_ros.analysis.fit.problem import Problem
from pfh_ros.analysis.fit.report import Estimate, FitResult, rms_error
from pfh_ros.analysis.fit.samples import Samples, longest_hold
from pfh_ros.analysis.fit.settings import FitError, FitSettings
from pfh_ros.model.linear import ActuatorModel
from pfh_ros.model.names import STAGES
from pfh_ros.model.nonideal import NonidealModel
from pfh_ros.model.params import MODEL_SPECS, ActuatorParams


def _unit(name: str) -> str:
    spec = MODEL_SPECS.get(name)
    return spec.unit if spec else ""


def _weighted(problem: Problem, fun: np.ndarray, jac: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Jacobian (divided in place) and the residual ``(N, S)`` with each stage divided by
    its own scatter."""
    rows, stages = problem.rows, problem.offsets
    residual = fun.reshape(rows, stages)
    scatter = np.sqrt(np.mean(residual**2, axis=0))
    scatter = np.where(scatter > 0, scatter, 1.0)
    jac = jac.reshape(rows, stages, -1)
    jac /= scatter[None, :, None]
    return jac.reshape(rows * stages, -1), residual / scatter


def _covariance(problem: Problem, result: optimize.OptimizeResult) -> tuple[np.ndarray, int]:
    """Covariance of the scaled vector, each stage weighted by its own scatter, summed over
    blocks of the residual's correlation (:func:`~.diagnosis.block_covariance`), and its
    degrees of freedom. The Jacobian is taken afresh by central differences of
    ``interval_step``: the solver's forward differences of ``diff_step`` can cross one of the
    friction's stick-slip switches, a jump that reads as a steep slope (an interval a hundred
    times too narrow)."""
    jac = problem.jacobian(result.x, problem.settings.interval_step)
    jac, residual = _weighted(problem, result.fun, jac)
    return diagnosis.block_covariance(jac, residual, diagnosis.block_length(residual))


def _interval(value: float, sd: float, t: float, relative: float) -> tuple[float, float, bool]:
    half = t * sd
    ok = math.isfinite(half) and half <= relative * abs(value) and value != 0.0
    return value - half, value + half, ok


def _lacking(samples: Samples, friction: bool) -> dict[str, str]:
    """The parameters the drive cannot show whatever the fit finds, and why."""
    span = float(np.ptp(samples.voltage))
    if friction and diagnosis.reversals(samples.voltage, 0.1 * span) < 2:
        return {"seal_coulomb_friction": "the drive does not reverse"}
    return {}


def _mode_unseen(
    problem: Problem, x: np.ndarray, settings: FitSettings
) -> tuple[tuple[str, ...], str] | None:
    """The load mode's parameters and why, when the drive has no content about the mode the
    fit found (or the mode lies above the Nyquist frequency)."""
    names = ("output_piston_mass", "seal_viscous_friction")
    if not any(n in problem.names for n in names):
        return None
    params = problem.params(x)
    simulated = problem.simulated(params).output_piston_mass
    if simulated != params.output_piston_mass:
        return names, (
            f"the output mass fitted ({params.output_piston_mass:.3g} kg) is lighter than the "
            f"recording can show: simulated at {simulated:.3g} kg"
        )
    frequency, _ = _load_mode(params)
    nyquist = problem.top_frequency
    if not math.isfinite(frequency) or frequency >= 0.8 * nyquist:
        what = "Nyquist frequency" if problem.band is None else "top of the band fitted"
        return names, f"the load mode lies near or above the {what} {nyquist:.4g} Hz"
    content = diagnosis.band_fraction(
        problem.samples.voltage, problem.samples.dt, frequency / 3.0, min(3.0 * frequency, nyquist)
    )
    if content < settings.mode_content:
        return names, f"the drive has no content about the load mode ({frequency:.3g} Hz)"
    return None


def _check(
    samples: Samples,
    prediction: np.ndarray,
    rms: dict[str, dict[str, float]],
    settings: FitSettings,
) -> dict[str, Any]:
    """The noise estimated from the recording, the residual against it and the verdict."""
    noise = diagnosis.estimate_noise(
        samples.voltage,
        samples.index,
        samples.measured,
        samples.dt,
        settings.hold_tolerance,
        settings.noise_min_hold,
    )
    error = np.array([rms[s]["m"] for s in samples.stages])
    # Below a millionth of the stroke the residual is the fit's own precision, not the noise.
    floor = np.maximum(noise.sigma, 1e-6 * samples.stroke)
    ratio = error / np.where(floor > 0, floor, np.finfo(float).tiny)
    correlation = np.array(
        [
            diagnosis.correlation_factor(prediction[:, j] - samples.measured[:, j])
            for j in range(len(samples.stages))
        ]
    )
    percent = np.array([rms[s]["percent_of_stroke"] for s in samples.stages])
    verdict, reason = diagnosis.verdict(
        ratio,
        correlation,
        noise.correlation,
        percent,
        settings.noise_ratio_limit,
        settings.correlation_limit,
        settings.failed_percent,
    )

    def per_stage(values: np.ndarray) -> dict[str, float]:
        return {s: float(v) for s, v in zip(samples.stages, values, strict=True)}

    return {
        "verdict": verdict,
        "reason": reason,
        "noise_m": per_stage(noise.sigma),
        "noise_method": noise.method,
        "noise_correlation": per_stage(noise.correlation),
        "residual_to_noise": per_stage(ratio),
        "residual_correlation": per_stage(correlation),
    }


def fit(
    samples: Samples,
    base: ActuatorParams,
    model: str,
    settings: FitSettings,
    creep: bool = False,
    friction: bool = False,
) -> FitResult:
    """Fit ``model`` (a key of :data:`MODELS`) to ``samples`` from the ``base`` parameters.

    BLAS runs on one thread within the fit (and in its workers, forked from it): after each
    of scipy's matrix exponentials of a discretisation OpenBLAS's second thread spins idle for
    about 0.1 s, which took 40 % more CPU than the simulation itself on the other core (the
    workers' own), and the least-squares step's SVD of a tall Jacobian is no faster on two
    threads when the workers hold both cores.

    :raises FitError: ``creep`` without a hold long enough to show it.
    """
    with threadpool_limits(1, "blas"):
        return _fit(samples, base, model, settings, creep, friction)


def _fit(
    samples: Samples,
    base: ActuatorParams,
    model: str,
    settings: FitSettings,
    creep: bool,
    friction: bool,
) -> FitResult:
    started = time.perf_counter()
    if creep:
        hold = longest_hold(samples, settings.hold_tolerance)
        if hold < settings.creep_min_hold:
            raise FitError(
                f"{samples.source}: --creep needs the voltage held for at least "
                f"{settings.creep_min_hold:g} s; the longest hold is {hold:.3g} s"
            )
    reasons = _lacking(samples, friction)
    fixed = list(reasons)
    # A drive without content about the configured start's load mode: fixed before the search
    # rather than found so after it (each pass costs a polish); checked again at the end.
    configured = Problem(samples, base, model, creep, friction, settings, fixed)
    unseen = _mode_unseen(configured, configured.configured(), settings)
    if unseen:
        reasons.update(dict.fromkeys(unseen[0], unseen[1]))
        fixed += [n for n in unseen[0] if n in configured.names]
    evaluations = 0
    tried: dict[str, Any] = {}
    start = base
    while True:
        problem = Problem(samples, start, model, creep, friction, settings, fixed)
        # With friction, the search is made with each hold's level free (Problem.pieces), and
        # its minimum polished with the levels given back to the model.
        searched = problem
        if problem.holds:
            searched = Problem(samples, start, model, creep, friction, settings, fixed, True)
        if tried:
            with searched.columns_on(settings.workers):
                result = search.solve(searched, searched.start())
        else:
            result, tried = search.search(
                searched, settings.starts, settings.workers, settings.seed
            )
        with problem.columns_on(settings.workers):
            if searched is not problem:
                evaluations += searched.evaluations
                result = search.solve(problem, result.x)
                tried["holds_freed"] = len(searched.pieces)
            cov, dof = _covariance(problem, result)
        evaluations += problem.evaluations  # the intervals' central differences included
        t = float(stats.t.ppf(0.5 + 0.5 * settings.confidence, dof))
        sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        loose = []
        for i, f in enumerate(problem.free):
            if f.name.startswith("bouc_wen_beta_"):
                continue
            value = f.scale * result.x[i]
            if not t * f.scale * sd[i] < abs(value):
                loose.append(f.name)
        unseen = _mode_unseen(problem, result.x, settings)
        if unseen:
            reasons.update(dict.fromkeys(unseen[0], unseen[1]))
            loose += [n for n in unseen[0] if n in problem.names]
        if not loose:
            break
        fixed += loose
        fitted = problem.params(result.x)
        back = {n: getattr(base, n) for n in fixed}
        if "hydraulic_gain" in fixed:  # at once: the two are checked against each other
            back["output_piston_diameter"] = base.output_piston_diameter
        start = fitted.replace(**back)
    params = problem.simulated(problem.params(result.x))
    estimates = _estimates(problem, result.x, cov, t, fixed, reasons)
    derived = _derived(problem, result.x, cov, t)
    prediction = problem.prediction(result.x)
    offsets = dict(zip(samples.stages, problem.offset_values(result.x).tolist(), strict=True))
    notes = []
    if problem.band is not None:
        notes.append(
            f"fitted on the lowest {problem.band} of {samples.index.size} coefficients of the "
            f"residual's cosine transform, up to {problem.top_frequency:.4g} Hz: the Jacobian "
            f"of every sample would exceed jacobian_budget ({settings.jacobian_budget:g} MB)"
        )
    if not friction:
        notes.append(
            f"seal Coulomb friction not fitted (kept at {params.seal_coulomb_friction:g} N): "
            "the RMS error above includes what it would explain; fit with --friction to see"
        )
    rms = rms_error(prediction, samples)
    check = _check(samples, prediction, rms, settings)
    if check["verdict"] != "ok":
        for e in estimates + derived:
            if math.isfinite(e.low):
                e.determined = False
                e.note = "interval not reliable: see the verdict"
    return FitResult(
        params=params,
        model=model,
        estimates=estimates,
        derived=derived,
        offsets=offsets,
        rms={"fit": rms},
        samples=samples,
        prediction=prediction,
        evaluations=evaluations,
        seconds=time.perf_counter() - started,
        confidence=settings.confidence,
        notes=notes,
        check={**check, "search": tried},
    )


def _estimates(
    problem: Problem,
    x: np.ndarray,
    cov: np.ndarray,
    t: float,
    fixed: Sequence[str],
    reasons: dict[str, str],
) -> list[Estimate]:
    relative = problem.settings.determined_relative_ci
    names = [f.name for f in problem.free]
    out = []
    for i, f in enumerate(problem.free):
        if f.name.startswith("bouc_wen_beta_"):
            continue
        value = f.scale * x[i]
        low, high, ok = _interval(value, f.scale * math.sqrt(max(cov[i, i], 0.0)), t, relative)
        out.append(Estimate(f.name, value, _unit(f.name), low, high, ok))
    if "bouc_wen_beta_plus_gamma" in names:
        i, j = names.index("bouc_wen_beta_plus_gamma"), names.index("bouc_wen_beta_minus_gamma")
        si, sj = problem.free[i].scale, problem.free[j].scale
        plus, minus = si * x[i], sj * x[j]
        for name, value, sign in (
            ("bouc_wen_beta", 0.5 * (plus + minus), 1.0),
            ("bouc_wen_gamma", 0.5 * (plus - minus), -1.0),
        ):
            grad = np.zeros(x.size)
            grad[i], grad[j] = 0.5 * si, 0.5 * sign * sj
            sd = math.sqrt(max(grad @ cov @ grad, 0.0))
            low, high, ok = _interval(value, sd, t, relative)
            out.append(Estimate(name, value, _unit(name), low, high, ok))
    p = problem.base
    simulated = problem.simulated(problem.params(x))
    for name in fixed:
        note = reasons.get(name, "not determined by this recording") + ": left as configured"
        value = float(getattr(simulated, name))
        if value != getattr(p, name):
            note += f" ({getattr(p, name):.3g}), simulated at the lightest the recording shows"
        out.append(Estimate(name, value, _unit(name), note=note))
    stack = ActuatorModel(p).natural_frequency
    nyquist = 0.5 / problem.samples.dt
    out.append(
        Estimate(
            "stack_mode_frequency",
            stack,
            "Hz",
            note=(
                f"not identifiable: above the Nyquist frequency {nyquist:g} Hz; psa_mass, "
                "psa_stiffness and psa_damping left as configured"
                if stack > nyquist
                else "psa_mass, psa_stiffness and psa_damping left as configured"
            ),
        )
    )
    return out


def _load_mode(params: ActuatorParams) -> tuple[float, float]:
    """Frequency (Hz) and damping ratio of the slowest oscillatory mode with an output mass."""
    if params.output_piston_mass + params.load_mass == 0.0:
        return math.nan, math.nan
    mode = NonidealModel(params).lowest_mode()
    return (mode.frequency, mode.damping_ratio) if mode else (math.nan, math.nan)


def _derived(problem: Problem, x: np.ndarray, cov: np.ndarray, t: float) -> list[Estimate]:
    """Sensitivities, gain ratios and the load mode, with intervals by the delta method."""
    stages = problem.samples.stages
    measured = [s for s in STAGES if s in stages]

    def quantities(v: np.ndarray) -> dict[str, tuple[float, str]]:
        p = problem.simulated(problem.params(v))
        gains = dict(zip(STAGES, p.stage_gains, strict=True))
        out = {f"sensitivity_{s}": (p.d33 * gains[s], "m/V") for s in measured}
        for a, b in itertools.pairwise(measured):
            out[f"gain_{b}_per_{a}"] = (gains[b] / gains[a], "")
        if len(measured) == 3:
            out["gain_pha_per_psa"] = (gains["pha"] / gains["psa"], "")
        frequency, damping = _load_mode(p)
        if math.isfinite(frequency):
            out["load_mode_frequency"] = (frequency, "Hz")
            out["load_mode_damping_ratio"] = (damping, "")
        return out

    centre = quantities(x)
    grads = {k: np.zeros(x.size) for k in centre}
    low, high = problem.bounds
    for i in range(len(problem.free)):
        h = 1e-6 * max(abs(x[i]), 1.0)
        if x[i] + h > high[i]:
            h = -h
        step = x.copy()
        step[i] += h
        moved = quantities(step)
        for k in centre:
            if k in moved:
                grads[k][i] = (moved[k][0] - centre[k][0]) / h
    relative = problem.settings.determined_relative_ci
    out = []
    for k, (value, unit) in centre.items():
        sd = math.sqrt(max(grads[k] @ cov @ grads[k], 0.0))
        lo, hi, ok = _interval(value, sd, t, relative)
        out.append(Estimate(k, value, unit, lo, hi, ok))
    return out
