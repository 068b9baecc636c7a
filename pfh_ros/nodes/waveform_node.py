"""waveform_node: the paper's function generator and voltage amplifier (Fig. 1b) as a ROS 2 node.

Publishes ``voltage_cmd`` (the amplifier's output, clamped to [out_min, out_max]) and
``generator_output`` (the generator's signal), std_msgs/Float64, reliable, at ``rate_hz``.
Each value is the generator's (:mod:`pfh_ros.waveform.generator`) at the clock time of publishing,
counted from the node's first message: jitter and ``use_sim_time`` do not distort
the waveform. Services ``~/start`` and ``~/stop`` (std_srvs/Trigger) start and end a run;
``autostart`` starts one with the first message. Every parameter is declared from
the core's specs with its default from ``config/waveform.yaml``; a run-time change is checked
with the rest of the settings and refused, with the reason, if the result is not valid.

Timing: a dedicated thread sleeps to absolute deadlines of the steady clock (rclpy's Timer
loses ticks at 1 kHz on a 2-core machine; ``Clock.sleep_until`` keeps the rate but, measured,
costs twice the CPU of this plain wait, a jump callback and an event per call). After a stall
it catches up on the missed deadlines at once, up to :data:`MAX_LAG_NS`, so the count of
messages holds. Under ``use_sim_time`` the instants are those of the ROS clock: the thread
takes ``/clock`` itself, raw, in a wait set of its own (not rclpy's time source, whose
subscription the executor would take at every sample: 0.3 ms of CPU each, the largest cost of a
lockstep run), sets the node's clock from it, and publishes the value at the clock's instant
once a period has passed since the last one, and the values at every period in between, so
that it keeps ``rate_hz`` of simulated time however fast the clock runs (a jump beyond
:data:`MAX_SIM_CATCH_UP_NS` or back publishes the new instant alone). ``start_subscribers`` holds
the first message until the two topics have that many matched subscriptions in all, so
that in a simulated run a recorder misses nothing; ``start_topics`` until another node
subscribes to each of those topics and this node has heard a message on it (a subscription of
its own until then), so that the device it drives is active and publishing. The run of
``autostart``, or of a ``~/start`` that came while held, begins with the first message.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock_type import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rclpy.time import Time
from rclpy.time_source import CLOCK_TOPIC
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from pfh_ros.cdr import clock_ns
from pfh_ros.config import WAVEFORM_NODE, ConfigError, ParamSpec
from pfh_ros.nodes.common import (
    NotSpun,
    SubscriptionClosed,
    Waiter,
    adapted_qos,
    config_defaults,
    declare_from_specs,
    drain,
    message_class,
    run,
    wait_for_acks,
)
from pfh_ros.settings import Settings, param
from pfh_ros.waveform.generator import (
    GENERATOR_SPECS,
    SETTING_NAMES,
    Generator,
    GeneratorSettings,
)
from pfh_ros.waveform.shapes import WAVEFORM_SPECS

NODE_NAME = WAVEFORM_NODE
CONFIG_FILE = "waveform.yaml"


@dataclass(frozen=True)
class WaveformNodeSettings(Settings):
    """waveform_node's own settings, beside the generator's (``config/waveform.yaml``)."""

    rate_hz: float = param(
        "publishing rate of voltage_cmd and generator_output",
        "Hz",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=10000.0,
    )
    autostart: bool = param(
        "start a run at the first valid clock reading; false: wait for ~/start"
    )
    start_subscribers: int = param(
        "the first message waits until voltage_cmd and generator_output have this many "
        "matched subscriptions in all (a recorder of both and actuator_node: 3); 0 = at once",
        minimum=0,
        maximum=1000,
    )
    start_topics: tuple[str, ...] = param(
        "the first message also waits until each of these topics has a subscription of "
        "another node on the graph and this node has heard a message on it "
        "(stage_displacements: the recorder takes the stage's response, and actuator_node "
        "is active and publishing); [''] = none"
    )


#: The same by name (derived from :class:`WaveformNodeSettings`).
NODE_SPECS = WaveformNodeSettings.specs()
#: Every parameter of the node.
PARAMETER_SPECS: dict[str, ParamSpec] = {**WAVEFORM_SPECS, **GENERATOR_SPECS, **NODE_SPECS}
QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: Under use_sim_time (at start) a clock as fast as the machine allows may run far ahead of a
#: lagging recorder: as deep a history as actuator_node's samples have as the clock.
SIM_QOS = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
#: How far behind its deadlines the publishing thread may fall and still catch up (publishing
#: the missed ticks at once, each with the value at its clock time); beyond it, it skips them.
MAX_LAG_NS = 100_000_000
#: Under use_sim_time, the longest step of the clock whose periods are filled in; after a longer
#: one the node publishes the new instant alone.
MAX_SIM_CATCH_UP_NS = 1_000_000_000
#: Under use_sim_time, how long the thread waits for the clock to move before it looks again
#: (a change of use_sim_time).
SIM_WAIT_NS = 100_000_000
#: /clock as rclpy's time source takes it: best effort (any publisher matches), the latest only.
CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)


class WaveformNode(Node):
    """The generator and amplifier node; see the module docstring."""

    def __init__(self, **kwargs: Any):
        super().__init__(NODE_NAME, **kwargs)
        defaults = config_defaults(self, CONFIG_FILE)
        values = declare_from_specs(self, PARAMETER_SPECS, defaults)
        settings = GeneratorSettings.from_mapping({k: values[k] for k in SETTING_NAMES})
        self._values = values
        self._pending: tuple[dict[str, Any], GeneratorSettings] | None = None
        self._lock = threading.Lock()
        self._generator = Generator(settings)
        self._period_ns = _period_ns(values["rate_hz"])
        self._epoch_ns: int | None = None  # the clock at the first message
        self._start_asked = False  # ~/start came before the first message
        self._last_tick_ns: int | None = None  # under use_sim_time, the last instant published
        self._start_topics = [self.resolve_topic_name(t) for t in values["start_topics"] if t]
        # The start topics heard, and the subscriptions of those not heard yet (each made once
        # the graph shows a publisher to take its type from).
        self._heard: set[str] = set()
        self._listening: dict[str, Subscription] = {}
        self._holding = values["start_subscribers"] > 0 or bool(self._start_topics)
        qos = SIM_QOS if self.get_parameter("use_sim_time").value else QOS
        self._voltage_pub = self.create_publisher(Float64, "voltage_cmd", qos)
        self._generator_pub = self.create_publisher(Float64, "generator_output", qos)
        self.create_service(Trigger, "~/start", self._on_start)
        self.create_service(Trigger, "~/stop", self._on_stop)
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.get_logger().info(
            f"{settings.waveform.describe()}, gain {settings.amplifier_gain:g}, "
            f"at {values['rate_hz']:g} Hz"
            + ("" if values["autostart"] else "; waiting for ~/start")
        )
        # Under use_sim_time the thread takes /clock (see the module docstring): rclpy's time
        # source keeps the node's clock active or not as use_sim_time says, without its
        # subscription (Node has no public way to leave it out).
        self._time_source.detach_node()
        self._clock_subscription: Subscription | None = None  # made by the thread, and its
        self._waiter: Waiter | None = None
        self._halt = threading.Event()
        self._thread = threading.Thread(
            target=self._loop, name="waveform_node publisher", daemon=True
        )
        self._thread.start()

    def destroy_node(self) -> None:
        """Stop the publishing thread, wait for the subscribers' acknowledgements of the last
        messages, then destroy the node."""
        self._halt.set()
        if (waiter := self._waiter) is not None:
            waiter.wake()
        self._thread.join()
        wait_for_acks((self._generator_pub, self._voltage_pub))
        super().destroy_node()

    # --- time --------------------------------------------------------------------------------

    def _seconds(self, now_ns: int) -> float | None:
        """Seconds since the clock's epoch, the instant of the first message (None before it,
        and while the clock reads zero: sim time before the first /clock message). Call with
        the lock held."""
        if now_ns == 0 or self._epoch_ns is None:
            return None
        return (now_ns - self._epoch_ns) * 1e-9

    def _first(self, now_ns: int) -> float | None:
        """:meth:`_seconds` for a tick that publishes, the epoch taken at the first one: an
        autostarted run, or one that ~/start asked for while the first message was held,
        begins there, so that whoever the hold waited for gets it from its first value."""
        if now_ns != 0 and self._epoch_ns is None:
            self._epoch_ns = now_ns
            if self._values["autostart"] or self._start_asked:
                self._start_asked = False
                self._generator.start(0.0)
        return self._seconds(now_ns)

    def _loop(self) -> None:
        deadline = time.monotonic_ns()
        while not self._halt.is_set():
            if self.get_clock().ros_time_is_active:
                try:
                    self._take_clock()
                except SubscriptionClosed:  # shutting down
                    return
                self._guarded(self._tick_sim)
                deadline = time.monotonic_ns()
                continue
            if self._clock_subscription is not None:  # use_sim_time set to false
                self.destroy_subscription(self._clock_subscription)
                self._clock_subscription = self._waiter = None
            wait = deadline - time.monotonic_ns()
            if wait > 0 and self._halt.wait(wait * 1e-9):
                return
            deadline += self._period_ns
            now = time.monotonic_ns()
            if now - deadline > MAX_LAG_NS:  # stalled too long to catch up: start afresh
                deadline = now + self._period_ns
            self._guarded(self._tick)

    def _take_clock(self) -> None:
        """Under use_sim_time: wait until /clock comes (or a start topic is heard, or
        :data:`SIM_WAIT_NS`), and set the node's clock to the last one taken, as rclpy's time
        source would."""
        if self._clock_subscription is None:
            self._clock_subscription = self.create_subscription(
                Clock, CLOCK_TOPIC, lambda _: None, CLOCK_QOS, callback_group=NotSpun(), raw=True
            )
            self._waiter = Waiter(self.context, [self._clock_subscription])
        self._waiter.wait(SIM_WAIT_NS)
        taken: list[int] = []
        drain(self._clock_subscription, lambda data, _: taken.append(clock_ns(data)))
        if taken:
            self.get_clock().set_ros_time_override(
                Time(nanoseconds=taken[-1], clock_type=ClockType.ROS_TIME)
            )

    def _guarded(self, tick: Callable[[], None]) -> None:
        try:
            tick()
        except Exception:
            if self.context.ok():
                raise

    def _held(self) -> bool:
        """Whether start_subscribers or start_topics still hold the first message back."""
        if self._holding:
            heard = self._hear_start_topics()
            self._holding = (
                self._values["start_subscribers"]
                > sum(p.get_subscription_count() for p in (self._voltage_pub, self._generator_pub))
                or not heard
                or not all(self._subscribed_by_others(t) for t in self._start_topics)
            )
        return self._holding

    def _hear_start_topics(self) -> bool:
        """Subscribe to each start topic not heard yet once the graph shows a publisher: of its
        type, with a QoS that matches every publisher (rosbag2's adaptation). Whether every
        start topic has been heard."""
        for topic in self._start_topics:
            if topic in self._heard or topic in self._listening:
                continue
            offers = self.get_publishers_info_by_topic(topic)
            if len({i.topic_type for i in offers}) != 1:
                continue
            self._listening[topic] = self.create_subscription(
                message_class(offers[0].topic_type),
                topic,
                lambda _, topic=topic: self._on_start_message(topic),
                adapted_qos([i.qos_profile for i in offers], 1),
                raw=True,
            )
        return len(self._heard) == len(self._start_topics)

    def _on_start_message(self, topic: str) -> None:
        """A start topic's first message (in the executor): heard, its subscription destroyed
        (the stream costs its publisher and this process from then on), the thread woken. The
        lock: the thread makes the subscription and keeps it in ``_listening`` under it."""
        with self._lock:
            self._heard.add(topic)
            subscription = self._listening.pop(topic, None)
            if subscription is not None:  # None: a second message already taken
                self.destroy_subscription(subscription)
        if (waiter := self._waiter) is not None:  # under use_sim_time the thread waits there
            waiter.wake()

    def _subscribed_by_others(self, topic: str) -> bool:
        """A node other than this one subscribes to ``topic`` (on the graph)."""
        me = (self.get_name(), self.get_namespace())
        return any(
            (i.node_name, i.node_namespace) != me
            for i in self.get_subscriptions_info_by_topic(topic)
        )

    def _tick(self) -> None:
        """One tick of the steady clock: the value at the node clock's time now."""
        now_ns = self.get_clock().now().nanoseconds
        with self._lock:
            if self._held() or (t := self._first(now_ns)) is None:
                return
            out = self._generator.output(t)
        self._publish(out.command, out.generator)

    def _tick_sim(self) -> None:
        """The ROS clock moved: the value at its instant, and at every period since the last
        one published (so a clock faster than real time, or one that moves in coarse steps,
        still gets rate_hz of its time); nothing until a period has passed."""
        now_ns = self.get_clock().now().nanoseconds
        with self._lock:
            if self._held() or self._first(now_ns) is None:
                return
            last, period = self._last_tick_ns, self._period_ns
            if last is not None and 0 <= now_ns - last < period:
                return
            instants = [now_ns]
            if last is not None and period <= now_ns - last <= MAX_SIM_CATCH_UP_NS:
                instants = list(range(last + period, now_ns, period)) + instants
            self._last_tick_ns = now_ns
            outputs = [self._generator.output((i - self._epoch_ns) * 1e-9) for i in instants]
        for out in outputs:
            self._publish(out.command, out.generator)

    def _publish(self, command: float, generator: float) -> None:
        # voltage_cmd last: in lockstep it is the answer, and the clock moves on once it is in
        self._generator_pub.publish(Float64(data=generator))
        self._voltage_pub.publish(Float64(data=command))

    # --- services ----------------------------------------------------------------------------

    def _on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            now_ns = self.get_clock().now().nanoseconds
            t = self._seconds(now_ns)
            if now_ns == 0:
                response.success, response.message = (
                    False,
                    "the clock has not started (use_sim_time, no /clock yet)",
                )
            elif t is None and not self._start_asked:
                self._start_asked = True
                response.success = True
                response.message = (
                    "started; the run begins with the first message, which "
                    "start_subscribers and start_topics hold"
                )
            elif t is not None and self._generator.start(t):
                delay = self._generator.settings.start_delay
                response.success = True
                response.message = (
                    f"started; the run begins in {delay:g} s" if delay else "started"
                )
            else:
                response.success, response.message = False, "already running; call ~/stop first"
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            t = self._seconds(self.get_clock().now().nanoseconds)
            stopped = self._start_asked or (t is not None and self._generator.stop(t))
            self._start_asked = False
        response.success = stopped
        response.message = (
            f"stopped; output: {self._values['after']}" if stopped else "not running"
        )
        return response

    # --- parameters --------------------------------------------------------------------------

    def _check_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        # A later callback (the time source's) may still refuse the set: nothing is applied
        # until the post-set callback, and a refused set leaves nothing pending for the next.
        self._pending = None
        changes = {p.name: p.value for p in parameters if p.name in self._values}
        if not changes:
            return SetParametersResult(successful=True)
        candidate = {**self._values, **changes}
        try:
            for name in changes.keys() & NODE_SPECS.keys():
                NODE_SPECS[name].check(candidate[name], name)
            settings = GeneratorSettings.from_mapping({k: candidate[k] for k in SETTING_NAMES})
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending = (candidate, settings)
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        if self._pending is None:
            return
        candidate, settings = self._pending
        self._pending = None
        with self._lock:
            self._values = candidate
            self._period_ns = _period_ns(candidate["rate_hz"])
            t = self._seconds(self.get_clock().now().nanoseconds)
            self._generator.update(settings, 0.0 if t is None else t)


def _period_ns(rate_hz: float) -> int:
    return max(1, round(1e9 / rate_hz))


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``waveform_node [--ros-args ...]``: ``argv`` is the command line as in
    :data:`sys.argv` (default: it), whose ``--ros-args`` rclpy reads; returns the exit
    status."""
    return run(WaveformNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
