"""The actuator as a device: what actuator_node does, without ROS (no rclpy import here).

:class:`Device` wraps the stepper (a :class:`~pfh_ros.model.protocol.Stepper`) of the model
that :func:`~pfh_ros.model.factory.make_model` chooses with what a real drive adds around its
physics: command validation (NaN and inf refused, the last valid command kept), clamping to
``[v_min, v_max]``, a slew-rate limit, a command watchdog, enable/disable and reset. It locks
simulated time to a clock: every call to :meth:`Device.tick` with the clock's time steps the
model to exactly that instant (to one step), so a late wake-up steps through the samples it
missed instead of stretching time. Counters and :func:`diagnose` give the
diagnostics and their OK/WARN/ERROR rules.

Times are integer nanoseconds on the caller's clock; everything else is SI.
The node's settings are :class:`DeviceSettings`; their defaults live in ``config/actuator.yaml``.
"""

from __future__ import annotations

import dataclasses
import math
import random
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from pfh_ros.config import ACTUATOR_NODE, ConfigError, package_parameters, read_parameter_files
from pfh_ros.model.factory import make_model
from pfh_ros.model.names import HOLDS, STAGES
from pfh_ros.model.params import MODEL_SPECS, SECTION, ActuatorParams
from pfh_ros.model.protocol import Discrete
from pfh_ros.servo import SECTION as SERVO_SECTION
from pfh_ros.servo import SERVO_SPECS, ServoController, ServoSettings
from pfh_ros.settings import Settings, param
from pfh_ros.trajectory import TrajectoryError, TrajectoryPoint

TIMEOUT_ACTIONS: tuple[str, ...] = ("hold", "zero")

#: The settings that change the discretisation (the others act on the command path or output).
_DISCRETISATION = ("rate_hz", "hold")
_NOISE = ("noise_psa", "noise_apa", "noise_pha", "noise_seed")

#: A forward jump of the clock larger than this many seconds, or any backward jump beyond one
#: step, is not caught up: the time lock starts again from the new instant (counted).
MAX_CATCH_UP = 1.0
#: A late wake-up publishes the samples of this many seconds before it that it stepped
#: through (late, but the stream stays complete); older ones are missed.
LATE_WINDOW = 0.05

#: Diagnostics levels, the values of diagnostic_msgs/DiagnosticStatus.
OK, WARN, ERROR = 0, 1, 2
#: ERROR when more than this fraction of the samples due in a diagnostics window went unpublished.
ERROR_MISSED_FRACTION = 0.1
#: WARN when more than this fraction of them were published late (after the next was due).
WARN_LATE_FRACTION = 0.01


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


class Sample(NamedTuple):
    """One published sample: the state at ``stamp_ns`` (simulated instant on the clock).

    ``position`` (m, noise included), ``velocity`` (m/s) and ``effort`` (N) per stage in the
    order of :data:`~pfh_ros.model.names.STAGES`; ``voltage`` is the applied voltage (V),
    ``current`` the drive current over the last step, C*dV/dt + T_em*dx_p/dt (A)."""

    stamp_ns: int
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    effort: tuple[float, float, float]
    voltage: float
    current: float
    reference: tuple[float, float] | None = None


@dataclass
class Counters:
    """Cumulative counts since start; :func:`diagnose` compares two of them."""

    samples_due: int = 0
    published: int = 0
    late_cycles: int = 0
    late_samples: int = 0
    missed_samples: int = 0
    worst_lateness_ns: int = 0
    commands: int = 0
    clamped_commands: int = 0
    refused_commands: int = 0
    watchdog_trips: int = 0
    clock_jumps: int = 0
    withheld_samples: int = 0
    position_commands: int = 0
    clamped_targets: int = 0
    refused_targets: int = 0
    refused_in_servo: int = 0
    servo_saturations: int = 0


@dataclass(frozen=True)
class Status:
    """A snapshot of the device for the diagnostics."""

    now_ns: int
    counters: Counters
    rate_hz: float
    enabled: bool
    watchdog_enabled: bool
    watchdog_tripped: bool
    command_age: float | None
    target_voltage: float
    applied_voltage: float
    model_fault: bool = False
    servo: bool = False
    servo_stage: str = ""
    servo_target: float = math.nan
    servo_error: float = math.nan


class Device:
    """The simulated actuator with its drive electronics; see the module docstring.

    Not thread-safe: a caller that uses it from several threads holds a lock around each call.
    """

    def __init__(
        self,
        params: ActuatorParams,
        settings: DeviceSettings,
        servo: ServoSettings | None = None,
    ):
        self.params = params
        self.settings = settings
        self.servo_settings = servo
        self._servo: ServoController | None = None
        self._servo_origin_ns = 0
        self.counters = Counters()
        self.enabled = True
        self._command: float = 0.0
        self._command_ns: int | None = None
        self._tripped = False
        self._anchor_ns: int | None = None
        self._anchor_step = 0
        self._step = 0
        self._period_ns = 1e9 / settings.rate_hz
        self._model = make_model(params)
        discrete = self._model.discretise(settings.period, settings.hold)
        check_discretisation(discrete)
        self._stepper = discrete.stepper()
        self._noisy = any(settings.noise)
        self._rng = random.Random(settings.noise_seed)
        #: The model's state stopped being finite: no sample is published until a reset.
        self.model_fault = False

    # -- commands and modes -------------------------------------------------------------------

    def command(self, voltage: float, now_ns: int) -> str:
        """Take a voltage command (V) received at ``now_ns``.

        Returns ``"accepted"``, ``"clamped"`` (outside [v_min, v_max]: it applies clamped),
        ``"refused"`` (NaN or inf: ignored, the last valid command stays) or, in servo mode,
        ``"refused_in_servo"`` (ignored); each is counted.
        """
        voltage = float(voltage)
        if self._servo is not None:
            self.counters.refused_in_servo += 1
            return "refused_in_servo"
        if not math.isfinite(voltage):
            self.counters.refused_commands += 1
            return "refused"
        self.counters.commands += 1
        self._command = voltage
        self._command_ns = now_ns
        self._tripped = False
        if not self.settings.v_min <= voltage <= self.settings.v_max:
            self.counters.clamped_commands += 1
            return "clamped"
        return "accepted"

    def set_enabled(self, enabled: bool) -> None:
        """Disable (the applied voltage drops to 0 V at once and stays there) or enable the
        drive (it follows the last valid command again, through the slew limit; in servo mode
        the servo starts again, bumplessly, holding where the stage is)."""
        if enabled and not self.enabled and self._servo is not None:
            self.enabled = True
            self._start_servo()
        self.enabled = bool(enabled)

    # -- servo mode -----------------------------------------------------------------------------

    @property
    def servo_on(self) -> bool:
        """Whether the servo drives the stage (else the voltage command does)."""
        return self._servo is not None

    def set_servo(self, on: bool) -> None:
        """Servo mode on (the servo takes over bumplessly, holding the present position) or off
        (the voltage applied now becomes the command: the stage stays where it is)."""
        if on and self.servo_settings is None:
            raise ValueError("servo: no servo settings given to the device")
        if on and self._servo is None:
            self._start_servo()
        elif not on and self._servo is not None:
            self.counters.servo_saturations += self._servo.servo.saturations
            self._servo = None
            self._command = self._stepper.voltage

    def _start_servo(self) -> None:
        s = self.settings
        if self._servo is not None:
            self.counters.servo_saturations += self._servo.servo.saturations
        self._servo = ServoController(
            self.servo_settings, self.params, s.period, s.v_min, s.v_max, s.slew_rate_limit
        )
        self._servo_origin_ns = 0 if self._anchor_ns is None else self._stamp(self._step)
        self._servo.start(self._measured(), self._stepper.voltage, 0.0)

    def _seconds(self, stamp_ns: int) -> float:
        """A clock instant on the servo's time base (s since it started)."""
        return (stamp_ns - self._servo_origin_ns) / 1e9

    def _measured(self) -> float:
        """The servoed stage's position as its sensor reads it (m, noise included)."""
        index = self.servo_settings.stage_index
        position = self._stepper.stage_values()[0][index]
        sigma = self.settings.noise[index]
        return position + self._rng.gauss(0.0, sigma) if sigma > 0 else position

    def _servo_fresh(self, now_ns: int) -> None:
        self._command_ns = now_ns
        self._tripped = False

    def position_command(self, position: float, now_ns: int) -> str:
        """A target position (m) for the servoed stage, received at ``now_ns``: ``accepted``,
        ``clamped`` (beyond the reachable stroke), ``refused`` (not finite) or ``not_servo``
        (servo mode off); each is counted."""
        if self._servo is None:
            self.counters.refused_targets += 1
            return "not_servo"
        outcome = self._servo.set_target(float(position))
        self._count(outcome)
        if outcome != "refused":
            self._servo_fresh(now_ns)
        return outcome

    def trajectory(self, points: list[TrajectoryPoint], start_ns: int | None, now_ns: int) -> str:
        """A trajectory for the servoed stage (times from ``start_ns``, None = now), replacing
        the present reference from where it is: ``accepted``, ``clamped`` (a point beyond the
        stroke), ``refused`` (TrajectoryError: not followable) or ``not_servo``."""
        if self._servo is None:
            self.counters.refused_targets += 1
            return "not_servo"
        start = None if start_ns is None else self._seconds(start_ns)
        try:
            outcome = self._servo.set_trajectory(start, points)
        except TrajectoryError:
            outcome = "refused"
            self._servo.refused_targets += 1
        self._count(outcome)
        if outcome != "refused":
            self._servo_fresh(now_ns)
        return outcome

    def refuse_target(self) -> None:
        """Count a position command refused before it reached the servo (e.g. an unknown
        joint name)."""
        self.counters.refused_targets += 1

    def _count(self, outcome: str) -> None:
        c = self.counters
        if outcome == "refused":
            c.refused_targets += 1
        else:
            c.position_commands += 1
            if outcome == "clamped":
                c.clamped_targets += 1

    def reset(self) -> None:
        """The model back to rest: state zero, applied voltage and command 0 V (this also
        clears a model fault; in servo mode the servo starts again there)."""
        self._stepper.reset()
        self._command = 0.0
        self.model_fault = False
        if self._servo is not None:
            self._start_servo()

    def reconfigure(
        self,
        params: ActuatorParams | None = None,
        settings: DeviceSettings | None = None,
        servo: ServoSettings | None = None,
    ) -> None:
        """Swap in new (validated) model parameters and/or settings without a jump of the
        state: the model is discretised again and continues from where it is. A change of the
        model's structure (a non-ideal effect switched on or off) starts it at rest under the
        applied voltage instead. A new rate restarts the time lock from the current simulated
        instant. In servo mode the servo starts again, bumplessly, with the new values.

        Raises ConfigError, changing nothing, if the new model cannot be stepped (see
        :func:`check_discretisation`)."""
        old = self.settings
        new = settings if settings is not None else old
        discrete = None
        restructured = False
        if params is not None or any(getattr(old, k) != getattr(new, k) for k in _DISCRETISATION):
            model = make_model(params) if params is not None else self._model
            discrete = model.discretise(new.period, new.hold)
            check_discretisation(discrete)
            restructured = type(model) is not type(self._model)
            self._model = model
        if params is not None:
            self.params = params
        self.settings = new
        if restructured or (discrete is not None and self.model_fault):
            self._restart_at_rest()
            self.model_fault = False
        elif discrete is not None:
            self._stepper.rebind(discrete)
        self._noisy = any(self.settings.noise)
        if old.rate_hz != self.settings.rate_hz:
            if self._anchor_ns is not None:
                self._anchor_ns, self._anchor_step = self._stamp(self._step), self._step
            self._period_ns = 1e9 / self.settings.rate_hz
        if any(getattr(old, k) != getattr(self.settings, k) for k in _NOISE):
            self._rng = random.Random(self.settings.noise_seed)
        if servo is not None:
            self.servo_settings = servo
        if self._servo is not None and (params or settings or servo):
            self._start_servo()

    def _restart_at_rest(self) -> None:
        """A stepper of the current model at rest under the applied voltage."""
        discrete = self._model.discretise(self.settings.period, self.settings.hold)
        self._stepper = discrete.stepper(voltage=self._stepper.voltage)

    # -- the time lock --------------------------------------------------------------------------

    def _stamp(self, step: int) -> int:
        """The clock instant of sample ``step`` (ns)."""
        return self._anchor_ns + round((step - self._anchor_step) * self._period_ns)

    def _due(self, now_ns: int) -> int:
        """The latest sample whose instant has come at ``now_ns``."""
        step = self._anchor_step + int((now_ns - self._anchor_ns) // self._period_ns)
        if self._stamp(step + 1) <= now_ns:
            return step + 1
        if self._stamp(step) > now_ns:
            return step - 1
        return step

    def next_deadline_ns(self) -> int | None:
        """When the next sample is due (ns on the clock); None before the first tick."""
        return None if self._anchor_ns is None else self._stamp(self._step + 1)

    @property
    def simulated_ns(self) -> int | None:
        """The simulated instant of the model's state (ns on the clock); None before the first
        tick."""
        return None if self._anchor_ns is None else self._stamp(self._step)

    def tick(self, now_ns: int, every: bool = False) -> list[Sample]:
        """Step the model to ``now_ns`` and return the samples to publish, oldest first: none
        if no sample has come due since the last tick.

        The first tick starts the time lock and returns the state at rest at that instant.
        A late wake-up steps every sample that came due, the commands taken for it acting from
        the first, and returns those of the last :data:`LATE_WINDOW` seconds: a complete
        stream, late. Older ones count as missed. With ``every`` (a simulated clock that moves
        in coarse steps) all are returned and nothing counts as late.
        """
        if self._anchor_ns is None:
            self._anchor_ns, self._anchor_step = now_ns, self._step
            self._servo_origin_ns = now_ns
            if self._command_ns is None:
                self._command_ns = now_ns
            self.counters.samples_due += 1
            return self._finite([self._sample()])
        due = self._due(now_ns)
        behind = due - self._step
        if behind > MAX_CATCH_UP * self.settings.rate_hz or behind < -1:
            self.counters.clock_jumps += 1
            self._anchor_ns, self._anchor_step = now_ns - round(self._period_ns), self._step
            behind = 1
        if behind < 1:
            return []
        c = self.counters
        c.samples_due += behind
        publish = behind
        if not every:
            c.worst_lateness_ns = max(c.worst_lateness_ns, now_ns - self._stamp(self._step + 1))
            if behind > 1:
                publish = min(behind, max(1, int(LATE_WINDOW * self.settings.rate_hz)))
                c.late_cycles += 1
                c.late_samples += publish - 1
                c.missed_samples += behind - publish
        if behind > publish:
            self._step += behind - publish
            self._watchdog(self._stamp(self._step))
            self._advance(behind - publish)
        samples = []
        for _ in range(publish):
            self._step += 1
            self._watchdog(self._stamp(self._step))
            self._advance(1)
            samples.append(self._sample())
        return self._finite(samples)

    def _finite(self, samples: list[Sample]) -> list[Sample]:
        """``samples`` if the model's state is finite; else none (counted as withheld, and a
        model fault until :meth:`reset`): a NaN or inf is never published."""
        last = samples[-1]
        if not self.model_fault and math.isfinite(
            sum(last.position) + sum(last.velocity) + last.current
        ):
            return samples
        self.model_fault = True
        self.counters.withheld_samples += len(samples)
        self.counters.published -= len(samples)
        return []

    def _watchdog(self, now_ns: int) -> None:
        """Trip the watchdog once no valid command has come for ``command_timeout``."""
        timeout = self.settings.command_timeout
        if timeout > 0 and not self._tripped and (now_ns - self._command_ns) > timeout * 1e9:
            self._tripped = True
            self.counters.watchdog_trips += 1

    def _target(self) -> float:
        """The voltage the drive is heading for: the clamped command, or 0 V by the watchdog."""
        if self._tripped and self.settings.timeout_action == "zero":
            return 0.0
        return min(max(self._command, self.settings.v_min), self.settings.v_max)

    def _advance(self, count: int) -> None:
        """Step ``count`` samples, the applied voltage moving to the target through the limits
        (in servo mode the servo's output, one sample at a time)."""
        if not self.enabled:
            self._stepper.step(0.0, count)
            return
        if self._servo is not None and not (
            self._tripped and self.settings.timeout_action == "zero"
        ):
            first = self._step - count + 1
            for i in range(count):
                ahead = self._seconds(self._stamp(first + i))
                position = self._measured()
                # a model whose state is no longer finite (a fault) keeps the applied voltage
                self._stepper.step(
                    self._servo.step(position, ahead)
                    if math.isfinite(position)
                    else self._stepper.voltage
                )
            return
        target = self._target()
        limit = self.settings.slew_rate_limit
        if limit == 0.0 or self._stepper.voltage == target:
            self._stepper.step(target, count)
            return
        per_step = limit / self.settings.rate_hz
        for i in range(count):
            applied = self._stepper.voltage
            if abs(target - applied) <= per_step:
                self._stepper.step(target, count - i)
                return
            self._stepper.step(applied + math.copysign(per_step, target - applied))

    # -- outputs --------------------------------------------------------------------------------

    def _sample(self) -> Sample:
        self.counters.published += 1
        stepper = self._stepper
        position, velocity, effort = stepper.stage_values()
        if self._noisy:
            position = tuple(
                x + self._rng.gauss(0.0, s) if s > 0 else x
                for x, s in zip(position, self.settings.noise, strict=True)
            )
        servo = self._servo
        reference = None if servo is None else servo.reference[:2]
        return Sample(
            self._stamp(self._step),
            position,
            velocity,
            effort,
            stepper.voltage,
            stepper.current,
            reference,
        )

    def status(self, now_ns: int) -> Status:
        """A snapshot for the diagnostics at ``now_ns``."""
        if self._anchor_ns is not None:
            self._watchdog(now_ns)
        age = (
            None
            if self._command_ns is None or self.counters.commands == 0
            else (now_ns - self._command_ns) / 1e9
        )
        return Status(
            now_ns=now_ns,
            counters=dataclasses.replace(self.counters),
            rate_hz=self.settings.rate_hz,
            enabled=self.enabled,
            watchdog_enabled=self.settings.command_timeout > 0,
            watchdog_tripped=self._tripped,
            command_age=age,
            target_voltage=min(max(self._command, self.settings.v_min), self.settings.v_max),
            applied_voltage=self._stepper.voltage,
            model_fault=self.model_fault,
            **self._servo_status(),
        )

    def _servo_status(self) -> dict[str, Any]:
        servo = self._servo
        if servo is None:
            return {}
        self.counters.servo_saturations += servo.servo.saturations
        servo.servo.saturations = 0
        target = servo.profile.target if servo.trajectory is None else servo.reference.position
        return dict(
            servo=True,
            servo_stage=servo.settings.stage,
            servo_target=target,
            servo_error=servo.error,
        )


def diagnose(status: Status, previous: Status | None) -> tuple[int, str, list[tuple[str, str]]]:
    """The diagnostics of a window (from ``previous`` to ``status``, or since start):
    ``(level, message, [(key, value), ...])`` with ``level`` one of OK, WARN, ERROR.

    Rules, over the window:

    - ERROR: the model's state is not finite (its samples withheld); the watchdog has
      tripped; or more than :data:`ERROR_MISSED_FRACTION` of the
      samples due were not published.
    - WARN: any sample missed; more than :data:`WARN_LATE_FRACTION` of them published late;
      a command refused (NaN/inf) or clamped; a clock jump; the drive disabled.
    - OK otherwise.
    """
    now, before = status.counters, previous.counters if previous is not None else Counters()
    window = {
        f.name: getattr(now, f.name) - getattr(before, f.name)
        for f in dataclasses.fields(Counters)
    }
    seconds = (status.now_ns - previous.now_ns) / 1e9 if previous is not None else 0.0
    achieved = window["published"] / seconds if seconds > 0 else 0.0
    errors, warnings = [], []
    if status.model_fault:
        errors.append(
            f"model state not finite: {now.withheld_samples} samples withheld; call ~/reset"
        )
    if status.watchdog_tripped:
        since = "since start" if status.command_age is None else f"for {status.command_age:.3f} s"
        errors.append(f"watchdog: no valid command {since}")
    if window["missed_samples"] > ERROR_MISSED_FRACTION * window["samples_due"]:
        errors.append(f"{window['missed_samples']} of {window['samples_due']} samples missed")
    elif window["missed_samples"]:
        warnings.append(f"{window['missed_samples']} of {window['samples_due']} samples missed")
    if window["late_samples"] > WARN_LATE_FRACTION * window["samples_due"]:
        warnings.append(f"{window['late_samples']} of {window['samples_due']} samples late")
    if window["refused_commands"]:
        warnings.append(f"{window['refused_commands']} commands refused (not finite)")
    if window["clamped_commands"]:
        warnings.append(f"{window['clamped_commands']} commands clamped")
    if window["clock_jumps"]:
        warnings.append(f"clock jumped {window['clock_jumps']} times")
    if not status.enabled:
        warnings.append("drive disabled")
    if window["refused_in_servo"]:
        warnings.append(f"{window['refused_in_servo']} voltage commands refused in servo mode")
    if window["refused_targets"]:
        warnings.append(f"{window['refused_targets']} position targets refused")
    if window["clamped_targets"]:
        warnings.append(f"{window['clamped_targets']} position targets clamped to the stroke")
    level = ERROR if errors else WARN if warnings else OK
    message = "; ".join(errors + warnings) or f"running at {achieved:.1f} Hz"
    c = now
    values = [
        ("rate_hz", f"{status.rate_hz:g}"),
        ("achieved_rate_hz", f"{achieved:.2f}"),
        ("samples_published", str(c.published)),
        ("late_cycles", str(c.late_cycles)),
        ("late_samples", str(c.late_samples)),
        ("missed_samples", str(c.missed_samples)),
        ("missed_samples_window", str(window["missed_samples"])),
        ("worst_lateness_s", f"{c.worst_lateness_ns / 1e9:.6f}"),
        ("command_age_s", "none" if status.command_age is None else f"{status.command_age:.3f}"),
        ("commands", str(c.commands)),
        ("clamped_commands", str(c.clamped_commands)),
        ("refused_commands", str(c.refused_commands)),
        (
            "watchdog",
            "off"
            if not status.watchdog_enabled
            else "tripped"
            if status.watchdog_tripped
            else "ok",
        ),
        ("watchdog_trips", str(c.watchdog_trips)),
        ("clock_jumps", str(c.clock_jumps)),
        ("withheld_samples", str(c.withheld_samples)),
        ("enabled", str(status.enabled).lower()),
        ("target_voltage_v", f"{status.target_voltage:.6g}"),
        ("applied_voltage_v", f"{status.applied_voltage:.6g}"),
        ("mode", f"servo ({status.servo_stage})" if status.servo else "open loop"),
        ("servo_target_m", f"{status.servo_target:.9g}" if status.servo else "none"),
        ("servo_error_m", f"{status.servo_error:.6g}" if status.servo else "none"),
        ("servo_saturations", str(c.servo_saturations)),
        ("position_commands", str(c.position_commands)),
        ("clamped_targets", str(c.clamped_targets)),
        ("refused_targets", str(c.refused_targets)),
        ("refused_in_servo", str(c.refused_in_servo)),
    ]
    return level, message, values
