"""A writer SIGKILLed mid-run, then ``pfh-bag repair``: the bag is complete for rosbags and for
rosbag2's own decoding (test/rosbag2_yaml.py) and holds every message older than flush_period
before the kill. Bad input to ``pfh-bag``."""

import signal
import subprocess
import sys
import textwrap
import time

import pytest
import yaml
from rosbag2_yaml import check_bag
from rosbags.highlevel import AnyReader
from support import run_tool

from pfh_ros.bag import BagError, BagReader, repair

FLUSH_PERIOD = 0.4

WRITER = textwrap.dedent("""
    import sys, time
    from rosbags.typesys import Stores, get_typestore
    from pfh_ros.bag import BagWriter, WriterOptions
    store = get_typestore(Stores.ROS2_JAZZY)
    Float64 = store.types["std_msgs/msg/Float64"]
    writer = BagWriter(sys.argv[1], WriterOptions(compression="zstd", chunk_size=1 << 20,
                                                  flush_period=float(sys.argv[2])))
    writer.add_topic("/voltage_cmd", "std_msgs/msg/Float64", sys.argv[3])
    writer.add_metadata("pfh_ros", {"version": "test"})
    print("ready", flush=True)
    i = 0
    while True:
        data = bytes(store.serialize_cdr(Float64(data=float(i)), "std_msgs/msg/Float64"))
        now = time.time_ns()
        writer.write("/voltage_cmd", data, now, now)
        i += 1
        time.sleep(0.001)
""")


def pfh_bag(*args):
    return run_tool("pfh-bag", *args)


def test_sigkilled_writer_then_repair_keeps_everything_older_than_flush_period(tmp_path, qos_yaml):
    bag = tmp_path / "killed"
    writer = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(bag), str(FLUSH_PERIOD), qos_yaml],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert writer.stdout.readline().strip() == "ready"
    time.sleep(5 * FLUSH_PERIOD)
    killed_at = time.time_ns()
    writer.send_signal(signal.SIGKILL)
    writer.wait(timeout=10)
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(BagError, match="repair"):
        BagReader(bag / "killed_0.mcap")

    out = pfh_bag("repair", bag)
    assert out.returncode == 0, out.stderr
    assert "kept" in out.stdout
    assert (bag / "killed_0.mcap.damaged").exists()
    with AnyReader([bag]) as reader:
        values, times = [], []
        for connection, timestamp, raw in reader.messages():
            values.append(reader.deserialize(raw, connection.msgtype).data)
            times.append(timestamp)
    assert values == [float(i) for i in range(len(values))]  # a prefix, nothing missing
    assert times[-1] >= killed_at - FLUSH_PERIOD * 1e9
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == len(values)
    assert meta["topics_with_message_count"][0]["message_count"] == len(values)
    assert meta["custom_data"] == {"pfh_ros.version": "test"}
    decoded = check_bag(bag)  # what rosbag2 reads of metadata.yaml and the repaired file
    assert decoded.message_count == len(values)
    assert decoded.topics[0].offered_qos_profiles == yaml.safe_load(qos_yaml)
    assert pfh_bag("repair", bag).stdout.startswith(f"{bag}: complete, nothing to repair")


def test_repair_of_a_bare_truncated_mcap(tmp_path, make_cdr, write_bag):
    bag = tmp_path / "bare"
    joints = [
        ("/stage_displacements", "sensor_msgs/msg/JointState", make_cdr("joint", i)[0], i, i)
        for i in range(200)
    ]
    write_bag(bag, joints, compression="lz4", chunk_size=512)
    file = bag / "bare_0.mcap"
    whole = file.read_bytes()
    file.write_bytes(whole[: len(whole) // 2])
    report = repair(file)
    assert report.repaired == [file]
    kept = report.kept_messages["bare_0.mcap"]
    assert 0 < kept < 200
    with AnyReader([file]) as reader:
        assert reader.message_count == kept
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
    assert check_bag(file).message_count == kept


def test_cli_bad_input_exits_2_with_one_line(tmp_path):
    missing = pfh_bag("info", tmp_path / "nothing")
    assert missing.returncode == 2
    assert missing.stderr.strip().count("\n") == 0
    assert "no such bag folder or .mcap file" in missing.stderr
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    junk = pfh_bag("info", tmp_path / "junk.mcap")
    assert junk.returncode == 2 and "Traceback" not in junk.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    nobag = pfh_bag("repair", empty)
    assert nobag.returncode == 2 and "holds no empty_<N>.mcap file" in nobag.stderr
    usage = pfh_bag("frobnicate")
    assert usage.returncode == 2


def test_cli_info_lists_topics_and_counts(tmp_path, make_cdr, write_bag):
    bag = tmp_path / "shown"
    floats = [
        ("/voltage_cmd", "std_msgs/msg/Float64", make_cdr("float", i)[0], 10**9 + i, 10**9 + i)
        for i in range(7)
    ]
    write_bag(bag, floats, chunk_size=4096)
    out = pfh_bag("info", bag)
    assert out.returncode == 0, out.stderr
    assert "Messages:          7" in out.stdout
    assert "Topic: /voltage_cmd | Type: std_msgs/msg/Float64 | Count: 7" in out.stdout


def test_bag_core_does_not_import_rclpy():
    code = (
        "import sys, pfh_ros.bag, pfh_ros.cli.bag; "
        "sys.exit(1 if any(m.split('.')[0] == 'rclpy' for m in sys.modules) else 0)"
    )
    assert subprocess.run([sys.executable, "-c", code], timeout=60).returncode == 0
