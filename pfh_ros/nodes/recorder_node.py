"""recorder_node: records topics into rosbag2 MCAP bags, losing nothing it can avoid.

Subscriptions are raw (the CDR bytes go to the bag untouched) and are not handed to the
executor: a dedicated thread drains every subscription queue until it is empty, then sleeps
``poll_period`` (doubling up to ``idle_poll_period`` while nothing arrives); the executors hand
over one message per wake-up and fall behind at 10 kHz.
log_time is the middleware's receive time, publish_time the sender's source timestamp; gaps in
the publishers' sequence numbers are counted as drops and reported in ``/diagnostics`` and the
bag. The recorder's core (:class:`pfh_ros.bag.recorder.Recorder`: what to record, the bag's
life, drops, pause, the parameters of other nodes, the report) and the bag core
(:mod:`pfh_ros.bag`) are pure; this node adds ROS: topic discovery, subscriptions with QoS
adapted to the publishers (as rosbag2 does), parameter clients, services, ``/diagnostics``.

Services (std_srvs/Trigger): ``~/start``, ``~/stop``, ``~/pause``, ``~/resume``. SIGINT and
SIGTERM finish the bag. A write error (unwritable folder, full disk) stops the bag with an
ERROR in ``/diagnostics``; what reached the disk can be completed with ``pfh-bag repair``.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from pfh_ros.bag import WriterOptions, qos_profiles_yaml
from pfh_ros.bag.recorder import ParameterCollection, Recorder, Selection, Topic, next_bag_path
from pfh_ros.cdr import clock_bytes, clock_ns
from pfh_ros.config import RECORDER_NODE
from pfh_ros.drive.diagnostics import ERROR, OK, WARN
from pfh_ros.nodes.common import (
    POLL_SPECS,
    PROGRESS_QOS,
    Receiver,
    SubscriptionClosed,
    adapted_qos,
    config_defaults,
    declare_settings,
    drain,
    message_class,
    run,
)
from pfh_ros.settings import Settings, param, shared

CONFIG = "recorder.yaml"


@dataclass(frozen=True)
class RecorderSettings(Settings):
    """recorder_node's settings (``config/recorder.yaml``)."""

    topics: tuple[str, ...] = param(
        "topics to record; relative names resolve in the node's namespace"
    )
    parameters_from: tuple[str, ...] = param(
        "nodes whose parameters are stored in the bag at its start ([''] for none)"
    )
    topics_regex: str = param(
        "record every topic this regular expression fully matches, "
        "as well as 'topics' (empty: only 'topics')"
    )
    discovery_period: float = param(
        "period of the search for new topics", "s", minimum=0.0, exclusive_minimum=True
    )
    autostart: bool = param("start a bag when the node starts")
    output_folder: str = param("folder in which bags are created")
    bag_name: str = param("name of the next bag (empty: pfh_<local time>)")
    queue_depth: int = param("messages kept per topic between takes", minimum=1)
    poll_period: float = shared(POLL_SPECS["poll_period"])
    idle_poll_period: float = shared(POLL_SPECS["idle_poll_period"])
    parameters_timeout: float = param(
        "wait for the parameters of 'parameters_from'", "s", minimum=0.0
    )
    diagnostics_period: float = param(
        "period of the /diagnostics reports", "s", minimum=0.0, exclusive_minimum=True
    )


#: The same by name (derived from :class:`RecorderSettings`).
RECORDER_SPECS = RecorderSettings.specs()


@dataclass(frozen=True)
class StorageSettings(Settings):
    """How recorder_node writes the bag (ROS parameters ``storage.*``, in
    ``config/recorder.yaml``)."""

    compression: str = param("chunk compression", choices=("zstd", "lz4", "none"))
    chunk_size: int = param("bytes of messages per chunk", "B", minimum=1)
    flush_period: float = param(
        "longest time between flushes to the disk", "s", minimum=0.0, exclusive_minimum=True
    )
    fsync: bool = param("sync the file to the disk at each flush")
    max_bag_size: int = param("bytes per file before a split (0: no split)", "B", minimum=0)
    max_bag_duration: float = param(
        "seconds per file before a split (0: no split)", "s", minimum=0.0
    )


#: The same by name (derived from :class:`StorageSettings`).
STORAGE_SPECS = StorageSettings.specs()


_PARAMETER_POLL = 0.1  # s, how often the parameter services of 'parameters_from' are looked at
_LEVELS = {OK: DiagnosticStatus.OK, WARN: DiagnosticStatus.WARN, ERROR: DiagnosticStatus.ERROR}


def _duration(value: Duration) -> dict[str, int]:
    """A QoS duration as rosbag2 stores it, ``{sec, nsec}``."""
    ns = value.nanoseconds
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_dict(profile: QoSProfile) -> dict[str, Any]:
    """A publisher's QoS as rosbag2 (metadata version 9) stores it."""
    return {
        "history": profile.history.name.lower(),
        "depth": profile.depth,
        "reliability": profile.reliability.name.lower(),
        "durability": profile.durability.name.lower(),
        "deadline": _duration(profile.deadline),
        "lifespan": _duration(profile.lifespan),
        "liveliness": profile.liveliness.name.lower(),
        "liveliness_lease_duration": _duration(profile.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": profile.avoid_ros_namespace_conventions,
    }


class RecorderNode(Node):
    """The recorder; see the module docstring. Parameters: ``config/recorder.yaml``."""

    def __init__(self, **kwargs: Any):
        super().__init__(RECORDER_NODE, **kwargs)
        defaults = config_defaults(self, CONFIG)
        self.settings = declare_settings(self, RecorderSettings, defaults)
        self.storage = declare_settings(self, StorageSettings, defaults, prefix="storage.")
        # [''] is how ROS says "none": an empty list has no type in a parameter file.
        self.settings = self.settings.replace(
            **{
                n: tuple(v for v in getattr(self.settings, n) if v)
                for n in ("topics", "parameters_from")
            }
        )
        self._selection = Selection(
            (self.resolve_topic_name(t) for t in self.settings.topics),
            self.settings.topics_regex,
        )
        options = WriterOptions(
            compression=self.storage.compression,
            chunk_size=self.storage.chunk_size,
            flush_period=self.storage.flush_period,
            fsync=self.storage.fsync,
            max_file_size=self.storage.max_bag_size,
            max_file_duration=self.storage.max_bag_duration,
        )
        simulated = self.get_parameter("use_sim_time").value
        self._recorder = Recorder(options, self.get_fully_qualified_name(), simulated)
        self._lock = threading.Lock()
        self._refused: set[str] = set()
        # every message received is kept: the last take gets what came while it slept
        self._receiver = Receiver(
            "recorder-rx",
            self._take_all,
            self.settings.poll_period,
            self.settings.idle_poll_period,
            self.get_logger(),
            last_take=True,
        )
        # Under use_sim_time the log times are simulated: the recorder takes /clock itself
        # (reliably: it needs every one), with the source timestamp of each.
        self._clock_subscription = (
            self.create_subscription(
                Clock,
                "/clock",
                lambda *_: None,
                QoSProfile(
                    depth=self.settings.queue_depth, reliability=ReliabilityPolicy.RELIABLE
                ),
                callback_group=self._receiver.group,
                raw=True,
            )
            if simulated
            else None
        )
        # ... and says on ~/recorded_until how far it has got, for a clock that must not
        # outrun it (actuator_node's clock.followers).
        self._recorded_until = (
            self.create_publisher(Clock, "~/recorded_until", PROGRESS_QOS) if simulated else None
        )
        self._clock_ns = 0  # the latest simulated instant taken on /clock
        self._reported_ns = 0  # the latest on ~/recorded_until
        self._parameter_clients: dict[str, AsyncParameterClient] = {}
        self._diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        for name, action in (
            ("start", self.start),
            ("stop", self.stop),
            ("pause", self.pause),
            ("resume", self.resume),
        ):
            self.create_service(Trigger, f"~/{name}", lambda _, r, a=action: _respond(a, r))
        if self.settings.autostart:
            ok, message = self.start()
            if not ok:
                self.get_logger().error(message)
        self._receiver.start()
        self._discover()
        # On wall time, also under use_sim_time: a simulated clock that stands (paused, at the
        # end of a run) or runs 1000 times faster must not stop or flood them.
        wall = RosClock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self.settings.discovery_period, self._discover, clock=wall)
        self.create_timer(self.settings.diagnostics_period, self._report, clock=wall)
        self.create_timer(_PARAMETER_POLL, self._collect_parameters, clock=wall)

    # Control

    def start(self) -> tuple[bool, str]:
        """Begin a new bag; returns (success, message)."""
        folder = Path(os.path.expanduser(self.settings.output_folder))
        with self._lock:
            ok, message = self._recorder.start(
                next_bag_path(folder, self.settings.bag_name),
                time.time_ns(),
                time.monotonic(),
                self.settings.parameters_from,
                self.settings.parameters_timeout,
            )
        if ok:
            self.get_logger().info(message)
        return ok, message

    def stop(self) -> tuple[bool, str]:
        """Finish the current bag (metadata.yaml included); returns (success, message)."""
        with self._lock:
            return self._recorder.stop()

    def pause(self) -> tuple[bool, str]:
        """Stop writing messages (they are taken and discarded) until :meth:`resume`."""
        with self._lock:
            return self._recorder.pause()

    def resume(self) -> tuple[bool, str]:
        """Write messages again after :meth:`pause`."""
        with self._lock:
            return self._recorder.resume()

    def destroy_node(self) -> None:
        """Stop the receive thread after a last take, finish the bag, then destroy the node
        (signals and normal ends alike; a second call has nothing left to do)."""
        self._receiver.stop()
        ok, message = self.stop()
        if ok and self.context.ok():
            self.get_logger().info(message)
        elif ok:  # after SIGINT/SIGTERM the context is down and /rosout is gone
            print(f"[recorder_node] {message}", file=sys.stderr)
        super().destroy_node()

    # Topics

    def _discover(self) -> None:
        known = {t.name: t for t in self._recorder.topics}
        added = []
        for name, types in self.get_topic_names_and_types():
            if name in known:
                self._follow_publishers(known[name])
                continue
            if name in self._refused or not self._selection.matches(name):
                continue
            if len(types) != 1:
                self._refuse(name, f"has several types {types}; not recorded")
                continue
            try:
                python_class = message_class(types[0])
            except (ImportError, AttributeError, ValueError):
                self._refuse(name, f"type {types[0]} is not installed; not recorded")
                continue
            offers = [info.qos_profile for info in self.get_publishers_info_by_topic(name)]
            if not offers:
                continue
            added.append(
                Topic(
                    name,
                    types[0],
                    qos_profiles_yaml([qos_dict(p) for p in offers]),
                    subscription=self._subscribe(python_class, name, offers),
                    single_publisher=len(offers) == 1,
                )
            )
        for topic in added:
            with self._lock:
                refused = self._recorder.add(topic)
            if refused:
                self._refuse(topic.name, refused)
            self.get_logger().info(f"recording {topic.name} ({topic.type_name})")

    def _subscribe(self, python_class: type, topic: str, offers: list[QoSProfile]) -> Any:
        return self.create_subscription(
            python_class,
            topic,
            lambda *_: None,
            adapted_qos(offers, self.settings.queue_depth),
            callback_group=self._receiver.group,
            raw=True,
        )

    def _follow_publishers(self, topic: Topic) -> None:
        """Count the publishers (drops are only attributed with one), and subscribe again if
        a new publisher offers less than the subscription requests (a best-effort publisher
        does not talk to a reliable subscription)."""
        offers = [info.qos_profile for info in self.get_publishers_info_by_topic(topic.name)]
        topic.single_publisher = len(offers) <= 1
        if not offers:
            return
        wanted = adapted_qos(offers, self.settings.queue_depth)
        current = topic.subscription.qos_profile
        if (wanted.reliability, wanted.durability) == (current.reliability, current.durability):
            return
        replacement = self._subscribe(topic.subscription.msg_type, topic.name, offers)
        with self._lock:
            with contextlib.suppress(SubscriptionClosed):  # shutting down: nothing to take
                self._drain_locked(topic)
            old, topic.subscription = topic.subscription, replacement
            topic.last_sequence = None
        self.destroy_subscription(old)
        self.get_logger().info(
            f"{topic.name}: subscribed again with "
            f"{wanted.reliability.name.lower()} reliability, "
            f"{wanted.durability.name.lower()} durability for new publishers"
        )

    def _refuse(self, topic: str, why: str) -> None:
        self._refused.add(topic)
        self.get_logger().warning(f"{topic} {why}")

    # Messages

    def _take_all(self) -> int:
        """Take every queued message (under use_sim_time /clock's first); how many."""
        with self._lock:
            if self._clock_subscription is None:
                return sum(self._drain_locked(topic) for topic in self._recorder.topics)
            drain(self._clock_subscription, self._on_clock_locked)
            taken = sum(self._drain_locked(topic) for topic in self._recorder.topics)
            error = self._recorder.release()
            if error:
                self.get_logger().error(f"recording stopped: {error}")
            if self._clock_ns > self._reported_ns:
                self._reported_ns = self._clock_ns
                self._recorded_until.publish(clock_bytes(self._clock_ns))
            return taken

    def _on_clock_locked(self, data: bytes, info: dict[str, Any]) -> None:
        stamp = clock_ns(data)
        self._clock_ns = max(self._clock_ns, stamp)
        self._recorder.clock(info["source_timestamp"], stamp)

    def _drain_locked(self, topic: Topic) -> int:
        def store(data: bytes, info: dict[str, Any]) -> None:
            error = self._recorder.store(topic, data, info)
            if error:
                self.get_logger().error(f"recording stopped: {error}")

        return drain(topic.subscription, store)

    # Other nodes' parameters

    def _parameter_client(self, node_name: str) -> AsyncParameterClient:
        if node_name not in self._parameter_clients:
            self._parameter_clients[node_name] = AsyncParameterClient(self, node_name)
        return self._parameter_clients[node_name]

    def _collect_parameters(self) -> None:
        with self._lock:
            collection = self._recorder.parameters
            if collection is None:
                return
            ask, expired = collection.poll(
                time.monotonic(), lambda n: self._parameter_client(n).services_are_ready()
            )
        for node in expired:
            self._store_parameters(collection, node, None)
        for node in ask:
            self._parameter_client(node).list_parameters(
                callback=lambda future, n=node, c=collection: self._on_list(future, n, c)
            )

    def _on_list(self, future: Future, node: str, collection: ParameterCollection) -> None:
        names = list(future.result().result.names) if future.result() else []
        self._parameter_client(node).get_parameters(
            names, callback=lambda f, n=node, c=collection, k=names: self._on_get(f, n, c, k)
        )

    def _on_get(
        self, future: Future, node: str, collection: ParameterCollection, names: list[str]
    ) -> None:
        values = future.result().values if future.result() else None
        self._store_parameters(
            collection,
            node,
            None
            if values is None
            else {
                name: parameter_value_to_python(value)
                for name, value in zip(names, values, strict=False)
            },
        )

    def _store_parameters(
        self, collection: ParameterCollection, node: str, values: dict[str, Any] | None
    ) -> None:
        with self._lock:
            if self._recorder.parameters is not collection:  # that bag is finished
                return
            warning = self._recorder.store_parameters(node, values)
        if warning:
            self.get_logger().warning(warning)

    # Diagnostics

    def _report(self) -> None:
        with self._lock:
            level, message, values = self._recorder.report(time.monotonic())
            subscriptions = [(t.name, t.subscription) for t in self._recorder.topics]
        if self._clock_subscription is not None:
            subscriptions.append(("/clock", self._clock_subscription))
        # a topic whose reader has not matched a publisher yet (the writer may count it
        # already): what is sent on it now can be lost (docs/simtime.md)
        values["unmatched"] = " ".join(n for n, s in subscriptions if not s.get_publisher_count())
        status = DiagnosticStatus(
            name=f"{self.get_name()}: recorder",
            hardware_id="",
            level=_LEVELS[level],
            message=message,
            values=[KeyValue(key=k, value=v) for k, v in values.items()],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(array)


def _respond(
    action: Callable[[], tuple[bool, str]], response: Trigger.Response
) -> Trigger.Response:
    response.success, response.message = action()
    return response


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``recorder_node``: ``argv`` is the command line as in :data:`sys.argv`
    (default: it), whose ``--ros-args`` rclpy reads; returns the exit status."""
    return run(RecorderNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
