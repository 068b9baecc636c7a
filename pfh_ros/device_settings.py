"""actuator_node's settings and the one check of its parameters (pure, no rclpy import).

:class:`DeviceSettings` is the node's own schema (the ROS parameters beside ``model.*``,
``servo.*``, ``clock.*`` and ``lockstep.*``), its defaults in ``config/actuator.yaml``.
:func:`actuator_parameters` checks every parameter of the node as the node checks it, and
:func:`load_actuator_file` reads parameter files with it for the node and the tools.
:func:`check_discretisation` refuses a model that cannot be stepped at the node's rate.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pfh_ros.config import ACTUATOR_NODE, ConfigError, package_parameters, read_parameter_files
from pfh_ros.model.factory import make_model
from pfh_ros.model.names import HOLDS, STAGES
from pfh_ros.model.params import MODEL_SPECS, SECTION, ActuatorParams
from pfh_ros.model.protocol import Discrete
from pfh_ros.servo import SECTION as SERVO_SECTION
from pfh_ros.servo import SERVO_SPECS, ServoSettings
from pfh_ros.settings import Settings, param
from pfh_ros.simtime import CLOCK_SECTION, CLOCK_SPECS, LOCKSTEP_SECTION, LOCKSTEP_SPECS

TIMEOUT_ACTIONS: tuple[str, ...] = ("hold", "zero")


@dataclass(frozen=True)
class DeviceSettings(Settings):
    """actuator_node's own settings (the ROS parameters beside ``model.*`` and ``servo.*``),
    validated. Build with :meth:`from_mapping`; change with :meth:`replace`, which validates
    the whole again."""

    rate_hz: float = param(
        "loop and publishing rate; the model steps 1/rate_hz each sample",
        "Hz",
        minimum=1.0,
        maximum=100000.0,
    )
    realtime_priority: int = param(
        "SCHED_FIFO priority of the loop thread where the system grants it; 0 = the normal "
        "scheduler",
        minimum=0,
        maximum=99,
    )
    v_min: float = param(
        "lowest voltage the drive applies; commands below are clamped",
        "V",
        minimum=-1000.0,
        maximum=1000.0,
    )
    v_max: float = param(
        "highest voltage the drive applies; commands above are clamped (must be above v_min)",
        "V",
        minimum=-1000.0,
        maximum=1000.0,
    )
    slew_rate_limit: float = param(
        "largest rate of change of the applied voltage; 0 = no limit",
        "V/s",
        minimum=0.0,
        maximum=1.0e9,
    )
    command_timeout: float = param(
        "watchdog: time without a valid command after which timeout_action applies; "
        "0 = no watchdog",
        "s",
        minimum=0.0,
        maximum=3600.0,
    )
    timeout_action: str = param(
        "what the watchdog does: hold the last command, or drive to 0 V",
        choices=TIMEOUT_ACTIONS,
    )
    hold: str = param(
        "input hold over a step: zoh holds each sample; foh ramps from the previous applied "
        "voltage over one step",
        choices=HOLDS,
    )
    joint_prefix: str = param("prepended to the joint names psa, apa, pha")
    hardware_id: str = param("hardware_id of the diagnostics status")
    noise_psa: float = param(
        "standard deviation of the noise added to the published PSA position; 0 = none",
        "m",
        minimum=0.0,
        maximum=1.0,
    )
    noise_apa: float = param(
        "standard deviation of the noise added to the published APA position; 0 = none",
        "m",
        minimum=0.0,
        maximum=1.0,
    )
    noise_pha: float = param(
        "standard deviation of the noise added to the published PHA position; 0 = none",
        "m",
        minimum=0.0,
        maximum=1.0,
    )
    noise_seed: int = param(
        "seed of the noise generator (the same seed gives the same noise)",
        minimum=0,
        maximum=2**31 - 1,
    )
    autostart: bool = param(
        "configure and activate at start (as an unmanaged node); false: stay unconfigured "
        "until ros2 lifecycle set configure"
    )

    def check(self, prefix: str = "") -> None:
        """v_max above v_min."""
        if not self.v_min < self.v_max:
            raise ConfigError(
                prefix + "v_max",
                f"{self.v_max!r} is out of range: must be above v_min = {self.v_min!r} V",
            )

    @property
    def period(self) -> float:
        """The step, 1/rate_hz (s)."""
        return 1.0 / self.rate_hz

    @property
    def joint_names(self) -> list[str]:
        """The published joint names: ``joint_prefix`` + psa, apa, pha."""
        return [self.joint_prefix + stage for stage in STAGES]

    @property
    def noise(self) -> tuple[float, float, float]:
        """Noise standard deviation per stage (m)."""
        return (self.noise_psa, self.noise_apa, self.noise_pha)


#: actuator_node's own parameters, by name (derived from :class:`DeviceSettings`).
DEVICE_SPECS = DeviceSettings.specs()


#: How far outside the unit circle an eigenvalue of the discretised model may lie and still
#: count as stable: the rounding of an undamped mode (|lambda| = 1 exactly).
STABILITY_TOLERANCE = 1e-9


def check_discretisation(discrete: Discrete) -> None:
    """Refuse a discretised model (of either kind) that cannot be stepped: matrices that are
    not finite, or a transition matrix with an eigenvalue outside the unit circle (the state
    would grow without bound). ConfigError naming the model, so a caller keeps the old one.

    Both come from the model's :class:`~pfh_ros.model.protocol.Discrete`: ``matrices`` and
    ``transition``.
    """
    transition = discrete.transition
    if not all(np.all(np.isfinite(m)) for m in discrete.matrices):
        raise ConfigError(
            SECTION,
            "these values make the discretised model overflow (not finite): the model is not "
            "changed",
        )
    radius = float(np.max(np.abs(np.linalg.eigvals(transition))))
    if not radius <= 1.0 + STABILITY_TOLERANCE:
        raise ConfigError(
            SECTION,
            f"these values make the discretised model unstable (spectral radius {radius:.6g} "
            "> 1): the model is not changed",
        )


def actuator_parameters(values: Mapping[str, Any]) -> tuple[ActuatorParams, DeviceSettings]:
    """actuator_node's parameters from flat names (``model.<key>``, ``servo.<key>`` and the
    settings of :data:`DEVICE_SPECS`) over the defaults of ``config/actuator.yaml``, validated
    as the node validates them: an unknown name, a bad value or a model that cannot be stepped
    is a ConfigError naming it. The one check of a parameter file for the node and the tools
    (the servo's settings are checked here, read by :func:`~pfh_ros.servo.load_servo_settings`)."""
    servo = f"{SERVO_SECTION}."
    known = (
        {f"{SECTION}.{k}" for k in MODEL_SPECS}
        | {servo + k for k in SERVO_SPECS}
        | set(DEVICE_SPECS)
        | {f"{CLOCK_SECTION}.{k}" for k in CLOCK_SPECS}
        | {f"{LOCKSTEP_SECTION}.{k}" for k in LOCKSTEP_SPECS}
    )
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(
            unknown[0],
            f"unknown parameter; known: {SECTION}.<key> for {', '.join(MODEL_SPECS)}, "
            f"{servo}<key> for {', '.join(SERVO_SPECS)}, and {', '.join(DEVICE_SPECS)}",
        )
    merged = {**package_parameters("actuator.yaml", ACTUATOR_NODE), **values}
    prefix = f"{SECTION}."
    params = ActuatorParams.from_mapping(
        {k[len(prefix) :]: v for k, v in merged.items() if k.startswith(prefix)}
    )
    settings = DeviceSettings.from_mapping({k: v for k, v in merged.items() if k in DEVICE_SPECS})
    ServoSettings.from_mapping(
        {k[len(servo) :]: v for k, v in merged.items() if k.startswith(servo)}, servo
    )
    check_discretisation(make_model(params).discretise(settings.period, settings.hold))
    return params, settings


def load_actuator_file(
    *paths: str | Path, node: str = ACTUATOR_NODE
) -> tuple[ActuatorParams, DeviceSettings]:
    """Actuator parameter files (the ``--params-file`` arguments of actuator_node, the
    ``--params`` of pfh-sim and pfh-fit) read as rcl reads them for ``node``
    (:func:`~pfh_ros.config.read_parameter_files`), over the defaults of
    ``config/actuator.yaml``, and checked by :func:`actuator_parameters`. No file or an empty
    one gives the defaults; an error names the file that gave the key."""
    given = read_parameter_files(paths, node)
    try:
        return actuator_parameters(given.values)
    except ConfigError as exc:
        raise given.located(exc) from None


def proposed(
    params: ActuatorParams,
    settings: DeviceSettings,
    servo: ServoSettings,
    changes: Mapping[str, Any],
) -> tuple[ActuatorParams | None, DeviceSettings | None, ServoSettings | None]:
    """The model parameters and settings that the parameter ``changes`` (flat names as
    actuator_node declares them) would make of the current ones, validated by
    :func:`actuator_parameters` as a start would be (ConfigError naming the parameter if not,
    or saying that the model could not be stepped); None for a part they leave alone. Names
    of other sections (``clock.*``) are not looked at."""
    model_prefix, servo_prefix = f"{SECTION}.", f"{SERVO_SECTION}."
    current = {
        **{model_prefix + k: v for k, v in params.as_dict().items()},
        **dataclasses.asdict(settings),
    }
    servo_changes = {
        name[len(servo_prefix) :]: value
        for name, value in changes.items()
        if name.startswith(servo_prefix) and name[len(servo_prefix) :] in SERVO_SPECS
    }
    new_servo = servo.replace(**servo_changes) if servo_changes else None
    ours = {name: value for name, value in changes.items() if name in current}
    if not ours:
        return None, None, new_servo
    new_params, new_settings = actuator_parameters({**current, **ours})
    model_changed = any(name.startswith(model_prefix) for name in ours)
    device_changed = any(not name.startswith(model_prefix) for name in ours)
    return (
        new_params if model_changed else None,
        new_settings if device_changed else None,
        new_servo,
    )
