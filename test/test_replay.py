"""Replay (``pfh-bag play``, which runs replay_node): a subscriber in this test receives the
recorded bytes, in order, with the recorded spacing (scaled by the rate), on remapped topics,
with /clock in bag time; and bad input is refused."""

import time

import numpy as np
import pytest
from rosgraph_msgs.msg import Clock
from rosutil import spinning_node, start, stop, wait_for
from std_msgs.msg import Float64
from std_srvs.srv import Trigger
from support import VENV_BIN

pytestmark = pytest.mark.ros

T0 = 1_700_000_000_000_000_000
FLOAT64 = "std_msgs/msg/Float64"
GAPS_MS = [20, 35, 10, 50, 25, 15, 40, 30, 20, 60, 10, 25] * 2  # irregular spacing


@pytest.fixture(scope="module")
def ros():
    with spinning_node("replay_test") as node:
        yield node


@pytest.fixture
def bag(tmp_path, make_cdr, write_bag):
    """/voltage_cmd at irregular log_times, and /generator_output beside it."""
    path = tmp_path / "played"
    log_times = [int(t) for t in T0 + 1_000_000 * np.cumsum([0] + GAPS_MS)]
    messages = []
    for i, log_time in enumerate(log_times):
        data = make_cdr("float", i)[0]
        messages.append(("/voltage_cmd", FLOAT64, data, log_time, log_time - 1000))
        other = make_cdr("float", 1000 + i)[0]
        messages.append(("/generator_output", FLOAT64, other, log_time + 1, log_time))
    sent = write_bag(path, messages, chunk_size=1024)["/voltage_cmd"]
    return path, sent, (np.array(log_times) - log_times[0]) * 1e-9


@pytest.fixture
def listen(ros):
    """``listen(topic, received)``: a raw Float64 subscription of the test's node appending
    (bytes, the player's publish time: the source timestamp, which neither this process's
    load nor the delivery delays) to ``received``; destroyed after the test."""
    subscriptions = []

    def subscribe(topic, received):
        def on_message(data, info):
            received.append((bytes(data), info["source_timestamp"]))

        subscriptions.append(ros.create_subscription(Float64, topic, on_message, 100, raw=True))
        return subscriptions[-1]

    yield subscribe
    for subscription in subscriptions:
        ros.destroy_subscription(subscription)


@pytest.fixture
def play():
    """``play(path, *options)``: ``pfh-bag play`` waiting for one subscriber; the process is
    stopped after the test if it still runs."""
    processes = []

    def start_player(path, *options):
        command = [str(VENV_BIN / "pfh-bag"), "play", str(path), "--wait-for-subscribers", "1"]
        processes.append(start([*command, *options]))
        return processes[-1]

    yield start_player
    for process in processes:
        stop(process)


def check_spacing(received, recorded_s, rate):
    """Publish times follow the recorded log_times / rate. The player keeps to absolute
    deadlines, so a late message (a busy 2-core machine) does not shift the next ones: compare
    each publish time with the schedule, allowing a rare scheduling hiccup."""
    arrival = (np.array([t for _, t in received]) - received[0][1]) * 1e-9
    late = arrival - recorded_s / rate
    error = np.abs(late - np.median(late))
    assert np.median(error) < 0.002
    # the player's own lateness beside a busy loop reached 5.7 ms at the 90th percentile
    assert np.percentile(error, 90) < 0.01
    assert np.max(error) < 0.05


def test_play_republishes_the_same_bytes_in_order_with_the_recorded_spacing(bag, listen, play):
    path, sent, recorded_s = bag
    received, other = [], []
    listen("/voltage_cmd", received)
    listen("/generator_output", other)
    process = play(path, "--topics", "/voltage_cmd")
    wait_for(lambda: len(received) >= len(sent), 30, what="all replayed messages")
    status = process.wait(timeout=15)
    assert status == 0
    assert [data for data, _ in received] == sent
    assert other == []
    check_spacing(received, recorded_s, rate=1.0)


def test_play_at_twice_the_rate_remapped_with_clock(ros, bag, listen, play):
    path, sent, recorded_s = bag
    received, clocks = [], []
    listen("/replayed", received)
    clock_subscription = ros.create_subscription(Clock, "/clock", clocks.append, 100)
    process = play(
        path,
        "--rate",
        "2",
        "--remap",
        "/voltage_cmd:=/replayed",
        "--topics",
        "/voltage_cmd",
        "--clock",
        "100",
    )
    try:
        wait_for(lambda: len(received) >= len(sent), 30, what="all replayed messages")
        status = process.wait(timeout=15)
    finally:
        ros.destroy_subscription(clock_subscription)
    assert status == 0
    assert [data for data, _ in received] == sent
    check_spacing(received, recorded_s, rate=2.0)
    stamps = np.array([c.clock.sec * 10**9 + c.clock.nanosec for c in clocks])
    assert len(stamps) >= 0.8 * 100 * recorded_s[-1] / 2.0
    assert stamps.min() >= T0 and stamps.max() <= T0 + recorded_s[-1] * 1e9 + 1e8
    assert np.all(np.diff(stamps) > 0)
    assert np.median(np.diff(stamps)) == pytest.approx(2.0 * 1e9 / 100, rel=0.2)


def test_start_paused_waits_for_resume(ros, bag, listen, play):
    path, sent, _ = bag
    received = []
    listen("/voltage_cmd", received)
    process = play(path, "--topics", "/voltage_cmd", "--start-paused")
    client = ros.create_client(Trigger, "/replay_node/resume")
    try:
        assert client.wait_for_service(timeout_sec=30)
        time.sleep(0.5)
        assert received == []
        future = client.call_async(Trigger.Request())
        wait_for(future.done, 10, what="the resume response")
        assert future.result().success
        wait_for(lambda: len(received) >= len(sent), 30, what="all replayed messages")
        assert process.wait(timeout=15) == 0
    finally:
        ros.destroy_client(client)
    assert [data for data, _ in received] == sent


def test_play_refuses_bad_input(tmp_path):
    missing = start([str(VENV_BIN / "pfh-bag"), "play", str(tmp_path / "none")])
    status, err = missing.wait(timeout=30), missing.stderr.read()
    assert status == 2 and "no such bag folder" in err and "Traceback" not in err
