"""The bag writer's output, read by independent readers: rosbags (AnyReader) and mcap with
mcap_ros2's decoder; plus what rosbag2's format requires of metadata.yaml and the channels, held
against rosbag2's own decoding (test/rosbag2_yaml.py, ported from rosbag2 jazzy), and
``pfh-bag info`` against ``ros2 bag info``'s layout (format_bag_metadata.cpp)."""

import os
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbag2_yaml import Rosbag2Error, check_bag, read_mcap_metadata, read_metadata_yaml
from rosbags.highlevel import AnyReader
from support import rosbag2_reference, run_tool, small_disk, writer_options

from pfh_ros.bag import BagError, BagReader, BagWriter, repair
from pfh_ros.bag.info import format_bag_info

TOPICS = {"/stage_displacements": "joint", "/voltage_cmd": "float", "/diagnostics": "diag"}
T0 = 1_700_000_000_000_000_000


@pytest.fixture
def write_test_bag(write_bag, make_cdr, qos_yaml):
    """``write_test_bag(path, count=300, **options)``: ``count`` messages per topic 1 ms apart,
    publish_time 7 ns before log_time, and a parameters record; returns {topic: [cdr bytes]}."""

    def write(path, count=300, **options):
        messages = [
            (
                topic,
                make_cdr(kind, 0)[1],
                make_cdr(kind, i)[0],
                T0 + i * 1_000_000 + k,
                T0 + i * 1_000_000 - 7,
            )
            for i in range(count)
            for k, (topic, kind) in enumerate(TOPICS.items())
        ]
        metadata = {"pfh_ros.parameters": {"/actuator_node": "model:\n  d33: 1.334e-07\n"}}
        return write_bag(path, messages, qos_yaml, metadata, **options)

    return write


def metadata_yaml(path):
    with open(path / "metadata.yaml") as stream:
        return yaml.safe_load(stream)["rosbag2_bagfile_information"]


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_rosbags_reads_every_message_and_counts_match_metadata(
    tmp_path, write_test_bag, compression
):
    bag = tmp_path / "run1"
    sent = write_test_bag(bag, compression=compression)
    meta = metadata_yaml(bag)
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == ["run1_0.mcap"]
    counts = {
        t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]
    }
    assert counts == {topic: 300 for topic in TOPICS}
    assert meta["message_count"] == 900
    assert meta["starting_time"]["nanoseconds_since_epoch"] == T0
    assert meta["duration"]["nanoseconds"] == 299 * 1_000_000 + 2
    with AnyReader([bag]) as reader:
        assert reader.message_count == 900
        received = {topic: [] for topic in TOPICS}
        for connection, _timestamp, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            received[connection.topic].append(bytes(raw))
        assert received == sent
        last = reader.deserialize(raw, connection.msgtype)
    assert last.status[0].message == "ok 299"


def test_mcap_decoder_reads_every_message_with_ros2_profile(tmp_path, write_test_bag, qos_yaml):
    bag = tmp_path / "run2"
    write_test_bag(bag, count=50)
    with open(bag / "run2_0.mcap", "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            assert channel.metadata["offered_qos_profiles"] == qos_yaml
            assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
        for schema in summary.schemas.values():
            assert schema.encoding == "ros2msg"
            assert schema.data.decode() == rosbag2_reference(schema.name)
        decoded = list(reader.iter_decoded_messages())
    assert len(decoded) == 150
    positions = [m.position for _, c, _, m in decoded if c.topic == "/stage_displacements"]
    assert positions[10] == pytest.approx([1e-5, 6.39e-5, 5e-3])
    publish = {m.publish_time - m.log_time for _, _, m, _ in decoded}
    assert publish == {-7, -8, -9}


def test_rosbag2_metadata_record_and_custom_data(tmp_path, write_test_bag):
    bag = tmp_path / "run3"
    write_test_bag(bag, count=5)
    meta = metadata_yaml(bag)
    assert meta["custom_data"] == {
        "pfh_ros.parameters./actuator_node": "model:\n  d33: 1.334e-07\n"
    }
    with open(bag / "run3_0.mcap", "rb") as stream:
        records = {m.name: m.metadata for m in make_reader(stream).iter_metadata()}
    assert records["pfh_ros.parameters"] == {"/actuator_node": "model:\n  d33: 1.334e-07\n"}
    inner = yaml.safe_load(records["rosbag2"]["serialized_metadata"])
    assert inner["message_count"] == 15 and inner["version"] == 9
    assert inner["custom_data"] == meta["custom_data"]


@pytest.mark.parametrize("split", [{"max_file_size": 4096}, {"max_file_duration": 0.05}])
def test_split_files_are_numbered_and_read_as_one_bag(tmp_path, write_test_bag, split):
    bag = tmp_path / "long"
    sent = write_test_bag(bag, count=300, chunk_size=1024, **split)
    meta = metadata_yaml(bag)
    names = meta["relative_file_paths"]
    assert len(names) > 2
    assert names == [f"long_{i}.mcap" for i in range(len(names))]
    assert sorted(os.listdir(bag)) == sorted(names + ["metadata.yaml"])
    assert sum(f["message_count"] for f in meta["files"]) == 900
    with AnyReader([bag]) as reader:
        got = [bytes(raw) for c, _, raw in reader.messages() if c.topic == "/voltage_cmd"]
    assert got == sent["/voltage_cmd"]
    with BagReader(bag) as reader:
        assert sum(1 for _ in reader.messages(["/diagnostics"])) == 300


def test_existing_bag_is_never_overwritten(tmp_path, write_test_bag):
    bag = tmp_path / "kept"
    write_test_bag(bag, count=3)
    before = (bag / "kept_0.mcap").read_bytes()
    with pytest.raises(BagError, match="already exists"):
        BagWriter(bag, writer_options())
    assert (bag / "kept_0.mcap").read_bytes() == before


def test_unwritable_folder_is_a_clear_error(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    with pytest.raises(BagError, match="cannot create the bag folder .*a_file/bag"):
        BagWriter(blocker / "bag", writer_options())


@pytest.mark.parametrize(
    "field, value, allowed",
    [
        ("compression", "gzip", "allowed"),
        ("chunk_size", 0, "> 0"),
        ("flush_period", 0.0, "> 0"),
        ("max_file_size", 10, ">= 1024"),
        ("max_file_duration", -1.0, ">= 0"),
    ],
)
def test_bad_options_name_the_field_and_range(field, value, allowed):
    with pytest.raises(BagError, match=f"{field} .*{allowed}"):
        writer_options(**{field: value})


def test_unknown_topic_and_type_change_are_refused(tmp_path, qos_yaml):
    with BagWriter(tmp_path / "b", writer_options()) as writer:
        writer.add_topic("/voltage_cmd", "std_msgs/msg/Float64", qos_yaml)
        with pytest.raises(BagError, match="already in the bag with type std_msgs/msg/Float64"):
            writer.add_topic("/voltage_cmd", "sensor_msgs/msg/JointState", qos_yaml)
        with pytest.raises(BagError, match="'/nope' was not added"):
            writer.write("/nope", b"", 0, 0)


def test_full_disk_stops_with_a_clear_error_and_keeps_what_reached_the_disk(tmp_path):
    # A file size limit makes the kernel refuse writes (EFBIG) as a full disk does (ENOSPC).
    script = textwrap.dedent(f"""
        import resource, signal, sys
        from rosbags.typesys import Stores, get_typestore
        from pfh_ros.bag import BagError, BagWriter, WriterOptions
        store = get_typestore(Stores.ROS2_JAZZY)
        Float64 = store.types["std_msgs/msg/Float64"]
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, 64 * 1024))
        writer = BagWriter({str(tmp_path / "full")!r}, WriterOptions(
            compression="none", chunk_size=4096, flush_period=1.0, fsync=False))
        writer.add_topic("/voltage_cmd", "std_msgs/msg/Float64")
        try:
            for i in range(100000):
                data = bytes(store.serialize_cdr(Float64(data=float(i)), "std_msgs/msg/Float64"))
                writer.write("/voltage_cmd", data, i, i)
        except BagError as error:
            print("WRITE", error)
        try:
            writer.close()
        except BagError as error:
            print("CLOSE", error)
    """)
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    assert "WRITE cannot write" in out.stdout and "File too large" in out.stdout
    assert "CLOSE cannot write" in out.stdout
    assert not (tmp_path / "full" / "metadata.yaml").exists()
    with pytest.raises(BagError, match="repair"):
        BagReader(tmp_path / "full" / "full_0.mcap")


@pytest.mark.parametrize("chunk_size", [16 * 1024, 786432])  # the tests', the recorder's
def test_a_full_disk_finishes_a_readable_bag_with_every_message_taken(tmp_path, chunk_size):
    """On a 2 MiB tmpfs, incompressible messages until the disk is full: the writer refuses
    with "disk full", close() finishes the bag from the space it reserved (summary, footer and
    metadata.yaml; no reserve left behind), and the mcap library, rosbags and pfh-bag info
    read exactly the messages the writer took, the count it reports (issue 21)."""
    rng = np.random.default_rng(5)
    with small_disk(tmp_path / "disk") as disk:
        writer = BagWriter(disk / "full", writer_options(chunk_size=chunk_size, fsync=True))
        writer.add_topic("/voltage_cmd", "std_msgs/msg/Float64")
        writer.add_metadata("pfh_ros.parameters", {"/actuator_node.rate_hz": "1000.0"})
        taken = 0
        with pytest.raises(BagError, match="disk full"):
            for i in range(10**6):
                writer.write("/voltage_cmd", rng.bytes(200), i, i)
                taken += 1
        writer.close()
        assert writer.message_count == taken > 1000
        assert sorted(p.name for p in (disk / "full").iterdir()) == [
            "full_0.mcap",
            "metadata.yaml",
        ]
        with open(disk / "full" / "full_0.mcap", "rb") as stream:
            reader = make_reader(stream)
            assert reader.get_summary().statistics.message_count == taken
            assert sum(1 for _ in reader.iter_messages()) == taken
        with AnyReader([disk / "full"]) as reader:
            assert reader.message_count == taken
        info = run_tool("pfh-bag", "info", disk / "full")
        assert info.returncode == 0, info.stderr
        assert "killed" not in info.stdout + info.stderr and str(taken) in info.stdout


def test_a_disk_without_room_to_finish_a_bag_refuses_to_start_one(tmp_path):
    """Less free space than finishing a bag needs: BagError at once, nothing left behind."""
    with small_disk(tmp_path / "disk", "64k") as disk:
        with pytest.raises(BagError, match="disk full: no room"):
            BagWriter(disk / "none", writer_options(chunk_size=786432))
        assert list(disk.iterdir()) == []


def test_rosbag2_decodes_metadata_yaml_the_rosbag2_record_and_the_channels(
    tmp_path, write_test_bag, qos_yaml
):
    bag = tmp_path / "decoded"
    write_test_bag(bag, count=300, chunk_size=1024, max_file_size=8192)
    offered = yaml.safe_load(qos_yaml)
    top = check_bag(bag)
    assert top.version == 9 and top.message_count == 900 and top.ros_distro == "jazzy"
    assert [t.name for t in top.topics] == list(TOPICS)
    assert all(t.offered_qos_profiles == offered for t in top.topics)
    assert all(t.type_description_hash.startswith("RIHS01_") for t in top.topics)
    assert top.custom_data == {"pfh_ros.parameters./actuator_node": "model:\n  d33: 1.334e-07\n"}
    assert len(top.relative_file_paths) > 2
    for name in top.relative_file_paths:
        inner = read_mcap_metadata(bag / name)
        assert inner.version == 9
        assert {t.name: t.offered_qos_profiles for t in inner.topics} == {
            topic: offered for topic in TOPICS
        }
    # The MCAP channel keeps the text: rosbag2 dumps the sequence (mcap_storage.cpp 936-937).
    with open(bag / top.relative_file_paths[0], "rb") as stream:
        channels = make_reader(stream).get_summary().channels.values()
        assert {c.metadata["offered_qos_profiles"] for c in channels} == {qos_yaml}


def test_a_string_where_version_9_has_a_sequence_is_refused_and_repair_rewrites_it(
    tmp_path, write_test_bag
):
    bag = tmp_path / "old"
    write_test_bag(bag, count=5)
    text = (bag / "metadata.yaml").read_text()
    meta = yaml.safe_load(text)
    for topic in meta["rosbag2_bagfile_information"]["topics_with_message_count"]:
        profiles = topic["topic_metadata"]["offered_qos_profiles"]
        topic["topic_metadata"]["offered_qos_profiles"] = yaml.safe_dump(profiles)
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    # What earlier versions wrote: rosbags reads it, rosbag2 does not.
    with AnyReader([bag]) as reader:
        assert reader.message_count == 15
    with pytest.raises(Rosbag2Error, match="Exception on parsing info file"):
        read_metadata_yaml(bag)
    with pytest.raises(BagError, match="offered_qos_profiles.*pfh-bag repair"):
        BagReader(bag)
    assert repair(bag).metadata_written
    assert check_bag(bag).message_count == 15


def test_a_qos_policy_rmw_does_not_know_is_caught_by_the_decoder(tmp_path, write_bag, make_cdr):
    # The decoder can fail: rmw_qos_reliability_policy_from_str("Reliable") is UNKNOWN.
    zero = {"sec": 0, "nsec": 0}
    profile = dict(history="keep_last", depth=1, reliability="Reliable", durability="volatile")
    profile.update(deadline=zero, lifespan=zero, liveliness="automatic")
    profile.update(liveliness_lease_duration=zero, avoid_ros_namespace_conventions=False)
    data, type_name = make_cdr("float", 0)
    write_bag(tmp_path / "bad", [("/x", type_name, data, 1, 1)], yaml.safe_dump([profile]))
    with pytest.raises(Rosbag2Error, match="unknown QoS policies"):
        check_bag(tmp_path / "bad")


def test_info_prints_what_ros2_bag_info_prints(tmp_path, write_bag, make_cdr, monkeypatch):
    monkeypatch.setenv("TZ", "UTC")
    time.tzset()
    try:
        data, type_name = make_cdr("float", 1)
        messages = [
            ("/voltage_cmd", type_name, data, T0 + i * 250_000_000 + 7, T0) for i in range(5)
        ]
        write_bag(tmp_path / "shown", messages)
        out = format_bag_info(tmp_path / "shown")
        size = sum(p.stat().st_size for p in (tmp_path / "shown").iterdir())
        single = format_bag_info(tmp_path / "shown" / "shown_0.mcap")
        file_size = (tmp_path / "shown" / "shown_0.mcap").stat().st_size
    finally:
        monkeypatch.delenv("TZ")
        time.tzset()
    # Written out by hand from format_bag_metadata.cpp 232-278 (T0 is Nov 14 2023 22:13:20 UTC).
    lines = [
        "",
        "Files:             shown_0.mcap",
        f"Bag size:          {size / 1024:.1f} KiB",
        "Storage id:        mcap",
        "ROS Distro:        jazzy",
        "Duration:          1.000000000s",
        "Start:             Nov 14 2023 22:13:20.000000007 (1700000000.000000007)",
        "End:               Nov 14 2023 22:13:21.000000007 (1700000001.000000007)",
        "Messages:          5",
        "Topic information: Topic: /voltage_cmd | Type: std_msgs/msg/Float64 | Count: 5 | "
        "Serialization Format: cdr",
        "Service:           0",
        "Service information: ",
    ]
    assert out == "\n".join(lines)
    lines[1] = f"Files:             {tmp_path / 'shown' / 'shown_0.mcap'}"
    lines[2] = f"Bag size:          {file_size / 1024:.1f} KiB"
    assert single == "\n".join(lines)
