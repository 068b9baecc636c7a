"""The identification drive of ``pfh-experiment --identify``: what :mod:`pfh_ros.analysis.fit`
needs to see, played by waveform_node as a ``file`` waveform.

Three parts at the stack, each starting where the one before ends: raised-cosine cycles
``A/2*(1 - cos(2 pi f t))`` at several amplitudes up to the full stroke (hysteresis loops,
friction), a logarithmic chirp through the reflected-load mode, and steps held for seconds
(creep). Settings: ``config/identify.yaml``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import yaml

from pfh_ros.config import ConfigError
from pfh_ros.settings import Settings, param
from pfh_ros.waveform.shapes import load_drive

_POSITIVE = {"minimum": 0.0, "exclusive_minimum": True}
_VOLTS = {"minimum": 0.0, "maximum": 150.0}


@dataclass(frozen=True)
class IdentifySettings(Settings):
    """The identification drive's settings (``config/identify.yaml``)."""

    FILE: ClassVar[str] = "identify.yaml"

    sine_amplitudes_pp: tuple[float, ...] = param(
        "the cycles' amplitudes, in the order played", "V", min_length=1, **_VOLTS
    )
    sine_frequency: float = param("frequency of the cycles", "Hz", **_POSITIVE)
    sine_cycles: int = param("cycles per amplitude", minimum=1)
    chirp_offset: float = param("centre of the chirp", "V", **_VOLTS)
    chirp_amplitude_pp: float = param("chirp amplitude", "V", **_VOLTS)
    chirp_start_frequency: float = param("chirp's first frequency", "Hz", **_POSITIVE)
    chirp_end_frequency: float = param("chirp's last frequency", "Hz", **_POSITIVE)
    chirp_time: float = param("duration of the chirp", "s", **_POSITIVE)
    step_levels: tuple[float, ...] = param(
        "the levels stepped to, in the order played", "V", min_length=1, **_VOLTS
    )
    step_hold: float = param("time each step is held", "s", **_POSITIVE)
    rate: float = param("sample rate of the drive", "Hz", **_POSITIVE)

    def check(self, prefix: str = "") -> None:
        """The chirp within 0 ... 150 V."""
        half = 0.5 * self.chirp_amplitude_pp
        if not 0.0 <= self.chirp_offset - half <= self.chirp_offset + half <= 150.0:
            raise ConfigError(
                prefix + "chirp_amplitude_pp", "the chirp must stay within 0.0 ... 150.0 V"
            )


#: The same by name (derived from :class:`IdentifySettings`).
IDENTIFY_SPECS = IdentifySettings.specs()


def identification_drive(settings: IdentifySettings) -> np.ndarray:
    """The drive at the stack (V), sampled at ``rate``, from 0 V."""
    rate = settings.rate
    parts = []
    cycle = np.arange(int(round(settings.sine_cycles / settings.sine_frequency * rate)))
    for amplitude in settings.sine_amplitudes_pp:
        phase = 2 * np.pi * settings.sine_frequency * cycle / rate
        parts.append(0.5 * amplitude * (1.0 - np.cos(phase)))
    t = np.arange(int(round(settings.chirp_time * rate))) / rate
    f0, f1, duration = (
        settings.chirp_start_frequency,
        settings.chirp_end_frequency,
        settings.chirp_time,
    )
    k = np.log(f1 / f0) / duration
    cycles = f0 * np.expm1(k * t) / k if f1 != f0 else f0 * t
    offset, half = settings.chirp_offset, 0.5 * settings.chirp_amplitude_pp
    # From 0 V: a raised cosine up to the offset over the first cycle, then the chirp.
    ramp = np.minimum(cycles, 1.0)
    start = 0.5 * offset * (1.0 - np.cos(np.pi * ramp))
    parts.append(np.where(cycles < 1.0, start, offset + half * np.sin(2 * np.pi * cycles)))
    hold = int(round(settings.step_hold * rate))
    for level in settings.step_levels:
        parts.append(np.full(hold, level))
    parts.append(np.zeros(1))
    return np.concatenate(parts)


def write_drive_csv(path: str | Path, drive: np.ndarray, rate: float, gain: float) -> Path:
    """``drive`` (V at the stack) as the CSV of a ``file`` waveform at the generator's output
    (divided by the amplifier ``gain``): one row per sample, the last closing the period."""
    path = Path(path)
    t = np.arange(drive.size) / rate
    np.savetxt(
        path,
        np.column_stack([t, drive / gain]),
        delimiter=",",
        header="time_s,voltage_v",
        comments="",
        fmt="%.9g",
    )
    return path


IDENTIFY_CSV = "identify_drive.csv"
IDENTIFY_WAVEFORM = "identify_waveform.yaml"


def write_identify_preset(folder: Path) -> tuple[Path, float]:
    """The identification drive as a waveform_node parameter file (a ``file`` waveform, one
    cycle, then 0 V) and its CSV in ``folder``; returns the file and the drive's length (s)."""
    settings = IdentifySettings.load()
    _, gain = load_drive()
    drive = identification_drive(settings)
    folder.mkdir(parents=True, exist_ok=True)
    csv = write_drive_csv(folder / IDENTIFY_CSV, drive, settings.rate, gain)
    preset = folder / IDENTIFY_WAVEFORM
    parameters = {
        "waveform": "file",
        "file_path": str(csv.resolve()),
        "cycles": 1,
        "after": "zero",
        "rate_hz": settings.rate,
    }
    preset.write_text(
        "# pfh-experiment --identify: the identification drive of config/identify.yaml for "
        "waveform_node\n" + yaml.safe_dump({"/**": {"ros__parameters": parameters}})
    )
    return preset, (drive.size - 1) / settings.rate
