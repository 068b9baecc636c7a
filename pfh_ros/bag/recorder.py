"""The recorder's logic without ROS (no rclpy import here): which topics to record, the life of
a bag (start, pause, resume, stop, a write error), the drops its sequence numbers tell, the
parameters of other nodes stored at its start, and its diagnostics.

recorder_node adapts :class:`Recorder` to ROS: it discovers the topics, subscribes, takes the
messages, asks the other nodes for their parameters and publishes the report; it holds a lock
around every call (a Recorder is not thread-safe). Times are the caller's: ``now_ns`` on the
system clock (the bag's start time), ``monotonic`` seconds for durations and deadlines.

On a simulated clock (``simulated``, the node's use_sim_time) the log and publish times are
simulated (:class:`pfh_ros.simtime.SimStamper`): :meth:`Recorder.clock` gives it each
``/clock`` message, :meth:`Recorder.store` holds a message until its time is settled and
:meth:`Recorder.release` writes those that are.
"""

from __future__ import annotations

import datetime
import importlib.metadata
import json
import re
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pfh_ros.bag.errors import BagError
from pfh_ros.bag.writer import BagWriter, WriterOptions
from pfh_ros.config import ConfigError
from pfh_ros.drive.diagnostics import ERROR, OK, WARN
from pfh_ros.simtime import SimStamper

#: The ``pfh_ros`` metadata record: package version, start time, recorder.
RECORD = "pfh_ros"
#: Prefix of the per-node parameter records, ``pfh_ros.parameters:<node>``.
PARAMETERS_RECORD = "pfh_ros.parameters:"
#: The drop counts, written when a bag is finished.
DROPS_RECORD = "pfh_ros.drops"


def package_version() -> str:
    """The installed pfh_ros version."""
    try:
        return importlib.metadata.version("pfh_ros")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


class Selection:
    """The topics to record: those named (resolved names) and those ``regex`` fully matches
    (empty: none); a bad expression is a ConfigError naming ``topics_regex``."""

    def __init__(self, topics: Iterable[str], regex: str = ""):
        self.topics = set(topics)
        try:
            self.regex = re.compile(regex) if regex else None
        except re.error as exc:
            raise ConfigError("topics_regex", f"not a regular expression: {exc}") from None

    def matches(self, topic: str) -> bool:
        """Whether ``topic`` is to be recorded."""
        return topic in self.topics or (
            self.regex is not None and self.regex.fullmatch(topic) is not None
        )


@dataclass
class Topic:
    """One recorded topic and what its publishers' sequence numbers told. ``subscription`` is
    the adapter's (the core never looks at it)."""

    name: str
    type_name: str
    qos_text: str
    subscription: Any = None
    single_publisher: bool = True
    last_sequence: int | None = None
    drops: int = 0
    received: int = 0  # messages taken, recorded or not (paused, no bag)

    def count(self, sequence: int | None) -> None:
        """A message with the publisher's ``sequence`` number (None: unknown): a gap is that
        many drops, attributed only while the topic has one publisher."""
        self.received += 1
        if sequence is None:
            return
        last = self.last_sequence
        if last is not None and sequence > last + 1 and self.single_publisher:
            self.drops += sequence - last - 1
        self.last_sequence = sequence


@dataclass
class _Request:
    node: str
    asked: float | None = None  # monotonic s of the last ask
    done: bool = False


#: s: a node asked and silent this long is asked again, until the deadline. Fast DDS drops a
#: service's response when its writer has not matched the client's reader within the writer's
#: max_blocking_time (100 ms; rmw_fastrtps_shared_cpp/src/rmw_response.cpp,
#: ``__rmw_send_response``: "client will not receive response"), which a node that has just
#: appeared on a loaded machine can hit: the graph shows its service before that match.
PARAMETER_RETRY = 2.0


class ParameterCollection:
    """The parameters of other nodes asked for at a bag's start, each stored once: at the
    node's first answer, or as unavailable at ``deadline`` (monotonic s)."""

    def __init__(self, nodes: Iterable[str], deadline: float, timeout: float):
        self.requests = [_Request(n) for n in nodes]
        self.deadline = deadline
        self.timeout = timeout

    def poll(self, monotonic: float, ready: Callable[[str], bool]) -> tuple[list[str], list[str]]:
        """``(ask, expired)``: the nodes to ask now (their parameter service is ``ready``, and
        they were not asked or have been silent :data:`PARAMETER_RETRY` since) and those whose
        time is up unanswered (store them unavailable)."""
        late = monotonic > self.deadline
        ask, expired = [], []
        for request in self.requests:
            if request.done:
                continue
            if late:
                expired.append(request.node)
            elif (request.asked is None or monotonic - request.asked >= PARAMETER_RETRY) and ready(
                request.node
            ):
                request.asked = monotonic
                ask.append(request.node)
        return ask, expired

    @property
    def pending(self) -> list[str]:
        """The nodes whose parameters are not stored yet."""
        return [r.node for r in self.requests if not r.done]

    def answer(
        self, node: str, values: Mapping[str, Any] | None, why: str = ""
    ) -> dict[str, str] | None:
        """The record to store for ``node``'s answer (``values`` by name; None: no answer,
        for the reason ``why``, by default the timeout), each value as JSON; None if it was
        stored already."""
        request = next(r for r in self.requests if r.node == node)
        if request.done:
            return None
        request.done = True
        if values is None:
            return {"unavailable": why or f"no answer within {self.timeout} s"}
        return {name: json.dumps(value, default=list) for name, value in values.items()}


def next_bag_path(folder: Path, bag_name: str = "") -> Path:
    """``folder/bag_name``, or with no name ``folder/pfh_<local time>`` (``_<n>`` added until
    it does not exist)."""
    if bag_name:
        return folder / bag_name
    stem = f"pfh_{time.strftime('%Y_%m_%d-%H_%M_%S')}"
    path, n = folder / stem, 0
    while path.exists():
        n += 1
        path = folder / f"{stem}_{n}"
    return path


@dataclass
class _Bag:
    writer: BagWriter
    started: float
    parameters: ParameterCollection


class Recorder:
    """The bag being written and the topics that go into it; see the module docstring.
    ``name`` is the recorder's, stored in the bag."""

    def __init__(self, options: WriterOptions, name: str, simulated: bool = False):
        self.options = options
        self.name = name
        self.stamper: SimStamper[tuple[str, bytes, int]] | None = (
            SimStamper() if simulated else None
        )
        self.topics: list[Topic] = []
        self.paused = False
        self.error = ""
        self.last_bag = ""
        self._bag: _Bag | None = None

    @property
    def writer(self) -> BagWriter | None:
        """The bag being written, None while not recording."""
        return None if self._bag is None else self._bag.writer

    @property
    def parameters(self) -> ParameterCollection | None:
        """The parameter requests of the bag being written."""
        return None if self._bag is None else self._bag.parameters

    def start(
        self,
        path: Path,
        now_ns: int,
        monotonic: float,
        parameters_from: Iterable[str] = (),
        parameters_timeout: float = 0.0,
    ) -> tuple[bool, str]:
        """Begin a bag at ``path``: the ``pfh_ros`` record, every topic known so far; drops
        count from 0. Returns (success, message)."""
        if self._bag is not None:
            return False, f"already recording to {self._bag.writer.path}"
        version = package_version()
        try:
            writer = BagWriter(path, self.options, library=f"pfh_ros/{version} recorder_node")
            writer.add_metadata(
                RECORD,
                {
                    "version": version,
                    "start_time": str(now_ns),
                    "start_time_utc": datetime.datetime.fromtimestamp(
                        now_ns / 1e9, tz=datetime.timezone.utc
                    ).isoformat(),
                    "recorder": self.name,
                },
            )
            for topic in self.topics:
                writer.add_topic(topic.name, topic.type_name, topic.qos_text)
        except BagError as exc:
            self.error = str(exc)
            return False, str(exc)
        for topic in self.topics:
            topic.drops = 0
        self._bag = _Bag(
            writer,
            monotonic,
            ParameterCollection(
                parameters_from, monotonic + parameters_timeout, parameters_timeout
            ),
        )
        self.paused = False
        self.error = ""
        self.last_bag = str(writer.path)
        return True, f"recording to {writer.path}"

    def clock(self, source_ns: int, sim_ns: int) -> None:
        """A ``/clock`` message (simulated): sent at ``source_ns``, the instant ``sim_ns``."""
        self.stamper.clock(source_ns, sim_ns)

    def release(self, final: bool = False) -> str | None:
        """Simulated: write the held messages whose log time is settled (``final``: all of
        them, with the clocks seen so far). A write error stops the bag (returned)."""
        stamped = self.stamper.flush() if final else self.stamper.release()
        if self._bag is None:
            return None
        try:
            for log_time, (name, data, sequence) in stamped:
                self._bag.writer.write(name, data, log_time, log_time, sequence)
        except BagError as exc:
            self.fail(exc)
            return str(exc)
        return None

    def stop(self) -> tuple[bool, str]:
        """Finish the bag: the drops record, then metadata.yaml. Returns (success, message)."""
        if self.stamper is not None:
            self.release(final=True)
        bag, self._bag = self._bag, None
        self.paused = False
        if bag is None:
            return False, "not recording"
        writer = bag.writer
        unanswered = {
            node: bag.parameters.answer(node, None, "the bag was finished before it answered")
            for node in bag.parameters.pending
        }
        drops = {t.name: t.drops for t in self.topics if t.single_publisher}
        unknown = [t.name for t in self.topics if not t.single_publisher]
        try:
            for node, record in unanswered.items():
                writer.add_metadata(PARAMETERS_RECORD + node, record)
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
            self.error = str(exc)
            _close(writer)
            return False, f"bag {writer.path} stopped by an error: {exc}"
        return True, (
            f"finished {writer.path}: {writer.message_count} messages, "
            f"{sum(drops.values())} dropped"
        )

    def pause(self) -> tuple[bool, str]:
        """Stop writing messages (they are taken and discarded) until :meth:`resume`."""
        if self._bag is None:
            return False, "not recording"
        if self.paused:
            return False, "already paused"
        self.paused = True
        return True, f"paused {self._bag.writer.path}"

    def resume(self) -> tuple[bool, str]:
        """Write messages again after :meth:`pause`."""
        if self._bag is None or not self.paused:
            return False, "not paused"
        self.paused = False
        return True, f"recording to {self._bag.writer.path}"

    def add(self, topic: Topic) -> str | None:
        """Record ``topic`` from now on (in the bag being written too); the reason if the bag
        refuses it."""
        self.topics = [*self.topics, topic]
        if self._bag is None:
            return None
        try:
            self._bag.writer.add_topic(topic.name, topic.type_name, topic.qos_text)
        except BagError as exc:
            return str(exc)
        return None

    def store(self, topic: Topic, data: bytes, info: Mapping[str, Any]) -> str | None:
        """One message of ``topic`` with its message info (``publication_sequence_number``,
        ``received_timestamp``: log time, ``source_timestamp``: publish time): counted, and
        written unless paused or not recording. A write error stops the bag (returned)."""
        sequence = info.get("publication_sequence_number")
        topic.count(sequence)
        if self._bag is None or self.paused:
            return None
        if self.stamper is not None:
            self.stamper.add(info["source_timestamp"], (topic.name, data, sequence or 0))
            return None
        try:
            self._bag.writer.write(
                topic.name,
                data,
                info["received_timestamp"],
                info["source_timestamp"],
                sequence or 0,
            )
        except BagError as exc:
            self.fail(exc)
            return str(exc)
        return None

    def fail(self, exc: BagError) -> None:
        """A write error: the bag is closed as far as it goes (``pfh-bag repair`` completes
        it) and the error kept for the report."""
        bag, self._bag = self._bag, None
        self.error = str(exc)
        if bag is not None:
            _close(bag.writer)

    def store_parameters(self, node: str, values: Mapping[str, Any] | None) -> str | None:
        """``node``'s parameters (None: no answer) into the bag being written, once; a
        warning text if they are not recorded."""
        bag = self._bag
        if bag is None:
            return None
        record = bag.parameters.answer(node, values)
        if record is None:
            return None
        try:
            bag.writer.add_metadata(PARAMETERS_RECORD + node, record)
        except BagError as exc:
            return f"parameters of {node} not recorded: {exc}"
        return None if values is not None else f"parameters of {node} not recorded: no answer"

    @property
    def state(self) -> str:
        """idle, recording or paused."""
        return "paused" if self.paused else "recording" if self._bag else "idle"

    def report(self, monotonic: float) -> tuple[int, str, dict[str, str]]:
        """The diagnostics: ``(level, message, values)``; ERROR after a write error, WARN
        with drops."""
        bag = self._bag
        drops = sum(t.drops for t in self.topics)
        written = bag.writer.message_count if bag else 0
        elapsed = monotonic - bag.started if bag else 0.0
        if self.error:
            level, message = ERROR, self.error
        elif drops:
            level, message = WARN, f"{drops} messages dropped"
        else:
            level, message = OK, self.state
        values = {
            "state": self.state,
            "bag": str(bag.writer.path) if bag else self.last_bag,
            "messages": str(written),
            "received": str(sum(t.received for t in self.topics)),
            "dropped": str(drops),
            "messages_per_s": f"{written / elapsed:.1f}" if elapsed > 0 else "0.0",
            "parameters_pending": " ".join(bag.parameters.pending) if bag else "",
            "topics": " ".join(t.name for t in self.topics),
        }
        values.update({f"dropped {t.name}": str(t.drops) for t in self.topics if t.drops})
        values.update(
            {
                f"drops not detected {t.name}": "several publishers"
                for t in self.topics
                if not t.single_publisher
            }
        )
        return level, message, values


def _close(writer: BagWriter) -> None:
    """Close what can be closed after an error."""
    try:
        writer.close()
    except BagError:
        pass
