"""pfh-experiment --fast (docs/simtime.md): the paper's experiment on simulated time, in
lockstep, is the same bag whatever the machine's load. Two runs, one beside scripts/busyloop
on a core, read with the mcap library (not the project's reader): every message's topic, log
time and bytes alike, every sample once, and the log times the samples' own stamps."""

import json
import os
import struct
import subprocess

import pytest
from mcap.reader import make_reader
from paper import assert_table3_row1
from support import REPO, VENV_BIN

pytestmark = [pytest.mark.ros, pytest.mark.slow]

DURATION = 1.0  # s of simulated time: one period of the 1 Hz drive
RATE = 1000  # Hz, actuator_node's and waveform_node's rate_hz
TOPICS = ("/applied_voltage", "/generator_output", "/stage_displacements", "/voltage_cmd")


def run_fast(folder, name: str, busy: bool) -> tuple[list[tuple[int, str, bytes]], dict]:
    """One --fast run; its messages (log time, topic, bytes) sorted, and its Table 3."""
    command = [
        str(VENV_BIN / "pfh-experiment"),
        "--fast",
        "--duration",
        str(DURATION),
        "--output",
        str(folder),
        "--name",
        name,
        "--json",
    ]
    env = dict(os.environ, BUSYLOOP_PIDFILE=str(folder / f"{name}.busyloop.pid"))
    if busy:
        command = [str(REPO / "scripts" / "busyloop"), "run", "--core", "0", *command]
    out = subprocess.run(command, capture_output=True, text=True, timeout=600, env=env)
    assert out.returncode == 0, out.stderr
    assert ("busyloop: stopped" in out.stdout) == busy
    (path,) = (folder / name).glob("*.mcap")
    with open(path, "rb") as f:
        messages = sorted(
            (m.log_time, c.topic, bytes(m.data))
            for _, c, m in make_reader(f).iter_messages(log_time_order=False)
        )
    return messages, json.loads(out.stdout[out.stdout.index("{") : out.stdout.rindex("}") + 1])


def test_two_fast_runs_one_on_a_loaded_machine_give_the_same_messages(tmp_path):
    quiet, table = run_fast(tmp_path, "quiet", busy=False)
    loaded, loaded_table = run_fast(tmp_path, "loaded", busy=True)
    samples = round(DURATION * RATE) + 1  # from the start instant to the end, both included
    assert sorted({t for _, t, _ in quiet}) == list(TOPICS)
    assert len(quiet) == len(TOPICS) * samples
    assert loaded == quiet
    assert loaded_table == table
    instants = [1_000_000_000 + k * 1_000_000 for k in range(samples)]
    for topic in TOPICS:  # every sample once, at its simulated instant
        assert [log for log, t, _ in quiet if t == topic] == instants, topic
    for log, topic, data in quiet:  # the log time is the sample's header stamp
        if topic == "/stage_displacements":
            sec, nanosec = struct.unpack_from("<iI", data, 4)
            assert sec * 10**9 + nanosec == log
    assert_table3_row1(table)
