"""foxglove_node: the live view, a Foxglove WebSocket server (foxglove-sdk) beside the device.

Each topic of ``topics`` that appears in the ROS graph (searched every ``discovery_period``) is
advertised as a channel with message encoding ``cdr`` and schema encoding ``ros2msg``, its schema
the text the recorder writes into bags (:func:`pfh_ros.bag.message_definition`), so that the
Foxglove app decodes the live stream and a recorded bag alike. The node subscribes to a topic
only while a client watches its channel, raw: the received CDR bytes are forwarded untouched, at
most ``max_rate_hz`` messages per second per channel. As in recorder_node, the subscriptions are
not handed to the executor: a receive thread takes every queued message, then sleeps.

The 3D view: the URDF (``robot_description_file``, by default the package's
``urdf/pfh_actuator.urdf``) on ``/robot_description`` (std_msgs/String, sent again to each client
that subscribes), and the frames of its links on ``/tf`` (Foxglove FrameTransforms) at
``frame_rate_hz``, from the latest joint positions of ``joint_states_topic`` times
``visual_scale.<joint>``.

Client publishing (``client_publish``, off by default): a client may advertise a channel on a
topic of ``client_publish_topics``, in CDR, with the topic's own type (the one in the graph, or
for actuator_node's inputs their type before the node runs), and each of its messages is
deserialised as that type and published; anything else is refused with a status message and
a warning, and the node goes on. The message classes are the node's own imports
(:data:`CLIENT_TYPES`): a client's schema name is never imported.

The SDK calls the listener on its own threads; the listener only queues the call and wakes the
executor (a guard condition), so that every rclpy call is made by the executor thread.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import foxglove
from foxglove.channels import FrameTransformsChannel
from foxglove.websocket import Capability, ChannelView, Client, ClientChannel, ServerListener
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.subscription import Subscription
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from trajectory_msgs.msg import JointTrajectory

from pfh_ros.bag import BagError, message_definition
from pfh_ros.config import FOXGLOVE_NODE, ConfigError, ParamSpec
from pfh_ros.liveview import (
    RateLimiter,
    UrdfError,
    description_path,
    frame_transforms,
    frames,
    is_loopback,
    parse_joints,
)
from pfh_ros.model.names import STAGES
from pfh_ros.nodes.common import (
    POLL_SPECS,
    Receiver,
    adapted_qos,
    config_defaults,
    declare_from_specs,
    declare_settings,
    drain,
    message_class,
    run,
    trigger,
)
from pfh_ros.settings import Settings, param, shared

CONFIG = "foxglove.yaml"
DESCRIPTION_TOPIC = "/robot_description"
FRAMES_TOPIC = "/tf"
#: The message encoding of the bridged channels and the one accepted from clients.
ENCODING = "cdr"
#: Depth of the publishers that forward the clients' messages.
CLIENT_PUBLISH_DEPTH = 10
#: The largest client message taken (bytes): a trajectory of some thousand points.
CLIENT_MESSAGE_LIMIT = 1 << 20
#: Bytes a client's message may carry after its last field (CDR aligns to at most 4 there).
CDR_END_PADDING = 3
#: The message types a client may publish, by name: the classes are the project's own imports,
#: so a client's schema name is only ever looked up here.
CLIENT_TYPES: dict[str, type] = {
    "std_msgs/msg/Float64": Float64,
    "sensor_msgs/msg/JointState": JointState,
    "trajectory_msgs/msg/JointTrajectory": JointTrajectory,
}
#: The type of each of actuator_node's inputs, for a client that advertises one before the
#: node runs (once it runs, the type in the graph decides).
INPUT_TYPES: dict[str, str] = {
    "voltage_cmd": "std_msgs/msg/Float64",
    "position_cmd": "std_msgs/msg/Float64",
    "joint_commands": "sensor_msgs/msg/JointState",
    "joint_trajectory": "trajectory_msgs/msg/JointTrajectory",
}

_period = dict(unit="s", minimum=0.0, exclusive_minimum=True)


@dataclass(frozen=True)
class FoxgloveSettings(Settings):
    """foxglove_node's settings (``config/foxglove.yaml``); the visual scales are SCALE_SPECS."""

    host: str = param("address the WebSocket server listens on")
    port: int = param(
        "port of the WebSocket server (0: any free one)", "", minimum=0, maximum=65535
    )
    topics: tuple[str, ...] = param("topics bridged once they appear ([''] for none)")
    discovery_period: float = param("period of the search for the topics", **_period)
    max_rate_hz: float = param("most messages per second per channel (0: all)", "Hz", minimum=0.0)
    queue_depth: int = param("messages kept per topic between takes", minimum=1)
    poll_period: float = shared(POLL_SPECS["poll_period"])
    idle_poll_period: float = shared(POLL_SPECS["idle_poll_period"])
    robot_description_file: str = param("URDF file served (empty: the package's URDF)")
    joint_states_topic: str = param("sensor_msgs/JointState topic that moves the URDF")
    frame_rate_hz: float = param(
        "rate of /tf while a client watches it",
        "Hz",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=1000.0,
    )
    client_publish: bool = param("let clients publish to client_publish_topics")
    client_publish_topics: tuple[str, ...] = param("topics clients may publish to ([''] for none)")


#: The same by name (derived from :class:`FoxgloveSettings`).
FOXGLOVE_SPECS = FoxgloveSettings.specs()
SCALE_PREFIX = "visual_scale."
SCALE_SPECS: dict[str, ParamSpec] = {
    stage: ParamSpec(
        stage,
        float,
        f"the {stage} joint's motion in the 3D view, in multiples of the real one",
        minimum=0.0,
        exclusive_minimum=True,
    )
    for stage in STAGES
}


@dataclass
class _Bridged:
    """One ROS topic offered as a channel, and its subscription while someone watches it."""

    topic: str
    type_name: str
    channel: foxglove.Channel
    limiter: RateLimiter
    subscription: Subscription | None = None
    watchers: int = 0


class _Listener(ServerListener):
    """The SDK's callbacks, run on its threads: each is handed to the executor thread."""

    def __init__(self, post: Callable[..., None], node: FoxgloveNode):
        self._post = post
        self._node = node

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self._post(self._node.watch, channel.id, 1)

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        self._post(self._node.watch, channel.id, -1)

    def on_client_advertise(self, client: Client, channel: ClientChannel) -> None:
        self._post(
            self._node.client_advertise,
            client.id,
            channel.id,
            channel.topic,
            channel.encoding,
            channel.schema_name,
        )

    def on_client_unadvertise(self, client: Client, client_channel_id: int) -> None:
        self._post(self._node.client_unadvertise, client.id, client_channel_id)

    def on_message_data(self, client: Client, client_channel_id: int, data: bytes) -> None:
        self._post(self._node.client_message, client.id, client_channel_id, data)


class FoxgloveNode(Node):
    """The live view; see the module docstring. Parameters: ``config/foxglove.yaml``."""

    def __init__(self, **kwargs: Any):
        super().__init__(FOXGLOVE_NODE, **kwargs)
        defaults = config_defaults(self, CONFIG)
        self.settings = declare_settings(self, FoxgloveSettings, defaults)
        self._scales = declare_from_specs(self, SCALE_SPECS, defaults, prefix=SCALE_PREFIX)
        # [''] is how ROS says "none": an empty list has no type in a parameter file.
        self.settings = self.settings.replace(
            **{
                n: tuple(v for v in getattr(self.settings, n) if v)
                for n in ("topics", "client_publish_topics")
            }
        )
        path = description_path(self.settings.robot_description_file)
        self._description = path.read_text()
        try:
            self._joints = parse_joints(self._description)
        except UrdfError as exc:
            raise ConfigError("robot_description_file", f"{path}: {exc}") from None
        self._wanted = [self.resolve_topic_name(t) for t in self.settings.topics]
        self._joint_topic = self.resolve_topic_name(self.settings.joint_states_topic)
        # what a client may name (as written in the settings, or resolved) -> resolved name
        self._publishable = {
            name: resolved
            for t in self.settings.client_publish_topics
            for resolved in [self.resolve_topic_name(t)]
            for name in (t, resolved)
        }
        self._lock = threading.Lock()
        self._bridged: dict[str, _Bridged] = {}
        self._by_channel: dict[int, _Bridged] = {}
        self._refused: set[str] = set()
        self._latest_joints: bytes | None = None
        self._frame_watchers = 0
        self._description_due = False
        self._client_publishers: dict[str, Publisher] = {}
        self._client_channels: dict[tuple[int, int], Publisher] = {}
        self._receiver = Receiver(
            "foxglove-rx",
            self._take_all,
            self.settings.poll_period,
            self.settings.idle_poll_period,
            self.get_logger(),
        )
        self._calls: queue.SimpleQueue = queue.SimpleQueue()
        self._wake = self.create_guard_condition(self._run_calls)

        self._fox = foxglove.Context()
        self._description_channel = foxglove.Channel(
            DESCRIPTION_TOPIC,
            message_encoding=ENCODING,
            schema=self._schema("std_msgs/msg/String"),
            context=self._fox,
        )
        self._frames_channel = FrameTransformsChannel(FRAMES_TOPIC, context=self._fox)
        host, port = self.settings.host, self.settings.port
        if not is_loopback(host):
            self.get_logger().warning(
                f"listening on {host}, not loopback: anyone who reaches this machine can watch"
                + (" and drive the actuator" if self.settings.client_publish else "")
            )
        try:
            self.server = foxglove.start_server(
                name="pfh_ros",
                host=host,
                port=port,
                capabilities=[Capability.ClientPublish] if self.settings.client_publish else [],
                supported_encodings=[ENCODING],
                server_listener=_Listener(self._post, self),
                context=self._fox,
            )
        except RuntimeError as exc:
            raise ConfigError("port", f"cannot listen on {host}:{port}: {exc}") from None
        self.get_logger().info(
            f"Foxglove WebSocket server on ws://{host}:{self.server.port} "
            f"(open {self.server.app_url()})"
        )
        self._receiver.start()
        self._discover()
        self.create_timer(self.settings.discovery_period, self._discover)
        self.create_timer(1.0 / self.settings.frame_rate_hz, self._send_view)

    def destroy_node(self) -> None:
        """Stop the server and the receive thread, then destroy the node."""
        self._receiver.stop()
        self.server.stop()
        super().destroy_node()

    # The SDK's threads hand their calls to the executor

    def _post(self, function: Callable[..., None], *args: Any) -> None:
        self._calls.put((function, args))
        trigger(self._wake)  # False once shutting down: nobody left to serve

    def _run_calls(self) -> None:
        while True:
            try:
                function, args = self._calls.get_nowait()
            except queue.Empty:
                return
            function(*args)

    # Bridged topics

    def _schema(self, type_name: str) -> foxglove.Schema:
        encoding, text = message_definition(type_name)
        return foxglove.Schema(name=type_name, encoding=encoding, data=text.encode())

    def _discover(self) -> None:
        types = dict(self.get_topic_names_and_types())
        for topic in self._wanted:
            if topic in self._bridged or topic in self._refused or topic not in types:
                continue
            type_name = types[topic][0]
            if len(types[topic]) > 1:
                self._refuse(topic, f"has several types {types[topic]}: not bridged")
                continue
            try:
                schema = self._schema(type_name)
                message_class(type_name)
            except (BagError, ImportError, AttributeError) as exc:
                self._refuse(topic, f"not bridged: {exc}")
                continue
            channel = foxglove.Channel(
                topic, message_encoding=ENCODING, schema=schema, context=self._fox
            )
            bridged = _Bridged(topic, type_name, channel, RateLimiter(self.settings.max_rate_hz))
            self._bridged[topic] = bridged
            self._by_channel[channel.id()] = bridged
            self.get_logger().info(f"bridging {topic} ({type_name})")
        self._reconcile()

    def _refuse(self, topic: str, why: str) -> None:
        self._refused.add(topic)
        self.get_logger().warning(f"{topic} {why}")

    def watch(self, channel_id: int, change: int) -> None:
        """A client subscribed to (+1) or left (-1) a channel."""
        if channel_id == self._frames_channel.id():
            self._frame_watchers += change
        elif channel_id == self._description_channel.id() and change > 0:
            self._description_due = True
        elif channel_id in self._by_channel:
            self._by_channel[channel_id].watchers += change
        self._reconcile()

    def _reconcile(self) -> None:
        """Subscribe to the topics someone watches (the joint states also for /tf), and leave
        the others."""
        for bridged in self._bridged.values():
            wanted = bridged.watchers > 0 or (
                bridged.topic == self._joint_topic and self._frame_watchers > 0
            )
            if wanted and bridged.subscription is None:
                offers = [i.qos_profile for i in self.get_publishers_info_by_topic(bridged.topic)]
                subscription = self.create_subscription(
                    message_class(bridged.type_name),
                    bridged.topic,
                    lambda *_: None,
                    adapted_qos(offers, self.settings.queue_depth),
                    callback_group=self._receiver.group,
                    raw=True,
                )
                with self._lock:
                    bridged.subscription = subscription
            elif not wanted and bridged.subscription is not None:
                with self._lock:
                    subscription, bridged.subscription = bridged.subscription, None
                self.destroy_subscription(subscription)

    def _take_all(self) -> int:
        with self._lock:
            return sum(
                drain(b.subscription, lambda data, info, b=b: self._forward(b, data, info))
                for b in self._bridged.values()
                if b.subscription is not None
            )

    def _forward(self, bridged: _Bridged, data: bytes, info: dict[str, Any]) -> None:
        """One message taken (under the lock): to the channel's watchers, within its rate."""
        if bridged.topic == self._joint_topic:
            self._latest_joints = data
        stamp = info["received_timestamp"]
        if bridged.watchers > 0 and bridged.limiter.allow(stamp):
            bridged.channel.log(data, log_time=stamp)

    # The 3D view

    def _send_view(self) -> None:
        if self._description_due:
            self._description_due = False
            self._description_channel.log(serialize_message(String(data=self._description)))
        if self._frame_watchers <= 0:
            return
        data = self._latest_joints
        if data is None:
            positions, stamp = {}, self.get_clock().now().nanoseconds
        else:
            joints = deserialize_message(data, JointState)
            positions = dict(zip(joints.name, joints.position, strict=False))
            stamp = joints.header.stamp.sec * 1_000_000_000 + joints.header.stamp.nanosec
        self._frames_channel.log(
            frame_transforms(frames(self._joints, positions, self._scales), stamp)
        )

    # Client publishing

    def _refuse_client(self, client_id: int, text: str) -> None:
        """A client's advertisement or message refused: a warning, and a status message (the
        SDK sends status to every client; the text names the one it is for)."""
        text = f"client {client_id}: {text}"
        self.get_logger().warning(text, throttle_duration_sec=1.0)
        self.server.publish_status(text, foxglove.StatusLevel.Warning)

    def _client_type(self, topic: str, schema_name: str) -> tuple[str, type | None]:
        """The message class a client may publish on the allowed ``topic`` with
        ``schema_name``, or why not. The type is the topic's own: one in the graph, or the
        project's for its input topics; the class comes from :data:`CLIENT_TYPES`, never from
        the client's string."""
        resolved = self._publishable[topic]
        graph = dict(self.get_topic_names_and_types()).get(resolved)
        if graph:
            if len(graph) > 1:
                return f"{resolved} has several types {graph}", None
            expected = graph[0]
        else:
            expected = INPUT_TYPES.get(resolved.rsplit("/", 1)[-1])
            if expected is None:
                return f"{resolved} is not in the graph yet, so its type is not known", None
        if schema_name != expected:
            return f"schema {schema_name!r}: the type of {resolved} is {expected!r}", None
        if expected not in CLIENT_TYPES:
            return f"{expected!r} is not a type clients may publish", None
        return "", CLIENT_TYPES[expected]

    def client_advertise(
        self, client_id: int, channel_id: int, topic: str, encoding: str, schema_name: str
    ) -> None:
        """A client offers to publish on ``topic``: accepted within the settings, else refused
        with a status message and a warning. The topic must be one of client_publish_topics
        as written there or resolved (a client's string is never resolved: a bad name is not
        on the list), in CDR, with the topic's own type."""
        message_type = None
        if not self.settings.client_publish:
            why = "client publishing is off (client_publish)"
        elif topic not in self._publishable:
            why = f"not in client_publish_topics {sorted(set(self._publishable.values()))}"
        elif encoding != ENCODING:
            why = f"encoding {encoding!r}: only {ENCODING!r} is accepted"
        else:
            why, message_type = self._client_type(topic, schema_name)
        if message_type is None:
            self._refuse_client(client_id, f"refused to publish on {topic!r}: {why}")
            return
        resolved = self._publishable[topic]
        if resolved not in self._client_publishers:
            self._client_publishers[resolved] = self.create_publisher(
                message_type, resolved, CLIENT_PUBLISH_DEPTH
            )
        publisher = self._client_publishers[resolved]
        self._client_channels[(client_id, channel_id)] = publisher
        self.get_logger().info(f"client {client_id} publishes on {resolved} ({schema_name})")

    def client_unadvertise(self, client_id: int, channel_id: int) -> None:
        """A client stopped publishing on one of its channels."""
        self._client_channels.pop((client_id, channel_id), None)

    def client_message(self, client_id: int, channel_id: int, data: bytes) -> None:
        """One message from a client, on a channel that was accepted: deserialised as the
        topic's type and published; one that does not deserialise, carries bytes after the
        message, or is over :data:`CLIENT_MESSAGE_LIMIT`, is refused with a status message."""
        publisher = self._client_channels.get((client_id, channel_id))
        if publisher is None:
            return
        what = f"message of {len(data)} B on {publisher.topic_name}"
        if len(data) > CLIENT_MESSAGE_LIMIT:
            self._refuse_client(client_id, f"{what} refused: over {CLIENT_MESSAGE_LIMIT} B")
            return
        name = publisher.msg_type.__name__
        try:
            message = deserialize_message(data, publisher.msg_type)
            extra = len(data) - len(serialize_message(message))
            if extra > CDR_END_PADDING:
                self._refuse_client(client_id, f"{what} refused: {extra} B after the {name}")
                return
            publisher.publish(message)
        except Exception as exc:  # noqa: BLE001 - any bad payload: refused, the node goes on
            self._refuse_client(
                client_id, f"{what} refused: not a serialized {name} ({type(exc).__name__})"
            )


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``foxglove_node``: ``argv`` is the command line as in :data:`sys.argv`
    (default: it), whose ``--ros-args`` rclpy reads; returns the exit status."""
    return run(FoxgloveNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
