"""What became of a command given to the device (a leaf module: it imports nothing)."""

from __future__ import annotations

from enum import StrEnum


class Outcome(StrEnum):
    """The answer to a voltage command, a position target or a trajectory. A ``str`` (its value
    is the word the diagnostics and logs use), so it compares equal to that word."""

    #: Taken as given.
    ACCEPTED = "accepted"
    #: Taken, limited: a voltage to [v_min, v_max], a target or trajectory point to the stroke.
    CLAMPED = "clamped"
    #: Not taken: not a finite number, or a trajectory that cannot be followed.
    REFUSED = "refused"
    #: A voltage command while servo mode is on: not taken.
    REFUSED_IN_SERVO = "refused_in_servo"
    #: A position target or trajectory while servo mode is off: not taken.
    NOT_SERVO = "not_servo"

    def target_warning(self, what: str) -> str | None:
        """The warning for a position target or trajectory ``what`` (e.g. ``position_cmd 0.1
        m``) that was not taken as given; None if it was."""
        reason = _TARGET_REASONS.get(self)
        return None if reason is None else f"{what}: {reason}"


_TARGET_REASONS = {
    Outcome.REFUSED: "not a finite number or not a followable trajectory",
    Outcome.NOT_SERVO: "servo mode is off",
    Outcome.CLAMPED: "beyond the reachable stroke, clamped",
}
