"""The voltage command path of the drive: validation, clamp, slew limit, watchdog, enable.

:class:`DrivePath` keeps the last valid command (NaN and inf are refused, the last valid one
stays), clamps it to ``[v_min, v_max]``, trips a watchdog once no valid command has come for
``command_timeout`` and moves the applied voltage toward its target no faster than
``slew_rate_limit``. Times are integer nanoseconds on the caller's clock.
"""

from __future__ import annotations

import math
from typing import Protocol

from pfh_ros.drive.diagnostics import Counters
from pfh_ros.drive.outcome import Outcome
from pfh_ros.model.protocol import Stepper


class Limits(Protocol):
    """What the path reads of the device's settings
    (:class:`pfh_ros.device_settings.DeviceSettings`)."""

    rate_hz: float
    v_min: float
    v_max: float
    slew_rate_limit: float
    command_timeout: float
    timeout_action: str


class DrivePath:
    """The command, the watchdog and the enable switch of the drive, counting into
    ``counters``; :attr:`limits` may be replaced at any time."""

    def __init__(self, limits: Limits, counters: Counters):
        self.limits = limits
        self.counters = counters
        #: The last valid command (V), before the clamp.
        self.command = 0.0
        #: When the last valid command (or servo target) came; None before the first wake-up.
        self.command_ns: int | None = None
        self.tripped = False
        self.enabled = True

    def take(self, voltage: float, now_ns: int) -> Outcome:
        """A voltage command (V) received at ``now_ns``: accepted, clamped (it applies
        clamped) or refused (not finite: ignored); counted."""
        if not math.isfinite(voltage):
            self.counters.refused_commands += 1
            return Outcome.REFUSED
        self.counters.commands += 1
        self.command = voltage
        self.fresh(now_ns)
        if not self.limits.v_min <= voltage <= self.limits.v_max:
            self.counters.clamped_commands += 1
            return Outcome.CLAMPED
        return Outcome.ACCEPTED

    def fresh(self, now_ns: int) -> None:
        """A valid command came at ``now_ns``: the watchdog starts counting again."""
        self.command_ns = now_ns
        self.tripped = False

    def start(self, now_ns: int) -> None:
        """The first wake-up: without a command yet, the watchdog counts from ``now_ns``."""
        if self.command_ns is None:
            self.command_ns = now_ns

    def watch(self, now_ns: int) -> None:
        """Trip the watchdog once no valid command has come for ``command_timeout``."""
        timeout = self.limits.command_timeout
        if timeout > 0 and not self.tripped and (now_ns - self.command_ns) > timeout * 1e9:
            self.tripped = True
            self.counters.watchdog_trips += 1

    @property
    def zeroing(self) -> bool:
        """Whether the tripped watchdog drives the voltage to 0 V."""
        return self.tripped and self.limits.timeout_action == "zero"

    @property
    def clamped(self) -> float:
        """The command clamped to ``[v_min, v_max]`` (V)."""
        return min(max(self.command, self.limits.v_min), self.limits.v_max)

    @property
    def target(self) -> float:
        """The voltage the drive is heading for: the clamped command, or 0 V by the watchdog."""
        return 0.0 if self.zeroing else self.clamped

    def drive(self, stepper: Stepper, count: int) -> None:
        """Step ``count`` samples, the applied voltage moving to the target through the slew
        limit (0 V at once while disabled)."""
        if not self.enabled:
            stepper.step(0.0, count)
            return
        target = self.target
        limit = self.limits.slew_rate_limit
        if limit == 0.0 or stepper.voltage == target:
            stepper.step(target, count)
            return
        per_step = limit / self.limits.rate_hz
        for i in range(count):
            applied = stepper.voltage
            if abs(target - applied) <= per_step:
                stepper.step(target, count - i)
                return
            stepper.step(applied + math.copysign(per_step, target - applied))
