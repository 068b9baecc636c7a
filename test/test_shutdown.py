"""Shutdown as supervisors deliver it (issue 9): each node, started in its own process group as
launch, systemd or a terminal start it, gets the signal bursts they send (a terminal's Ctrl-C
to the group and launch's own SIGINT 30 ms later, SIGINT then SIGTERM, repeated SIGTERMs,
SIGHUP, a user hammering Ctrl-C) while it imports (before ``rclpy.init``), while it builds
itself, while it runs and while it stops. Each run must end with status 0, no traceback on
stderr, before launch escalates (5 s), with the shutdown done once; the recorder's bag must
then be complete for two independent readers (rosbags, and mcap's seeking reader, which needs
the summary and footer) and hold every message it received before the signal.
"""

from __future__ import annotations

import signal
import threading
import time
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from rcl_interfaces.srv import ListParameters
from rclpy.duration import Duration
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from rosutil import Burst, deliver, executable, spinning_node, start, wait_exit, wait_for
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from pfh_ros.nodes import stopping

pytestmark = pytest.mark.ros

NODES = ("actuator_node", "waveform_node", "recorder_node", "replay_node", "foxglove_node")
#: launch's sigterm_timeout: a node still running this long after its SIGINT gets SIGTERM.
LAUNCH_TIMEOUT = 5.0
START_TIMEOUT = 30.0  # s for a node to start on a busy machine
INT, TERM, HUP = signal.SIGINT, signal.SIGTERM, signal.SIGHUP

BURSTS: dict[str, Burst] = {
    "SIGINT": [(0.0, INT, False)],
    "ctrl-c-under-launch": [(0.0, INT, True), (0.03, INT, False)],
    "SIGINT-then-SIGTERM": [(0.0, INT, False), (0.2, TERM, False)],
    "SIGTERM-twice": [(0.0, TERM, False), (0.03, TERM, False)],
    "SIGHUP": [(0.0, HUP, True)],
}
#: Ctrl-C, then 30 more signals of all three kinds 40 ms apart (to the group and to the
#: process in turn), over the whole shutdown.
HAMMERED: Burst = [(0.0, INT, True)] + [
    (0.04, (INT, TERM, HUP)[i % 3], i % 2 == 0) for i in range(30)
]

REPLAYED = "/shutdown_test_replayed"
RECORDED = "/voltage_cmd"  # one of the recorder's default topics


@pytest.fixture(scope="module")
def ros():
    with spinning_node("shutdown_test") as node:
        yield node


@pytest.fixture
def played_bag(tmp_path, make_cdr, write_bag) -> Path:
    """A bag of 1 s of Float64 at 1 kHz, for replay_node to play in a loop."""
    path = tmp_path / "played"
    t0 = 1_700_000_000_000_000_000
    write_bag(
        path,
        (
            (REPLAYED, "std_msgs/msg/Float64", make_cdr("float", i)[0], t0 + i * 10**6, t0)
            for i in range(1000)
        ),
    )
    return path


def command(name: str, folder: Path, played_bag: Path) -> list[str]:
    args = {
        "actuator_node": ["rate_hz:=100.0"],
        "waveform_node": ["rate_hz:=100.0"],
        "recorder_node": [
            f"output_folder:={folder}",
            "bag_name:=bag",
            "parameters_from:=['']",
        ],
        "replay_node": [f"bag:={played_bag}", "loop:=true"],
        "foxglove_node": ["port:=0"],
    }[name]
    result = [executable(name), "--ros-args"]
    for arg in args:
        result += ["-p", arg]
    return result


class Probe:
    """What the test sees of a running node: the messages of the topic it publishes (or, for
    the recorder, a publisher of a topic it records, fed from a thread on request; for the
    bridge, which publishes nothing to ROS, an answer of its parameter service: its executor
    serves it only once the node is built and its server listening)."""

    TOPICS = {
        "actuator_node": ("/stage_displacements", JointState),
        "waveform_node": ("/voltage_cmd", Float64),
        "replay_node": (REPLAYED, Float64),
    }

    def __init__(self, node, name: str, make_cdr):
        self.node, self.name, self.make_cdr = node, name, make_cdr
        self.received = 0
        self.sent: list[bytes] = []
        self._feeding = threading.Event()
        self._feeder: threading.Thread | None = None
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self._answer = None
        if name == "recorder_node":
            self.publisher = node.create_publisher(Float64, RECORDED, qos)
            self.entity = self.publisher
        elif name == "foxglove_node":
            self.entity = node.create_client(ListParameters, f"/{name}/list_parameters")
        else:
            topic, kind = self.TOPICS[name]
            self.entity = node.create_subscription(kind, topic, self._count, qos, raw=True)

    def _count(self, data) -> None:
        self.received += 1

    def ready(self) -> bool:
        if self.name == "recorder_node":
            return self.publisher.get_subscription_count() > 0
        if self.name == "foxglove_node":
            if self._answer is None and self.entity.service_is_ready():
                self._answer = self.entity.call_async(ListParameters.Request())
            return self._answer is not None and self._answer.done()
        return self.received > 0

    def publish(self, count: int) -> None:
        """Publish ``count`` messages and wait until the recorder has acknowledged them all."""
        for _ in range(count):
            self._publish_one()
        assert self.publisher.wait_for_all_acked(Duration(seconds=10)), "not acknowledged"

    def feed(self) -> None:
        """Keep publishing from a thread (every 2 ms) until :meth:`close`."""
        self._feeding.set()
        self._feeder = threading.Thread(target=self._feed, daemon=True)
        self._feeder.start()

    def _feed(self) -> None:
        while self._feeding.is_set():
            self._publish_one()
            time.sleep(0.002)

    def _publish_one(self) -> None:
        data = self.make_cdr("float", len(self.sent))[0]
        self.publisher.publish(data)
        self.sent.append(data)

    def close(self) -> None:
        self._feeding.clear()
        if self._feeder is not None:
            self._feeder.join()
        if self.name == "recorder_node":
            self.node.destroy_publisher(self.publisher)
        elif self.name == "foxglove_node":
            self.node.destroy_client(self.entity)
        else:
            self.node.destroy_subscription(self.entity)


def check_exit(status: int, err: str, once: bool = True) -> None:
    """Status 0, no traceback, no rclpy error; the shutdown logged once (when the node got as
    far as running: ``once``), at most once otherwise."""
    assert status == 0, f"exit status {status}\n{err}"
    assert "Traceback" not in err, err
    assert "RCLError" not in err and "context is invalid" not in err, err
    count = err.count(": shutting down")
    assert count == 1 if once else count <= 1, err


def read_bag(folder: Path) -> list[bytes]:
    """The recorded ``RECORDED`` messages, after checking that the bag is complete: a
    metadata.yaml whose counts match, and every file read in full by rosbags and by mcap's
    seeking reader (summary and footer present) to the same messages."""
    meta_path = folder / "metadata.yaml"
    assert meta_path.exists(), f"no metadata.yaml in {folder}: {sorted(folder.iterdir())}"
    meta = yaml.safe_load(meta_path.read_text())["rosbag2_bagfile_information"]
    counts = {
        t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]
    }
    with AnyReader([folder]) as reader:
        by_rosbags: dict[str, list[bytes]] = {}
        for connection, _, raw in reader.messages():
            by_rosbags.setdefault(connection.topic, []).append(bytes(raw))
    by_mcap: dict[str, list[bytes]] = {}
    for name in meta["relative_file_paths"]:
        with open(folder / name, "rb") as stream:
            mcap = make_reader(stream)
            assert mcap.get_summary() is not None, f"{name} has no summary"
            for _, channel, message in mcap.iter_messages(log_time_order=False):
                by_mcap.setdefault(channel.topic, []).append(message.data)
    assert by_mcap == by_rosbags
    assert {t: len(m) for t, m in by_rosbags.items()} == {t: n for t, n in counts.items() if n}
    return by_rosbags.get(RECORDED, [])


def check_recorded(folder: Path, probe: Probe, acknowledged: int) -> None:
    """The bag (if the recorder got as far as starting one) is complete and holds, in order
    and without a gap, at least the ``acknowledged`` messages it received before the signal."""
    bag = folder / "bag"
    if not bag.exists():
        assert acknowledged == 0
        return
    recorded = read_bag(bag)
    assert len(recorded) >= acknowledged
    assert recorded == probe.sent[: len(recorded)]


def run_node(name, folder, played_bag):
    return start(command(name, folder, played_bag), start_new_session=True)


@pytest.mark.parametrize("burst", list(BURSTS), ids=list(BURSTS))
@pytest.mark.parametrize("name", NODES)
def test_a_running_node_stops_cleanly(ros, make_cdr, played_bag, tmp_path, name, burst):
    """While it runs (and, for the recorder, while messages keep arriving)."""
    probe = Probe(ros, name, make_cdr)
    process = run_node(name, tmp_path, played_bag)
    acknowledged = 0
    try:
        wait_for(probe.ready, START_TIMEOUT, what=f"{name} to run")
        if name == "recorder_node":
            probe.publish(200)
            acknowledged = len(probe.sent)
            probe.feed()
        deliver(process, BURSTS[burst])
        status, _, err = wait_exit(process, LAUNCH_TIMEOUT)
    finally:
        wait_exit(process, 0.1)
        probe.close()
    check_exit(status, err)
    if name == "recorder_node":
        assert err.count("finished ") == 1, err
        check_recorded(tmp_path, probe, acknowledged)


@pytest.mark.parametrize("name", NODES)
def test_ctrl_c_hammered_during_the_shutdown(ros, make_cdr, played_bag, tmp_path, name):
    """One Ctrl-C, then 30 more signals of all three kinds 40 ms apart, over the shutdown."""
    probe = Probe(ros, name, make_cdr)
    process = run_node(name, tmp_path, played_bag)
    acknowledged = 0
    try:
        wait_for(probe.ready, START_TIMEOUT, what=f"{name} to run")
        if name == "recorder_node":
            probe.publish(100)
            acknowledged = len(probe.sent)
        deliver(process, HAMMERED)
        status, _, err = wait_exit(process, LAUNCH_TIMEOUT)
    finally:
        wait_exit(process, 0.1)
        probe.close()
    check_exit(status, err)
    if name == "recorder_node":
        check_recorded(tmp_path, probe, acknowledged)


def importing_ros(pid: int) -> bool:
    """Whether the process has loaded a ROS library: it is importing rclpy (or the message
    packages), before ``rclpy.init``."""
    try:
        maps = Path(f"/proc/{pid}/maps").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return True
    return "rclpy" in maps or "librcl" in maps or "rosidl" in maps


#: When (s after the node began to import rclpy) and which burst.
START_UP = {
    "importing-ctrl-c": (0.0, "ctrl-c-under-launch"),
    "importing-SIGHUP": (0.0, "SIGHUP"),
    "+1s-ctrl-c": (1.0, "ctrl-c-under-launch"),
}


@pytest.mark.parametrize("when", list(START_UP))
@pytest.mark.parametrize("name", NODES)
def test_a_signal_during_start_up(ros, make_cdr, played_bag, tmp_path, name, when):
    """A burst while the node imports rclpy (before ``rclpy.init``), and a given time later
    (its imports still, its initialisation or construction, or just after, depending on the
    node and the machine's load)."""
    later, burst = START_UP[when]
    process = run_node(name, tmp_path, played_bag)
    try:
        wait_for(lambda: importing_ros(process.pid), START_TIMEOUT, what="ROS imports")
        time.sleep(later)  # the point is when the signal comes, not a condition
        deliver(process, BURSTS[burst])
        status, _, err = wait_exit(process, LAUNCH_TIMEOUT)
    finally:
        wait_exit(process, 0.1)
    check_exit(status, err, once=False)
    if name == "recorder_node" and (tmp_path / "bag").exists():
        read_bag(tmp_path / "bag")


@pytest.mark.parametrize("attempt", range(3))
def test_recorder_stopped_while_it_starts_its_bag(ros, make_cdr, tmp_path, attempt):
    """SIGINT the moment the recorder's bag appears (the node is still being built): the bag
    is finished all the same, metadata.yaml included."""
    process = run_node("recorder_node", tmp_path, tmp_path)
    try:
        wait_for(lambda: (tmp_path / "bag").exists(), START_TIMEOUT, what="the bag")
        deliver(process, BURSTS["SIGINT"])
        status, _, err = wait_exit(process, LAUNCH_TIMEOUT)
    finally:
        wait_exit(process, 0.1)
    check_exit(status, err, once=False)
    assert read_bag(tmp_path / "bag") == []
    assert err.count("finished ") == 1, err


@pytest.mark.parametrize(
    "argv, orig_argv, expected",
    [
        (["/venv/bin/recorder_node"], ["/venv/bin/python", "/venv/bin/recorder_node"], True),
        (["/install/pfh_ros/lib/pfh_ros/actuator_node"], ["python3", "x"], True),
        (["-m"], ["python", "-m", "pfh_ros.nodes.waveform_node", "--ros-args"], True),
        (["-m"], ["python", "-X", "dev", "-mpfh_ros.nodes.replay_node"], True),
        (["/venv/bin/pytest"], ["python", "/venv/bin/pytest", "-m", "ros"], False),
        (["-m"], ["python", "-m", "pytest", "-m", "pfh_ros.nodes.replay_node"], False),
        (["-m"], ["python", "-m", "pfh_ros.nodes.common"], False),
        (["-c"], ["python", "-c", "import pfh_ros.nodes.recorder_node"], False),
        (["/venv/bin/pfh-bag"], ["python", "/venv/bin/pfh-bag", "play"], False),
        (["/usr/bin/foo_node"], ["python", "/usr/bin/foo_node"], False),
    ],
)
def test_only_a_process_started_as_a_node_takes_the_signals_at_import(argv, orig_argv, expected):
    """A test or a tool that imports the nodes keeps its own Ctrl-C."""
    assert stopping.started_as_node(argv, orig_argv) is expected
