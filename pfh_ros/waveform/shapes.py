"""Waveforms as pure functions of time: the function generator of the paper's Fig. 1b.

Every periodic shape is a function of the phase in cycles, ``phase = cycles(t) + phase_deg/360``,
normalised to [-1, 1] and aligned with the sine (rising through zero at phase 0, peak at a
quarter cycle), then scaled: ``value = offset + amplitude_pp/2 * shape``. ``cycles(t)`` is
``frequency * t`` for the periodic shapes, the integral of the swept frequency for ``chirp``,
and ``t / period`` for ``file``, whose CSV samples give the value itself (in volts, not scaled).
``step`` and ``ramp`` follow the time alone. The same code serves ``pfh-sim`` and waveform_node,
which accumulates the cycles itself so that a frequency change keeps the phase continuous
(:mod:`pfh_ros.waveform.generator`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pfh_ros.config import (
    WAVEFORM_NODE,
    ConfigError,
    ParamSpec,
    check_mapping,
    config_path,
    read_parameter_files,
)
from pfh_ros.settings import Settings, param


def sine_shape(phase: np.ndarray, duty_cycle: float = 0.5) -> np.ndarray:
    """sin(2*pi*phase)."""
    return np.sin(2 * np.pi * phase)


def square_shape(phase: np.ndarray, duty_cycle: float = 0.5) -> np.ndarray:
    """+1 for the first ``duty_cycle`` of each cycle, -1 for the rest."""
    return np.where(np.mod(phase, 1.0) < duty_cycle, 1.0, -1.0)


def triangle_shape(phase: np.ndarray, duty_cycle: float = 0.5) -> np.ndarray:
    """Symmetric triangle: 0 at phase 0, +1 at 1/4, 0 at 1/2, -1 at 3/4."""
    return 1.0 - 4.0 * np.abs(np.mod(phase + 0.25, 1.0) - 0.5)


def sawtooth_shape(phase: np.ndarray, duty_cycle: float = 0.5) -> np.ndarray:
    """Rising ramp from -1 to +1 over a cycle, through 0 at phase 0."""
    return 2.0 * np.mod(phase + 0.5, 1.0) - 1.0


def dc_shape(phase: np.ndarray, duty_cycle: float = 0.5) -> np.ndarray:
    """Zero: the value is the offset alone."""
    return np.zeros_like(np.asarray(phase, dtype=float))


#: The periodic shapes by name, each ``shape(phase_cycles, duty_cycle) -> [-1, 1]``.
SHAPES: dict[str, Callable[..., np.ndarray]] = {
    "sine": sine_shape,
    "square": square_shape,
    "triangle": triangle_shape,
    "sawtooth": sawtooth_shape,
    "dc": dc_shape,
}
#: Every waveform kind: the periodic shapes; ``step`` (offset - A/2 before ``step_time``,
#: offset + A/2 from it on); ``ramp`` (the same rise, linear over ``ramp_time``); ``chirp``
#: (a sine swept in frequency); ``file`` (a CSV of time and voltage, interpolated and repeated).
KINDS: tuple[str, ...] = (*SHAPES, "step", "ramp", "chirp", "file")
#: The kinds that run through cycles (all but ``step`` and ``ramp``).
CYCLIC_KINDS: tuple[str, ...] = (*SHAPES, "chirp", "file")
#: How a chirp's frequency goes from start to end: in equal steps of Hz or of ratio per second.
CHIRP_SWEEPS: tuple[str, ...] = ("linear", "logarithmic")

_POSITIVE = {"minimum": 0.0, "exclusive_minimum": True}


@dataclass(frozen=True, eq=False)
class SampledWaveform:
    """One period of an arbitrary waveform: strictly increasing times (s) and voltages (V).

    The period is ``times[-1] - times[0]``; the value is interpolated linearly between samples
    and the last sample closes the period (write the first voltage again to loop without a jump).
    """

    times: np.ndarray
    voltages: np.ndarray

    @property
    def period(self) -> float:
        """Length of one period (s)."""
        return float(self.times[-1] - self.times[0])

    def at_phase(self, phase: np.ndarray | float) -> np.ndarray:
        """The voltage at ``phase`` (cycles; the fraction of a period from the first sample)."""
        t = self.times[0] + np.mod(np.asarray(phase, dtype=float), 1.0) * self.period
        return np.interp(t, self.times, self.voltages)


def read_waveform_csv(path: str | Path, key: str = "file_path") -> SampledWaveform:
    """Read a CSV of ``time, voltage`` rows (s, V): blank lines and ``#`` comments skipped, one
    header line allowed. At least two rows, times strictly increasing, all values finite;
    anything else is a :class:`ConfigError` naming ``key``, the file and the line."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ConfigError(key, f"{path}: cannot read: {exc.strerror}") from None
    rows: list[tuple[float, float]] = []
    header_allowed = True
    for number, line in enumerate(text.splitlines(), start=1):
        content = line.split("#", 1)[0].strip()
        if not content:
            continue
        try:
            values = [float(f) for f in content.split(",")]
        except ValueError:
            values = []
            if header_allowed:
                header_allowed = False
                continue
        header_allowed = False
        if len(values) != 2 or not all(math.isfinite(v) for v in values):
            raise ConfigError(
                key,
                f"{path} line {number}: expected two finite numbers 'time_s, voltage_v', "
                f"got {content!r}",
            )
        if rows and values[0] <= rows[-1][0]:
            raise ConfigError(
                key,
                f"{path} line {number}: time {values[0]!r} s does not follow "
                f"{rows[-1][0]!r} s (times must increase strictly)",
            )
        rows.append((values[0], values[1]))
    if len(rows) < 2:
        raise ConfigError(
            key, f"{path}: {len(rows)} data row(s), at least 2 needed ('time_s, voltage_v')"
        )
    table = np.array(rows)
    return SampledWaveform(times=table[:, 0].copy(), voltages=table[:, 1].copy())


@dataclass(frozen=True)
class Waveform(Settings):
    """A waveform's settings; call it with times (s) since its start for values (V). Validated
    on creation; with ``waveform: file`` (or any ``file_path``) the CSV is read then.

    The defaults are in ``config/waveform.yaml`` (:func:`load_drive`), not here."""

    waveform: str = param("the shape", choices=KINDS)
    amplitude_pp: float = param(
        "peak-to-peak amplitude (step, ramp: the rise; file: not used)", "V", minimum=0.0
    )
    offset: float = param("DC offset, the mean of the periodic shapes (file: not used)", "V")
    frequency: float = param("frequency of the periodic shapes", "Hz", **_POSITIVE)
    phase_deg: float = param("phase at the start (periodic shapes, chirp, file)", "deg")
    duty_cycle: float = param(
        "square: fraction of each cycle spent high",
        "",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=1.0,
        exclusive_maximum=True,
    )
    step_time: float = param("step, ramp: when the rise begins, after the start", "s", minimum=0.0)
    ramp_time: float = param("ramp: duration of the rise from low to high", "s", **_POSITIVE)
    chirp_start_frequency: float = param("chirp: frequency at the start", "Hz", **_POSITIVE)
    chirp_end_frequency: float = param(
        "chirp: frequency reached after chirp_time, and kept", "Hz", **_POSITIVE
    )
    chirp_time: float = param(
        "chirp: duration of the sweep from start to end frequency", "s", **_POSITIVE
    )
    chirp_sweep: str = param("chirp: how the frequency changes with time", choices=CHIRP_SWEEPS)
    file_path: str = param(
        "file: CSV of time (s) and voltage (V) rows, one period, repeated; empty: none"
    )
    samples: SampledWaveform | None = field(init=False, repr=False, compare=False, default=None)

    def __post_init__(self) -> None:
        check_mapping(self.specs(), self.as_dict())
        if self.waveform == "file" and not self.file_path:
            raise ConfigError(
                "file_path", "required with waveform 'file': a CSV of 'time_s, voltage_v' rows"
            )
        if self.file_path:
            object.__setattr__(self, "samples", read_waveform_csv(self.file_path))

    def describe(self) -> str:
        """The waveform in a few words, e.g. ``sine, 15 Vpp, 7.5 V offset, 1 Hz``."""
        if self.waveform == "file":
            return f"file {self.file_path} ({self.samples.period:g} s period)"
        level = f"{self.amplitude_pp:g} Vpp, {self.offset:g} V offset"
        if self.waveform == "chirp":
            return (
                f"chirp, {level}, "
                f"{self.chirp_start_frequency:g} to {self.chirp_end_frequency:g} Hz "
                f"in {self.chirp_time:g} s ({self.chirp_sweep})"
            )
        if self.waveform in ("step", "ramp"):
            rise = f" over {self.ramp_time:g} s" if self.waveform == "ramp" else ""
            return f"{self.waveform}, {level}, rising at {self.step_time:g} s{rise}"
        return f"{self.waveform}, {level}, {self.frequency:g} Hz"

    def scaled(self, gain: float) -> Waveform:
        """The waveform after an amplifier of voltage gain ``gain`` (amplitude and offset scaled).

        ``file`` is refused: its voltages come from the CSV, not from amplitude and offset."""
        if self.waveform == "file":
            raise ConfigError(
                "waveform",
                "'file' plays the CSV's voltages, which amplitude_pp and offset "
                "cannot scale; multiply the values by the gain instead",
            )
        return dataclasses.replace(
            self, amplitude_pp=self.amplitude_pp * gain, offset=self.offset * gain
        )

    def cycles(self, t: np.ndarray | float) -> np.ndarray:
        """Cycles completed ``t`` seconds after the start, ``phase_deg`` not included; zero for
        ``step`` and ``ramp``, which have none."""
        t = np.asarray(t, dtype=float)
        if self.waveform in SHAPES:
            return self.frequency * t
        if self.waveform == "chirp":
            return self._chirp_cycles(t)
        if self.waveform == "file":
            return t / self.samples.period
        return np.zeros_like(t)

    def _chirp_cycles(self, t: np.ndarray) -> np.ndarray:
        f0, f1, span = self.chirp_start_frequency, self.chirp_end_frequency, self.chirp_time
        during = np.minimum(t, span)
        if self.chirp_sweep == "linear":
            swept = f0 * during + (f1 - f0) * during**2 / (2.0 * span)
        elif f1 == f0:
            swept = f0 * during
        else:
            ratio = f1 / f0
            swept = f0 * span * (ratio ** (during / span) - 1.0) / math.log(ratio)
        return swept + f1 * np.maximum(t - span, 0.0)

    def phase(self, t: np.ndarray | float) -> np.ndarray:
        """Phase in cycles at time ``t`` since the start: ``cycles(t) + phase_deg/360``."""
        return self.cycles(t) + self.phase_deg / 360.0

    def at(self, t: np.ndarray | float, cycles: np.ndarray | float) -> np.ndarray:
        """The value ``t`` seconds after the start with ``cycles`` completed by then.

        ``cycles`` is :meth:`cycles` of ``t`` unless the frequency changed on the way; the
        cyclic kinds follow ``cycles``, ``step`` and ``ramp`` follow ``t``."""
        t = np.asarray(t, dtype=float)
        if self.waveform == "file":
            return self.samples.at_phase(np.asarray(cycles, dtype=float) + self.phase_deg / 360.0)
        if self.waveform == "step":
            shape = np.where(t >= self.step_time, 1.0, -1.0)
        elif self.waveform == "ramp":
            shape = 2.0 * np.clip((t - self.step_time) / self.ramp_time, 0.0, 1.0) - 1.0
        else:
            phase = np.asarray(cycles, dtype=float) + self.phase_deg / 360.0
            shape = (
                sine_shape(phase)
                if self.waveform == "chirp"
                else SHAPES[self.waveform](phase, self.duty_cycle)
            )
        return self.offset + 0.5 * self.amplitude_pp * shape

    def __call__(self, t: np.ndarray | float) -> np.ndarray:
        return self.at(t, self.cycles(t))


#: The waveform's settings by name (derived from :class:`Waveform`).
WAVEFORM_SPECS = Waveform.specs()


AMPLIFIER_GAIN = ParamSpec(
    "amplifier_gain",
    float,
    "voltage amplifier gain after the generator",
    "V/V",
    minimum=0.0,
    exclusive_minimum=True,
)


def load_drive(path: str | Path | None = None) -> tuple[Waveform, float]:
    """The generator's waveform and the amplifier gain from a waveform parameter file
    (default: ``config/waveform.yaml``), read as rcl reads it for waveform_node
    (:func:`~pfh_ros.config.read_parameter_files`). Keys of the node's own are left to it."""
    path = Path(path) if path is not None else config_path("waveform.yaml")
    parameters = read_parameter_files([path], WAVEFORM_NODE).values
    try:
        generator = Waveform.from_mapping(
            {k: v for k, v in parameters.items() if k in WAVEFORM_SPECS}
        )
        if AMPLIFIER_GAIN.name not in parameters:
            raise ConfigError(AMPLIFIER_GAIN.name, "missing")
        gain = AMPLIFIER_GAIN.check(parameters[AMPLIFIER_GAIN.name])
    except ConfigError as exc:
        raise exc.in_file(path) from None
    return generator, gain
