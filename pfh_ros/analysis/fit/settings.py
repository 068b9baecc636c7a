"""The fit's settings (``config/fit.yaml``), the models it fits and its refusal."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from pfh_ros.model.names import HOLDS, STAGES
from pfh_ros.settings import Settings, param

#: The models ``--model`` chooses from, and the hysteresis each fits.
MODELS = {"linear": "none", "bouc_wen": "bouc_wen", "prandtl_ishlinskii": "prandtl_ishlinskii"}

_POSITIVE = {"minimum": 0.0, "exclusive_minimum": True}


@dataclass(frozen=True)
class FitSettings(Settings):
    """The fit's settings (``config/fit.yaml``); a tool's options override them."""

    FILE: ClassVar[str] = "fit.yaml"

    model: str = param("the hysteresis model fitted", choices=tuple(MODELS))
    float64_stage: str = param("the stage a Float64 displacement topic measures", choices=STAGES)
    hold: str = param("the drive between samples", choices=HOLDS)
    prehistory: float = param("hold of the first voltage before a recording", "s", minimum=0.0)
    min_samples: int = param("fewest displacement samples", minimum=10)
    min_voltage_span: float = param("smallest pp voltage of a drive", "V", **_POSITIVE)
    creep_min_hold: float = param("shortest hold for creep", "s", **_POSITIVE)
    hold_tolerance: float = param("voltage band of a hold", "V", **_POSITIVE)
    sampling_tolerance: float = param(
        "fraction of a step a sample may miss the grid by",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=0.5,
    )
    tolerance: float = param("least_squares xtol, ftol and gtol", **_POSITIVE)
    search_tolerance: float = param(
        "the same for the search's polishes when the holds' levels are freed", **_POSITIVE
    )
    max_evaluations: int = param("function evaluations per pass", minimum=2)
    diff_step: float = param("relative finite-difference step", **_POSITIVE)
    interval_step: float = param("relative central-difference step of the intervals", **_POSITIVE)
    jacobian_budget: float = param(
        "largest Jacobian; a longer recording is fitted on its low band", "MB", **_POSITIVE
    )
    confidence: float = param(
        "confidence of the intervals",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=1.0,
        exclusive_maximum=True,
    )
    determined_relative_ci: float = param(
        "largest relative half-width of a determined parameter", **_POSITIVE
    )
    start_output_piston_mass: float = param("starting output mass", "kg", **_POSITIVE)
    start_seal_viscous_friction: float = param("starting viscous friction", "N*s/m", **_POSITIVE)
    start_seal_coulomb_friction: float = param("starting Coulomb friction", "N", **_POSITIVE)
    start_creep_per_decade: float = param("starting creep per decade", maximum=0.2, **_POSITIVE)
    starts: int = param("starts screened, the configured one included", minimum=1)
    workers: int = param("processes the starts are polished on", minimum=1)
    seed: int = param("seed of the starts", minimum=0)
    noise_min_hold: float = param("shortest hold the noise is estimated on", "s", **_POSITIVE)
    noise_ratio_limit: float = param("largest residual / noise of a trusted fit", minimum=1.0)
    correlation_limit: float = param(
        "largest residual correlation / the noise's of a trusted fit", minimum=1.0
    )
    failed_percent: float = param("residual above which the fit failed", "%", **_POSITIVE)
    mode_content: float = param(
        "fraction of the drive's variance about the load mode that determines it",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=1.0,
    )


#: The same by name (derived from :class:`FitSettings`).
FIT_SPECS = FitSettings.specs()


class FitError(ValueError):
    """A recording or request that cannot determine the model; the message says what is missing."""
