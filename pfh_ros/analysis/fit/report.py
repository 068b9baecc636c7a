"""What a fit found: the estimates with their intervals, the errors, the report object."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pfh_ros.analysis.fit.problem import predict
from pfh_ros.analysis.fit.samples import Samples
from pfh_ros.analysis.fit.settings import FitError, FitSettings
from pfh_ros.model.params import ActuatorParams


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
    #: The noise estimated from the recording, the residual against it and the verdict
    #: (:func:`pfh_ros.analysis.fit.solver.fit`).
    check: dict[str, Any] = field(default_factory=dict)

    def holdout(self, samples: Samples, settings: FitSettings) -> dict[str, dict[str, float]]:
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
        predicted = predict(self.params, other, settings.hold, settings.prehistory)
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
            **self.check,
            "intervals_reliable": self.check.get("verdict") == "ok",
        }


def rms_error(prediction: np.ndarray, samples: Samples) -> dict[str, dict[str, float]]:
    """Per measured stage: RMS of model - measured (m) and as % of the measured stroke."""
    error = np.sqrt(np.mean((prediction - samples.measured) ** 2, axis=0))
    return {
        s: {"m": float(e), "percent_of_stroke": float(100.0 * e / stroke) if stroke > 0 else 0.0}
        for s, e, stroke in zip(samples.stages, error, samples.stroke, strict=True)
    }
