"""The recorder's core (pfh_ros/bag/recorder.py) without DDS: what is recorded, drops from
sequence numbers (a seeded matrix of gaps), pause, the parameters of other nodes, a write
error, and the bag it writes read back by mcap and checked as rosbag2 reads its metadata."""

from __future__ import annotations

import random

import pytest
import yaml
from mcap.reader import make_reader
from rosbag2_yaml import check_bag

from pfh_ros.bag import BagError, WriterOptions
from pfh_ros.bag.recorder import (
    DROPS_RECORD,
    PARAMETER_RETRY,
    PARAMETERS_RECORD,
    ParameterCollection,
    Recorder,
    Selection,
    Topic,
    next_bag_path,
)
from pfh_ros.cdr import float64_bytes
from pfh_ros.config import ConfigError
from pfh_ros.drive.diagnostics import ERROR, OK, WARN

T0 = 1_700_000_000 * 10**9


def info(sequence, k=0):
    return {
        "publication_sequence_number": sequence,
        "received_timestamp": T0 + k * 1000,
        "source_timestamp": T0 + k * 1000 - 10,
    }


def float64(value):
    return float64_bytes(float(value))


@pytest.fixture
def recorder():
    return Recorder(
        WriterOptions(compression="none", chunk_size=65536, flush_period=1.0), "/recorder_node"
    )


def custom_data(path):
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return meta, meta["custom_data"]


def test_the_selection_takes_named_topics_and_full_matches_of_the_expression():
    selection = Selection(["/voltage_cmd"], r"/stage_.*")
    assert selection.matches("/voltage_cmd") and selection.matches("/stage_displacements")
    assert not selection.matches("/voltage_cmd2") and not selection.matches("/a/stage_x")
    assert not Selection(["/a"]).matches("/b")
    with pytest.raises(ConfigError, match="topics_regex: not a regular expression"):
        Selection([], "(")


def test_drops_are_the_gaps_in_one_publishers_sequence_numbers():
    rng = random.Random(16)
    for _ in range(200):
        topic = Topic("/t", "std_msgs/msg/Float64", "")
        sequence, lost = rng.randint(1, 1000), 0
        for _ in range(rng.randint(1, 50)):
            topic.count(sequence)
            gap = rng.choice([0, 0, 0, 1, 5])
            lost += gap
            sequence += 1 + gap
        assert topic.drops == lost - gap  # the last gap is not seen: nothing came after it


def test_several_publishers_or_no_numbers_count_no_drops():
    topic = Topic("/t", "std_msgs/msg/Float64", "", single_publisher=False)
    for sequence in (1, 7, 3, 20):
        topic.count(sequence)
    topic.count(None)
    assert topic.drops == 0


def test_parameters_are_asked_until_answered_and_stored_once_or_unavailable_at_the_deadline():
    collection = ParameterCollection(["/a", "/b", "/c"], deadline=10.0, timeout=3.0)
    ready = {"/a"}
    assert collection.poll(1.0, ready.__contains__) == (["/a"], [])
    assert collection.poll(1.0 + PARAMETER_RETRY / 2, ready.__contains__) == ([], [])
    assert collection.answer("/a", {"x": 1.5, "list": (1, 2)}) == {"x": "1.5", "list": "[1, 2]"}
    assert collection.answer("/a", {"x": 2.0}) is None  # the answer to a second ask
    ready.add("/b")
    assert collection.poll(3.0, ready.__contains__) == (["/b"], [])
    # silent: its response lost (Fast DDS drops one whose reader it has not matched yet)
    assert collection.poll(3.0 + PARAMETER_RETRY, ready.__contains__) == (["/b"], [])
    assert collection.poll(3.5 + PARAMETER_RETRY, ready.__contains__) == ([], [])
    assert collection.poll(11.0, ready.__contains__) == ([], ["/b", "/c"])
    assert collection.answer("/c", None) == {"unavailable": "no answer within 3.0 s"}
    assert collection.poll(12.0, ready.__contains__) == ([], ["/b"])


def test_a_bag_holds_what_came_while_recording_and_not_paused(recorder, tmp_path):
    volts = Topic("/voltage_cmd", "std_msgs/msg/Float64", "")
    assert recorder.add(volts) is None
    recorder.store(volts, float64(0), info(1))  # before the bag: counted, not written
    path = next_bag_path(tmp_path, "bag")
    assert recorder.start(path, T0, 100.0, ["/actuator_node"], 3.0) == (
        True,
        f"recording to {path}",
    )
    assert recorder.start(path, T0, 100.0)[0] is False
    joints = Topic("/stage_displacements", "sensor_msgs/msg/JointState", "")
    assert recorder.add(joints) is None
    written = []
    for k in range(2, 12):
        if k == 5:
            assert recorder.pause()[0] and recorder.state == "paused"
            assert recorder.pause() == (False, "already paused")
        if k == 8:
            assert recorder.resume()[0] and recorder.state == "recording"
        recorder.store(volts, float64(k), info(k + (k >= 10), k))  # one lost after 9
        if not 5 <= k < 8:
            written.append(k)
    assert recorder.store_parameters("/actuator_node", {"model.d33": 1.334e-7}) is None
    level, message, values = recorder.report(101.0)
    assert (level, message) == (WARN, "1 messages dropped")
    assert values["dropped /voltage_cmd"] == "1" and values["messages"] == str(len(written))
    ok, message = recorder.stop()
    assert ok and message == f"finished {path}: {len(written)} messages, 1 dropped"
    assert recorder.stop() == (False, "not recording") and recorder.state == "idle"

    check_bag(path)
    meta, custom = custom_data(path)
    assert custom[f"{PARAMETERS_RECORD}/actuator_node.model.d33"] == "1.334e-07"
    assert custom[f"{DROPS_RECORD}.total"] == "1"
    assert custom[f"{DROPS_RECORD}./voltage_cmd"] == "1"
    assert custom["pfh_ros.recorder"] == "/recorder_node"
    with open(path / "bag_0.mcap", "rb") as stream:
        messages = list(make_reader(stream).iter_messages())
    assert [m.sequence for _, _, m in messages] == [k + (k >= 10) for k in written]
    assert all(m.log_time - m.publish_time == 10 for _, _, m in messages)
    assert {c.topic for _, c, _ in messages} == {"/voltage_cmd"}


def test_parameters_not_answered_when_the_bag_finishes_are_recorded_as_unavailable(
    recorder, tmp_path
):
    """A bag finished before a node answered says so in its custom_data (nothing silently
    missing), and the diagnostics name the nodes awaited until then."""
    path = next_bag_path(tmp_path, "bag")
    recorder.start(path, T0, 100.0, ["/actuator_node", "/waveform_node"], 30.0)
    assert recorder.report(100.5)[2]["parameters_pending"] == "/actuator_node /waveform_node"
    recorder.store_parameters("/actuator_node", {"rate_hz": 1000.0})
    assert recorder.report(101.0)[2]["parameters_pending"] == "/waveform_node"
    assert recorder.stop()[0]
    assert recorder.report(102.0)[2]["parameters_pending"] == ""
    check_bag(path)
    _, custom = custom_data(path)
    assert custom[f"{PARAMETERS_RECORD}/actuator_node.rate_hz"] == "1000.0"
    assert custom[f"{PARAMETERS_RECORD}/waveform_node.unavailable"] == (
        "the bag was finished before it answered"
    )
    assert f"{PARAMETERS_RECORD}/actuator_node.unavailable" not in custom


def test_a_write_error_stops_the_bag_with_an_error_and_counting_goes_on(
    recorder, tmp_path, monkeypatch
):
    volts = Topic("/voltage_cmd", "std_msgs/msg/Float64", "")
    recorder.add(volts)
    assert recorder.start(tmp_path / "bag", T0, 0.0)[0]
    recorder.store(volts, float64(1), info(1))
    writer = recorder.writer

    def full(*args, **kwargs):
        raise BagError("No space left on device")

    monkeypatch.setattr(writer, "write", full)
    assert recorder.store(volts, float64(2), info(2)) == "No space left on device"
    assert recorder.writer is None and recorder.state == "idle"
    recorder.store(volts, float64(4), info(4))
    level, message, values = recorder.report(1.0)
    assert (level, message) == (ERROR, "No space left on device")
    assert values["bag"] == str(tmp_path / "bag") and volts.drops == 1


def test_an_unwritable_folder_is_refused_and_reported(recorder, tmp_path):
    (tmp_path / "file").write_text("")
    ok, message = recorder.start(tmp_path / "file" / "bag", T0, 0.0)
    assert not ok and recorder.report(0.0)[:2] == (ERROR, message)
    assert recorder.start(tmp_path / "bag", T0, 0.0)[0]
    assert recorder.report(0.0)[:2] == (OK, "recording")


def test_a_bag_without_a_name_is_named_by_its_start_and_never_overwritten(tmp_path):
    first = next_bag_path(tmp_path)
    first.mkdir()
    second = next_bag_path(tmp_path)
    assert first.name.startswith("pfh_") and second != first and not second.exists()


def test_on_a_simulated_clock_the_log_times_are_the_senders_simulated_instants(tmp_path):
    """A lockstep run's messages taken in a scrambled order (seeded): each is logged at the
    /clock instant its sender had last sent or seen, read back by mcap, whatever the order."""
    rng = random.Random(19)
    recorder = Recorder(
        WriterOptions(compression="none", chunk_size=65536, flush_period=1.0), "/rec", True
    )
    topics = {
        n: Topic(n, "std_msgs/msg/Float64", "") for n in ("/applied_voltage", "/voltage_cmd")
    }
    for topic in topics.values():
        recorder.add(topic)
    assert recorder.start(tmp_path / "bag", T0, 0.0)[0]
    wall, sent = T0, []
    for k in range(300):  # /clock k, the device's output of k, the controller's answer to k
        for name in ("/clock", "/applied_voltage", "/voltage_cmd"):
            wall += rng.randint(1, 100_000)
            sent.append((name, wall, 10**9 + k * 10**6, k))
    queues = {n: [m for m in sent if m[0] == n] for n in ("/clock", *topics)}
    while any(queues.values()):
        name = rng.choice([n for n, q in queues.items() if q])
        for _ in range(rng.randint(1, 4)):
            if queues[name]:
                _, source, sim, k = queues[name].pop(0)
                if name == "/clock":
                    recorder.clock(source, sim)
                else:
                    recorder.store(topics[name], float64(k), {"source_timestamp": source})
        assert recorder.release() is None
    assert recorder.stop()[0]
    (path,) = (tmp_path / "bag").glob("*.mcap")
    with open(path, "rb") as f:
        got = sorted(
            (c.topic, m.log_time, m.publish_time, m.data)
            for _, c, m in make_reader(f).iter_messages(log_time_order=False)
        )
    expected = sorted((n, sim, sim, float64(k)) for n, _, sim, k in sent if n != "/clock")
    assert got == expected
