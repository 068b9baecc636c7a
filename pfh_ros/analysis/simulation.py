"""An offline run of the actuator: a drive through the model, into Table 3 and loop widths.

What ``pfh-sim`` computes, without its command line (which only parses, calls
:func:`simulate` and writes the table, CSV, JSON and figures). :func:`simulate` samples a
:class:`~pfh_ros.waveform.shapes.Waveform` (the voltage at the drive's input, V) at ``rate``,
runs it through the model the parameters call for
(:func:`~pfh_ros.model.factory.make_model`), starting at rest under the first sample as after
a long hold (no switch-on ringing), and summarises it: the paper's Table 3
(:func:`~pfh_ros.analysis.summary.table3`), the effects switched on and, for a periodic drive
of at least one full cycle, the hysteresis loop width of each stage over the last cycle
(:func:`~pfh_ros.analysis.summary.hysteresis_width`, against the voltage at the stack).

:func:`simulate_servo` is ``pfh-sim --servo``: the servo of :mod:`pfh_ros.servo` on the same
model following a position waveform (m), summarised as its tracking
(:func:`~pfh_ros.analysis.tracking.tracking`).

The run's settings are :class:`SimSettings`; their defaults live in ``config/sim.yaml``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from pfh_ros.analysis.summary import hysteresis_width, table3
from pfh_ros.analysis.tracking import tracking
from pfh_ros.config import ConfigError
from pfh_ros.device_settings import DeviceSettings, check_discretisation
from pfh_ros.model.factory import make_model
from pfh_ros.model.linear import ActuatorModel
from pfh_ros.model.names import HOLDS, STAGES
from pfh_ros.model.params import ActuatorParams
from pfh_ros.model.protocol import Model, StageSignals, Trajectory
from pfh_ros.servo import ServoRun, ServoSettings
from pfh_ros.servo import simulate as servo_run
from pfh_ros.settings import Settings, param
from pfh_ros.waveform.shapes import Waveform


@dataclass(frozen=True)
class SimSettings(Settings):
    """pfh-sim's run: what it simulates when no option says otherwise (``config/sim.yaml``)."""

    FILE: ClassVar[str] = "sim.yaml"

    duration: float = param("simulated time", "s", minimum=0.0, exclusive_minimum=True)
    rate: float = param(
        "simulation rate, the step being 1/rate",
        "Hz",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=1e8,
    )
    discretisation: str = param("input hold between samples", choices=HOLDS)
    servo_position_pp: float = param(
        "--servo: peak-to-peak of the position waveform of the servoed stage", "m", minimum=0.0
    )
    servo_position_offset: float = param(
        "--servo: offset (mean) of the position waveform of the servoed stage", "m"
    )


#: The same by name (derived from :class:`SimSettings`).
SIM_SPECS = SimSettings.specs()

#: The most samples one run may have (duration * rate): a run holds about 120 bytes a sample
#: (measured: 1e6 samples peak at 220 MB), so this bounds it near 600 MB; longer runs are
#: refused before anything is allocated.
MAX_SAMPLES = 5_000_000


@dataclass(frozen=True)
class Simulation:
    """The result of :func:`simulate`.

    ``time`` holds the sample instants (s), ``trajectory`` the model's run (command, stack
    voltage, per-stage signals), ``summary`` the Table 3 dictionary with ``effects`` and, where
    the drive has a full last cycle, ``loop_width`` (fraction of each stage's stroke, by
    stage name). ``last_cycle`` masks the samples of the last full cycle, or is None when
    the drive has none.
    """

    params: ActuatorParams
    drive: Waveform
    model: Model
    time: np.ndarray
    trajectory: Trajectory
    summary: dict[str, Any]
    last_cycle: np.ndarray | None

    @property
    def voltage(self) -> np.ndarray:
        """The drive voltage at each sample (V)."""
        return self.trajectory.voltage

    @property
    def stack_voltage(self) -> np.ndarray:
        """The voltage at the stack at each sample (V), after the drive electronics."""
        return self.trajectory.stack_voltage

    @property
    def stages(self) -> StageSignals:
        """Per-stage position, velocity and force at each sample, shape ``(N, 3)``."""
        return self.trajectory.stages


def model_label(params: ActuatorParams) -> str:
    """A short name of the model the parameters call for: its effects, or the paper's."""
    return ", ".join(params.effects) if params.effects else "paper's model"


def sample_times(duration: float, rate: float) -> np.ndarray:
    """The sample instants (s) of a run of ``duration`` seconds at ``rate`` (Hz).

    Raises :class:`~pfh_ros.config.ConfigError` naming ``duration`` when the run has fewer
    than two samples or more than :data:`MAX_SAMPLES`.
    """
    samples = round(duration * rate)
    if samples > MAX_SAMPLES:
        raise ConfigError(
            "duration",
            f"{duration!r} s at {rate!r} Hz is {samples} samples, more than the "
            f"{MAX_SAMPLES} one run may hold (MAX_SAMPLES): shorten it or lower the rate",
        )
    if samples < 2:
        raise ConfigError("duration", f"{duration!r} s at {rate!r} Hz gives fewer than 2 samples")
    return np.arange(samples) / rate


def simulate(
    params: ActuatorParams, drive: Waveform, duration: float, rate: float, hold: str = "zoh"
) -> Simulation:
    """Run ``drive`` for ``duration`` seconds sampled at ``rate`` (Hz) with the input hold
    ``hold`` through the model of ``params``; see the module docstring.

    Raises :class:`~pfh_ros.config.ConfigError` naming the model when it cannot be stepped at
    that rate (:func:`~pfh_ros.device_settings.check_discretisation`), and naming ``duration``
    when the run has fewer than two samples or more than :data:`MAX_SAMPLES`.
    """
    model = make_model(params)
    discrete = model.discretise(1.0 / rate, hold)
    check_discretisation(discrete)
    t = sample_times(duration, rate)
    voltage = drive(t)
    trajectory = discrete.simulate(voltage, model.rest_state(voltage[0]))
    stages = trajectory.stages
    summary = table3(voltage, stages.position)
    summary["effects"] = list(params.effects)
    cycle = t >= t[-1] - 1.0 / drive.frequency - 0.5 / rate
    rises = np.diff(trajectory.stack_voltage[cycle])
    periodic = (
        t[-1] >= 1.0 / drive.frequency
        and np.count_nonzero(rises > 0) > 1
        and np.count_nonzero(rises < 0) > 1
    )
    if periodic:
        widths = hysteresis_width(trajectory.stack_voltage[cycle], stages.position[cycle])
        summary["loop_width"] = dict(zip(STAGES, widths.tolist(), strict=True))
    return Simulation(params, drive, model, t, trajectory, summary, cycle if periodic else None)


@dataclass(frozen=True)
class ServoSimulation:
    """The result of :func:`simulate_servo`.

    ``reference`` is the position waveform the servo followed (m), ``time`` the sample
    instants (s), ``run`` the servo's run (reference, the servoed stage's position and the
    voltage it applied, per sample) and ``summary`` the tracking report
    (:func:`~pfh_ros.analysis.tracking.tracking`) with the stage, the effects and the rate.
    """

    params: ActuatorParams
    servo: ServoSettings
    reference: Waveform
    time: np.ndarray
    run: ServoRun
    summary: dict[str, Any]


def simulate_servo(
    params: ActuatorParams,
    servo: ServoSettings,
    reference: Waveform,
    duration: float,
    rate: float,
    device: DeviceSettings,
    hold: str = "zoh",
) -> ServoSimulation:
    """The servo (``servo``) on the model of ``params`` following the position waveform
    ``reference`` (m) for ``duration`` seconds at ``rate`` (Hz), one servo step per model
    step as the device runs it, within the device's ``v_min`` .. ``v_max`` and slew limit.

    It fails as :func:`simulate` does: the model not steppable at that rate, or too few or
    too many samples.
    """
    check_discretisation(make_model(params).discretise(1.0 / rate, hold))
    t = sample_times(duration, rate)
    run = servo_run(
        params,
        servo,
        reference(t),
        1.0 / rate,
        device.v_min,
        device.v_max,
        device.slew_rate_limit,
        hold,
    )
    summary = {
        "stage": servo.stage,
        "effects": list(params.effects),
        "rate_hz": rate,
        **tracking(run.reference, run.position),
    }
    return ServoSimulation(params, servo, reference, t, run, summary)


def small_signal_responses(
    params: ActuatorParams, frequency_hz: np.ndarray
) -> dict[str, np.ndarray]:
    """The small-signal response of each stage per volt at ``frequency_hz`` (complex,
    ``(len(f), 3)``, m/V), by label: the paper's model, and the configured one beside it when
    a non-ideal effect is on."""
    responses = {"paper's model": ActuatorModel(params).frequency_response(frequency_hz)}
    if params.effects:
        responses[f"configured ({model_label(params)})"] = make_model(params).frequency_response(
            frequency_hz
        )
    return responses
