"""Simulated time: the device as the clock, paced, paused, stepped and in lockstep (no rclpy).

With ``clock.publish`` on, actuator_node does not follow a clock: it *is* one. Its simulated
time starts at ``clock.start_time`` and moves one sample (1/rate_hz) per step; the node
publishes it on ``/clock`` and every other node follows it with ``use_sim_time``. When the
next step is taken is this module's business (:class:`Pacer`):

- the real-time factor: 1 steps at the wall-clock rate, N at N times it, 0 as fast as the
  machine allows;
- pause and resume; ``step(n)``, exactly ``n`` samples while paused; ``run_to(t)``, until the
  sample at ``t`` (the first at or after it), then paused (both at the real-time factor);
- lockstep: after publishing sample k the device waits for the controller's answer (one
  message on a command topic) before it steps to k+1, so a slow controller stretches wall
  time instead of changing the result; past ``lockstep.timeout`` without an answer the
  controller counts as lost (the node says which in a WARN) and the device runs on without
  waiting until an answer comes again;
- followers: nodes that only listen (a recorder) but must miss nothing say how far they
  have got; the clock runs at most ``clock.max_lead`` ahead of the slowest, so a follower
  that falls behind (a busy machine) holds it back before any history overflows. A follower
  is never given up: losing nothing is its point.

:class:`SimStamper` gives the recorder its log times under a simulated clock: the simulated
time at which each message was sent, from the sender's source timestamp and those of the
``/clock`` messages, so the log times do not depend on when the recorder got to a message.

Times are integer nanoseconds: ``wall`` on the system clock, ``sim`` on the simulated one.
"""

from __future__ import annotations

import bisect
import enum
import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from pfh_ros.config import ConfigError
from pfh_ros.settings import Settings, param

CLOCK_SECTION = "clock"
LOCKSTEP_SECTION = "lockstep"
#: The topics a lockstep answer may come on (actuator_node's command topics).
COMMAND_TOPICS: tuple[str, ...] = (
    "voltage_cmd",
    "position_cmd",
    "joint_commands",
    "joint_trajectory",
)


@dataclass(frozen=True)
class ClockPart(Settings):
    """The clock's settings (ROS parameters ``clock.*``)."""

    publish: bool = param(
        "be the clock: publish /clock from the simulated time, paced by real_time_factor "
        "(not with use_sim_time)"
    )
    real_time_factor: float = param(
        "simulated seconds per wall-clock second: 1 = real time, N = N times faster, "
        "0 = as fast as the machine allows",
        minimum=0.0,
        maximum=1.0e6,
    )
    period: float = param(
        "/clock is published every this much simulated time; 0 = at every sample",
        "s",
        minimum=0.0,
        maximum=3600.0,
    )
    start_time: float = param(
        "simulated instant of the first sample (above 0: rclpy nodes read a clock at 0 as "
        "not started)",
        "s",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=1.0e9,
    )
    start_paused: bool = param(
        "hold the clock at start_time, the first sample unpublished, until ~/pause false, "
        "~/step or ~/run_to"
    )
    start_subscribers: int = param(
        "the clock starts once /clock, stage_displacements, applied_voltage and "
        "drive_current have this many matched subscriptions in all (a recorder of two of "
        "them under use_sim_time: 4, with its own /clock and rclpy's), so that they miss "
        "nothing, and in lockstep once the answer topics have a publisher matched; 0 = at once",
        minimum=0,
        maximum=1000,
    )
    followers: tuple[str, ...] = param(
        "rosgraph_msgs/Clock topics on which nodes that must keep up (a recorder's "
        "~/recorded_until) say the simulated instant they have taken; the clock runs at most "
        "max_lead ahead of the slowest ([''] = none; set at start only)"
    )
    max_lead: float = param(
        "how far the clock may run ahead of its slowest follower (below the samples' history, "
        "10000 samples, over rate_hz)",
        "s",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=3600.0,
    )
    step_count: int = param("samples that ~/step advances", minimum=1, maximum=2**31 - 1)
    run_until: float = param(
        "simulated instant that ~/run_to runs to (then the clock pauses)",
        "s",
        minimum=0.0,
        maximum=1.0e9,
    )


#: The same by name (derived from :class:`ClockPart`).
CLOCK_SPECS = ClockPart.specs()


@dataclass(frozen=True)
class LockstepSettings(Settings):
    """The lockstep's settings (ROS parameters ``lockstep.*``)."""

    enabled: bool = param(
        "after each published sample wait for the controller's answer before the next "
        "step (with clock.publish)"
    )
    topics: tuple[str, ...] = param(
        "the command topics whose messages answer ([''] = any of "
        + ", ".join(COMMAND_TOPICS)
        + "); with several, one message on each",
        choices=("", *COMMAND_TOPICS),
    )
    answer_every: int = param(
        "samples per answer: a controller on a timer of answer_every samples answers only then",
        minimum=1,
        maximum=1000000,
    )
    timeout: float = param(
        "wall-clock wait for an answer after which the controller counts as lost "
        "(WARN) and the clock runs on without it until it answers again",
        "s",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=3600.0,
    )


#: The same by name (derived from :class:`LockstepSettings`).
LOCKSTEP_SPECS = LockstepSettings.specs()


@dataclass(frozen=True)
class ClockSettings:
    """The clock's and the lockstep's settings, validated; build with :meth:`from_mapping`
    from the flat names ``clock.<key>`` and ``lockstep.<key>``. The lockstep's topics are
    kept once each, without the empty ones."""

    clock: ClockPart
    lockstep: LockstepSettings

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> ClockSettings:
        """Validate ``clock.<key>`` and ``lockstep.<key>`` (every key of both);
        ConfigError naming the first bad one."""
        clock = ClockPart.from_mapping(_section(values, CLOCK_SECTION), CLOCK_SECTION + ".")
        lockstep = LockstepSettings.from_mapping(
            _section(values, LOCKSTEP_SECTION), LOCKSTEP_SECTION + "."
        )
        if lockstep.enabled and not clock.publish:
            raise ConfigError(
                "lockstep.enabled", "lockstep needs clock.publish: the device must be the clock"
            )
        topics = tuple(dict.fromkeys(t for t in lockstep.topics if t))
        followers = tuple(dict.fromkeys(t for t in clock.followers if t))
        return cls(clock.replace(followers=followers), lockstep.replace(topics=topics))

    def as_flat(self) -> dict[str, Any]:
        """The flat parameter names and values (the inverse of :meth:`from_mapping`)."""
        lockstep = {**self.lockstep.as_dict(), "topics": list(self.lockstep.topics) or [""]}
        clock = {**self.clock.as_dict(), "followers": list(self.clock.followers) or [""]}
        return {
            **{f"{CLOCK_SECTION}.{k}": v for k, v in clock.items()},
            **{f"{LOCKSTEP_SECTION}.{k}": v for k, v in lockstep.items()},
        }

    @property
    def answer_topics(self) -> tuple[str, ...]:
        """The topics that answer: the configured ones, or any command topic."""
        return self.lockstep.topics or COMMAND_TOPICS


def _section(values: Mapping[str, Any], section: str) -> dict[str, Any]:
    prefix = section + "."
    return {k[len(prefix) :]: v for k, v in values.items() if k.startswith(prefix)}


class State(enum.Enum):
    """What the clock is doing (the diagnostics' ``clock_state``)."""

    STARTING = "starting"  # waiting for the subscribers of start_subscribers
    RUNNING = "running"
    PAUSED = "paused"
    STEPPING = "stepping"  # paused, with steps of ~/step or ~/run_to left
    WAITING = "waiting"  # lockstep: for the controller's answer
    LOST = "lost"  # lockstep: the controller did not answer in time; running without it
    HELD = "held"  # a follower (clock.followers) is max_lead behind: waiting for it


@dataclass(frozen=True)
class Decision:
    """What the loop does next: ``count`` steps now, or (0) wait until the wall instant
    ``until_ns`` (None: until something happens, e.g. a service call or an answer). ``lost``
    names the topics whose answer timed out on this call (to be warned about once),
    ``regained`` is True when an answer came back after a loss."""

    count: int
    until_ns: int | None = None
    lost: tuple[str, ...] = ()
    regained: bool = False

    @property
    def step(self) -> bool:
        return self.count > 0


#: The most steps one decision allows (the commands are taken between two batches).
MAX_BATCH = 50
#: How far behind its pacing deadline the clock may fall and still catch up (wall ns): a
#: longer stall (a lockstep wait, a busy machine) re-anchors the pace instead of a burst.
MAX_PACE_LAG_NS = 50_000_000


class Pacer:
    """When the device steps; see the module docstring. Pure: the caller gives it the wall
    time and the answers it took, it says whether to step. Not thread-safe (the node holds
    its lock)."""

    def __init__(self, settings: ClockSettings, rate_hz: float):
        self.settings = settings
        self.period_ns = 1e9 / rate_hz
        self.paused = settings.clock.start_paused
        self.started = False
        self.steps = 0  # steps taken since the start
        self.steps_left = 0  # of ~/step and ~/run_to while paused
        self.target_ns: int | None = None  # ~/run_to's instant
        self.lost = False
        self.timeouts = 0
        self.answers = 0
        self._answered: set[str] = set()
        self._waiting_since: int | None = None
        self._pace_ns: float | None = None  # wall instant of the next paced step
        self._followed: dict[str, int] = {}  # follower topic: the step it has reached
        self.held = False  # the last decision waited for a follower

    # -- commands ---------------------------------------------------------------------------

    def start(self) -> None:
        """The clock has started (sample 0 published at start_time)."""
        self.started = True

    def pause(self) -> None:
        self.paused = True
        self.steps_left = 0
        self.target_ns = None

    def resume(self) -> None:
        self.paused = False
        self.steps_left = 0
        self.target_ns = None
        self._pace_ns = None

    def step(self, count: int) -> None:
        """Exactly ``count`` more samples, then paused."""
        self.paused = True
        self.target_ns = None
        self.steps_left = count
        self._pace_ns = None

    def run_to(self, target_ns: int, stamp: Callable[[int], int]) -> int:
        """Step until the sample at ``target_ns`` (the first at or after it), then pause;
        ``stamp(i)`` is the simulated instant ``i`` steps ahead (``stamp(0)`` now). Returns
        the number of steps that takes (0 if the clock is already there)."""
        count = max(0, math.ceil((target_ns - stamp(0)) / self.period_ns))
        while count > 0 and stamp(count - 1) >= target_ns:
            count -= 1
        while stamp(count) < target_ns:
            count += 1
        self.step(count)
        return count

    def rebind(self, settings: ClockSettings, rate_hz: float) -> None:
        """New settings (a parameter change): the pace starts again from now."""
        self.settings = settings
        self.period_ns = 1e9 / rate_hz
        self._pace_ns = None

    def follow(self, topic: str, step: int) -> None:
        """Follower ``topic`` has reached the sample of step ``step`` (0: start_time)."""
        if topic in self.settings.clock.followers:
            self._followed[topic] = max(step, self._followed.get(topic, 0))

    @property
    def follower_lag(self) -> int:
        """How many steps the slowest follower is behind (0 without followers); a follower
        not heard from yet is at the start."""
        followers = self.settings.clock.followers
        if not followers:
            return 0
        return max(0, self.steps - min(self._followed.get(t, 0) for t in followers))

    def _room(self) -> int:
        """Steps the followers allow before the clock is max_lead ahead of the slowest."""
        if not self.settings.clock.followers:
            return MAX_BATCH
        lead = math.floor(self.settings.clock.max_lead * 1e9 / self.period_ns + 1e-9)
        return max(lead, 1) - self.follower_lag

    def answer(self, topic: str) -> None:
        """A message came on ``topic`` (a command topic the loop took from)."""
        if topic in self.settings.answer_topics:
            self._answered.add(topic)

    # -- the decision -----------------------------------------------------------------------

    @property
    def state(self) -> State:
        if not self.started:
            return State.STARTING
        if self.paused:
            return State.STEPPING if self.steps_left else State.PAUSED
        if self._waiting_since is not None:
            return State.WAITING
        if self.held:
            return State.HELD
        return State.LOST if self.lost else State.RUNNING

    def _may_step(self) -> bool:
        return self.started and (not self.paused or self.steps_left > 0)

    def _answer_due(self) -> bool:
        """Whether the sample just published (number ``steps``) needs an answer first."""
        return (
            self.settings.lockstep.enabled
            and self.steps % self.settings.lockstep.answer_every == 0
        )

    @property
    def awaiting(self) -> bool:
        """Free to step, the clock waits for the answer to the sample published last (in
        lockstep, not lost): only a message, a service call or a time-out lets it step."""
        return self._may_step() and not self.lost and not self.answered

    @property
    def answered(self) -> bool:
        """Whether the sample published last has the answer it needs (True without one)."""
        return not self._answer_due() or self._answer_complete()

    def _answer_complete(self) -> bool:
        wanted = self.settings.lockstep.topics
        if wanted:
            return all(t in self._answered for t in wanted)
        return bool(self._answered)

    def decide(self, wall_ns: int) -> Decision:
        """Whether to step now, or until when to wait."""
        self.held = False
        if not self._may_step():
            self._waiting_since = None
            return Decision(0)
        regained = False
        if self._answer_due():
            if self._answer_complete():
                regained, self.lost = self.lost, False
                self._waiting_since = None
            elif not self.lost:
                if self._waiting_since is None:
                    self._waiting_since = wall_ns
                timeout_ns = round(self.settings.lockstep.timeout * 1e9)
                if wall_ns - self._waiting_since < timeout_ns:
                    return Decision(0, self._waiting_since + timeout_ns)
                missing = tuple(t for t in self.settings.answer_topics if t not in self._answered)
                self.lost = True
                self.timeouts += 1
                self._waiting_since = None
                return Decision(*self._paced(wall_ns), lost=missing)
        if self._room() <= 0:
            self.held = True
            self._pace_ns = None  # the pace starts again when the follower has caught up
            return Decision(0, regained=regained)
        count, until = self._paced(wall_ns)
        return Decision(count, until, regained=regained)

    def _limit(self) -> int:
        """The most steps allowed before something must be looked at again: the next sample
        that needs an answer, the end of a ~/step, the followers' lead, :data:`MAX_BATCH`."""
        limit = min(MAX_BATCH, self._room())
        if self.settings.lockstep.enabled and not self.lost:
            every = self.settings.lockstep.answer_every
            limit = min(limit, every - self.steps % every)
        if self.paused:
            limit = min(limit, self.steps_left)
        return limit

    def _paced(self, wall_ns: int) -> tuple[int, int | None]:
        limit = self._limit()
        factor = self.settings.clock.real_time_factor
        if factor == 0.0:
            return limit, None
        if self._pace_ns is None or wall_ns - self._pace_ns > MAX_PACE_LAG_NS:
            self._pace_ns = float(wall_ns)
        if wall_ns < self._pace_ns:
            return 0, int(self._pace_ns)
        due = 1 + int((wall_ns - self._pace_ns) * factor // self.period_ns)
        return min(limit, due), None

    def stepped(self, count: int = 1) -> None:
        """``count`` steps were taken (as a decision allowed) and their samples published."""
        if self._answer_due():  # the answers so far were for the sample stepped from
            self.answers += bool(self._answered)
            self._answered.clear()
        self.steps += count
        if self.paused and self.steps_left > 0:
            self.steps_left -= count
        if self._pace_ns is not None and self.settings.clock.real_time_factor > 0:
            self._pace_ns += count * self.period_ns / self.settings.clock.real_time_factor


T = TypeVar("T")
#: How long (wall ns) the stamper remembers a /clock message for messages still to come.
CLOCK_MEMORY_NS = 10_000_000_000


class SimStamper(Generic[T]):
    """Log times on a simulated clock for messages taken in any order.

    A message gets the simulated time of the latest ``/clock`` message its sender could have
    seen: the one with the latest source timestamp at or before the message's own (every
    sender stamps on the same machine's system clock). A message is held until a ``/clock``
    sent after it has been seen (before that, a later clock may still arrive), or until
    :meth:`flush`; messages sent before the first ``/clock`` take its time.
    """

    def __init__(self) -> None:
        self._sources: list[int] = []  # source timestamps of the clocks, ascending
        self._times: list[int] = []  # their simulated times
        self._held: deque[tuple[int, T]] = deque()

    def clock(self, source_ns: int, sim_ns: int) -> None:
        """A ``/clock`` message, sent at ``source_ns`` (the clocks of one publisher come in
        order)."""
        if self._sources and source_ns < self._sources[-1]:
            return
        self._sources.append(source_ns)
        self._times.append(sim_ns)

    def add(self, source_ns: int, item: T) -> None:
        self._held.append((source_ns, item))

    def _time(self, source_ns: int) -> int:
        i = bisect.bisect_right(self._sources, source_ns)
        return self._times[max(i - 1, 0)]

    def release(self) -> list[tuple[int, T]]:
        """``(log time, item)`` of every held message whose time is settled, in the order
        added (held ones stay)."""
        if not self._sources:
            return []
        last = self._sources[-1]
        out, kept = [], deque()
        for source, item in self._held:
            if source < last:
                out.append((self._time(source), item))
            else:
                kept.append((source, item))
        self._held = kept
        self._forget()
        return out

    def flush(self) -> list[tuple[int, T]]:
        """Every held message with the time the clocks seen so far give (at the end)."""
        if not self._sources:
            out, self._held = [(0, item) for _, item in self._held], deque()
            return out
        out = [(self._time(s), item) for s, item in self._held]
        self._held.clear()
        self._forget()
        return out

    def _forget(self) -> None:
        """Drop the clocks sent more than :data:`CLOCK_MEMORY_NS` before the last one (a message
        taken that much after it was sent would be beyond any subscription queue)."""
        if len(self._sources) < 1024:
            return
        keep = bisect.bisect_left(self._sources, self._sources[-1] - CLOCK_MEMORY_NS)
        keep = min(keep, len(self._sources) - 1)
        if keep:
            del self._sources[:keep]
            del self._times[:keep]
