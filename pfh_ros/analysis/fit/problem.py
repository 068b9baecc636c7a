"""The least-squares problem: the quantities fitted, their mapping onto the parameters, the
model's prediction at the samples, the weighted residual, its Jacobian and the start."""

from __future__ import annotations

import concurrent.futures
import contextlib
import math
import multiprocessing
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import fft

from pfh_ros.analysis.fit import diagnosis
from pfh_ros.analysis.fit.samples import Samples
from pfh_ros.analysis.fit.settings import MODELS, FitSettings
from pfh_ros.model.nonideal import NonidealModel
from pfh_ros.model.nonideal.hysteresis import PrandtlIshlinskii, plays
from pfh_ros.model.nonideal.model import NonidealDiscrete, NonidealState
from pfh_ros.model.params import MODEL_SPECS, ActuatorParams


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
    return _positions(model, discrete, samples, state)


#: Steps simulated at a time by :func:`predict`: the model's full record (eight outputs) is
#: kept for one chunk only, the measured stages' positions at the samples for the whole.
CHUNK = 1 << 16


def _positions(
    model: NonidealModel, discrete: NonidealDiscrete, samples: Samples, state: NonidealState
) -> np.ndarray:
    """The measured stages' positions at the samples, the model run from ``state`` through the
    recorded voltage chunk by chunk (row k of the record is the state at step k)."""
    u = np.ascontiguousarray(samples.voltage, dtype=float)
    out = np.empty((samples.index.size, len(samples.stages)))
    columns = samples.columns
    first = discrete.record_now(state)[None, :]
    at = np.searchsorted(samples.index, 0, side="right")
    out[:at] = model.stage_signals(first).position[:, columns]
    for a in range(0, u.size - 1, CHUNK):
        b = min(a + CHUNK, u.size - 1)
        record = np.empty((b - a, first.shape[1]))
        discrete.run(u[a : b + 1], state, record)
        stop = np.searchsorted(samples.index, b, side="right")
        rows = samples.index[at:stop] - (a + 1)
        out[at:stop] = model.stage_signals(record[rows]).position[:, columns]
        at = stop
    return out


#: The problem a process of :meth:`Problem.columns_on` simulates for (set before the fork).
_FORKED: Problem | None = None


def _forked_moved(task: tuple[np.ndarray, int, float]) -> np.ndarray:
    return _FORKED._moved(*task)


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
        settings: FitSettings,
        fixed: Sequence[str] = (),
        free_holds: bool = False,
    ):
        self.samples, self.settings, self.hold = samples, settings, settings.hold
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
            starts[name] = getattr(b, name) or getattr(settings, f"start_{name}")
        starts["creep_per_decade"] = b.creep_per_decade or settings.start_creep_per_decade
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
        #: The samples ``[lo, hi)`` of each hold (as the noise is estimated on) when the
        #: friction is fitted: where the seal sticks in a hold depends on which stop of the
        #: motion before it holds it, a jump in the parameters that leaves a local minimum
        #: on either side of it.
        self.holds = self._holds() if friction else []
        #: The holds whose level is free (``free_holds``, the search's problem): each stage's
        #: residual over each of them has its own mean taken out (the level fitted and
        #: profiled out, exactly, as a linear parameter), so that the level a stuck hold
        #: settles at is no part of the cost and its jumps are left to the transitions.
        self.pieces = self.holds if free_holds else []
        self.weight = 1.0 / np.where(samples.stroke > 0, samples.stroke, 1.0)
        rows, stages = samples.measured.shape
        columns = len(self.free) + self.offsets
        fits = int(settings.jacobian_budget * 1e6 // (8 * stages * columns))
        #: The residual's rows: every sample's, or the lowest ``band`` coefficients of its
        #: orthonormal cosine transform when the Jacobian of every sample would exceed the
        #: budget (a long recording fitted on its low-frequency band).
        self.band = fits if fits < rows else None
        self.rows = self.band or rows
        #: Whether the output mass simulated has a floor (:meth:`simulated`).
        self.floored = friction or self.base.seal_coulomb_friction > 0.0
        self._cache: tuple[bytes, np.ndarray] | None = None
        self._pool: concurrent.futures.Executor | None = None
        self.evaluations = 0

    def _holds(self) -> list[tuple[int, int]]:
        s, settings = self.samples, self.settings
        steps = max(8, int(round(settings.noise_min_hold / s.dt)))
        out = []
        for start, stop in diagnosis.holds(s.voltage, settings.hold_tolerance, steps):
            lo, hi = np.searchsorted(s.index, [start, stop])
            if hi - lo > 1:
                out.append((int(lo), int(hi)))
        return out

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
        """:func:`predict` with this problem's recording and settings, of
        :meth:`simulated`'s parameters."""
        return predict(self.simulated(params), self.samples, self.hold, self.settings.prehistory)

    def simulated(self, params: ActuatorParams) -> ActuatorParams:
        """The parameters simulated for ``params``: with the seal's friction, the output piston
        no lighter than the recording can tell from a lighter one, its load mode (undamped) at
        most at :attr:`top_frequency` and its viscous time (mass / viscous friction) at least
        half a step. A lighter body is what no sample shows, and costs the friction's substeps
        in proportion to its speed (a mass of 1e-6 kg: 11890 a step against 4)."""
        if not self.floored:
            return params
        model = NonidealModel(params)
        if not model.two_body:
            return params
        floor = max(
            model.output_mass_at(self.top_frequency),
            0.5 * self.samples.dt * params.seal_viscous_friction,
        )
        floor -= params.load_mass
        if params.output_piston_mass >= floor:
            return params
        return params.replace(output_piston_mass=floor)

    def prediction(self, x: np.ndarray) -> np.ndarray:
        """The model with the offsets at the samples, ``(N, S)`` (m)."""
        self.evaluations += 1
        out = self.predict(self.params(x))
        out += self.offset_values(x)
        return out

    def _difference(self, x: np.ndarray) -> np.ndarray:
        """(model - measured) / stroke at the samples, ``(N, S)``, made in place in the
        prediction's array (a recording of 10^6 samples: 24 MB each copy)."""
        out = self.prediction(x)
        out -= self.samples.measured
        out *= self.weight
        return out

    @property
    def top_frequency(self) -> float:
        """The highest frequency the residual holds (Hz): the Nyquist frequency, or the top of
        the band a long recording is fitted in."""
        nyquist = 0.5 / self.samples.dt
        if self.band is None:
            return nyquist
        return nyquist * self.band / self.samples.measured.shape[0]

    def _rows(self, weighted: np.ndarray) -> np.ndarray:
        """The residual's rows of a weighted difference ``(N, S)``, flattened (each free
        hold's mean taken out in place). On a band, each stage is transformed in place in
        ``weighted`` and its band kept in an array of its own: a slice of the whole transform
        would keep all of it alive in each residual the solver holds."""
        for lo, hi in self.pieces:
            weighted[lo:hi] -= weighted[lo:hi].mean(axis=0)
        if self.band is None:
            return weighted.ravel()
        out = np.empty((self.band, weighted.shape[1]))
        for j in range(weighted.shape[1]):
            column = fft.dct(weighted[:, j], type=2, norm="ortho", overwrite_x=True)
            out[:, j] = column[: self.band]
        return out.ravel()

    def residual(self, x: np.ndarray) -> np.ndarray:
        """(model - measured) / stroke, stage by stage, flattened (its low band, see
        :attr:`band`)."""
        key = x.tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        r = self._rows(self._difference(x))
        self._cache = (key, r)
        return r

    def _moved(self, x: np.ndarray, i: int, h: float) -> np.ndarray:
        step = x.copy()
        step[i] += h
        return self._rows(self._difference(step))

    @contextlib.contextmanager
    def columns_on(self, workers: int) -> Iterator[None]:
        """Within it, :meth:`jacobian` simulates its columns on ``workers`` processes forked
        from this one (the problem inherited, only the steps sent); the columns are those of
        one process, in the same order. Below 2 workers, or without fork, in this process."""
        if workers < 2 or "fork" not in multiprocessing.get_all_start_methods():
            yield
            return
        global _FORKED
        _FORKED = self
        context = multiprocessing.get_context("fork")
        self._pool = concurrent.futures.ProcessPoolExecutor(workers, mp_context=context)
        try:
            yield
        finally:
            self._pool.shutdown()
            self._pool, _FORKED = None, None

    def _columns(self, x: np.ndarray, steps: list[tuple[int, float]]) -> Iterable[np.ndarray]:
        """The residual with ``x[i]`` moved by ``h`` for each ``(i, h)`` of ``steps``, one at a
        time (held all at once, they would be the Jacobian again)."""
        if self._pool is None:
            return (self._moved(x, i, h) for i, h in steps)
        self.evaluations += len(steps)  # simulated in the workers
        return self._pool.map(_forked_moved, [(x, i, h) for i, h in steps])

    def jacobian(
        self, x: np.ndarray, central: float | None = None, out: np.ndarray | None = None
    ) -> np.ndarray:
        """Forward differences for the model's quantities (one simulation each, stepped away
        from a bound), or with ``central`` central differences of that relative step (two
        each, within the bounds); exact columns for the offsets (one per stage). Written into
        ``out`` (``(rows * stages, quantities + stages)``, every element) if given."""
        r0 = self.residual(x)
        low, high = self.bounds
        n, stages = len(self.free), self.offsets
        jac = np.empty((r0.size, n + stages)) if out is None else out
        if central is not None:
            h = central * np.maximum(np.abs(x[:n]), 1.0)
            down = np.maximum(x[:n] - h, low[:n]) - x[:n]
            up = np.minimum(x[:n] + h, high[:n]) - x[:n]
            moved = iter(
                self._columns(x, [(i, float(s)) for i in range(n) for s in (up[i], down[i])])
            )
            for i in range(n):
                jac[:, i] = (next(moved) - next(moved)) / (up[i] - down[i])
        else:
            h = self.settings.diff_step * np.maximum(np.abs(x[:n]), 1.0)
            h = np.where(x[:n] + h > high[:n], -h, h)
            moved = self._columns(x, [(i, float(h[i])) for i in range(n)])
            for i, column in enumerate(moved):
                jac[:, i] = (column - r0) / h[i]
        rows = self.samples.measured.shape[0]
        for j in range(stages):
            if self.pieces:  # zero over the free holds
                column = np.zeros((rows, stages))
                column[:, j] = self.samples.stroke[j] * self.weight[j]
                jac[:, n + j] = self._rows(column)
                continue
            column = np.zeros((self.rows, stages))
            # A constant's cosine transform is its first coefficient alone.
            column[:, j] = self.samples.stroke[j] * self.weight[j]
            if self.band is not None:
                column[1:, j], column[0, j] = 0.0, column[0, j] * math.sqrt(rows)
            jac[:, n + j] = column.ravel()
        return jac

    # -- the start ---------------------------------------------------------------------------

    def configured(self) -> np.ndarray:
        """The scaled vector of the configured starting values, the offsets zero."""
        return np.array([f.start / f.scale for f in self.free] + [0.0] * self.offsets)

    def start(self) -> np.ndarray:
        """The starting vector: the configured values, the static chain scaled onto the data
        by linear least squares (and the Prandtl-Ishlinskii weights, its thresholds fixed),
        the offsets from the mean residual."""
        s = self.samples
        v = s.voltage[s.index]
        x = self.configured()
        names = [f.name for f in self.free]
        if "pi_hysteretic_fraction" in names:
            b = self.base
            thresholds = PrandtlIshlinskii.from_params(
                b.pi_operator_count, b.pi_threshold_max, b.pi_hysteretic_fraction
            ).thresholds
            mean_play = plays(s.voltage, thresholds)[s.index].mean(axis=1)
            design = np.column_stack([v, mean_play, np.ones_like(v)])
            j = len(s.stages) - 1  # the last stage of the chain measured
            (w_linear, w_plays, _), *_ = np.linalg.lstsq(design, s.measured[:, j], rcond=None)
            total = w_linear + w_plays
            if total > 0 and 0.0 <= w_plays / total < 0.999:
                k = names.index("pi_hysteretic_fraction")
                x[k] = (w_plays / total) / self.free[k].scale
        return self.rescaled(x)

    def rescaled(self, x: np.ndarray) -> np.ndarray:
        """``x`` with the static chain scaled onto the data by linear least squares and the
        offsets from the mean residual (two simulations)."""
        s = self.samples
        x = np.array(x, dtype=float)
        names = [f.name for f in self.free]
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
