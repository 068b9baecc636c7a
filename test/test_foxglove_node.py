"""foxglove_node over real DDS and a real WebSocket: the installed console scripts started as
processes in an isolated ROS domain (test/rosutil.py), watched by a client of the Foxglove
WebSocket protocol written here with ``websockets`` and by a plain rclpy subscriber. Messages
are decoded with mcap_ros2 from the schema text the server advertises, the robot description
with yourdfpy, and client messages are serialized by rosbags: none of it is our code."""

from __future__ import annotations

import io
import json
import re
import signal
import socket
import struct
import time
import uuid

import pytest
import rclpy
import rosutil
import yourdfpy
from mcap_ros2._dynamic import generate_dynamic
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from support import REPO, rosbag2_reference
from websockets.sync.client import connect

from pfh_ros.model.names import STAGES

pytestmark = pytest.mark.ros

SUBPROTOCOL = "foxglove.sdk.v1"
LAYOUT = REPO / "config" / "foxglove" / "pfh_layout.json"
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FoxgloveClient:
    """The protocol's client side: serverInfo, advertisements, subscriptions, message data,
    status messages, and client channels."""

    def __init__(self, port: int, timeout: float = 60.0):
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.ws = connect(
                    f"ws://127.0.0.1:{port}",
                    subprotocols=[SUBPROTOCOL],
                    open_timeout=5,
                    legacy=True,  # a connection held across calls, not a with-block
                )
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        self.server_info: dict | None = None
        self.channels: dict[str, dict] = {}
        self.statuses: list[dict] = []
        self.data: dict[int, list[tuple[int, bytes]]] = {}
        self._next_id = 1

    def pump(self, timeout: float = 0.05) -> None:
        """Read what arrives within ``timeout``."""
        end = time.monotonic() + timeout
        while True:
            try:
                message = self.ws.recv(timeout=max(0.0, end - time.monotonic()))
            except TimeoutError:
                return
            if isinstance(message, bytes):
                assert message[0] == 1, f"opcode {message[0]}"
                subscription, stamp = struct.unpack_from("<IQ", message, 1)
                self.data.setdefault(subscription, []).append((stamp, message[13:]))
            else:
                op = json.loads(message)
                if op["op"] == "serverInfo":
                    self.server_info = op
                elif op["op"] == "advertise":
                    self.channels.update({c["topic"]: c for c in op["channels"]})
                elif op["op"] == "status":
                    self.statuses.append(op)

    def wait(self, condition, timeout: float = 30.0, what: str = "condition"):
        return rosutil.wait_for(condition, timeout, spin=self.pump, what=what)

    def subscribe(self, topic: str) -> int:
        channel = self.wait(lambda: self.channels.get(topic), what=f"advertisement of {topic}")
        subscription = self._next_id
        self._next_id += 1
        self.ws.send(
            json.dumps(
                {
                    "op": "subscribe",
                    "subscriptions": [{"id": subscription, "channelId": channel["id"]}],
                }
            )
        )
        return subscription

    def advertise(self, topic: str, schema_name: str) -> int:
        channel = self._next_id
        self._next_id += 1
        self.ws.send(
            json.dumps(
                {
                    "op": "advertise",
                    "channels": [
                        {
                            "id": channel,
                            "topic": topic,
                            "encoding": "cdr",
                            "schemaName": schema_name,
                            "schema": "float64 data\n",
                            "schemaEncoding": "ros2msg",
                        }
                    ],
                }
            )
        )
        return channel

    def publish(self, channel: int, payload: bytes) -> None:
        self.ws.send(b"\x01" + struct.pack("<I", channel) + payload)

    def decoder(self, topic: str):
        channel = self.channels[topic]
        return generate_dynamic(channel["schemaName"], channel["schema"])[channel["schemaName"]]

    def close(self) -> None:
        self.ws.close()


class Probe:
    """A plain rclpy node of the test: subscribes and publishes."""

    def __init__(self):
        self.node = rclpy.create_node(f"probe_{uuid.uuid4().hex[:8]}")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)

    def spin(self) -> None:
        self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture(scope="module")
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


def start_bridge(port: int, *overrides: str):
    command = [rosutil.executable("foxglove_node"), "--ros-args", "-p", f"port:={port}"]
    for override in overrides:
        command += ["-p", override]
    return rosutil.start(command)


def layout_topics() -> set[str]:
    """Every topic the shipped layout refers to (message paths, topic settings, keys)."""
    found: set[str] = set()

    def walk(value):
        if isinstance(value, dict):
            for key, item in value.items():
                if key.startswith("/"):
                    found.add(key)
                walk(item)
        elif isinstance(value, list):
            for item in value:
                walk(item)
        elif isinstance(value, str) and value.startswith("/"):
            found.add(re.match(r"/[A-Za-z0-9_/]+", value).group(0))

    walk(json.loads(LAYOUT.read_text()))
    return found


def test_bridge_forwards_what_ros_receives(ros, tmp_path):
    """Started before the nodes, the bridge advertises their topics as they appear, with the
    rosbag2 schema text; the positions it forwards are those a plain subscriber receives; the
    layout's topics all exist; a client that vanishes leaves everything running; the
    robot description parses as URDF; SIGINT ends the bridge with status 0."""
    port = free_port()
    bridge = start_bridge(port)
    nodes = []
    probe = Probe()
    ros_positions: dict[tuple[int, int], list[float]] = {}

    def on_joints(msg: JointState) -> None:
        ros_positions[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = list(msg.position)

    probe.node.create_subscription(JointState, "stage_displacements", on_joints, RELIABLE)
    try:
        client = FoxgloveClient(port)
        client.wait(lambda: client.server_info, what="serverInfo")
        assert "clientPublish" not in client.server_info["capabilities"]
        for name in ("actuator_node", "waveform_node"):
            nodes.append(rosutil.start([rosutil.executable(name)]))
        client.wait(
            lambda: (
                "/stage_displacements" in client.channels
                and "/generator_output" in client.channels
            ),
            what="the nodes' topics advertised",
        )
        channel = client.channels["/stage_displacements"]
        assert (channel["encoding"], channel["schemaEncoding"]) == ("cdr", "ros2msg")
        assert channel["schemaName"] == "sensor_msgs/msg/JointState"
        assert channel["schema"] == rosbag2_reference("sensor_msgs/msg/JointState")

        joints = client.subscribe("/stage_displacements")
        decode = client.decoder("/stage_displacements")
        bridged: dict[tuple[int, int], list[float]] = {}

        def seen_by_both() -> bool:
            for _, payload in client.data.pop(joints, []):
                msg = decode(payload)
                bridged[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = list(msg.position)
            return len(set(bridged) & set(ros_positions)) >= 500

        def pump_both() -> None:
            client.pump(0.01)
            probe.spin()

        rosutil.wait_for(seen_by_both, 60, pump_both, "500 samples seen by both")
        common = set(bridged) & set(ros_positions)
        assert all(bridged[k] == ros_positions[k] for k in common)
        assert max(abs(bridged[k][2]) for k in common) > 1e-4  # the waveform moves the piston

        missing = layout_topics() - set(client.channels)
        assert not missing, f"the layout refers to topics nobody offers: {missing}"

        description = client.subscribe("/robot_description")
        client.wait(lambda: client.data.get(description), what="the robot description")
        text = client.decoder("/robot_description")(client.data[description][0][1]).data
        robot = yourdfpy.URDF.load(io.StringIO(text), load_meshes=False, build_scene_graph=False)
        kinds = {j.name: j.type for j in robot.robot.joints}
        assert all(kinds[stage] == "prismatic" for stage in STAGES)
        frames = client.subscribe("/tf")
        client.wait(lambda: len(client.data.get(frames, [])) >= 3, what="frames on /tf")

        client.ws.socket.close()  # gone without a goodbye
        time.sleep(1.0)
        assert bridge.poll() is None and all(n.poll() is None for n in nodes)
        second = FoxgloveClient(port)
        joints = second.subscribe("/stage_displacements")
        second.wait(lambda: len(second.data.get(joints, [])) >= 10, what="data for a new client")

        status, _, err = rosutil.stop(bridge, signal.SIGINT)
        assert status == 0, err
        assert "Traceback" not in err
        assert all(n.poll() is None for n in nodes)
        second.close()
    finally:
        probe.close()
        for process in [bridge, *nodes]:
            print(process.args[0], *rosutil.stop(process)[1:])  # shown if the test fails


def _float64_cdr(typestore, value: float) -> bytes:
    msg = typestore.types["std_msgs/msg/Float64"](data=value)
    return bytes(typestore.serialize_cdr(msg, msg.__msgtype__))


@pytest.mark.parametrize("enabled", [False, True])
def test_client_publishing(ros, typestore, enabled):
    """voltage_cmd from a client reaches ROS only with client_publish on (off, the server does
    not offer the capability); with it on, a topic not in client_publish_topics is refused with
    a status message; SIGTERM ends the bridge with status 0."""
    port = free_port()
    bridge = start_bridge(port, f"client_publish:={'true' if enabled else 'false'}")
    probe = Probe()
    received: dict[str, list[float]] = {"/voltage_cmd": [], "/applied_voltage": []}
    for topic, values in received.items():
        probe.node.create_subscription(
            Float64, topic, lambda m, v=values: v.append(m.data), RELIABLE
        )
    try:
        client = FoxgloveClient(port)
        client.wait(lambda: client.server_info, what="serverInfo")
        assert ("clientPublish" in client.server_info["capabilities"]) is enabled
        allowed = client.advertise("/voltage_cmd", "std_msgs/msg/Float64")
        refused = client.advertise("/applied_voltage", "std_msgs/msg/Float64")
        if enabled:
            rosutil.wait_for(
                lambda: probe.node.count_publishers("/voltage_cmd"), 20, probe.spin, "publisher"
            )
            client.wait(lambda: client.statuses, what="the refusal of /applied_voltage")
            assert "/applied_voltage" in client.statuses[0]["message"]
        deadline = time.monotonic() + (20.0 if enabled else 2.0)
        while time.monotonic() < deadline and not received["/voltage_cmd"]:
            client.publish(allowed, _float64_cdr(typestore, 42.5))
            client.publish(refused, _float64_cdr(typestore, 7.0))
            client.pump(0.05)
            probe.spin()
        assert received["/voltage_cmd"][:1] == ([42.5] if enabled else [])
        assert received["/applied_voltage"] == []
        client.close()
        status, _, err = rosutil.stop(bridge, signal.SIGTERM)
        assert status == 0, err
        assert "Traceback" not in err
    finally:
        probe.close()
        rosutil.stop(bridge)


def test_hostile_client_messages_are_refused_and_the_bridge_lives(ros, typestore):
    """With client_publish on, a client's bad topic name, a schema name that names a module
    (``this/msg/Zen``: importing it would print the Zen of Python on the node's stdout), a
    second type on an allowed topic and payloads that are not a Float64 (empty, 1 MB) are
    each refused with a status message naming the reason; the node keeps bridging (a
    good message after them arrives) and SIGTERM still ends it with status 0 (issue 21)."""
    port = free_port()
    bridge = start_bridge(port, "client_publish:=true")
    probe = Probe()
    received: list[float] = []
    probe.node.create_subscription(
        Float64, "/voltage_cmd", lambda m: received.append(m.data), RELIABLE
    )
    try:
        client = FoxgloveClient(port)
        client.wait(lambda: client.server_info, what="serverInfo")

        def refused(what: str, *words: str) -> None:
            client.wait(
                lambda: any(all(w in s["message"] for w in words) for s in client.statuses),
                what=what,
            )

        client.advertise("bad name", "std_msgs/msg/Float64")
        refused("the refusal of a bad topic name", "bad name")
        client.advertise("/position_cmd", "this/msg/Zen")
        refused("the refusal of a module's name as schema", "this/msg/Zen")
        client.advertise("/position_cmd", "std_msgs/msg/String")
        refused("the refusal of a second type", "std_msgs/msg/String", "std_msgs/msg/Float64")
        allowed = client.advertise("/voltage_cmd", "std_msgs/msg/Float64")
        rosutil.wait_for(
            lambda: probe.node.count_publishers("/voltage_cmd"), 20, probe.spin, "publisher"
        )
        for size in (0, 1 << 20):  # nothing, and a Float64 followed by a megabyte
            client.publish(allowed, bytes(size))
            refused(f"the refusal of a {size} B payload", f"{size} B")
        client.publish(allowed, bytes(13))  # 0.0 big endian and a byte of end padding
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and 42.5 not in received:
            client.publish(allowed, _float64_cdr(typestore, 42.5))
            client.pump(0.05)
            probe.spin()
        assert 42.5 in received
        client.close()
        status, out, err = rosutil.stop(bridge, signal.SIGTERM)
        assert status == 0, err
        assert "Traceback" not in err
        assert "Beautiful is better than ugly" not in out
    finally:
        probe.close()
        rosutil.stop(bridge)


def test_max_rate_throttles_each_channel(ros):
    """With max_rate_hz 50, the 1 kHz joint states reach the client at 50 per second or just
    under (a message passes once a full period has gone by since the last one that did)."""
    port = free_port()
    bridge = start_bridge(port, "max_rate_hz:=50.0")
    actuator = rosutil.start([rosutil.executable("actuator_node")])
    try:
        client = FoxgloveClient(port)
        joints = client.subscribe("/stage_displacements")
        client.wait(lambda: len(client.data.get(joints, [])) >= 150, what="150 throttled messages")
        stamps = [stamp for stamp, _ in client.data[joints][20:]]  # after the start-up
        rate = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1e9)
        assert 40.0 < rate <= 50.5
        assert min(b - a for a, b in zip(stamps, stamps[1:], strict=False)) >= 20_000_000
        client.close()
    finally:
        for process in (bridge, actuator):
            rosutil.stop(process)


def test_experiment_live_runs_the_bridge_beside_the_nodes(tmp_path):
    """``pfh-experiment --live`` prints the address, the bridge there offers the actuator's
    joint states while the experiment runs, and the experiment still ends well."""
    port = free_port()
    params = tmp_path / "foxglove.yaml"
    params.write_text(f"/**:\n  ros__parameters:\n    port: {port}\n")
    experiment = rosutil.start(
        [
            rosutil.executable("pfh-experiment"),
            "--live",
            "--foxglove-params",
            str(params),
            "--duration",
            "4",
            "--output",
            str(tmp_path),
        ]
    )
    try:
        client = FoxgloveClient(port)
        joints = client.subscribe("/stage_displacements")
        client.wait(lambda: len(client.data.get(joints, [])) >= 100, what="joint states")
        client.close()
        out, err = experiment.communicate(timeout=120)
    finally:
        rosutil.stop(experiment)
    assert experiment.returncode == 0, err
    assert f"ws://127.0.0.1:{port}" in err
    assert "PHA" in out
