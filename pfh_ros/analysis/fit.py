"""Calibrating the actuator model from a recording of the voltage and the displacement.

The recording (any rosbag2 MCAP bag, read by :func:`pfh_ros.analysis.recording.read_recording`)
gives the voltage at the stack and the displacement of one, two or all three stages. The model
is :class:`pfh_ros.model.nonideal.NonidealModel` started at rest under the first voltage and
run through the recorded voltage by its compiled kernel; :func:`scipy.optimize.least_squares`
(trust-region reflective, bounded) fits the parameters that the data can show, each stage's
residual weighted by the inverse of its stroke:

- the static chain: ``d33`` always, ``flexure_gain`` when the PSA and the APA are measured,
  ``hydraulic_gain`` when the PHA and a stage before it are (the output piston's diameter
  follows it, so that the file stays consistent); each measured stage's sensitivity and the
  gain ratios between measured stages are reported;
- the reflected-load mode: ``output_piston_mass`` (its frequency) and
  ``seal_viscous_friction`` (its damping and the lag of the output);
- hysteresis: Bouc-Wen ``alpha``, ``beta``, ``gamma`` (fitted as beta + gamma and
  beta - gamma >= 0, so that |gamma| <= beta holds), or the Prandtl-Ishlinskii hysteretic
  fraction, its play thresholds fixed as configured and started from the linear least squares
  of the displacement on the voltage and the mean play output;
- with ``creep``: ``creep_per_decade`` (the recording must hold the voltage);
- with ``friction``: ``seal_coulomb_friction``;
- a sensor offset per measured stage (reported, not written: it belongs to the sensor).

The stack's own mode (18 kHz for the paper's values) lies far above the Nyquist frequency of a
recording at 1 kHz: it is reported as not identifiable and left as configured, as is everything
else not listed. Intervals: ``t * sqrt(diag(s^2 (J^T J)^-1))`` from the Jacobian at the solution,
the residuals weighted by each stage's own scatter; a parameter is *determined* when its
interval's half-width is below ``determined_relative_ci`` of its value. A parameter the data
leaves undetermined is put back to its configured value and the rest fitted again.

Settings: ``config/fit.yaml``; refusals (:class:`FitError`) say in one line what is missing.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import optimize, stats

from pfh_ros.analysis.recording import FLOAT64, Recording, read_recording
from pfh_ros.bag import BagReader
from pfh_ros.config import ConfigError, ParamSpec, load_settings
from pfh_ros.model.linear import HOLDS, STAGES
from pfh_ros.model.nonideal import NonidealModel
from pfh_ros.model.nonideal.hysteresis import PrandtlIshlinskii
from pfh_ros.model.params import MODEL_SPECS, ActuatorParams

#: The models ``--model`` chooses from, and the hysteresis each fits.
MODELS = {"linear": "none", "bouc_wen": "bouc_wen", "prandtl_ishlinskii": "prandtl_ishlinskii"}

_POSITIVE = {"minimum": 0.0, "exclusive_minimum": True}
FIT_SPECS: dict[str, ParamSpec] = {
    s.name: s
    for s in (
        ParamSpec("model", str, "the hysteresis model fitted", choices=tuple(MODELS)),
        ParamSpec(
            "float64_stage", str, "the stage a Float64 displacement topic measures", choices=STAGES
        ),
        ParamSpec("hold", str, "the drive between samples", choices=HOLDS),
        ParamSpec(
            "prehistory", float, "hold of the first voltage before a recording", "s", minimum=0.0
        ),
        ParamSpec("min_samples", int, "fewest displacement samples", minimum=10),
        ParamSpec("min_voltage_span", float, "smallest pp voltage of a drive", "V", **_POSITIVE),
        ParamSpec("creep_min_hold", float, "shortest hold for creep", "s", **_POSITIVE),
        ParamSpec("hold_tolerance", float, "voltage band of a hold", "V", **_POSITIVE),
        ParamSpec(
            "sampling_tolerance",
            float,
            "fraction of a step a sample may miss the grid by",
            minimum=0.0,
            exclusive_minimum=True,
            maximum=0.5,
        ),
        ParamSpec("tolerance", float, "least_squares xtol, ftol and gtol", **_POSITIVE),
        ParamSpec("max_evaluations", int, "function evaluations per pass", minimum=2),
        ParamSpec("diff_step", float, "relative finite-difference step", **_POSITIVE),
        ParamSpec(
            "confidence",
            float,
            "confidence of the intervals",
            minimum=0.0,
            exclusive_minimum=True,
            maximum=1.0,
            exclusive_maximum=True,
        ),
        ParamSpec(
            "determined_relative_ci",
            float,
            "largest relative half-width of a determined parameter",
            **_POSITIVE,
        ),
        ParamSpec("start_output_piston_mass", float, "starting output mass", "kg", **_POSITIVE),
        ParamSpec(
            "start_seal_viscous_friction", float, "starting viscous friction", "N*s/m", **_POSITIVE
        ),
        ParamSpec(
            "start_seal_coulomb_friction", float, "starting Coulomb friction", "N", **_POSITIVE
        ),
        ParamSpec(
            "start_creep_per_decade", float, "starting creep per decade", maximum=0.2, **_POSITIVE
        ),
    )
}


class FitError(ValueError):
    """A recording or request that cannot determine the model; the message says what is missing."""


def load_fit_settings(path: str | Path | None = None) -> dict[str, Any]:
    """``config/fit.yaml``, validated."""
    return load_settings(FIT_SPECS, "fit.yaml", path)


@dataclass
class Samples:
    """A recording on the model's time grid: the voltage at every step of ``dt`` (held between
    samples), and where each displacement sample falls on it.

    :ivar voltage: V, shape ``(M,)``, the grid from the first sample to the last.
    :ivar index: grid step of each displacement sample, shape ``(N,)``.
    :ivar measured: m, shape ``(N, S)``, one column per measured stage.
    """

    voltage: np.ndarray
    index: np.ndarray
    measured: np.ndarray
    stages: tuple[str, ...]
    dt: float
    source: str

    @property
    def stroke(self) -> np.ndarray:
        """Peak-to-peak of each measured stage (m)."""
        return np.ptp(self.measured, axis=0)

    @property
    def columns(self) -> list[int]:
        """The measured stages' columns in :data:`~pfh_ros.model.linear.STAGES` order."""
        return [STAGES.index(s) for s in self.stages]


def load_samples(
    path: str | Path,
    displacements_topic: str,
    voltage_topics: Sequence[str],
    stages: Sequence[str] | None,
    settings: dict[str, Any],
) -> Samples:
    """The recording of the bag at ``path`` on the model's grid (see :func:`samples_from`).

    ``stages`` None: every stage of the JointState, or ``float64_stage`` for a Float64 topic.

    :raises BagError: what :func:`~pfh_ros.analysis.recording.read_recording` raises.
    :raises FitError: what :func:`samples_from` raises.
    """
    if stages is None:
        with BagReader(path) as reader:
            info = reader.topics.get(displacements_topic)
        if info is not None and info.type == FLOAT64:
            stages = (settings["float64_stage"],)
    recording = read_recording(path, displacements_topic, voltage_topics, stages, "nearest")
    return samples_from(recording, settings, str(path))


def samples_from(recording: Recording, settings: dict[str, Any], source: str = "") -> Samples:
    """Put ``recording`` on a uniform grid at its median sample interval; the voltage of a
    sample acts over the step that ends at it, and over a gap of missing samples before it.

    :raises FitError: too few samples, a constant voltage, irregular sampling.
    """
    t, source = recording.time, source or recording.source
    n = t.size
    if n < settings["min_samples"]:
        raise FitError(
            f"{source}: {n} displacement samples; at least {settings['min_samples']} are needed"
        )
    span = float(np.ptp(recording.voltage))
    if span < settings["min_voltage_span"]:
        raise FitError(
            f"{source}: the voltage spans {span:.3g} V; a drive of at least "
            f"{settings['min_voltage_span']:g} V peak to peak is needed to see the model"
        )
    steps = np.diff(t)
    dt = float(np.median(steps))
    if not dt > 0.0:
        raise FitError(f"{source}: the displacement samples have no time between them")
    position = (t - t[0]) / dt
    index = np.rint(position).astype(np.int64)
    off = np.abs(position - index)
    if off.max() > settings["sampling_tolerance"] or np.any(np.diff(index) < 1):
        worst = int(np.argmax(off))
        raise FitError(
            f"{source}: sample {worst} lies {off[worst]:.2f} steps off the {dt * 1e3:.4g} ms grid "
            f"(at most {settings['sampling_tolerance']:g}): the sampling is irregular"
        )
    # Sample k's voltage acts over the step before it; across missing samples, the voltage of
    # the sample after the gap (as actuator_node steps a late wake-up: its command from the first).
    voltage = recording.voltage[np.searchsorted(index, np.arange(index[-1] + 1))]
    return Samples(voltage, index, recording.positions.copy(), recording.stages, dt, source)


def longest_hold(samples: Samples, tolerance: float) -> float:
    """The longest time (s) the voltage stays within ``tolerance`` of a value."""
    v = samples.voltage
    best, start = 0, 0
    for k in range(1, v.size + 1):
        if k == v.size or abs(v[k] - v[start]) > tolerance:
            best = max(best, k - 1 - start)
            start = k
    return best * samples.dt


def _within_spec(name: str, low: float, high: float) -> tuple[float, float]:
    """``[low, high]`` narrowed to the range of the parameter's ParamSpec (an exclusive bound
    moved inside by a relative 1e-9)."""
    spec = MODEL_SPECS.get(name)
    if spec is None:
        return low, high
    if spec.minimum is not None:
        edge = spec.minimum + (1e-9 * abs(spec.minimum) or 1e-300) * spec.exclusive_minimum
        low = max(low, edge)
    if spec.maximum is not None:
        edge = spec.maximum - 1e-9 * abs(spec.maximum) * spec.exclusive_maximum
        high = min(high, edge)
    return low, high


@dataclass
class Free:
    """A fitted quantity: ``value = scale * x`` within ``[lower, upper]`` (in value units)."""

    name: str
    scale: float
    start: float
    lower: float = -math.inf
    upper: float = math.inf


def _stack_mode_hz(params: ActuatorParams) -> float:
    stiffness = params.psa_stiffness + (params.flexure_stiffness if params.flexure_loading else 0)
    return math.sqrt(stiffness / params.psa_mass) / (2.0 * math.pi)


def predict(
    params: ActuatorParams, samples: Samples, hold: str, prehistory: float = 0.0
) -> np.ndarray:
    """The model's displacement of the measured stages at the samples, ``(N, S)`` (m).

    The model starts at rest at 0 V, steps to the first voltage and holds it ``prehistory``
    seconds before the first sample, as a drive switched on at that voltage (the hysteresis on
    its rising branch, the friction stuck where the rise left it, creep under way); at rest
    under the first voltage if ``prehistory`` is 0 or the first voltage is 0 V.
    """
    model = NonidealModel(params)
    discrete = model.discretise(samples.dt, hold)
    first = float(samples.voltage[0])
    state = model.rest_state(first)
    steps = int(round(prehistory / samples.dt))
    if steps > 0 and first != 0.0:
        stepper = discrete.stepper(model.rest_state(0.0), 0.0)
        stepper.step(first, steps)
        state = stepper.state
    trajectory = discrete.simulate(samples.voltage, state)
    return trajectory.stages.position[samples.index][:, samples.columns]


def _plays(voltage: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """The play operators' outputs for ``voltage`` from no memory, ``(len(voltage), n)``."""
    z = np.full(thresholds.size, voltage[0])
    out = np.empty((voltage.size, thresholds.size))
    for k, v in enumerate(voltage):
        z = np.maximum(v - thresholds, np.minimum(v + thresholds, z))
        out[k] = z
    return out


class Problem:
    """The least-squares problem of one recording: the quantities fitted, their mapping onto
    the parameters, the weighted residual and its Jacobian."""

    def __init__(
        self,
        samples: Samples,
        base: ActuatorParams,
        model: str,
        creep: bool,
        friction: bool,
        settings: dict[str, Any],
        fixed: Sequence[str] = (),
    ):
        self.samples, self.settings, self.hold = samples, settings, settings["hold"]
        self.base = base.replace(hysteresis_model=MODELS[model])
        measured = set(samples.stages)
        names = ["d33"]
        if {"psa", "apa"} <= measured:
            names.append("flexure_gain")
        if "pha" in measured and measured & {"psa", "apa"}:
            names.append("hydraulic_gain")
        if model == "bouc_wen":
            names += ["bouc_wen_beta_plus_gamma", "bouc_wen_beta_minus_gamma", "bouc_wen_alpha"]
        elif model == "prandtl_ishlinskii":
            names.append("pi_hysteretic_fraction")
        names += ["output_piston_mass", "seal_viscous_friction"]
        if creep:
            names.append("creep_per_decade")
        if friction:
            names.append("seal_coulomb_friction")
        self.names = [n for n in names if n not in fixed]
        b = self.base
        starts = {
            "d33": b.d33,
            "flexure_gain": b.flexure_gain,
            "hydraulic_gain": b.hydraulic_gain,
            "bouc_wen_alpha": b.bouc_wen_alpha,
            "bouc_wen_beta_plus_gamma": b.bouc_wen_beta + b.bouc_wen_gamma,
            "bouc_wen_beta_minus_gamma": b.bouc_wen_beta - b.bouc_wen_gamma,
            "pi_hysteretic_fraction": b.pi_hysteretic_fraction,
        }
        for name in ("output_piston_mass", "seal_viscous_friction", "seal_coulomb_friction"):
            starts[name] = getattr(b, name) or settings[f"start_{name}"]
        starts["creep_per_decade"] = b.creep_per_decade or settings["start_creep_per_decade"]
        bounds = {
            "bouc_wen_alpha": (0.0, 0.999),
            "pi_hysteretic_fraction": (0.0, 0.999),
            "creep_per_decade": (0.0, 0.2),
            "bouc_wen_beta_minus_gamma": (0.0, math.inf),
        }
        self.free = []
        for name in self.names:
            start = starts[name]
            scale = abs(start) or abs(starts["bouc_wen_beta_plus_gamma"]) or 1.0
            low, high = bounds.get(name, (1e-9 * scale, math.inf))
            if name in ("output_piston_mass", "seal_viscous_friction", "seal_coulomb_friction"):
                low = 0.0
            low, high = _within_spec(name, low, high)
            self.free.append(Free(name, scale, min(max(start, low), high), low, high))
        self.offsets = len(samples.stages)
        self.weight = 1.0 / np.where(samples.stroke > 0, samples.stroke, 1.0)
        self._cache: tuple[bytes, np.ndarray] | None = None
        self.evaluations = 0

    # -- the mapping ---------------------------------------------------------------------------

    def values(self, x: np.ndarray) -> dict[str, float]:
        """The fitted quantities (value units) of the scaled vector ``x``."""
        return {
            f.name: float(f.scale * xi)
            for f, xi in zip(self.free, x[: len(self.free)], strict=True)
        }

    def params(self, x: np.ndarray) -> ActuatorParams:
        """The parameter set of ``x``: the base with the fitted values."""
        v = self.values(x)
        changes = {k: val for k, val in v.items() if not k.startswith("bouc_wen_beta_")}
        b = self.base
        if "bouc_wen_beta_plus_gamma" in v or "bouc_wen_beta_minus_gamma" in v:
            plus = v.get("bouc_wen_beta_plus_gamma", b.bouc_wen_beta + b.bouc_wen_gamma)
            minus = v.get("bouc_wen_beta_minus_gamma", b.bouc_wen_beta - b.bouc_wen_gamma)
            changes["bouc_wen_beta"] = 0.5 * (plus + minus)
            changes["bouc_wen_gamma"] = 0.5 * (plus - minus)
        if "hydraulic_gain" in changes:
            changes["output_piston_diameter"] = b.input_piston_diameter / math.sqrt(
                changes["hydraulic_gain"]
            )
        return b.replace(**changes)

    def offset_values(self, x: np.ndarray) -> np.ndarray:
        """The sensor offsets (m) in ``x``."""
        return x[len(self.free) :] * self.samples.stroke

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        low = [f.lower / f.scale for f in self.free] + [-np.inf] * self.offsets
        high = [f.upper / f.scale for f in self.free] + [np.inf] * self.offsets
        return np.array(low), np.array(high)

    # -- the residual and its Jacobian ------------------------------------------------------------

    def predict(self, params: ActuatorParams) -> np.ndarray:
        """:func:`predict` with this problem's recording and settings."""
        return predict(params, self.samples, self.hold, self.settings["prehistory"])

    def prediction(self, x: np.ndarray) -> np.ndarray:
        """The model with the offsets at the samples, ``(N, S)`` (m)."""
        self.evaluations += 1
        return self.predict(self.params(x)) + self.offset_values(x)

    def residual(self, x: np.ndarray) -> np.ndarray:
        """(model - measured) / stroke, stage by stage, flattened."""
        key = x.tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        r = ((self.prediction(x) - self.samples.measured) * self.weight).ravel()
        self._cache = (key, r)
        return r

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """Forward differences for the model's quantities (one simulation each, stepped away
        from a bound), exact columns for the offsets (one per stage)."""
        r0 = self.residual(x)
        low, high = self.bounds
        n, stages = len(self.free), self.offsets
        jac = np.zeros((r0.size, n + stages))
        for i in range(n):
            h = self.settings["diff_step"] * max(abs(x[i]), 1.0)
            if x[i] + h > high[i]:
                h = -h
            step = x.copy()
            step[i] += h
            r = ((self.prediction(step) - self.samples.measured) * self.weight).ravel()
            jac[:, i] = (r - r0) / h
        rows = self.samples.measured.shape[0]
        for j in range(stages):
            column = np.zeros((rows, stages))
            column[:, j] = self.samples.stroke[j] * self.weight[j]
            jac[:, n + j] = column.ravel()
        return jac

    # -- the start ---------------------------------------------------------------------------

    def start(self) -> np.ndarray:
        """The starting vector: the configured values, the static chain scaled onto the data
        by linear least squares (and the Prandtl-Ishlinskii weights, its thresholds fixed),
        the offsets from the mean residual."""
        s = self.samples
        v = s.voltage[s.index]
        x = np.array([f.start / f.scale for f in self.free] + [0.0] * self.offsets)
        names = [f.name for f in self.free]
        if "pi_hysteretic_fraction" in names:
            b = self.base
            thresholds = PrandtlIshlinskii.from_params(
                b.pi_operator_count, b.pi_threshold_max, b.pi_hysteretic_fraction
            ).thresholds
            plays = _plays(s.voltage, thresholds)[s.index].mean(axis=1)
            design = np.column_stack([v, plays, np.ones_like(v)])
            j = len(s.stages) - 1  # the last stage of the chain measured
            (w_linear, w_plays, _), *_ = np.linalg.lstsq(design, s.measured[:, j], rcond=None)
            total = w_linear + w_plays
            if total > 0 and 0.0 <= w_plays / total < 0.999:
                k = names.index("pi_hysteretic_fraction")
                x[k] = (w_plays / total) / self.free[k].scale
        predicted = self.predict(self.params(x))
        ratio = np.ones(len(s.stages))
        for j in range(len(s.stages)):
            p, m = (
                predicted[:, j] - predicted[:, j].mean(),
                s.measured[:, j] - s.measured[:, j].mean(),
            )
            if p @ p > 0:
                ratio[j] = (p @ m) / (p @ p)
        if np.all(ratio > 0):
            scaled = {"d33": ratio[0]}
            measured = list(s.stages)
            if "flexure_gain" in names:
                scaled["flexure_gain"] = ratio[measured.index("apa")] / ratio[0]
            if "hydraulic_gain" in names:
                before = measured.index("apa") if "apa" in measured else 0
                scaled["hydraulic_gain"] = ratio[measured.index("pha")] / ratio[before]
            for name, factor in scaled.items():
                if name in names:
                    x[names.index(name)] *= factor
        predicted = self.predict(self.params(x))
        x[len(self.free) :] = (s.measured - predicted).mean(axis=0) / s.stroke
        return x


@dataclass
class Estimate:
    """One reported quantity: value, interval, whether the data determined it, and why not."""

    name: str
    value: float
    unit: str
    low: float = math.nan
    high: float = math.nan
    determined: bool = False
    note: str = ""

    def as_dict(self) -> dict[str, Any]:
        def number(v: float) -> float | None:
            return None if not math.isfinite(v) else float(v)

        return {
            "name": self.name,
            "value": number(self.value),
            "unit": self.unit,
            "ci_low": number(self.low),
            "ci_high": number(self.high),
            "determined": bool(self.determined),
            "note": self.note,
        }


@dataclass
class FitResult:
    """What :func:`fit` found: the parameter set, the estimates, the errors."""

    params: ActuatorParams
    model: str
    estimates: list[Estimate]
    derived: list[Estimate]
    offsets: dict[str, float]
    rms: dict[str, dict[str, float]]
    samples: Samples
    prediction: np.ndarray
    evaluations: int
    seconds: float
    confidence: float
    notes: list[str] = field(default_factory=list)

    def holdout(self, samples: Samples, settings: dict[str, Any]) -> dict[str, dict[str, float]]:
        """The RMS error of the fitted model on another recording of the same stages.

        Its sensor offsets are estimated afresh (the mean residual per stage): a sensor zeroed
        again, and the part of the unknown state the recording starts in (friction stuck where
        the drive left it, creep under way) that stays constant, are not the model's error.
        """
        missing = [s for s in self.samples.stages if s not in samples.stages]
        if missing:
            raise FitError(f"{samples.source}: the held-out recording lacks {', '.join(missing)}")
        columns = [samples.stages.index(s) for s in self.samples.stages]
        other = Samples(
            samples.voltage,
            samples.index,
            samples.measured[:, columns],
            self.samples.stages,
            samples.dt,
            samples.source,
        )
        predicted = predict(self.params, other, settings["hold"], settings["prehistory"])
        predicted += (other.measured - predicted).mean(axis=0)
        return rms_error(predicted, other)

    def report(self) -> dict[str, Any]:
        """The report as one JSON-ready object."""
        return {
            "source": self.samples.source,
            "model": self.model,
            "stages": list(self.samples.stages),
            "samples": int(self.samples.index.size),
            "rate_hz": 1.0 / self.samples.dt,
            "confidence": self.confidence,
            "parameters": [e.as_dict() for e in self.estimates],
            "derived": [e.as_dict() for e in self.derived],
            "sensor_offsets_m": self.offsets,
            "rms": self.rms,
            "evaluations": self.evaluations,
            "fit_time_s": self.seconds,
            "notes": self.notes,
        }


def rms_error(prediction: np.ndarray, samples: Samples) -> dict[str, dict[str, float]]:
    """Per measured stage: RMS of model - measured (m) and as % of the measured stroke."""
    error = np.sqrt(np.mean((prediction - samples.measured) ** 2, axis=0))
    return {
        s: {"m": float(e), "percent_of_stroke": float(100.0 * e / stroke) if stroke > 0 else 0.0}
        for s, e, stroke in zip(samples.stages, error, samples.stroke, strict=True)
    }


def _unit(name: str) -> str:
    spec = MODEL_SPECS.get(name)
    return spec.unit if spec else ""


def _solve(problem: Problem, x0: np.ndarray) -> optimize.OptimizeResult:
    tol = problem.settings["tolerance"]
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
        max_nfev=problem.settings["max_evaluations"],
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
    settings: dict[str, Any],
    creep: bool = False,
    friction: bool = False,
) -> FitResult:
    """Fit ``model`` (a key of :data:`MODELS`) to ``samples`` from the ``base`` parameters.

    :raises FitError: ``creep`` without a hold long enough to show it.
    """
    started = time.perf_counter()
    if creep:
        hold = longest_hold(samples, settings["hold_tolerance"])
        if hold < settings["creep_min_hold"]:
            raise FitError(
                f"{samples.source}: --creep needs the voltage held for at least "
                f"{settings['creep_min_hold']:g} s; the longest hold is {hold:.3g} s"
            )
    fixed: list[str] = []
    evaluations = 0
    while True:
        problem = Problem(samples, base, model, creep, friction, settings, fixed)
        result = _solve(problem, problem.start())
        evaluations += problem.evaluations
        cov = _covariance(problem, result)
        t = float(stats.t.ppf(0.5 + 0.5 * settings["confidence"], max(result.fun.size - 1, 1)))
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
        confidence=settings["confidence"],
        notes=notes,
    )


def _estimates(
    problem: Problem, x: np.ndarray, cov: np.ndarray, t: float, fixed: Sequence[str]
) -> list[Estimate]:
    relative = problem.settings["determined_relative_ci"]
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
    stack = _stack_mode_hz(p)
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
    eig = np.linalg.eigvals(NonidealModel(params).A)
    modes = eig[eig.imag > 0]
    if modes.size == 0:
        return math.nan, math.nan
    slowest = modes[np.argmin(np.abs(modes))]
    omega = abs(slowest)
    return omega / (2 * math.pi), -slowest.real / omega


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
    relative = problem.settings["determined_relative_ci"]
    out = []
    for k, (value, unit) in centre.items():
        sd = math.sqrt(max(grads[k] @ cov @ grads[k], 0.0))
        lo, hi, ok = _interval(value, sd, t, relative)
        out.append(Estimate(k, value, unit, lo, hi, ok))
    return out


def format_report(report: dict[str, Any]) -> str:
    """The report as a table."""
    interval = f"{100 * report['confidence']:g} % interval"
    lines = [
        f"pfh-fit: {report['source']}, {report['samples']} samples at {report['rate_hz']:g} Hz, "
        f"stages {', '.join(report['stages'])}, model {report['model']}",
        f"{'parameter':<28}{'value':>14}{interval:>30}  {'unit':<10}determined",
    ]

    def row(e: dict[str, Any]) -> str:
        value = "-" if e["value"] is None else f"{e['value']:.6g}"
        interval = (
            f"[{e['ci_low']:.6g}, {e['ci_high']:.6g}]" if e["ci_low"] is not None else e["note"]
        )
        flag = "yes" if e["determined"] else "no"
        if e["ci_low"] is None:
            return f"{e['name']:<28}{value:>14}  {flag:<4}{interval}"
        return f"{e['name']:<28}{value:>14}{interval:>30}  {e['unit']:<10}{flag}"

    lines += [row(e) for e in report["parameters"]]
    lines.append("derived")
    lines += [row(e) for e in report["derived"]]
    for name, value in report["sensor_offsets_m"].items():
        lines.append(f"{'sensor offset ' + name:<28}{value:>14.6g}  m")
    for which, errors in report["rms"].items():
        for stage, e in errors.items():
            lines.append(
                f"RMS error ({which}) {stage}: {e['m']:.4g} m, "
                f"{e['percent_of_stroke']:.4g} % of stroke"
            )
    lines += report["notes"]
    lines.append(f"{report['evaluations']} simulations in {report['fit_time_s']:.2f} s")
    return "\n".join(lines)


def _number(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        text = repr(value)
        mantissa, _, exponent = text.partition("e")
        if "." not in mantissa:
            mantissa += ".0"
        return mantissa + ("e" + exponent if exponent else "")
    if isinstance(value, str):
        return value
    return str(value)


def parameter_file(params: ActuatorParams, header: Sequence[str]) -> str:
    """The ``model`` section of ``params`` as a parameter file in the form of
    ``config/actuator.yaml`` (``/**: ros__parameters: model:``), ``header`` as comments."""
    lines = [f"# {h}" for h in header]
    lines += ["/**:", "  ros__parameters:", "    model:"]
    for name, value in params.as_dict().items():
        spec = MODEL_SPECS[name]
        text = f"      {name}: {_number(value)}"
        comment = f"{spec.unit:<8}  {spec.description}" if spec.unit else spec.description
        lines.append(f"{text:<43} # {comment}")
    return "\n".join(lines) + "\n"


def check_stages(requested: Sequence[str]) -> tuple[str, ...]:
    """``requested`` as known stage names in chain order; a ConfigError for an unknown one."""
    unknown = [s for s in requested if s not in STAGES]
    if unknown or not requested:
        raise ConfigError("--stages", f"{','.join(requested)!r}: expected some of psa,apa,pha")
    return tuple(s for s in STAGES if s in requested)


__all__: list[str] = [
    "FIT_SPECS",
    "MODELS",
    "FitError",
    "FitResult",
    "Samples",
    "check_stages",
    "fit",
    "format_report",
    "load_fit_settings",
    "load_samples",
    "parameter_file",
    "predict",
    "samples_from",
]
