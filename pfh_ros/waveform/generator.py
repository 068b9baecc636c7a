"""The function generator and voltage amplifier of the paper's Fig. 1b as a pure state machine:
waveform_node's logic, without ROS, as a function of clock time.

A run begins ``start_delay`` after :meth:`Generator.start` and lasts forever, or ``cycles``
periods, or ``duration`` seconds, or the amplitude sweep (each of ``sweep_amplitudes_pp`` held
for ``sweep_cycles`` periods, the paper's Fig. 3 in one run). Before it, after it and after
:meth:`Generator.stop`, the output rests as ``after`` says: ``hold`` (the run's last value; before
any run, the value the run starts with), ``offset`` or ``zero``. The generator keeps the run's
completed cycles as its state: a change of settings during a run (:meth:`Generator.update`)
continues from the cycles reached then, so a frequency change keeps the phase continuous.
The command is ``amplifier_gain`` times the generator's output, clamped to ``[out_min, out_max]``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pfh_ros.config import ConfigError, check_mapping
from pfh_ros.settings import Settings, param, part, shared
from pfh_ros.waveform.shapes import AMPLIFIER_GAIN, CYCLIC_KINDS, SHAPES, WAVEFORM_SPECS, Waveform

#: What the output does after a run and while stopped.
AFTER_CHOICES: tuple[str, ...] = ("hold", "offset", "zero")
#: The kinds whose amplitude an amplitude sweep can step.
SWEEP_KINDS: tuple[str, ...] = (*(k for k in SHAPES if k != "dc"), "chirp")

_RUN_LIMITS = ("cycles", "duration", "sweep_cycles")


@dataclass(frozen=True)
class GeneratorSettings(Settings):
    """Every setting of the generator, validated on creation, also across fields: the
    waveform's (a :class:`~pfh_ros.waveform.shapes.Waveform`), the amplifier's and the run's.
    :meth:`from_mapping`, :meth:`as_dict` and :meth:`replace` take them all by their names
    (:data:`SETTING_NAMES`)."""

    waveform: Waveform = part()
    amplifier_gain: float = shared(AMPLIFIER_GAIN)
    out_min: float = param(
        "lowest voltage_cmd: the amplifier's output is clamped to [out_min, out_max]", "V"
    )
    out_max: float = param("highest voltage_cmd, above out_min", "V")
    start_delay: float = param("from the start to the beginning of the run", "s", minimum=0.0)
    cycles: int = param(
        "length of the run in periods of the waveform; 0: not limited by cycles", "", minimum=0
    )
    duration: float = param("length of the run; 0.0: not limited by time", "s", minimum=0.0)
    after: str = param("the output after the run and while stopped", choices=AFTER_CHOICES)
    sweep_cycles: int = param("amplitude sweep: periods per amplitude; 0: no sweep", "", minimum=0)
    sweep_amplitudes_pp: tuple[float, ...] = param(
        "amplitude sweep: the amplitude_pp of each level in turn, at the generator",
        "V",
        minimum=0.0,
        min_length=1,
    )

    def __post_init__(self) -> None:
        check_mapping(self.specs(), super().as_dict())
        if not self.out_min < self.out_max:
            raise ConfigError(
                "out_max",
                f"{self.out_max!r} V is not above out_min = {self.out_min!r} V: "
                "the output range needs out_min < out_max",
            )
        limits = [k for k in _RUN_LIMITS if getattr(self, k) != 0]
        if len(limits) > 1:
            raise ConfigError(
                limits[1],
                f"cannot be combined with {limits[0]} = {getattr(self, limits[0])!r}: "
                "a run is limited by at most one of cycles, duration and sweep_cycles "
                "(0 = not used)",
            )
        kind = self.waveform.waveform
        if self.cycles and kind not in CYCLIC_KINDS:
            raise ConfigError(
                "cycles", f"waveform {kind!r} has no cycles to count: limit it with duration"
            )
        if self.sweep_cycles and kind not in SWEEP_KINDS:
            raise ConfigError(
                "sweep_cycles",
                f"the sweep steps amplitude_pp of {', '.join(SWEEP_KINDS)}, "
                f"not of waveform {kind!r}",
            )

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], prefix: str = "") -> GeneratorSettings:
        """Build from a mapping holding exactly the keys of :data:`SETTING_NAMES`."""
        unknown = sorted(set(values) - set(SETTING_NAMES))
        if unknown:
            raise ConfigError(
                prefix + unknown[0],
                f"unknown parameter; known: {', '.join(sorted(SETTING_NAMES))}",
            )
        waveform = Waveform.from_mapping(
            {k: v for k, v in values.items() if k in WAVEFORM_SPECS}, prefix
        )
        run = check_mapping(
            cls.specs(), {k: v for k, v in values.items() if k not in WAVEFORM_SPECS}, prefix
        )
        return cls(waveform=waveform, **run)

    def as_dict(self) -> dict[str, Any]:
        """Every setting by name, the waveform's too."""
        return {**self.waveform.as_dict(), **super().as_dict()}

    def command(self, generator_value: float) -> float:
        """The amplifier's output for a generator value: gain times it, clamped to the range."""
        return min(max(self.amplifier_gain * generator_value, self.out_min), self.out_max)


#: The amplifier's and the run's settings by name (derived from :class:`GeneratorSettings`).
GENERATOR_SPECS = GeneratorSettings.specs()
#: Every setting of the generator: the waveform's, the amplifier's and the run's.
SETTING_NAMES: tuple[str, ...] = (*WAVEFORM_SPECS, *GENERATOR_SPECS)


@dataclass(frozen=True)
class Output:
    """One sample: the generator's output (V), the amplified and clamped command (V) and the
    generator's state then."""

    generator: float
    command: float
    state: str


#: The generator's states: never started, waiting out ``start_delay``, in a run, after a run
#: (its end, or :meth:`Generator.stop`).
STATES: tuple[str, ...] = ("idle", "waiting", "running", "finished")


class Generator:
    """The generator's state over clock time ``t`` (s, any origin, never decreasing)."""

    def __init__(self, settings: GeneratorSettings):
        self._settings = settings
        self._levels = _levels(settings)
        self._state = "idle"
        self._t_start = 0.0
        self._t_run = 0.0
        self._anchor = (0.0, 0.0)  # (time into the run, cycles completed then) of the last change
        self._held: float | None = None

    @property
    def settings(self) -> GeneratorSettings:
        """The settings in force."""
        return self._settings

    def state(self, t: float) -> str:
        """The state at ``t``: one of :data:`STATES`."""
        self._advance(t)
        return self._state

    def start(self, t: float) -> bool:
        """Start at ``t``: the run begins ``start_delay`` later, from the waveform's beginning.
        False (and nothing changes) while waiting or running."""
        self._advance(t)
        if self._state in ("waiting", "running"):
            return False
        self._state = "waiting"
        self._t_start = t
        self._anchor = (0.0, 0.0)
        self._advance(t)
        return True

    def stop(self, t: float) -> bool:
        """End the run (or the wait before it) at ``t``; ``hold`` then holds the value at ``t``.
        False (and nothing changes) when neither waiting nor running."""
        self._advance(t)
        if self._state == "running":
            tau = t - self._t_run
            self._held = self._running_value(tau, self._cycles(tau))
        elif self._state != "waiting":
            return False
        self._state = "finished"
        return True

    def update(self, settings: GeneratorSettings, t: float) -> None:
        """New settings from ``t`` on. In a run, the cycles completed at ``t`` carry over, so the
        phase is continuous across a change of frequency (a change of ``phase_deg`` shifts it)."""
        self._advance(t)
        if self._state == "running":
            tau = t - self._t_run
            self._anchor = (tau, self._cycles(tau))
        self._settings = settings
        self._levels = _levels(settings)
        self._advance(t)

    def output(self, t: float) -> Output:
        """The generator's output and the amplifier's command at ``t``."""
        self._advance(t)
        if self._state == "running":
            tau = t - self._t_run
            value = self._running_value(tau, self._cycles(tau))
        else:
            value = self._resting_value()
        return Output(generator=value, command=self._settings.command(value), state=self._state)

    def _cycles(self, tau: float) -> float:
        anchor_tau, anchor_cycles = self._anchor
        waveform = self._settings.waveform
        return anchor_cycles + float(waveform.cycles(tau) - waveform.cycles(anchor_tau))

    def _running_value(self, tau: float, cycles: float) -> float:
        s = self._settings
        if s.sweep_cycles:
            level = min(int(math.floor(cycles / s.sweep_cycles)), len(self._levels) - 1)
            return float(self._levels[level].at(tau, cycles))
        return float(s.waveform.at(tau, cycles))

    def _resting_value(self) -> float:
        after = self._settings.after
        if after == "zero":
            return 0.0
        if after == "offset":
            return self._settings.waveform.offset
        if self._held is not None:
            return self._held
        return float(self._levels[0].at(0.0, 0.0))

    def _advance(self, t: float) -> None:
        s = self._settings
        if self._state == "waiting" and t >= self._t_start + s.start_delay:
            self._state = "running"
            self._t_run = self._t_start + s.start_delay
        if self._state != "running":
            return
        tau = t - self._t_run
        end: tuple[float, float] | None = None
        if s.duration and tau >= s.duration:
            end = (s.duration, self._cycles(s.duration))
        elif s.cycles or s.sweep_cycles:
            total = s.cycles or s.sweep_cycles * len(s.sweep_amplitudes_pp)
            if self._cycles(tau) >= total:
                end = (tau, float(total))
        if end is not None:
            self._held = self._running_value(*end)
            self._state = "finished"


def _levels(settings: GeneratorSettings) -> tuple[Waveform, ...]:
    """The waveform of each sweep level (the waveform itself when there is no sweep)."""
    if not settings.sweep_cycles:
        return (settings.waveform,)
    return tuple(
        dataclasses.replace(settings.waveform, amplitude_pp=a)
        for a in settings.sweep_amplitudes_pp
    )
