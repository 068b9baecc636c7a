"""recorder_node as a process, fed over DDS by this test: the bag it writes is read by rosbags
and by mcap with mcap_ros2's decoder; SIGINT/SIGTERM finish it; SIGKILL then repair keeps all
but the last flush_period; drops are counted; services and errors behave."""

import shutil
import signal
import sys
import time
import uuid

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.duration import Duration
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbag2_yaml import check_bag
from rosbags.highlevel import AnyReader
from rosutil import executable, spinning_node, start, stop, wait_for
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger
from support import rosbag2_reference, run_tool, small_disk

from pfh_ros.bag import BagReader, repair

pytestmark = pytest.mark.ros

#: A history that holds every message a test sends: none is lost while the recorder lags.
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture(scope="module")
def ros():
    """A node of this test, spun in a thread. It is named actuator_node and has a parameter, so
    that the recorder records it."""
    with spinning_node("actuator_node") as node:
        node.declare_parameter("model.d33", 0.1334e-6)
        yield node


def recorder(folder, *params):
    args = [f"output_folder:={folder}", "bag_name:=bag", "parameters_timeout:=3.0", *params]
    command = [executable("recorder_node"), "--ros-args"]
    for arg in args:
        command += ["-p", arg]
    return start(command)


def call(node, service, timeout=20.0):
    client = node.create_client(Trigger, service)
    try:
        assert client.wait_for_service(timeout_sec=timeout), f"no service {service}"
        future = client.call_async(Trigger.Request())
        wait_for(future.done, timeout, what=f"{service} response")
        return future.result()
    finally:
        node.destroy_client(client)


def received(reports, count: int, timeout=30.0) -> None:
    """Until a /diagnostics report of the recorder (in ``reports``) says it has taken
    ``count`` messages (recorded or, paused, discarded)."""

    def seen() -> bool:
        return any(
            v.key == "received" and v.value == str(count)
            for r in list(reports)
            for v in r.status[0].values
        )

    wait_for(seen, timeout, what=f"the recorder to take {count} messages")


def salvage(bag, copy):
    """What a SIGKILL now would leave of ``bag`` once repaired: ``copy`` (a folder of the same
    name), the bag as it stands on disk, copied while the recorder writes it, and repaired."""
    shutil.rmtree(copy, ignore_errors=True)
    shutil.copytree(bag, copy)
    repair(copy)
    return copy


def matched(*publishers, timeout=30.0):
    wait_for(
        lambda: all(p.get_subscription_count() > 0 for p in publishers),
        timeout,
        what="the recorder to subscribe",
    )


def test_recorded_bag_is_read_by_rosbags_and_mcap(ros, tmp_path, make_cdr):
    # the recorder may wait long for our parameter services on a busy machine
    process = recorder(tmp_path, "parameters_timeout:=60.0")
    joints = ros.create_publisher(JointState, "stage_displacements", RELIABLE)
    volts = ros.create_publisher(Float64, "voltage_cmd", RELIABLE)

    def complete() -> bool:
        """The bag on disk holds every message, two reports and our parameters."""
        copy = salvage(tmp_path / "bag", tmp_path / "copy" / "bag")
        meta = yaml.safe_load((copy / "metadata.yaml").read_text())
        info = meta["rosbag2_bagfile_information"]
        counts = {
            t["topic_metadata"]["name"]: t["message_count"]
            for t in info["topics_with_message_count"]
        }
        return (
            counts.get("/stage_displacements") == counts.get("/voltage_cmd") == 300
            and counts.get("/diagnostics", 0) >= 2
            and "pfh_ros.parameters:/actuator_node.model.d33" in (info["custom_data"] or {})
        )

    try:
        matched(joints, volts)
        sent = {"/stage_displacements": [], "/voltage_cmd": []}
        for i in range(300):
            for topic, publisher, kind in (
                ("/stage_displacements", joints, "joint"),
                ("/voltage_cmd", volts, "float"),
            ):
                data = make_cdr(kind, i)[0]
                publisher.publish(data)
                sent[topic].append(data)
        # the recorder asks for our parameters, and reports diagnostics; the flushes show it
        wait_for(complete, 60, lambda: time.sleep(0.2), "the messages, reports and parameters")
        response = call(ros, "/recorder_node/stop")
        assert response.success, response.message
    finally:
        status, _, err = stop(process)
        ros.destroy_publisher(joints)
        ros.destroy_publisher(volts)
    assert status == 0, err
    bag = tmp_path / "bag"
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {
        t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]
    }
    assert counts["/stage_displacements"] == 300 and counts["/voltage_cmd"] == 300
    assert counts["/diagnostics"] >= 2
    custom = meta["custom_data"]
    assert custom["pfh_ros.parameters:/actuator_node.model.d33"] == "1.334e-07"
    assert custom["pfh_ros.drops.total"] == "0"
    assert custom["pfh_ros.version"]

    with AnyReader([bag]) as reader:
        received = {topic: [] for topic in sent}
        for connection, _timestamp, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            if connection.topic in received:
                received[connection.topic].append(bytes(raw))
            else:
                assert message.status[0].name == "recorder_node: recorder"
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in reader.connections}
    assert received == sent
    assert qos["/voltage_cmd"].reliability.name == "RELIABLE"
    # rosbag2's decoding of metadata.yaml and the file: the publisher's offer as DDS reports
    # it (history unknown, durations infinite with Fast DDS), one profile per publisher.
    decoded = {t.name: t.offered_qos_profiles for t in check_bag(bag).topics}
    (offer,) = decoded["/voltage_cmd"]
    assert (offer["reliability"], offer["durability"]) == ("reliable", "volatile")

    with open(bag / "bag_0.mcap", "rb") as stream:
        mcap = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert mcap.get_header().profile == "ros2"
        summary = mcap.get_summary()
        for schema in summary.schemas.values():
            assert schema.encoding == "ros2msg"
            assert schema.data.decode() == rosbag2_reference(schema.name)
        for channel in summary.channels.values():
            assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
        decoded = list(mcap.iter_decoded_messages())
    assert len(decoded) == meta["message_count"]
    for _, _channel, message, _value in decoded:
        assert 0 <= message.log_time - message.publish_time < 1e9
    positions = [v.position for _, c, _, v in decoded if c.topic == "/stage_displacements"]
    assert list(positions[100]) == pytest.approx([1e-4, 6.39e-4, 5e-2])


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_finish_the_bag(ros, tmp_path, make_cdr, sig):
    process = recorder(
        tmp_path,
        "parameters_from:=['/nobody']",
        "parameters_timeout:=0.0",
        "diagnostics_period:=0.1",
        "topics:=['voltage_cmd']",  # not its own /diagnostics: the count is of voltage_cmd
    )
    volts = ros.create_publisher(Float64, "voltage_cmd", RELIABLE)
    reports = []
    diagnostics = ros.create_subscription(DiagnosticArray, "/diagnostics", reports.append, 50)
    try:
        matched(volts)
        for i in range(200):
            volts.publish(make_cdr("float", i)[0])
        received(reports, 200)
    finally:
        status, _, err = stop(process, sig)
        ros.destroy_publisher(volts)
        ros.destroy_subscription(diagnostics)
    assert status == 0, err
    assert "finished" in err
    with BagReader(tmp_path / "bag") as reader:
        assert reader.topics["/voltage_cmd"].message_count == 200
        assert [m.data for m in reader.messages(["/voltage_cmd"])] == [
            make_cdr("float", i)[0] for i in range(200)
        ]


def test_drops_are_counted_and_reported(ros, tmp_path, make_cdr):
    # A queue of 1 taken every 100 ms overflows under a burst: the gaps in the publisher's
    # sequence numbers are the drops, and from the first message recorded to the last, every
    # one sent was recorded or counted as dropped (best effort: what comes before the first
    # or after the last may never arrive, and is not counted).
    process = recorder(
        tmp_path,
        "queue_depth:=1",
        "poll_period:=0.1",
        "diagnostics_period:=0.2",
        "topics:=['generator_output']",  # not its own /diagnostics: the counts are of ours
    )
    volts = ros.create_publisher(
        Float64,
        "generator_output",
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT),
    )
    reports = []
    diagnostics = ros.create_subscription(DiagnosticArray, "/diagnostics", reports.append, 50)
    sent = 0

    def value(key: str) -> int:
        """The largest ``key`` the recorder has reported."""
        return max(
            (int(v.value) for r in list(reports) for v in r.status[0].values if v.key == key),
            default=0,
        )

    def sending(condition):
        """``condition``, and until it holds one more message at each poll (0.2 s: slower
        than the recorder takes them)."""

        def poll() -> bool:
            nonlocal sent
            if condition():
                return True
            volts.publish(make_cdr("float", sent)[0])
            sent += 1
            return False

        return poll

    try:
        matched(volts)
        # best effort: the recorder's reader may match this writer later than it matched
        # the reader; the burst goes once a message has been taken
        wait_for(sending(lambda: value("received")), 30, lambda: time.sleep(0.2), "a message")
        for _ in range(500):  # the burst
            volts.publish(make_cdr("float", sent)[0])
            sent += 1
        wait_for(sending(lambda: value("dropped")), 30, lambda: time.sleep(0.2), "drops")
        response = call(ros, "/recorder_node/stop")
        assert response.success
    finally:
        stop(process)
        ros.destroy_publisher(volts)
        ros.destroy_subscription(diagnostics)
    meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    recorded = next(
        t["message_count"]
        for t in info["topics_with_message_count"]
        if t["topic_metadata"]["name"] == "/generator_output"
    )
    dropped = int(info["custom_data"]["pfh_ros.drops./generator_output"])
    with BagReader(tmp_path / "bag") as reader:
        indices = [round(m.data / 0.5) for _, m in reader.decoded(["/generator_output"])]
    assert len(indices) == recorded and indices == sorted(set(indices))
    assert dropped > 0
    assert recorded + dropped == indices[-1] - indices[0] + 1
    warn = next(r for r in reports if r.status[0].level == DiagnosticStatus.WARN).status[0]
    assert "messages dropped" in warn.message


def test_services_pause_resume_and_a_new_bag_per_start(ros, tmp_path, make_cdr):
    """Each service is called once the recorder has taken the message before it (its own
    count in /diagnostics), so what each bag holds does not depend on timing."""
    process = recorder(
        tmp_path,
        "autostart:=false",
        "bag_name:=''",
        "parameters_from:=['/nobody']",
        "parameters_timeout:=0.0",
        "diagnostics_period:=0.1",
        "topics:=['voltage_cmd']",  # not its own /diagnostics: the count is of voltage_cmd
    )
    volts = ros.create_publisher(Float64, "voltage_cmd", 10)
    reports = []
    diagnostics = ros.create_subscription(DiagnosticArray, "/diagnostics", reports.append, 50)
    try:
        assert not call(ros, "/recorder_node/stop").success
        first = call(ros, "/recorder_node/start")
        assert first.success and "recording to" in first.message
        matched(volts)
        assert not call(ros, "/recorder_node/start").success
        volts.publish(make_cdr("float", 1)[0])
        received(reports, 1)
        assert call(ros, "/recorder_node/pause").success
        volts.publish(make_cdr("float", 2)[0])
        received(reports, 2)
        assert call(ros, "/recorder_node/resume").success
        volts.publish(make_cdr("float", 3)[0])
        received(reports, 3)
        assert call(ros, "/recorder_node/stop").success
        second = call(ros, "/recorder_node/start")
        assert second.success and second.message != first.message
        volts.publish(make_cdr("float", 4)[0])
        received(reports, 4)
        assert call(ros, "/recorder_node/stop").success
    finally:
        status, _, err = stop(process)
        ros.destroy_publisher(volts)
        ros.destroy_subscription(diagnostics)
    assert status == 0, err
    bags = sorted(p for p in tmp_path.iterdir() if p.name.startswith("pfh_"))
    assert len(bags) == 2
    with BagReader(bags[0]) as reader:
        assert [m.data for m in reader.messages(["/voltage_cmd"])] == [
            make_cdr("float", 1)[0],
            make_cdr("float", 3)[0],
        ]
    with BagReader(bags[1]) as reader:
        assert [m.data for m in reader.messages(["/voltage_cmd"])] == [make_cdr("float", 4)[0]]


def test_unwritable_output_folder_is_a_clear_error(ros, tmp_path):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("")
    process = recorder(blocker, "autostart:=false")
    try:
        response = call(ros, "/recorder_node/start")
    finally:
        status, _, err = stop(process)
    assert not response.success
    assert (
        "cannot create the bag folder" in response.message and "not_a_folder" in response.message
    )
    assert status == 0, err


def test_full_disk_stops_the_bag_with_an_error_in_diagnostics(ros, tmp_path, make_cdr):
    # A file size limit makes the kernel refuse the bag's writes (EFBIG), as a full disk does.
    wrapper = (
        "import resource, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); "
        "resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000)); "
        "from pfh_ros.nodes.recorder_node import main; sys.exit(main())"
    )
    command = [sys.executable, "-c", wrapper, "--ros-args"]
    for arg in (
        f"output_folder:={tmp_path}",
        "bag_name:=bag",
        "parameters_from:=['']",
        "storage.compression:=none",
        "storage.chunk_size:=4096",
        "diagnostics_period:=0.2",
    ):
        command += ["-p", arg]
    process = start(command)
    joints = ros.create_publisher(JointState, "stage_displacements", 1000)
    reports = []
    diagnostics = ros.create_subscription(DiagnosticArray, "/diagnostics", reports.append, 50)
    try:
        matched(joints)
        sent = 0
        while sent < 20000 and not any(
            r.status[0].level == DiagnosticStatus.ERROR for r in reports
        ):
            joints.publish(make_cdr("joint", sent)[0])
            sent += 1
            time.sleep(0.0002)
        error = wait_for(
            lambda: next(
                (r.status[0] for r in reports if r.status[0].level == DiagnosticStatus.ERROR), None
            ),
            10,
            what="an ERROR in /diagnostics",
        )
        assert process.poll() is None  # the node stays up and can be asked for a new bag
    finally:
        status, _, err = stop(process)
        ros.destroy_publisher(joints)
        ros.destroy_subscription(diagnostics)
    assert "File too large" in error.message and "bag_0.mcap" in error.message
    assert status == 0, err
    report = repair(tmp_path / "bag")
    assert 0 < report.message_count < sent


def test_a_full_disk_stops_the_bag_cleanly_with_everything_reported(ros, tmp_path, make_cdr):
    """recorder_node on a 2 MiB tmpfs: an ERROR in /diagnostics and no crash, and the bag is
    finished (summary and metadata.yaml, as rosbag2 decodes it): rosbags reads at least every
    message the diagnostics reported as written, and pfh-bag info reads it without a guess
    that the recorder was killed (issue 21)."""
    with small_disk(tmp_path / "disk") as disk:
        process = recorder(
            disk,
            "parameters_from:=['']",
            "storage.compression:=none",
            "storage.chunk_size:=16384",
            "diagnostics_period:=0.2",
        )
        joints = ros.create_publisher(JointState, "stage_displacements", 1000)
        reports = []
        diagnostics = ros.create_subscription(DiagnosticArray, "/diagnostics", reports.append, 50)

        def error():
            return next((r for r in reports if r.status[0].level == DiagnosticStatus.ERROR), None)

        try:
            matched(joints)
            sent = 0
            while sent < 100000 and error() is None:
                joints.publish(make_cdr("joint", sent)[0])
                sent += 1
                time.sleep(0.0001)
            wait_for(error, 10, what="an ERROR in /diagnostics")
            assert process.poll() is None
        finally:
            status, _, err = stop(process)
            ros.destroy_publisher(joints)
            ros.destroy_subscription(diagnostics)
        assert status == 0, err
        assert "disk full" in error().status[0].message
        reported = max(
            int(v.value) for r in reports for v in r.status[0].values if v.key == "messages"
        )
        bag = disk / "bag"
        assert (bag / "metadata.yaml").is_file()
        check_bag(bag)
        with AnyReader([bag]) as reader:
            assert reader.message_count >= reported > 1000
        info = run_tool("pfh-bag", "info", bag)
        assert info.returncode == 0 and "killed" not in info.stdout + info.stderr, info.stderr


def values(bag, topic: str) -> list[float]:
    """The Float64 values on ``topic`` in ``bag``, as rosbags reads them."""
    with AnyReader([bag]) as reader:
        return [
            reader.deserialize(raw, c.msgtype).data
            for c, _, raw in reader.messages()
            if c.topic == topic
        ]


def test_sigkill_then_repair_keeps_all_but_the_last_flush_period(ros, tmp_path, make_cdr):
    """What the recorder has flushed survives a SIGKILL: repair completes the bag with every
    message the file held, in order, the unflushed tail lost at most. Counted on what the
    file holds before the kill (a repaired copy), not by when the messages were sent: a busy
    machine delays the recorder's taking and flushing by more than any window of sender
    time."""
    # Last in this module: a SIGKILLed participant lingers in Fast DDS discovery for a while.
    # A topic of its own: a recorder killed before (a repeat) still counts as its subscriber.
    topic = f"/sigkill_{uuid.uuid4().hex[:8]}"
    process = recorder(tmp_path, "storage.flush_period:=0.5", f"topics:=['{topic}']")
    volts = ros.create_publisher(Float64, topic, RELIABLE)
    bag = tmp_path / "bag"
    try:
        matched(volts)
        for i in range(300):
            volts.publish(make_cdr("float", i)[0])
        assert volts.wait_for_all_acked(Duration(seconds=30)), "not acknowledged"

        def flushed() -> list[float] | None:
            held = values(salvage(bag, tmp_path / "copy" / "bag"), topic)
            return held if len(held) >= 300 else None

        # 300 small messages stay in the open chunk (storage.chunk_size) until a flush
        before = wait_for(flushed, 30, what="the first 300 messages flushed to the file")
        for i in range(300, 600):  # the tail, being written when the kill comes
            volts.publish(make_cdr("float", i)[0])
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=10)
    finally:
        stop(process)
        ros.destroy_publisher(volts)
    assert before[:300] == [0.5 * k for k in range(300)]
    assert not (bag / "metadata.yaml").exists()
    repair(bag)
    kept = values(bag, topic)
    assert len(kept) >= 300 and kept == [0.5 * k for k in range(len(kept))]
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["custom_data"]["pfh_ros.recorder"] == "/recorder_node"
    check_bag(bag)
