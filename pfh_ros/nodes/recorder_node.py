"""recorder_node: records topics into rosbag2 MCAP bags, losing nothing it can avoid.

Subscriptions are raw (the CDR bytes go to the bag untouched) and are not handed to the
executor: a dedicated thread drains every subscription queue until it is empty, then sleeps
``poll_period`` (doubling up to ``idle_poll_period`` while nothing arrives); the executors hand
over one message per wake-up and fall behind at 10 kHz.
log_time is the middleware's receive time, publish_time the sender's source timestamp; gaps in
the publishers' sequence numbers are counted as drops and reported in ``/diagnostics`` and the
bag. The bag core (:mod:`pfh_ros.bag`) writes the files; this node adds ROS: topic discovery,
QoS adapted to the publishers (as rosbag2 does), the parameters of other nodes, services.

Services (std_srvs/Trigger): ``~/start``, ``~/stop``, ``~/pause``, ``~/resume``. SIGINT and
SIGTERM finish the bag. A write error (unwritable folder, full disk) stops the bag with an
ERROR in ``/diagnostics``; what reached the disk can be completed with ``pfh-bag repair``.
"""

from __future__ import annotations

import datetime
import importlib.metadata
import json
import os
import re
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile
from rclpy.task import Future
from std_srvs.srv import Trigger

from pfh_ros.bag import BagError, BagWriter, WriterOptions, qos_profiles_yaml
from pfh_ros.config import RECORDER_NODE, ConfigError, ParamSpec
from pfh_ros.nodes.common import (
    POLL_SPECS,
    NotSpun,
    SubscriptionClosed,
    adapted_qos,
    config_defaults,
    declare_from_specs,
    drain,
    message_class,
    receive,
    run,
)

CONFIG = "recorder.yaml"

RECORDER_SPECS: dict[str, ParamSpec] = {
    s.name: s
    for s in (
        ParamSpec(
            "topics",
            list,
            "topics to record; relative names resolve in the node's namespace",
            item=str,
        ),
        ParamSpec(
            "parameters_from",
            list,
            "nodes whose parameters are stored in the bag at its start ([''] for none)",
            item=str,
        ),
        ParamSpec(
            "topics_regex",
            str,
            "record every topic this regular expression fully matches, "
            "as well as 'topics' (empty: only 'topics')",
        ),
        ParamSpec(
            "discovery_period",
            float,
            "period of the search for new topics",
            "s",
            minimum=0.0,
            exclusive_minimum=True,
        ),
        ParamSpec("autostart", bool, "start a bag when the node starts"),
        ParamSpec("output_folder", str, "folder in which bags are created"),
        ParamSpec("bag_name", str, "name of the next bag (empty: pfh_<local time>)"),
        ParamSpec("queue_depth", int, "messages kept per topic between takes", minimum=1),
        *POLL_SPECS.values(),
        ParamSpec(
            "parameters_timeout",
            float,
            "wait for the parameters of 'parameters_from'",
            "s",
            minimum=0.0,
        ),
        ParamSpec(
            "diagnostics_period",
            float,
            "period of the /diagnostics reports",
            "s",
            minimum=0.0,
            exclusive_minimum=True,
        ),
    )
}

STORAGE_SPECS: dict[str, ParamSpec] = {
    s.name: s
    for s in (
        ParamSpec("compression", str, "chunk compression", choices=("zstd", "lz4", "none")),
        ParamSpec("chunk_size", int, "bytes of messages per chunk", "B", minimum=1),
        ParamSpec(
            "flush_period",
            float,
            "longest time between flushes to the disk",
            "s",
            minimum=0.0,
            exclusive_minimum=True,
        ),
        ParamSpec("fsync", bool, "sync the file to the disk at each flush"),
        ParamSpec(
            "max_bag_size", int, "bytes per file before a split (0: no split)", "B", minimum=0
        ),
        ParamSpec(
            "max_bag_duration",
            float,
            "seconds per file before a split (0: no split)",
            "s",
            minimum=0.0,
        ),
    )
}


#: The ``pfh_ros`` metadata record: package version, start time, recorder.
RECORD = "pfh_ros"
#: Prefix of the per-node parameter records, ``pfh_ros.parameters:<node>``.
PARAMETERS_RECORD = "pfh_ros.parameters:"
#: The drop counts, written when a bag is finished.
DROPS_RECORD = "pfh_ros.drops"
_PARAMETER_POLL = 0.1  # s, how often the parameter services of 'parameters_from' are looked at


@dataclass
class _Recorded:
    """One subscribed topic and what its sequence numbers told."""

    topic: str
    type_name: str
    subscription: Any
    qos_text: str
    single_publisher: bool = True
    last_sequence: int | None = None
    drops: int = 0


@dataclass
class _ParameterRequest:
    """The request for another node's parameters, stored in the bag at its start."""

    node: str
    client: AsyncParameterClient
    requested: bool = False
    done: bool = False


@dataclass
class _Bag:
    """The bag being written: its writer, its start (monotonic s) and parameter requests."""

    writer: BagWriter
    started: float
    parameter_requests: list[_ParameterRequest] = field(default_factory=list)
    deadline: float = 0.0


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


def package_version() -> str:
    """The installed pfh_ros version."""
    try:
        return importlib.metadata.version("pfh_ros")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


class RecorderNode(Node):
    """The recorder; see the module docstring. Parameters: ``config/recorder.yaml``."""

    def __init__(self, **kwargs: Any):
        super().__init__(RECORDER_NODE, **kwargs)
        defaults = config_defaults(self, CONFIG)
        self.settings = declare_from_specs(self, RECORDER_SPECS, defaults)
        self.storage = declare_from_specs(self, STORAGE_SPECS, defaults, prefix="storage.")
        for name in ("topics", "parameters_from"):
            # [''] is how ROS says "none": an empty list has no type in a parameter file.
            self.settings[name] = [v for v in self.settings[name] if v]
        try:
            self._regex = (
                re.compile(self.settings["topics_regex"])
                if self.settings["topics_regex"]
                else None
            )
        except re.error as exc:
            raise ConfigError("topics_regex", f"not a regular expression: {exc}") from None
        self._options = WriterOptions(
            compression=self.storage["compression"],
            chunk_size=self.storage["chunk_size"],
            flush_period=self.storage["flush_period"],
            fsync=self.storage["fsync"],
            max_file_size=self.storage["max_bag_size"],
            max_file_duration=self.storage["max_bag_duration"],
        )
        self._wanted = {self.resolve_topic_name(t) for t in self.settings["topics"]}
        self._lock = threading.Lock()
        self._recorded: list[_Recorded] = []
        self._refused: set[str] = set()
        self._bag: _Bag | None = None
        self._paused = False
        self._error = ""
        self._last_bag = ""
        self._not_spun = NotSpun()
        self._parameter_clients: dict[str, AsyncParameterClient] = {}
        self._diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        for name, handler in (
            ("start", self._on_start),
            ("stop", self._on_stop),
            ("pause", self._on_pause),
            ("resume", self._on_resume),
        ):
            self.create_service(Trigger, f"~/{name}", handler)
        if self.settings["autostart"]:
            ok, message = self.start()
            if not ok:
                self.get_logger().error(message)
        self._stop_event = threading.Event()
        self._receiver = threading.Thread(
            target=self._receive_loop, name="recorder-rx", daemon=True
        )
        self._receiver.start()
        self._discover()
        self.create_timer(self.settings["discovery_period"], self._discover)
        self.create_timer(self.settings["diagnostics_period"], self._report)
        self.create_timer(_PARAMETER_POLL, self._collect_parameters)

    # Control

    def start(self) -> tuple[bool, str]:
        """Begin a new bag; returns (success, message)."""
        with self._lock:
            if self._bag is not None:
                return False, f"already recording to {self._bag.writer.path}"
            folder = Path(os.path.expanduser(self.settings["output_folder"]))
            try:
                writer = BagWriter(
                    self._bag_path(folder),
                    self._options,
                    library=f"pfh_ros/{package_version()} recorder_node",
                )
                now = time.time_ns()
                writer.add_metadata(
                    RECORD,
                    {
                        "version": package_version(),
                        "start_time": str(now),
                        "start_time_utc": datetime.datetime.fromtimestamp(
                            now / 1e9, tz=datetime.timezone.utc
                        ).isoformat(),
                        "recorder": self.get_fully_qualified_name(),
                    },
                )
                for entry in self._recorded:
                    writer.add_topic(entry.topic, entry.type_name, entry.qos_text)
            except BagError as exc:
                self._error = str(exc)
                return False, str(exc)
            for entry in self._recorded:
                entry.drops = 0
            self._bag = _Bag(
                writer=writer,
                started=time.monotonic(),
                deadline=time.monotonic() + self.settings["parameters_timeout"],
                parameter_requests=[
                    _ParameterRequest(node=n, client=self._parameter_client(n))
                    for n in self.settings["parameters_from"]
                ],
            )
            self._paused = False
            self._error = ""
            self._last_bag = str(writer.path)
        self.get_logger().info(f"recording to {writer.path}")
        return True, f"recording to {writer.path}"

    def stop(self) -> tuple[bool, str]:
        """Finish the current bag (metadata.yaml included); returns (success, message)."""
        with self._lock:
            bag, self._bag = self._bag, None
            self._paused = False
            if bag is None:
                return False, "not recording"
            return self._finish(bag)

    def pause(self) -> tuple[bool, str]:
        """Stop writing messages (they are taken and discarded) until :meth:`resume`."""
        with self._lock:
            if self._bag is None:
                return False, "not recording"
            if self._paused:
                return False, "already paused"
            self._paused = True
            return True, f"paused {self._bag.writer.path}"

    def resume(self) -> tuple[bool, str]:
        """Write messages again after :meth:`pause`."""
        with self._lock:
            if self._bag is None or not self._paused:
                return False, "not paused"
            self._paused = False
            return True, f"recording to {self._bag.writer.path}"

    def destroy_node(self) -> None:
        """Stop the receive thread after a last take, finish the bag, then destroy the node
        (signals and normal ends alike; a second call has nothing left to do)."""
        self._stop_event.set()
        self._receiver.join()
        ok, message = self.stop()
        if ok and self.context.ok():
            self.get_logger().info(message)
        elif ok:  # after SIGINT/SIGTERM the context is down and /rosout is gone
            print(f"[recorder_node] {message}", file=sys.stderr)
        super().destroy_node()

    # Service handlers

    def _trigger(
        self, action: Callable[[], tuple[bool, str]], response: Trigger.Response
    ) -> Trigger.Response:
        response.success, response.message = action()
        return response

    def _on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        return self._trigger(self.start, response)

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        return self._trigger(self.stop, response)

    def _on_pause(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        return self._trigger(self.pause, response)

    def _on_resume(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        return self._trigger(self.resume, response)

    # Internals (the lock is held where a name ends in _locked or says so)

    def _bag_path(self, folder: Path) -> Path:
        if self.settings["bag_name"]:
            return folder / self.settings["bag_name"]
        stem = f"pfh_{time.strftime('%Y_%m_%d-%H_%M_%S')}"
        path, n = folder / stem, 0
        while path.exists():
            n += 1
            path = folder / f"{stem}_{n}"
        return path

    def _parameter_client(self, node_name: str) -> AsyncParameterClient:
        if node_name not in self._parameter_clients:
            self._parameter_clients[node_name] = AsyncParameterClient(self, node_name)
        return self._parameter_clients[node_name]

    def _finish(self, bag: _Bag) -> tuple[bool, str]:
        writer = bag.writer
        drops = {e.topic: e.drops for e in self._recorded if e.single_publisher}
        unknown = [e.topic for e in self._recorded if not e.single_publisher]
        try:
            writer.add_metadata(
                DROPS_RECORD,
                {
                    **{t: str(n) for t, n in drops.items()},
                    "total": str(sum(drops.values())),
                    "not_detected": " ".join(unknown),
                },
            )
            writer.close()
        except BagError as exc:
            self._error = str(exc)
            try:
                writer.close()
            except BagError:
                pass
            return False, f"bag {writer.path} stopped by an error: {exc}"
        return True, (
            f"finished {writer.path}: {writer.message_count} messages, "
            f"{sum(drops.values())} dropped"
        )

    def _matches(self, topic: str) -> bool:
        return topic in self._wanted or (
            self._regex is not None and self._regex.fullmatch(topic) is not None
        )

    def _discover(self) -> None:
        known = {e.topic: e for e in self._recorded}
        added = []
        for topic, types in self.get_topic_names_and_types():
            if topic in known:
                self._follow_publishers(known[topic])
                continue
            if topic in self._refused or not self._matches(topic):
                continue
            if len(types) != 1:
                self._refuse(topic, f"has several types {types}; not recorded")
                continue
            try:
                python_class = message_class(types[0])
            except (ImportError, AttributeError, ValueError):
                self._refuse(topic, f"type {types[0]} is not installed; not recorded")
                continue
            offers = [info.qos_profile for info in self.get_publishers_info_by_topic(topic)]
            if not offers:
                continue
            added.append(
                _Recorded(
                    topic=topic,
                    type_name=types[0],
                    subscription=self._subscribe(python_class, topic, offers),
                    qos_text=qos_profiles_yaml([qos_dict(p) for p in offers]),
                    single_publisher=len(offers) == 1,
                )
            )
        if not added:
            return
        with self._lock:
            if self._bag is not None:
                for entry in added:
                    try:
                        self._bag.writer.add_topic(entry.topic, entry.type_name, entry.qos_text)
                    except BagError as exc:
                        self._refuse(entry.topic, str(exc))
            self._recorded = self._recorded + added
        for entry in added:
            self.get_logger().info(f"recording {entry.topic} ({entry.type_name})")

    def _subscribe(self, python_class: type, topic: str, offers: list[QoSProfile]) -> Any:
        return self.create_subscription(
            python_class,
            topic,
            lambda *_: None,
            adapted_qos(offers, self.settings["queue_depth"]),
            callback_group=self._not_spun,
            raw=True,
        )

    def _follow_publishers(self, entry: _Recorded) -> None:
        """Count the publishers (drops are only attributed with one), and subscribe again if
        a new publisher offers less than the subscription requests (a best-effort publisher
        does not talk to a reliable subscription)."""
        offers = [info.qos_profile for info in self.get_publishers_info_by_topic(entry.topic)]
        entry.single_publisher = len(offers) <= 1
        if not offers:
            return
        wanted = adapted_qos(offers, self.settings["queue_depth"])
        current = entry.subscription.qos_profile
        if (wanted.reliability, wanted.durability) == (current.reliability, current.durability):
            return
        replacement = self._subscribe(entry.subscription.msg_type, entry.topic, offers)
        with self._lock:
            self._drain_locked(entry)
            old, entry.subscription = entry.subscription, replacement
            entry.last_sequence = None
        self.destroy_subscription(old)
        self.get_logger().info(
            f"{entry.topic}: subscribed again with "
            f"{wanted.reliability.name.lower()} reliability, "
            f"{wanted.durability.name.lower()} durability for new publishers"
        )

    def _refuse(self, topic: str, why: str) -> None:
        self._refused.add(topic)
        self.get_logger().warning(f"{topic} {why}")

    def _receive_loop(self) -> None:
        receive(
            self._stop_event,
            self._take_all,
            self.settings["poll_period"],
            self.settings["idle_poll_period"],
        )
        self._take_all()  # what arrived while it slept: every message received is kept

    def _take_all(self) -> int:
        with self._lock:
            return sum(self._drain_locked(entry) for entry in self._recorded)

    def _drain_locked(self, entry: _Recorded) -> int:
        try:
            return drain(
                entry.subscription, lambda data, info: self._store_locked(entry, data, info)
            )
        except BagError as exc:
            self._fail_locked(exc)
        except SubscriptionClosed:  # shutting down: nothing more to take
            self._stop_event.set()
        return 0

    def _store_locked(self, entry: _Recorded, data: bytes, info: dict[str, Any]) -> None:
        sequence = info.get("publication_sequence_number")
        if sequence is not None:
            if (
                entry.last_sequence is not None
                and sequence > entry.last_sequence + 1
                and entry.single_publisher
            ):
                entry.drops += sequence - entry.last_sequence - 1
            entry.last_sequence = sequence
        if self._bag is None or self._paused:
            return
        self._bag.writer.write(
            entry.topic, data, info["received_timestamp"], info["source_timestamp"], sequence or 0
        )

    def _fail_locked(self, exc: BagError) -> None:
        bag, self._bag = self._bag, None
        self._error = str(exc)
        self.get_logger().error(f"recording stopped: {exc}")
        if bag is not None:
            try:
                bag.writer.close()
            except BagError:
                pass

    def _collect_parameters(self) -> None:
        with self._lock:
            bag = self._bag
        if bag is None:
            return
        late = time.monotonic() > bag.deadline
        for request in bag.parameter_requests:
            if request.done or request.requested:
                if late and not request.done:
                    self._store_parameters(bag, request, None)
                continue
            if request.client.services_are_ready():
                request.requested = True
                request.client.list_parameters(
                    callback=lambda future, r=request, b=bag: self._on_list(future, r, b)
                )
            elif late:
                self._store_parameters(bag, request, None)

    def _on_list(self, future: Future, request: _ParameterRequest, bag: _Bag) -> None:
        names = list(future.result().result.names) if future.result() else []
        request.client.get_parameters(
            names, callback=lambda f, r=request, b=bag, n=names: self._on_get(f, r, b, n)
        )

    def _on_get(
        self, future: Future, request: _ParameterRequest, bag: _Bag, names: list[str]
    ) -> None:
        values = future.result().values if future.result() else None
        self._store_parameters(
            bag,
            request,
            None
            if values is None
            else {
                name: json.dumps(parameter_value_to_python(value), default=list)
                for name, value in zip(names, values, strict=False)
            },
        )

    def _store_parameters(
        self, bag: _Bag, request: _ParameterRequest, values: dict[str, str] | None
    ) -> None:
        if request.done:
            return
        request.done = True
        if values is None:
            values = {"unavailable": f"no answer within {self.settings['parameters_timeout']} s"}
            self.get_logger().warning(f"parameters of {request.node} not recorded: no answer")
        try:
            bag.writer.add_metadata(PARAMETERS_RECORD + request.node, values)
        except BagError as exc:
            self.get_logger().warning(f"parameters of {request.node} not recorded: {exc}")

    def _report(self) -> None:
        with self._lock:
            bag, paused, error = self._bag, self._paused, self._error
            recorded = list(self._recorded)
            drops = sum(e.drops for e in recorded)
            written = bag.writer.message_count if bag else 0
            path = str(bag.writer.path) if bag else self._last_bag
            elapsed = time.monotonic() - bag.started if bag else 0.0
        status = DiagnosticStatus(name=f"{self.get_name()}: recorder", hardware_id="")
        if error:
            status.level, status.message = DiagnosticStatus.ERROR, error
        elif drops:
            status.level, status.message = DiagnosticStatus.WARN, f"{drops} messages dropped"
        else:
            status.level = DiagnosticStatus.OK
            status.message = "paused" if paused else "recording" if bag else "idle"
        values = {
            "state": "paused" if paused else "recording" if bag else "idle",
            "bag": path,
            "messages": str(written),
            "dropped": str(drops),
            "messages_per_s": f"{written / elapsed:.1f}" if elapsed > 0 else "0.0",
            "topics": " ".join(e.topic for e in recorded),
        }
        values.update({f"dropped {e.topic}": str(e.drops) for e in recorded if e.drops})
        values.update(
            {
                f"drops not detected {e.topic}": "several publishers"
                for e in recorded
                if not e.single_publisher
            }
        )
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(array)


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``recorder_node``: ``argv`` is the command line as in :data:`sys.argv`
    (default: it), whose ``--ros-args`` rclpy reads; returns the exit status."""
    return run(RecorderNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
