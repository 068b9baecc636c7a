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
