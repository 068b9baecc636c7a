"""Damaged bags (issue 9, finding 1): an experiment bag written once per session from a model
simulation, then truncated and bit-flipped at seeded random offsets. Each damaged copy is
refused with one line (BagError) or read back as exactly the original messages; its repair is
refused with one line or keeps only original messages, and says what it dropped. The original
messages are decoded by rosbags (an independent reader), the damaged ones by our reader."""

import random
import subprocess

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from support import VENV_BIN

from pfh_ros.bag import BagError, BagReader, BagWriter, WriterOptions, repair
from pfh_ros.model.linear import ActuatorModel
from pfh_ros.model.params import load_params

RATE = 1000.0
T0 = 1_700_000_000_000_000_000
CASES = 200
SEED = 9


@pytest.fixture(scope="session")
def experiment(tmp_path_factory, typestore):
    """A 0.5 s experiment (a 3 Hz sine of 150 Vpp) as recorder_node writes it (JointState and
    Float64 each step), zstd chunks of 4 KiB so that damage lands in many chunks; returns the
    .mcap file and its messages decoded by rosbags: ``{(topic, log_time): values}``."""
    t = np.arange(int(0.5 * RATE)) / RATE
    voltage = 75.0 + 75.0 * np.sin(2 * np.pi * 3 * t)
    model = ActuatorModel(load_params())
    positions = (
        model.discretise(1.0 / RATE).simulate(voltage, model.rest_state(voltage[0])).stages
    ).position
    types = typestore.types
    bag = tmp_path_factory.mktemp("damage") / "experiment"
    with BagWriter(
        bag, WriterOptions(compression="zstd", chunk_size=4096, flush_period=1.0, fsync=False)
    ) as writer:
        writer.add_topic("/stage_displacements", "sensor_msgs/msg/JointState")
        writer.add_topic("/applied_voltage", "std_msgs/msg/Float64")
        writer.add_metadata("pfh_ros", {"version": "test"})
        for i, (v, x) in enumerate(zip(voltage, positions, strict=True)):
            stamp = T0 + int(i * 1e9 / RATE)
            volts = types["std_msgs/msg/Float64"](data=float(v))
            writer.write(
                "/applied_voltage",
                bytes(typestore.serialize_cdr(volts, "std_msgs/msg/Float64")),
                stamp + 40_000,
                stamp,
            )
            header = types["std_msgs/msg/Header"](
                stamp=types["builtin_interfaces/msg/Time"](
                    sec=stamp // 10**9, nanosec=stamp % 10**9
                ),
                frame_id="",
            )
            joints = types["sensor_msgs/msg/JointState"](
                header=header,
                name=["psa", "apa", "pha"],
                position=np.asarray(x, dtype=float),
                velocity=np.zeros(0),
                effort=np.zeros(0),
            )
            writer.write(
                "/stage_displacements",
                bytes(typestore.serialize_cdr(joints, "sensor_msgs/msg/JointState")),
                stamp + 60_000,
                stamp + 10_000,
            )
    file = bag / "experiment_0.mcap"
    return file, independent_values(file)


def values_of(topic, message):
    if topic == "/applied_voltage":
        return (float(message.data),)
    return tuple(float(p) for p in message.position)


def independent_values(file):
    """Every message of ``file`` as rosbags decodes it: ``{(topic, log_time): values}``."""
    decoded = {}
    with AnyReader([file]) as reader:
        for connection, log_time, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            decoded[(connection.topic, log_time)] = values_of(connection.topic, message)
    return decoded


def our_values(file):
    with BagReader(file) as reader:
        return {
            (m.topic, m.log_time): values_of(m.topic, decoded) for m, decoded in reader.decoded()
        }


def damaged_copies(file, folder):
    """CASES damaged copies of ``file``: a quarter truncated, the rest with one bit flipped,
    at offsets drawn from a seeded generator; yields (what, path)."""
    whole = file.read_bytes()
    rng = random.Random(SEED)
    for case in range(CASES):
        data = bytearray(whole)
        if case % 4 == 0:
            cut = rng.randrange(len(whole))
            what = f"truncated to {cut} bytes"
            data = data[:cut]
        else:
            offset, bit = rng.randrange(len(whole)), rng.randrange(8)
            what = f"bit {bit} of byte {offset} flipped"
            data[offset] ^= 1 << bit
        path = folder / f"case_{case}.mcap"
        path.write_bytes(bytes(data))
        yield what, path


@pytest.mark.slow
def test_damaged_bags_are_refused_or_read_as_the_original_never_as_other_numbers(
    experiment, tmp_path
):
    file, original = experiment
    outcomes = {"read whole": 0, "refused": 0, "repaired": 0}
    for what, path in damaged_copies(file, tmp_path):
        try:
            values = our_values(path)
        except BagError as error:
            assert "\n" not in str(error), what
            outcomes["refused"] += 1
        else:
            assert values == original, what
            outcomes["read whole"] += 1
        try:
            report = repair(path)
        except BagError as error:
            assert "\n" not in str(error), what
            continue
        kept = independent_values(path)
        assert kept.items() <= original.items(), what  # nothing but original messages
        if report.repaired:
            outcomes["repaired"] += 1
            result = report.files[path.name]
            assert result.kept_messages == len(kept), what
            assert result.dropped, what  # it says what it dropped
        else:
            assert kept == original, what  # "complete" means complete
        assert our_values(path) == kept, what
    assert outcomes["refused"] > CASES / 4 and outcomes["read whole"] > 0, outcomes
    assert outcomes["repaired"] >= outcomes["refused"] / 2, outcomes


def chunk_offsets(file):
    with open(file, "rb") as stream:
        from mcap.reader import make_reader

        summary = make_reader(stream).get_summary()
    return sorted(c.chunk_start_offset for c in summary.chunk_indexes), summary


def test_a_flipped_chunk_is_named_and_repair_keeps_the_chunks_after_it(experiment, tmp_path):
    file, original = experiment
    offsets, summary = chunk_offsets(file)
    third = offsets[2]
    index = next(c for c in summary.chunk_indexes if c.chunk_start_offset == third)
    damaged = tmp_path / "flipped" / "flipped_0.mcap"
    damaged.parent.mkdir()
    data = bytearray(file.read_bytes())
    data[third + index.chunk_length - 10] ^= 0x10  # inside the compressed records
    damaged.write_bytes(bytes(data))
    with pytest.raises(BagError, match=rf"chunk 3 of {len(offsets)} \(byte {third},"):
        our_values(damaged)
    out = subprocess.run(
        [str(VENV_BIN / "pfh-analyze"), str(damaged)], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "chunk 3 of" in out.stderr
    out = subprocess.run(
        [str(VENV_BIN / "pfh-bag"), "repair", str(damaged)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert f"dropped chunk 3 of {len(offsets)} (byte {third})" in out.stdout
    kept = independent_values(damaged)
    lost = {k for k in original if index.message_start_time <= k[1] <= index.message_end_time}
    assert kept.keys() == original.keys() - lost  # every other chunk, also those after it
    assert f"of {len(original)} messages" in out.stdout and f"{len(lost)} messages" in out.stdout


def test_a_chunk_zstd_cannot_decompress_is_one_line_not_a_traceback(experiment, tmp_path):
    file, original = experiment
    offsets, _ = chunk_offsets(file)
    data = bytearray(file.read_bytes())
    records = data.find(b"\x28\xb5\x2f\xfd", offsets[1])  # the zstd frame magic of chunk 2
    data[records : records + 4] = b"\x00\x00\x00\x00"
    damaged = tmp_path / "zstd.mcap"
    damaged.write_bytes(bytes(data))
    out = subprocess.run(
        [str(VENV_BIN / "pfh-analyze"), str(damaged)], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.count("\n") == 1 and "chunk 2 of" in out.stderr and "Zstd" in out.stderr
    report = repair(damaged)
    assert report.files[damaged.name].dropped[0].chunk == 2
    assert 0 < len(independent_values(damaged)) < len(original)
