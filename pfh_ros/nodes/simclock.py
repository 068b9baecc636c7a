"""actuator_node as the clock (``clock.publish``): ``/clock``, ``~/pause``, ``~/step``,
``~/run_to`` and lockstep, around the pure :class:`pfh_ros.simtime.Pacer`.

The node's loop thread runs :meth:`SimClock.run` instead of sleeping to wall-clock deadlines.
Each pass takes the queued commands (noting which command topics answered), asks the pacer
whether to step, and either steps the device one sample (its next deadline on the simulated
clock) and publishes ``/clock`` and the sample, or waits in a wait set on the command
subscriptions and a guard condition (a service call, a parameter change, the shutdown)
until an answer comes or the pace allows the next step. The ``/clock`` of an instant goes out
before that instant's samples, and again every :data:`HELD_CLOCK_PERIOD` while the clock
stands (paused, or waiting long for an answer), so that a node that joins late, or lost a
best-effort ``/clock``, still learns the time. The followers' reports (``clock.followers``,
rosgraph_msgs/Clock) are taken in the same wait set; a follower that holds the clock for
longer than ``lockstep.timeout`` is named in a WARN (the clock still waits for it).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool, Trigger

from pfh_ros.cdr import clock_bytes, clock_ns
from pfh_ros.nodes.common import (
    ACK_TIMEOUT,
    PROGRESS_QOS,
    NotSpun,
    SubscriptionClosed,
    Waiter,
    drain,
    wait_for_acks,
)
from pfh_ros.simtime import ClockSettings, Pacer, State

if TYPE_CHECKING:
    from rclpy.node import Node
    from rclpy.publisher import Publisher
    from rclpy.subscription import Subscription

    from pfh_ros.device import Device
    from pfh_ros.device_settings import DeviceSettings
    from pfh_ros.drive.output import Sample

#: While the clock stands, /clock is published again this often (wall s).
HELD_CLOCK_PERIOD = 0.1
#: History of /clock: how far a reliable subscriber (a recorder) may fall behind.
CLOCK_DEPTH = 1000


class SimClock:
    """The clock of one actuator_node; see the module docstring.

    ``take`` takes every queued command under the node's lock with the simulated instant (from
    the subscriptions given, None: all) and returns the command topics that had messages;
    ``publish`` publishes samples; ``subscriptions`` are the command subscriptions to wait on;
    ``outputs`` the publishers whose subscribers ``clock.start_subscribers`` counts."""

    def __init__(
        self,
        node: Node,
        settings: ClockSettings,
        device: Device,
        lock: contextlib.AbstractContextManager,
        take: Callable[[int, Sequence[Subscription] | None], set[str]],
        publish: Callable[[Sequence[Sample]], None],
        subscriptions: Sequence[Subscription],
        outputs: Sequence[Publisher],
    ):
        self._node = node
        self._device = device
        self._lock = lock
        self._take = take
        self._publish = publish
        self._subscriptions = list(subscriptions)
        self._outputs = list(outputs)
        self.settings = settings
        self.pacer = Pacer(settings, device.settings.rate_hz)
        self._start_ns = round(settings.clock.start_time * 1e9)
        self._clock = node.create_publisher(
            Clock,
            "/clock",
            QoSProfile(depth=CLOCK_DEPTH, reliability=ReliabilityPolicy.RELIABLE),
        )
        self._last_clock_ns: int | None = None
        self._held_clock_wall = 0.0
        self._running = True
        self._followers: dict[str, Subscription] = {}
        self._group = NotSpun()
        self._held_since: float | None = None  # wall (monotonic) start of a hold by a follower
        self._waiter = Waiter(node.context, self._subscriptions)
        self._follow(settings.clock.followers)
        self._window = (time.time_ns(), self._start_ns)  # for the achieved real-time factor
        node.create_service(SetBool, "~/pause", self._on_pause)
        node.create_service(Trigger, "~/step", self._on_step)
        node.create_service(Trigger, "~/run_to", self._on_run_to)

    # -- the loop -------------------------------------------------------------------------------

    def now_ns(self) -> int:
        """The simulated instant (ns); start_time before the clock starts."""
        simulated = self._device.simulated_ns
        return self._start_ns if simulated is None else simulated

    def _follow(self, topics: Sequence[str]) -> None:
        """Subscribe to the followers' topics (and leave the others); the wait set over them
        and the commands (from the loop thread, or before it starts)."""
        if set(topics) == set(self._followers):
            return
        for topic in set(self._followers) - set(topics):
            self._node.destroy_subscription(self._followers.pop(topic))
        for topic in topics:
            if topic not in self._followers:
                self._followers[topic] = self._node.create_subscription(
                    Clock,
                    topic,
                    lambda _: None,
                    PROGRESS_QOS,
                    callback_group=self._group,
                    raw=True,
                )
        self._waiter = Waiter(
            self._node.context, [*self._subscriptions, *self._followers.values()]
        )

    def _take_followers(self, ready: Sequence[Subscription] | None) -> None:
        """The followers' reports, as steps from the start (under the node's lock), from
        those in ``ready`` (None: all)."""
        for topic, subscription in self._followers.items():
            if ready is not None and subscription not in ready:
                continue

            def take(data: bytes, _: object, topic: str = topic) -> None:
                reached = clock_ns(data) - self._start_ns
                self.pacer.follow(topic, round(reached / self.pacer.period_ns))

            drain(subscription, take)

    def _check_held(self) -> None:
        """A WARN once a follower has held the clock for lockstep.timeout of wall time."""
        if not self.pacer.held:
            self._held_since = None
            return
        now = time.monotonic()
        if self._held_since is None:
            self._held_since = now
        elif now - self._held_since > self.settings.lockstep.timeout:
            self._held_since = math.inf  # warned
            self._node.get_logger().warning(
                f"clock held at t = {self.now_ns() / 1e9:.6f} s: a follower on "
                f"{', '.join(self.settings.clock.followers)} is "
                f"{self.pacer.follower_lag} samples behind (clock.max_lead "
                f"{self.settings.clock.max_lead:g} s); waiting for it"
            )

    def run(self) -> None:
        """The loop thread's body, until :meth:`stop`."""
        self._wait_for_start()
        if not self._running:
            return
        with self._lock:
            self.pacer.start()
            for topic in self._take(self._start_ns, None):  # answers to the held clock
                self.pacer.answer(topic)
            samples = self._device.tick(self._start_ns, every=True)
        self._last_clock_ns = None  # /clock again with the first sample
        self._window = (time.time_ns(), self._start_ns)
        self._send(samples)
        # The subscriptions to take from: all (None), or after a wait those it found messages
        # on, and none after a step that waits for its answer (the wait finds it). After a
        # wait that found none (woken, timed out) all: a trajectory comes through the
        # trajectory thread's queue, which no wait sees.
        ready: Sequence[Subscription] | None = None
        while self._running:
            self._follow(self.settings.clock.followers)
            with self._lock:
                if ready is None or any(s in ready for s in self._subscriptions):
                    for topic in self._take(self.now_ns(), ready):
                        self.pacer.answer(topic)
                self._take_followers(ready)
                decision = self.pacer.decide(time.time_ns())
                samples = []
                if decision.count:
                    device = self._device
                    samples = device.tick(
                        device.clock.stamp(device.clock.step + decision.count), every=True
                    )
                    self.pacer.stepped(decision.count)
            if decision.lost:
                self._warn_lost(decision.lost)
            if decision.regained:
                self._node.get_logger().info("lockstep: the controller answers again")
            if decision.step:
                self._send(samples)
                with self._lock:
                    ready = [] if self.pacer.awaiting else None
                continue
            self._check_held()
            self._hold_clock()
            timeout = None if decision.until_ns is None else decision.until_ns - time.time_ns()
            ready = self._wait(timeout) or None

    def _wait_for_start(self) -> None:
        """Until the outputs have clock.start_subscribers matched subscriptions in all (in
        lockstep, and the answer topics their publishers: see :meth:`_answerers_matched`) and
        the clock is not paused (or has steps to take)."""
        while self._running:
            with self._lock:
                go = not self.pacer.paused or self.pacer.steps_left > 0
            count = sum(p.get_subscription_count() for p in (self._clock, *self._outputs))
            if go and count >= self.settings.clock.start_subscribers and self._answerers_matched():
                return
            self._hold_clock()
            self._wait(10_000_000, commands=False)  # they wait in their queues

    def _answerers_matched(self) -> bool:
        """In lockstep with clock.start_subscribers: whether the answer topics' subscriptions
        have matched a publisher (each configured one, or any command topic). A controller's
        writer that counts this node's reader as matched may still be unmatched here, and its
        first answer would then be lost: the clock would wait lockstep.timeout for it."""
        if not (self.settings.lockstep.enabled and self.settings.clock.start_subscribers):
            return True
        names = {s.topic_name.rsplit("/", 1)[-1]: s for s in self._subscriptions}
        matched = {name for name, s in names.items() if s.get_publisher_count()}
        # joint_trajectory comes through a thread of its own, not these subscriptions
        if self.settings.lockstep.topics:
            return matched.issuperset(t for t in self.settings.lockstep.topics if t in names)
        return bool(matched)

    def _send(self, samples: Sequence[Sample]) -> None:
        """Each sample, after /clock at its instant where one is due (every sample, or at
        each multiple of clock.period from the start)."""
        period = round(self.settings.clock.period * 1e9)
        begin = 0
        for i, sample in enumerate(samples):
            stamp, last = sample.stamp_ns, self._last_clock_ns
            if (
                last is None
                or period == 0
                or (stamp - self._start_ns) // period != (last - self._start_ns) // period
            ):
                self._publish(samples[begin:i])
                begin = i
                self._send_clock(stamp)
        self._publish(samples[begin:])

    def _send_clock(self, stamp_ns: int) -> None:
        self._clock.publish(clock_bytes(stamp_ns))
        self._last_clock_ns = stamp_ns
        self._held_clock_wall = time.monotonic()

    def _hold_clock(self) -> None:
        """While the clock stands: its instant on /clock every :data:`HELD_CLOCK_PERIOD` (not
        at each short wait of lockstep, which clock.period leaves to the steps)."""
        if time.monotonic() - self._held_clock_wall > HELD_CLOCK_PERIOD:
            self._send_clock(self.now_ns())

    def _wait(self, timeout_ns: int | None, commands: bool = True) -> list[Subscription]:
        """Until a command or a follower's report comes (if ``commands``), :meth:`wake`, or
        ``timeout_ns`` (at most the held clock's period) has passed; returns the
        subscriptions with messages."""
        limit = round(HELD_CLOCK_PERIOD * 1e9)
        timeout_ns = limit if timeout_ns is None else max(0, min(timeout_ns, limit))
        try:
            return self._waiter.wait(timeout_ns, commands)
        except SubscriptionClosed:  # shutting down
            self._running = False
            return []

    def wake(self) -> None:
        """Make the loop look again (from another thread)."""
        self._waiter.wake()

    def stop(self) -> None:
        self._running = False
        self.wake()

    def flush(self, timeout: float = ACK_TIMEOUT) -> None:
        """After the loop has stopped: until the reliable subscribers have every sample and
        /clock published (at most ``timeout`` s in all, well inside launch's 5 s), so that a
        recorder that lags behind a fast clock still gets the last ones before the writers
        go."""
        wait_for_acks((*self._outputs, self._clock), timeout)

    def rebind(self, settings: ClockSettings, device: DeviceSettings | None = None) -> None:
        """New clock or lockstep settings, or the device's new ones (its rate; call under the
        node's lock)."""
        self.settings = settings
        rate = (device or self._device.settings).rate_hz
        self.pacer.rebind(settings, rate)
        self.wake()

    def _warn_lost(self, topics: Sequence[str]) -> None:
        node = self._node
        who = sorted(
            {
                f"{info.node_namespace.rstrip('/')}/{info.node_name}"
                for topic in topics
                for info in node.get_publishers_info_by_topic(node.resolve_topic_name(topic))
            }
        )
        node.get_logger().warning(
            f"lockstep: no answer on {', '.join(topics)} within "
            f"{self.settings.lockstep.timeout:g} s at t = {self.now_ns() / 1e9:.6f} s "
            f"(publishers: {', '.join(who) if who else 'none'}); the clock runs on without "
            "waiting until they answer again"
        )

    # -- services -------------------------------------------------------------------------------

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        with self._lock:
            if request.data:
                self.pacer.pause()
            else:
                self.pacer.resume()
            now = self.now_ns()
        self.wake()
        response.success = True
        response.message = f"{'paused' if request.data else 'running'} at t = {now / 1e9:.6f} s"
        return response

    def _on_step(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        count = self.settings.clock.step_count
        with self._lock:
            self.pacer.step(count)
            now = self.now_ns()
        self.wake()
        response.success = True
        response.message = (
            f"stepping {count} samples from t = {now / 1e9:.6f} s to "
            f"{(now + round(count * self.pacer.period_ns)) / 1e9:.6f} s, then paused"
        )
        return response

    def _on_run_to(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        target = round(self.settings.clock.run_until * 1e9)
        device = self._device
        with self._lock:
            base = device.simulated_ns
            if base is None:  # from the first sample, at start_time
                base = self._start_ns
                count = self.pacer.run_to(
                    target, lambda i: self._start_ns + round(i * self.pacer.period_ns)
                )
            else:
                count = self.pacer.run_to(
                    target, lambda i: device.clock.stamp(device.clock.step + i)
                )
        self.wake()
        response.success = True
        response.message = (
            f"running {count} samples to t = {target / 1e9:.6f} s, then paused"
            if count
            else f"already at t = {base / 1e9:.6f} s (run_until {target / 1e9:.6f} s): paused"
        )
        return response

    # -- diagnostics ----------------------------------------------------------------------------

    def diagnostics(self) -> list[tuple[str, str]]:
        """The clock's values for /diagnostics, the achieved real-time factor over the time
        since the last call."""
        wall, sim = time.time_ns(), self.now_ns()
        before_wall, before_sim = self._window
        self._window = (wall, sim)
        achieved = (sim - before_sim) / (wall - before_wall) if wall > before_wall else 0.0
        pacer, s = self.pacer, self.settings
        values = [
            ("clock_state", pacer.state.value),
            ("simulated_time_s", f"{sim / 1e9:.6f}"),
            (
                "real_time_factor",
                f"{s.clock.real_time_factor:g}" if s.clock.real_time_factor else "max",
            ),
            ("achieved_real_time_factor", f"{achieved:.3f}"),
            ("lockstep", "on" if s.lockstep.enabled else "off"),
        ]
        if s.lockstep.enabled:
            values += [
                ("lockstep_topics", " ".join(s.answer_topics)),
                ("lockstep_answers", str(pacer.answers)),
                ("lockstep_answered", str(pacer.answered).lower()),
                ("lockstep_timeouts", str(pacer.timeouts)),
            ]
        if s.clock.followers:
            values += [
                ("followers", " ".join(s.clock.followers)),
                ("follower_lag_samples", str(pacer.follower_lag)),
            ]
        return values

    def level_warning(self) -> str | None:
        """A WARN for the diagnostics: the controller lost."""
        if self.pacer.state is State.LOST:
            return f"lockstep: controller lost ({self.pacer.timeouts} time-outs)"
        return None
