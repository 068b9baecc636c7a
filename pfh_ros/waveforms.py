"""Waveforms as pure functions of time: the function generator of the paper's Fig. 1b.

Every periodic shape is a function of the phase in cycles, ``phase = f*t + phase_deg/360``,
normalised to [-1, 1] and aligned with the sine (rising through zero at phase 0, peak at a
quarter cycle), then scaled: ``value = offset + amplitude_pp/2 * shape``. The same code serves
``pfh-sim`` and waveform_node, which keeps its own phase so that a frequency change is smooth.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from pathlib import Path

from .config import ConfigError, ParamSpec, check_mapping, config_path, read_yaml, ros_parameters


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
#: Every waveform kind: the periodic shapes and ``step`` (offset - A/2 before ``step_time``,
#: offset + A/2 from it on).
KINDS: tuple[str, ...] = (*SHAPES, "step")

WAVEFORM_SPECS: dict[str, ParamSpec] = {s.name: s for s in (
    ParamSpec("waveform", str, "the shape", choices=KINDS),
    ParamSpec("amplitude_pp", float, "peak-to-peak amplitude (step: the step's height)", "V", minimum=0.0),
    ParamSpec("offset", float, "DC offset (the mean of the periodic shapes)", "V"),
    ParamSpec("frequency", float, "frequency of the periodic shapes", "Hz", minimum=0.0, exclusive_minimum=True),
    ParamSpec("phase_deg", float, "phase at t = 0", "deg"),
    ParamSpec("duty_cycle", float, "square: fraction of each cycle spent high", "",
              minimum=0.0, exclusive_minimum=True, maximum=1.0, exclusive_maximum=True),
    ParamSpec("step_time", float, "step: the instant of the step", "s", minimum=0.0),
)}


@dataclass(frozen=True)
class Waveform:
    """A waveform's settings; call it with times (s) for values (V). Validated on creation.

    The defaults are in ``config/waveform.yaml`` (:func:`load_drive`), not here."""

    waveform: str
    amplitude_pp: float
    offset: float
    frequency: float
    phase_deg: float
    duty_cycle: float
    step_time: float

    def __post_init__(self) -> None:
        check_mapping(WAVEFORM_SPECS, dataclasses.asdict(self))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> "Waveform":
        """Build from a mapping holding exactly the keys of :data:`WAVEFORM_SPECS`."""
        return cls(**check_mapping(WAVEFORM_SPECS, values))

    def scaled(self, gain: float) -> "Waveform":
        """The waveform after an amplifier of voltage gain ``gain`` (amplitude and offset scaled)."""
        return dataclasses.replace(self, amplitude_pp=self.amplitude_pp * gain, offset=self.offset * gain)

    def phase(self, t: np.ndarray | float) -> np.ndarray:
        """Phase in cycles at time ``t``."""
        return self.frequency * np.asarray(t, dtype=float) + self.phase_deg / 360.0

    def __call__(self, t: np.ndarray | float) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if self.waveform == "step":
            shape = np.where(t >= self.step_time, 1.0, -1.0)
        else:
            shape = SHAPES[self.waveform](self.phase(t), self.duty_cycle)
        return self.offset + 0.5 * self.amplitude_pp * shape


AMPLIFIER_GAIN = ParamSpec("amplifier_gain", float, "voltage amplifier gain after the generator", "V/V",
                           minimum=0.0, exclusive_minimum=True)


def load_drive(path: str | Path | None = None) -> tuple[Waveform, float]:
    """The generator's waveform and the amplifier gain from a waveform parameter file
    (default: ``config/waveform.yaml``). Keys of waveform_node's own are left to the node."""
    path = Path(path) if path is not None else config_path("waveform.yaml")
    parameters = ros_parameters(read_yaml(path), str(path))
    try:
        generator = Waveform.from_mapping({k: v for k, v in parameters.items() if k in WAVEFORM_SPECS})
        if AMPLIFIER_GAIN.name not in parameters:
            raise ConfigError(AMPLIFIER_GAIN.name, "missing")
        gain = AMPLIFIER_GAIN.check(parameters[AMPLIFIER_GAIN.name])
    except ConfigError as exc:
        raise exc.in_file(path) from None
    return generator, gain
