"""The actuator's physical parameters (the paper's Tables 1 and 2), typed, immutable, validated.

The schema is :class:`ActuatorParams` (:data:`MODEL_SPECS` by name); the values live in
``config/actuator.yaml`` under ``model``, the same keys that actuator_node declares as
``model.<key>`` parameters.

Beyond the paper, :data:`NONIDEAL_SPECS` (part of the same schema) describe the non-ideal
actuator of :mod:`pfh_ros.model.nonideal`: hysteresis, creep, output load, fluid compliance, seal
friction, leakage and drive electronics. Every one is off in ``config/actuator.yaml`` (a zero
or ``none`` means off), so the paper's Table 3 is unchanged; ``config/actuator_realistic.yaml``,
an overlay on it, turns them on. A file may leave them out: the values of
``config/actuator.yaml`` then apply.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pfh_ros.config import (
    ACTUATOR_NODE,
    ConfigError,
    check_mapping,
    config_path,
    node_parameters,
    package_parameters,
)
from pfh_ros.settings import Settings, param

SECTION = "model"

#: Relative tolerance within which a given hydraulic gain must match (d_1/d_2)^2. The paper's
#: 79.02 is the table's rounding of 79.012 (1e-4 apart).
HYDRAULIC_GAIN_TOLERANCE = 1e-3

#: The hysteresis models of :mod:`pfh_ros.model.nonideal.hysteresis`.
HYSTERESIS_MODELS = ("none", "bouc_wen", "prandtl_ishlinskii")


@dataclass(frozen=True)
class ActuatorParams(Settings):
    """The paper's model parameters in SI units. Build with :meth:`from_mapping` or
    :func:`load_params`, which validate; change with :meth:`replace`, which validates again."""

    # Every number has a range that a real device of this kind could have, bounded above as
    # well as below and wide on purpose (orders of magnitude around the paper's values): a
    # value outside it is a slip of unit or exponent, and one like 1e+308 N/m or 5e-324 kg
    # would make the discretised model overflow to NaN. (psa_mass goes up to the tonnes that an
    # output mass reflected through the gains weighs at the stack: 2 g look like 510 kg.)
    psa_mass: float = param(
        "PSA mass m_p, the bond graph's I element", "kg", minimum=1e-6, maximum=1e4
    )
    psa_stiffness: float = param(
        "PSA stiffness k_p (the C element is 1/k_p)", "N/m", minimum=1e3, maximum=1e11
    )
    psa_damping: float = param("PSA damping c_p, the R element", "N*s/m", minimum=0.0, maximum=1e6)
    psa_capacitance: float = param(
        "PSA capacitance C (not used by the paper's model)", "F", minimum=1e-12, maximum=1e-2
    )
    d33: float = param(
        "electromechanical coupling d33 (free stroke per volt)", "m/V", minimum=1e-12, maximum=1e-4
    )
    flexure_stiffness: float = param(
        "flexural amplifier stiffness k_s along x", "N/m", minimum=1e3, maximum=1e11
    )
    flexure_gain: float = param(
        "flexural amplification factor AF_f", "", minimum=1e-2, maximum=1e3
    )
    hydraulic_gain: float = param(
        "hydraulic amplification factor AF_h; left out, it is (d_1/d_2)^2",
        "",
        minimum=1e-2,
        maximum=1e6,
    )
    input_piston_diameter: float = param(
        "input piston diameter d_1", "m", minimum=1e-4, maximum=1.0
    )
    output_piston_diameter: float = param(
        "output piston diameter d_2", "m", minimum=1e-4, maximum=1.0
    )
    chamber_diameter: float = param("chamber diameter D_c", "m", minimum=1e-4, maximum=1.0)
    chamber_depth: float = param("chamber depth h_c", "m", minimum=1e-5, maximum=1.0)
    flexure_loading: bool = param(
        "true: the flexure stiffness k_s loads the stack (Section 2.2.2); "
        "false: the bond graph of Fig. 1a, which reproduces Table 3"
    )
    # The non-ideal effects (see the module docstring); zero or ``none`` switches each off.
    hysteresis_model: str = param(
        "stack hysteresis: none, bouc_wen or prandtl_ishlinskii", choices=HYSTERESIS_MODELS
    )
    hysteresis_reference_pp: float = param(
        "peak-to-peak voltage at which the hysteretic stack keeps the free stroke d33*Vpp",
        "V",
        minimum=1e-3,
        maximum=1e4,
    )
    bouc_wen_alpha: float = param(
        "Bouc-Wen alpha: initial slope of the hysteretic voltage",
        minimum=0.0,
        maximum=1.0,
        exclusive_maximum=True,
    )
    bouc_wen_beta: float = param("Bouc-Wen beta (>= |gamma|)", "1/V", minimum=0.0, maximum=10.0)
    bouc_wen_gamma: float = param(
        "Bouc-Wen gamma (|gamma| <= beta)", "1/V", minimum=-10.0, maximum=10.0
    )
    pi_operator_count: int = param(
        "Prandtl-Ishlinskii: number of play operators", minimum=1, maximum=100
    )
    pi_threshold_max: float = param(
        "Prandtl-Ishlinskii: largest play threshold (thresholds evenly spaced)",
        "V",
        minimum=1e-3,
        maximum=1e4,
    )
    pi_hysteretic_fraction: float = param(
        "Prandtl-Ishlinskii: weight of the play operators (the rest is linear)",
        minimum=0.0,
        maximum=1.0,
        exclusive_maximum=True,
    )
    creep_per_decade: float = param(
        "logarithmic creep gamma_c: growth of a step's displacement per decade of time (0: off)",
        minimum=0.0,
        maximum=0.2,
    )
    creep_start_time: float = param(
        "creep reference time t_0: the displacement is nominal there",
        "s",
        minimum=1e-6,
        maximum=1e3,
    )
    creep_end_time: float = param(
        "creep modelled up to this time (one lag per decade)", "s", minimum=1e-6, maximum=1e8
    )
    output_piston_mass: float = param(
        "output piston mass m_o (0: the paper's massless stages)", "kg", minimum=0.0, maximum=10.0
    )
    load_mass: float = param(
        "external load mass moving with the output piston", "kg", minimum=0.0, maximum=1e3
    )
    load_stiffness: float = param(
        "external load spring at the output piston", "N/m", minimum=0.0, maximum=1e9
    )
    load_force: float = param(
        "constant external force on the output piston, + along the stroke",
        "N",
        minimum=-1e5,
        maximum=1e5,
    )
    fluid_bulk_modulus: float = param(
        "bulk modulus of the oil (0: rigid fluid)", "Pa", minimum=0.0, maximum=1e11
    )
    entrained_air_fraction: float = param(
        "volume fraction of entrained air in the oil",
        minimum=0.0,
        maximum=1.0,
        exclusive_maximum=True,
    )
    air_pressure: float = param(
        "absolute pressure of the entrained air (isothermal bulk modulus)",
        "Pa",
        minimum=1e2,
        maximum=1e9,
    )
    seal_coulomb_friction: float = param(
        "Coulomb (and static) friction of the output seal (0: off)", "N", minimum=0.0, maximum=1e4
    )
    seal_viscous_friction: float = param(
        "viscous friction of the output seal", "N*s/m", minimum=0.0, maximum=1e6
    )
    leakage_clearance: float = param(
        "radial clearance of the output piston for laminar leakage (0: off)",
        "m",
        minimum=0.0,
        maximum=1e-3,
    )
    leakage_length: float = param(
        "length of the leakage gap along the output piston", "m", minimum=1e-6, maximum=1.0
    )
    oil_viscosity: float = param(
        "dynamic viscosity of the oil in the leakage gap", "Pa*s", minimum=1e-6, maximum=1e4
    )
    drive_resistance: float = param(
        "amplifier output resistance (0: ideal voltage source)", "ohm", minimum=0.0, maximum=1e6
    )
    drive_current_limit: float = param(
        "amplifier current limit (0: unlimited)", "A", minimum=0.0, maximum=1e3
    )

    @classmethod
    def from_mapping(
        cls, values: Mapping[str, Any], prefix: str = f"{SECTION}."
    ) -> ActuatorParams:
        """Validate a mapping of the ``model`` keys; ``hydraulic_gain`` may be left out, and
        so may the non-ideal keys (they then take the values of ``config/actuator.yaml``).

        Raises :class:`~pfh_ros.config.ConfigError` naming the first bad key.
        """
        checked = check_mapping(
            MODEL_SPECS, values, prefix, optional=("hydraulic_gain", *NONIDEAL_SPECS)
        )
        left_out = [k for k in NONIDEAL_SPECS if k not in checked]
        if left_out:
            defaults = _default_model_section()
            checked.update({k: NONIDEAL_SPECS[k].check(defaults[k], prefix + k) for k in left_out})
        _check_nonideal(checked, prefix)
        from_diameters = (
            checked["input_piston_diameter"] / checked["output_piston_diameter"]
        ) ** 2
        given = checked.get("hydraulic_gain")
        if given is None:
            checked["hydraulic_gain"] = from_diameters
        elif abs(given - from_diameters) > HYDRAULIC_GAIN_TOLERANCE * from_diameters:
            raise ConfigError(
                prefix + "hydraulic_gain",
                f"{given!r} disagrees with the piston diameters, (d_1/d_2)^2 = "
                f"{from_diameters:.4f}: give one or make them agree to "
                f"{HYDRAULIC_GAIN_TOLERANCE:.1%}",
            )
        return cls(**checked)

    def replace(self, **changes: Any) -> ActuatorParams:
        """A copy with ``changes`` applied and validated as a whole.

        Changing a piston diameter without the gain re-derives the gain from the diameters.
        """
        values = dataclasses.asdict(self)
        if {
            "input_piston_diameter",
            "output_piston_diameter",
        } & changes.keys() and "hydraulic_gain" not in changes:
            del values["hydraulic_gain"]
        values.update(changes)
        return ActuatorParams.from_mapping(values)

    @property
    def transformer_ratio(self) -> float:
        """T_em = k_p * d33 (N/V): the force the stack generates per volt."""
        return self.psa_stiffness * self.d33

    @property
    def stage_gains(self) -> tuple[float, float, float]:
        """Displacement of each stage (PSA, APA, PHA) per metre of stack displacement."""
        return (1.0, self.flexure_gain, self.flexure_gain * self.hydraulic_gain)

    @property
    def effects(self) -> tuple[str, ...]:
        """The non-ideal effects switched on, by name (empty: the paper's linear model)."""
        on = {
            "hysteresis": self.hysteresis_model != "none",
            "creep": self.creep_per_decade > 0.0,
            "output_mass": self.output_piston_mass + self.load_mass > 0.0,
            "load": self.load_stiffness > 0.0 or self.load_force != 0.0,
            "fluid": self.fluid_bulk_modulus > 0.0,
            "friction": self.seal_coulomb_friction > 0.0 or self.seal_viscous_friction > 0.0,
            "leakage": self.leakage_clearance > 0.0,
            "drive": self.drive_resistance > 0.0 or self.drive_current_limit > 0.0,
        }
        return tuple(name for name, enabled in on.items() if enabled)


#: The model's parameters by name (derived from :class:`ActuatorParams`).
MODEL_SPECS = ActuatorParams.specs()
#: The non-ideal ones: the fields from ``hysteresis_model`` on.
NONIDEAL_SPECS = dict(list(MODEL_SPECS.items())[list(MODEL_SPECS).index("hysteresis_model") :])


def _default_model_section() -> Mapping[str, Any]:
    """The ``model`` mapping of the installed ``config/actuator.yaml``."""
    prefix = f"{SECTION}."
    defaults = package_parameters("actuator.yaml", ACTUATOR_NODE)
    model = {k[len(prefix) :]: v for k, v in defaults.items() if k.startswith(prefix)}
    if not set(NONIDEAL_SPECS) <= set(model):
        raise ConfigError(
            str(config_path("actuator.yaml")),
            "the default model section must give every non-ideal key",
        )
    return model


def _check_nonideal(values: Mapping[str, Any], prefix: str) -> None:
    """The conditions between non-ideal keys that no single range expresses."""
    if abs(values["bouc_wen_gamma"]) > values["bouc_wen_beta"]:
        raise ConfigError(
            prefix + "bouc_wen_gamma",
            f"{values['bouc_wen_gamma']!r} is out of range: must be within "
            f"+-bouc_wen_beta = +-{values['bouc_wen_beta']!r} 1/V",
        )
    if (
        values["hysteresis_model"] == "bouc_wen"
        and values["bouc_wen_beta"] + values["bouc_wen_gamma"] <= 0.0
    ):
        raise ConfigError(
            prefix + "bouc_wen_beta", "beta + gamma must be > 0 for the bouc_wen model"
        )
    if values["creep_end_time"] <= values["creep_start_time"]:
        raise ConfigError(
            prefix + "creep_end_time",
            f"{values['creep_end_time']!r} is out of range: must be > creep_start_time "
            f"= {values['creep_start_time']!r} s",
        )
    if values["leakage_clearance"] > 0.0 and values["fluid_bulk_modulus"] == 0.0:
        raise ConfigError(
            prefix + "fluid_bulk_modulus",
            "0.0 is out of range: must be > 0.0 Pa when leakage_clearance > 0 "
            "(the leak relaxes the chamber's pressure)",
        )
    two_body = values["fluid_bulk_modulus"] > 0.0
    if two_body and values["output_piston_mass"] + values["load_mass"] == 0.0:
        raise ConfigError(
            prefix + "output_piston_mass",
            "0.0 is out of range: must be > 0.0 kg (with load_mass) when fluid_bulk_modulus > 0 "
            "(the fluid's compliance separates the output piston from the stack)",
        )


def load_params(*paths: str | Path, node: str = ACTUATOR_NODE) -> ActuatorParams:
    """The ``model.*`` parameters that actuator parameter files give ``node``, read as rcl
    reads them (:func:`~pfh_ros.config.read_parameter_files`) over the defaults of
    ``config/actuator.yaml``, as the node takes several ``--params-file`` arguments.

    A file therefore gives only the keys it changes (``config/actuator_realistic.yaml`` turns
    on the non-ideal effects); an error names the file that gave the bad value.
    """
    given = node_parameters("actuator.yaml", paths, node)
    try:
        return ActuatorParams.from_mapping(given.under(f"{SECTION}."))
    except ConfigError as exc:
        raise given.located(exc) from None
