"""The actuator's physical parameters (the paper's Tables 1 and 2), typed, immutable, validated.

The schema is :data:`MODEL_SPECS`; the values live in ``config/actuator.yaml`` under
``model``, the same keys that actuator_node declares as ``model.<key>`` parameters.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from .config import ConfigError, ParamSpec, check_mapping, config_path, read_yaml, ros_parameters

SECTION = "model"

#: Relative tolerance within which a given hydraulic gain must match (d_1/d_2)^2. The paper's
#: 79.02 is the table's rounding of 79.012 (1e-4 apart).
HYDRAULIC_GAIN_TOLERANCE = 1e-3

_POSITIVE = {"minimum": 0.0, "exclusive_minimum": True}

MODEL_SPECS: dict[str, ParamSpec] = {s.name: s for s in (
    ParamSpec("psa_mass", float, "PSA mass m_p, the bond graph's I element", "kg", **_POSITIVE),
    ParamSpec("psa_stiffness", float, "PSA stiffness k_p (the C element is 1/k_p)", "N/m", **_POSITIVE),
    ParamSpec("psa_damping", float, "PSA damping c_p, the R element", "N*s/m", minimum=0.0),
    ParamSpec("psa_capacitance", float, "PSA capacitance C (not used by the paper's model)", "F", **_POSITIVE),
    ParamSpec("d33", float, "electromechanical coupling d33 (free stroke per volt)", "m/V", **_POSITIVE),
    ParamSpec("flexure_stiffness", float, "flexural amplifier stiffness k_s along x", "N/m", **_POSITIVE),
    ParamSpec("flexure_gain", float, "flexural amplification factor AF_f", "", **_POSITIVE),
    ParamSpec("hydraulic_gain", float,
              "hydraulic amplification factor AF_h; left out, it is (d_1/d_2)^2", "", **_POSITIVE),
    ParamSpec("input_piston_diameter", float, "input piston diameter d_1", "m", **_POSITIVE),
    ParamSpec("output_piston_diameter", float, "output piston diameter d_2", "m", **_POSITIVE),
    ParamSpec("chamber_diameter", float, "chamber diameter D_c", "m", **_POSITIVE),
    ParamSpec("chamber_depth", float, "chamber depth h_c", "m", **_POSITIVE),
    ParamSpec("flexure_loading", bool,
              "true: the flexure stiffness k_s loads the stack (Section 2.2.2); "
              "false: the bond graph of Fig. 1a, which reproduces Table 3"),
)}


@dataclass(frozen=True)
class ActuatorParams:
    """The paper's model parameters in SI units. Build with :meth:`from_mapping` or
    :func:`load_params`, which validate; change with :meth:`replace`, which validates again."""

    psa_mass: float
    psa_stiffness: float
    psa_damping: float
    psa_capacitance: float
    d33: float
    flexure_stiffness: float
    flexure_gain: float
    hydraulic_gain: float
    input_piston_diameter: float
    output_piston_diameter: float
    chamber_diameter: float
    chamber_depth: float
    flexure_loading: bool

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], prefix: str = f"{SECTION}.") -> "ActuatorParams":
        """Validate a mapping of the ``model`` keys; ``hydraulic_gain`` may be left out.

        Raises :class:`~pfh_ros.config.ConfigError` naming the first bad key.
        """
        checked = check_mapping(MODEL_SPECS, values, prefix, optional=("hydraulic_gain",))
        from_diameters = (checked["input_piston_diameter"] / checked["output_piston_diameter"]) ** 2
        given = checked.get("hydraulic_gain")
        if given is None:
            checked["hydraulic_gain"] = from_diameters
        elif abs(given - from_diameters) > HYDRAULIC_GAIN_TOLERANCE * from_diameters:
            raise ConfigError(
                prefix + "hydraulic_gain",
                f"{given!r} disagrees with the piston diameters, (d_1/d_2)^2 = {from_diameters:.4f}: "
                f"give one or make them agree to {HYDRAULIC_GAIN_TOLERANCE:.1%}")
        return cls(**checked)

    def replace(self, **changes: Any) -> "ActuatorParams":
        """A copy with ``changes`` applied and validated as a whole.

        Changing a piston diameter without the gain re-derives the gain from the diameters.
        """
        values = dataclasses.asdict(self)
        if {"input_piston_diameter", "output_piston_diameter"} & changes.keys() and "hydraulic_gain" not in changes:
            del values["hydraulic_gain"]
        values.update(changes)
        return ActuatorParams.from_mapping(values)

    def as_dict(self) -> dict[str, Any]:
        """The parameters as the ``model`` mapping of ``config/actuator.yaml``."""
        return dataclasses.asdict(self)

    @property
    def transformer_ratio(self) -> float:
        """T_em = k_p * d33 (N/V): the force the stack generates per volt."""
        return self.psa_stiffness * self.d33

    @property
    def stage_gains(self) -> tuple[float, float, float]:
        """Displacement of each stage (PSA, APA, PHA) per metre of stack displacement."""
        return (1.0, self.flexure_gain, self.flexure_gain * self.hydraulic_gain)


def load_params(path: str | Path | None = None) -> ActuatorParams:
    """Load the ``model`` section of an actuator parameter file (default: ``config/actuator.yaml``)."""
    path = Path(path) if path is not None else config_path("actuator.yaml")
    parameters = ros_parameters(read_yaml(path), str(path))
    model = parameters.get(SECTION)
    if not isinstance(model, Mapping):
        raise ConfigError(SECTION, "missing: the file has no 'model' mapping of parameters").in_file(path)
    try:
        return ActuatorParams.from_mapping(model)
    except ConfigError as exc:
        raise exc.in_file(path) from None
