"""The solver: bounded least squares, the covariance and intervals, the undetermined
parameters put back and the rest fitted again, the derived quantities."""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Sequence

import numpy as np
from scipy import optimize, stats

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


def _solve(problem: Problem, x0: np.ndarray) -> optimize.OptimizeResult:
    tol = problem.settings.tolerance
    return optimize.least_squares(
        problem.residual,
        x0,
        jac=problem.jacobian,
        bounds=problem.bounds,
        method="trf",
        x_scale=1.0,
        xtol=tol,
        ftol=tol,
        gtol=tol,
        max_nfev=problem.settings.max_evaluations,
    )


def _covariance(problem: Problem, result: optimize.OptimizeResult) -> np.ndarray:
    """Covariance of the scaled vector: each stage's rows weighted by its own scatter."""
    s = problem.samples
    rows, stages = s.measured.shape
    residual = result.fun.reshape(rows, stages)
    scatter = np.sqrt(np.mean(residual**2, axis=0))
    scatter = np.where(scatter > 0, scatter, 1.0)
    jac = (result.jac.reshape(rows, stages, -1) / scatter[None, :, None]).reshape(
        rows * stages, -1
    )
    r = (residual / scatter).ravel()
    dof = max(r.size - jac.shape[1], 1)
    return np.linalg.pinv(jac.T @ jac, rcond=1e-15) * (r @ r) / dof


def _interval(value: float, sd: float, t: float, relative: float) -> tuple[float, float, bool]:
    half = t * sd
    ok = math.isfinite(half) and half <= relative * abs(value) and value != 0.0
    return value - half, value + half, ok


def fit(
    samples: Samples,
    base: ActuatorParams,
    model: str,
    settings: FitSettings,
    creep: bool = False,
    friction: bool = False,
) -> FitResult:
    """Fit ``model`` (a key of :data:`MODELS`) to ``samples`` from the ``base`` parameters.

    :raises FitError: ``creep`` without a hold long enough to show it.
    """
    started = time.perf_counter()
    if creep:
        hold = longest_hold(samples, settings.hold_tolerance)
        if hold < settings.creep_min_hold:
            raise FitError(
                f"{samples.source}: --creep needs the voltage held for at least "
                f"{settings.creep_min_hold:g} s; the longest hold is {hold:.3g} s"
            )
    fixed: list[str] = []
    evaluations = 0
    while True:
        problem = Problem(samples, base, model, creep, friction, settings, fixed)
        result = _solve(problem, problem.start())
        evaluations += problem.evaluations
        cov = _covariance(problem, result)
        t = float(stats.t.ppf(0.5 + 0.5 * settings.confidence, max(result.fun.size - 1, 1)))
        sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        loose = []
        for i, f in enumerate(problem.free):
            if f.name.startswith("bouc_wen_beta_"):
                continue
            value = f.scale * result.x[i]
            if not t * f.scale * sd[i] < abs(value):
                loose.append(f.name)
        if not loose:
            break
        fixed += loose
    params = problem.params(result.x)
    estimates = _estimates(problem, result.x, cov, t, fixed)
    derived = _derived(problem, result.x, cov, t)
    prediction = problem.prediction(result.x)
    offsets = dict(zip(samples.stages, problem.offset_values(result.x).tolist(), strict=True))
    notes = []
    if not friction:
        notes.append(
            f"seal Coulomb friction not fitted (kept at {params.seal_coulomb_friction:g} N): "
            "the RMS error above includes what it would explain; fit with --friction to see"
        )
    return FitResult(
        params=params,
        model=model,
        estimates=estimates,
        derived=derived,
        offsets=offsets,
        rms={"fit": rms_error(prediction, samples)},
        samples=samples,
        prediction=prediction,
        evaluations=evaluations,
        seconds=time.perf_counter() - started,
        confidence=settings.confidence,
        notes=notes,
    )


def _estimates(
    problem: Problem, x: np.ndarray, cov: np.ndarray, t: float, fixed: Sequence[str]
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
    for name in fixed:
        out.append(
            Estimate(
                name,
                float(getattr(p, name)),
                _unit(name),
                note="not determined by this recording: left as configured",
            )
        )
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
        p = problem.params(v)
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
