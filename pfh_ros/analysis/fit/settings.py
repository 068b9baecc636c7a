"""The fit's settings (``config/fit.yaml``), the models it fits and its refusal."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pfh_ros.config import ParamSpec, load_settings
from pfh_ros.model.names import HOLDS, STAGES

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
