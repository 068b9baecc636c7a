"""The device's one set of counters, its status snapshot and the rules of its diagnostics.

:class:`Counters` are cumulative since start; every part of the device counts into the same
instance. :class:`Status` is what :meth:`pfh_ros.device.Device.status` reads without changing
anything; :func:`diagnose` compares two of them. :data:`VALUES` names and explains every value
of the diagnostics, in their order (the table in ``docs/actuator_node.md`` is made from it).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

#: Diagnostics levels, the values of diagnostic_msgs/DiagnosticStatus.
OK, WARN, ERROR = 0, 1, 2
#: ERROR when more than this fraction of the samples due in a diagnostics window went unpublished.
ERROR_MISSED_FRACTION = 0.1
#: WARN when more than this fraction of them were published late (after the next was due).
WARN_LATE_FRACTION = 0.01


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
    servo_friction: bool = False
    servo_saturated: bool = False


#: Every value of the diagnostics, ``(key, meaning)``, in the order published.
VALUES: tuple[tuple[str, str], ...] = (
    ("rate_hz", "the loop rate set (Hz)"),
    ("achieved_rate_hz", "samples published per second over the window"),
    ("samples_published", "samples published since start"),
    ("late_cycles", "wake-ups that came after the next sample was due"),
    ("late_samples", "samples published late (by a late wake-up)"),
    ("missed_samples", "samples stepped but never published (older than 50 ms at a wake-up)"),
    ("missed_samples_window", "missed samples in the window"),
    ("worst_lateness_s", "the latest a wake-up has come after its sample was due (s)"),
    ("command_age_s", "time since the last valid command (s); none before the first"),
    ("commands", "valid voltage commands taken"),
    ("clamped_commands", "voltage commands clamped to [v_min, v_max]"),
    ("refused_commands", "voltage commands refused (NaN, inf)"),
    ("watchdog", "off, ok or tripped"),
    ("watchdog_trips", "times the watchdog has tripped"),
    ("clock_jumps", "jumps of the clock that restarted the time lock"),
    ("withheld_samples", "samples not published because the model's state was not finite"),
    ("enabled", "whether the drive is enabled (true, false)"),
    ("target_voltage_v", "the clamped voltage command (V)"),
    ("applied_voltage_v", "the voltage applied now (V)"),
    ("mode", "open loop, or servo (<stage>)"),
    ("servo_target_m", "the servo's target, or its trajectory's reference (m); none off servo"),
    ("servo_error_m", "reference minus measured position (m); none off servo"),
    ("servo_saturations", "samples whose servo output was limited (voltage range, slew)"),
    ("servo_saturated", "whether the servo's last output was limited; none off servo"),
    (
        "servo_friction_compensation",
        "on: the seal's Coulomb friction is fed forward (servo.friction); off; none off servo",
    ),
    ("position_commands", "position targets and trajectories taken"),
    ("clamped_targets", "targets or trajectories clamped to the reachable stroke"),
    ("refused_targets", "targets refused (not finite, not followable, unknown joint, servo off)"),
    ("refused_in_servo", "voltage commands refused because servo mode is on"),
)


def diagnose(status: Status, previous: Status | None) -> tuple[int, str, list[tuple[str, str]]]:
    """The diagnostics of a window (from ``previous`` to ``status``, or since start):
    ``(level, message, [(key, value), ...])`` with ``level`` one of OK, WARN, ERROR and the
    keys of :data:`VALUES`.

    Rules, over the window:

    - ERROR: the model's state is not finite (its samples withheld); the watchdog has
      tripped; or more than :data:`ERROR_MISSED_FRACTION` of the
      samples due were not published.
    - WARN: any sample missed; more than :data:`WARN_LATE_FRACTION` of them published late;
      a command refused (NaN/inf) or clamped; a clock jump; the drive disabled; a voltage
      refused in servo mode; a position target refused or clamped; the servo's output limited
      (saturated) in the window.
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
    if window["servo_saturations"]:
        warnings.append(f"servo saturated in {window['servo_saturations']} samples")
    level = ERROR if errors else WARN if warnings else OK
    message = "; ".join(errors + warnings) or f"running at {achieved:.1f} Hz"
    c = now
    servo = status.servo
    values = {
        "rate_hz": f"{status.rate_hz:g}",
        "achieved_rate_hz": f"{achieved:.2f}",
        "samples_published": str(c.published),
        "late_cycles": str(c.late_cycles),
        "late_samples": str(c.late_samples),
        "missed_samples": str(c.missed_samples),
        "missed_samples_window": str(window["missed_samples"]),
        "worst_lateness_s": f"{c.worst_lateness_ns / 1e9:.6f}",
        "command_age_s": "none" if status.command_age is None else f"{status.command_age:.3f}",
        "commands": str(c.commands),
        "clamped_commands": str(c.clamped_commands),
        "refused_commands": str(c.refused_commands),
        "watchdog": "off"
        if not status.watchdog_enabled
        else "tripped"
        if status.watchdog_tripped
        else "ok",
        "watchdog_trips": str(c.watchdog_trips),
        "clock_jumps": str(c.clock_jumps),
        "withheld_samples": str(c.withheld_samples),
        "enabled": str(status.enabled).lower(),
        "target_voltage_v": f"{status.target_voltage:.6g}",
        "applied_voltage_v": f"{status.applied_voltage:.6g}",
        "mode": f"servo ({status.servo_stage})" if servo else "open loop",
        "servo_target_m": f"{status.servo_target:.9g}" if servo else "none",
        "servo_error_m": f"{status.servo_error:.6g}" if servo else "none",
        "servo_saturations": str(c.servo_saturations),
        "servo_saturated": str(status.servo_saturated).lower() if servo else "none",
        "servo_friction_compensation": ("on" if status.servo_friction else "off")
        if servo
        else "none",
        "position_commands": str(c.position_commands),
        "clamped_targets": str(c.clamped_targets),
        "refused_targets": str(c.refused_targets),
        "refused_in_servo": str(c.refused_in_servo),
    }
    return level, message, [(key, values[key]) for key, _ in VALUES]
