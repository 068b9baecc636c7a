"""replay_node: republishes a recorded bag: the same CDR bytes on the same topics and types.

A dedicated thread publishes each message when its log_time comes, relative to the first one
played and divided by ``rate``; the bag is read lazily (a chunk at a time). ``/clock``
(rosgraph_msgs/Clock) can be published in bag time so that other nodes run on
``use_sim_time``. Publishers take the recorded reliability and durability (rosbag2's
``adapt_offer_to_recorded_offers``). ``~/pause`` and ``~/resume`` (std_srvs/Trigger) hold and
continue playback. The node ends when the bag is played (unless ``loop``).
"""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import yaml
from builtin_interfaces.msg import Time
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from pfh_ros.bag import BagError, BagReader
from pfh_ros.config import REPLAY_NODE, ConfigError
from pfh_ros.nodes import stopping
from pfh_ros.nodes.common import (
    adapted_qos,
    config_defaults,
    declare_settings,
    message_class,
    run,
    wait_for_acks,
)
from pfh_ros.settings import Settings, param

CONFIG = "replay.yaml"


@dataclass(frozen=True)
class ReplaySettings(Settings):
    """replay_node's settings (``config/replay.yaml``)."""

    bag: str = param("the bag folder or .mcap file to play")
    rate: float = param(
        "playback speed factor", minimum=0.0, exclusive_minimum=True, maximum=1000.0
    )
    loop: bool = param("start again at the end")
    start_offset: float = param(
        "time after the bag's first message where playback starts", "s", minimum=0.0
    )
    topics_regex: str = param("play only the topics this fully matches (empty: all)")
    clock_frequency: float = param(
        "rate of /clock in bag time (0: none)", "Hz", minimum=0.0, maximum=10000.0
    )
    queue_depth: int = param("history depth of the publishers", minimum=1)
    wait_for_subscribers: int = param(
        "subscribers per topic to wait for before playing", minimum=0
    )
    start_paused: bool = param("wait for ~/resume before playing")


#: The same by name (derived from :class:`ReplaySettings`).
REPLAY_SPECS = ReplaySettings.specs()

_LONGEST_SLEEP = 0.05  # s: how long the player sleeps at most before looking at pause/stop


def recorded_qos(offered_qos_profiles: str, depth: int) -> QoSProfile:
    """The publisher QoS for a topic from its recorded ``offered_qos_profiles``: reliable and
    transient local only if every recorded publisher was."""
    try:
        profiles = yaml.safe_load(offered_qos_profiles) or []
    except yaml.YAMLError:
        profiles = []
    offers = [
        QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE
            if str(p.get("reliability")).lower() in ("reliable", "1")
            else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL
            if str(p.get("durability")).lower() in ("transient_local", "1")
            else DurabilityPolicy.VOLATILE,
        )
        for p in profiles
    ]
    return adapted_qos(offers, depth, reliable_without_offers=True)


class ReplayNode(Node):
    """The player; see the module docstring. Parameters: ``config/replay.yaml``."""

    def __init__(self, **kwargs: Any):
        super().__init__(REPLAY_NODE, **kwargs)
        self.settings = declare_settings(self, ReplaySettings, config_defaults(self, CONFIG))
        if not self.settings.bag:
            raise ConfigError("bag", "no bag given: set the bag folder or .mcap file to play")
        try:
            pattern = re.compile(self.settings.topics_regex or ".*")
        except re.error as exc:
            raise ConfigError("topics_regex", f"not a regular expression: {exc}") from None
        try:
            self._reader = BagReader(self.settings.bag)
        except BagError as exc:
            raise ConfigError("bag", str(exc)) from None
        self._played = [t for t in self._reader.topics.values() if pattern.fullmatch(t.name)]
        if not self._played:
            self._reader.close()
            raise ConfigError(
                "topics_regex",
                f"{self.settings.topics_regex!r} matches none of "
                f"the bag's topics {sorted(self._reader.topics)}",
            )
        self._outputs: dict[str, Publisher] = {}
        for topic in self._played:
            try:
                python_class = message_class(topic.type)
            except (ImportError, AttributeError, ValueError):
                self._reader.close()
                raise ConfigError(
                    "bag", f"{topic.name}: type {topic.type} is not installed"
                ) from None
            self._outputs[topic.name] = self.create_publisher(
                python_class,
                topic.name,
                recorded_qos(topic.offered_qos_profiles, self.settings.queue_depth),
            )
        self._clock_out = (
            self.create_publisher(Clock, "/clock", 10)
            if self.settings.clock_frequency > 0
            else None
        )
        self._paused = threading.Event()
        if self.settings.start_paused:
            self._paused.set()
        self._stopping = threading.Event()
        self.create_service(Trigger, "~/pause", self._on_pause)
        self.create_service(Trigger, "~/resume", self._on_resume)
        self._player = threading.Thread(target=self._play, name="replay", daemon=True)
        self._player.start()

    def destroy_node(self) -> None:
        """Stop playing, close the bag, destroy the node."""
        self._stopping.set()
        self._player.join()
        self._reader.close()
        super().destroy_node()

    def _on_pause(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success = not self._paused.is_set()
        response.message = "paused" if response.success else "already paused"
        self._paused.set()
        return response

    def _on_resume(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success = self._paused.is_set()
        response.message = "playing" if response.success else "not paused"
        self._paused.clear()
        return response

    def _play(self) -> None:
        """The player thread: wait for subscribers, play (again with ``loop``), then end the
        node's context, the replies of reliable subscribers waited for."""
        try:
            self._wait_for_subscribers()
            while not self._stopping.is_set():
                self._play_once()
                if not self.settings.loop:
                    break
        except BagError as exc:
            self.get_logger().error(f"playback stopped: {exc}")
        if not self._stopping.is_set():
            wait_for_acks(self._outputs.values())
            self.get_logger().info("playback finished")
            stopping.request("playback finished")

    def _wait_for_subscribers(self) -> None:
        """Until every topic has ``wait_for_subscribers`` subscribers, or the node stops."""
        wanted = self.settings.wait_for_subscribers
        while (
            wanted
            and not self._stopping.is_set()
            and any(p.get_subscription_count() < wanted for p in self._outputs.values())
        ):
            time.sleep(0.01)

    def _play_once(self) -> None:
        """Publish the bag once at its recorded timing, with /clock and pauses."""
        rate = self.settings.rate
        period = 1.0 / self.settings.clock_frequency if self._clock_out else None
        bag_start = self._reader.info.start_time + int(self.settings.start_offset * 1e9)
        clock = _BagClock(bag_start, rate)
        next_clock = time.monotonic()
        for message in self._reader.messages([t.name for t in self._played]):
            if message.log_time < bag_start:
                continue
            while True:
                if self._stopping.is_set():
                    return
                now = time.monotonic()
                if self._paused.is_set():
                    clock.hold(now)
                    time.sleep(_LONGEST_SLEEP / 5)
                    continue
                clock.run(now)
                if period is not None and now >= next_clock:
                    self._clock_out.publish(Clock(clock=_stamp(clock.bag_time(now))))
                    next_clock += period * max(1, int((now - next_clock) / period) + 1)
                wait = clock.wall_time(message.log_time) - now
                if wait <= 0:
                    break
                if period is not None:
                    wait = min(wait, next_clock - now)
                time.sleep(min(wait, _LONGEST_SLEEP))
            self._outputs[message.topic].publish(message.data)


class _BagClock:
    """Bag time against wall time (monotonic), at a rate, with pauses."""

    def __init__(self, bag_start: int, rate: float):
        self.bag_start = bag_start
        self.rate = rate
        self.wall_start: float | None = None
        self.held_at: float | None = None

    def run(self, now: float) -> None:
        """Bag time runs from the monotonic instant ``now`` (s) on, a pause ended."""
        if self.wall_start is None:
            self.wall_start = now
        if self.held_at is not None:
            self.wall_start += now - self.held_at
            self.held_at = None

    def hold(self, now: float) -> None:
        """Bag time stops at the monotonic instant ``now`` (s) until :meth:`run`."""
        if self.held_at is None and self.wall_start is not None:
            self.held_at = now

    def wall_time(self, log_time: int) -> float:
        """The monotonic instant (s) at which ``log_time`` (ns) is due."""
        return self.wall_start + (log_time - self.bag_start) * 1e-9 / self.rate

    def bag_time(self, now: float) -> int:
        """The bag time (ns) at the monotonic instant ``now`` (s)."""
        return self.bag_start + int((now - self.wall_start) * self.rate * 1e9)


def _stamp(ns: int) -> Time:
    """A builtin_interfaces Time of ``ns`` nanoseconds."""
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``replay_node``: ``argv`` is the command line as in :data:`sys.argv`
    (default: it), whose ``--ros-args`` rclpy reads; returns the exit status."""
    return run(ReplayNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
