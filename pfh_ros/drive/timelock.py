"""Simulated time locked to a clock: sample ``k`` is the state at ``t0 + k/rate_hz``.

:class:`TimeLock` says, at each wake-up, how many samples have come due since the last and
which of them to publish: a late wake-up steps through the samples it missed instead of
stretching time, and publishes those of the last :data:`LATE_WINDOW` seconds. Times are
integer nanoseconds on the caller's clock.
"""

from __future__ import annotations

from pfh_ros.drive.diagnostics import Counters

#: A forward jump of the clock larger than this many seconds, or any backward jump beyond one
#: step, is not caught up: the time lock starts again from the new instant (counted).
MAX_CATCH_UP = 1.0
#: A late wake-up publishes the samples of this many seconds before it that it stepped
#: through (late, but the stream stays complete); older ones are missed.
LATE_WINDOW = 0.05


class TimeLock:
    """Sample numbers against clock instants, counting what is due, late, missed and jumped
    into ``counters``. ``step`` is the sample the caller's state is at."""

    def __init__(self, rate_hz: float, counters: Counters):
        self.counters = counters
        self.rate_hz = rate_hz
        self.period_ns = 1e9 / rate_hz
        self.anchor_ns: int | None = None
        self.anchor_step = 0
        self.step = 0

    @property
    def started(self) -> bool:
        """Whether the first wake-up has anchored the lock."""
        return self.anchor_ns is not None

    def start(self, now_ns: int) -> None:
        """Anchor the present sample at ``now_ns`` (the first wake-up; it is due)."""
        self.anchor_ns, self.anchor_step = now_ns, self.step
        self.counters.samples_due += 1

    def set_rate(self, rate_hz: float) -> None:
        """A new rate from the present sample's instant on."""
        if self.anchor_ns is not None:
            self.anchor_ns, self.anchor_step = self.stamp(self.step), self.step
        self.rate_hz = rate_hz
        self.period_ns = 1e9 / rate_hz

    def stamp(self, step: int) -> int:
        """The clock instant of sample ``step`` (ns)."""
        return self.anchor_ns + round((step - self.anchor_step) * self.period_ns)

    def _due(self, now_ns: int) -> int:
        """The latest sample whose instant has come at ``now_ns``."""
        step = self.anchor_step + int((now_ns - self.anchor_ns) // self.period_ns)
        if self.stamp(step + 1) <= now_ns:
            return step + 1
        if self.stamp(step) > now_ns:
            return step - 1
        return step

    def next_deadline_ns(self) -> int | None:
        """When the next sample is due (ns on the clock); None before the first wake-up."""
        return None if self.anchor_ns is None else self.stamp(self.step + 1)

    @property
    def simulated_ns(self) -> int | None:
        """The instant of the present sample (ns on the clock); None before the first
        wake-up."""
        return None if self.anchor_ns is None else self.stamp(self.step)

    def wake(self, now_ns: int, every: bool = False, stalled: bool = False) -> tuple[int, int]:
        """A wake-up at ``now_ns`` of a started lock: ``(skipped, published)``, the samples
        due since the last wake-up to step without publishing, then those to step and
        publish (both 0: none due). With ``every`` (a simulated clock that moves in coarse
        steps) all are published and nothing counts as late. Does not move :attr:`step`.

        A gap over :data:`MAX_CATCH_UP` is not stepped through: the lock starts again from
        ``now_ns``. It counts as a jump of the clock, unless the caller says it ``stalled``
        itself for that long: then its samples count as due and missed."""
        behind = self._due(now_ns) - self.step
        if behind > MAX_CATCH_UP * self.rate_hz or behind < -1:
            if stalled and behind > 0:
                self.counters.samples_due += behind - 1
                self.counters.missed_samples += behind - 1
            else:
                self.counters.clock_jumps += 1
            self.anchor_ns, self.anchor_step = now_ns - round(self.period_ns), self.step
            behind = 1
        if behind < 1:
            return 0, 0
        c = self.counters
        c.samples_due += behind
        publish = behind
        if not every:
            c.worst_lateness_ns = max(c.worst_lateness_ns, now_ns - self.stamp(self.step + 1))
            if behind > 1:
                publish = min(behind, max(1, int(LATE_WINDOW * self.rate_hz)))
                c.late_cycles += 1
                c.late_samples += publish - 1
                c.missed_samples += behind - publish
        return behind - publish, publish
