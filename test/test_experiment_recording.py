"""Logged experiments with the project's own nodes as processes: recorder_node records
waveform_node (and actuator_node, where installed), the bag holds their parameters, and
pfh-analyze gives the paper's Table 3 from a recorded Fig. 2 experiment."""

import json
import os
import re
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path

import pytest
import rclpy
import yaml
from paper import assert_table3_row1
from rclpy.executors import SingleThreadedExecutor
from rosbag2_yaml import check_bag
from rosutil import (
    executable,
    recorder_parameters_pending,
    start,
    stop,
    wait_for,
    wait_for_recorder_parameters,
)
from std_srvs.srv import Trigger
from support import VENV_BIN

from pfh_ros.bag import BagReader

pytestmark = pytest.mark.ros


def _installed(name):
    try:
        return executable(name)
    except FileNotFoundError:
        return None


def record(folder, nodes, topics, seconds):
    """Start recorder_node and the nodes (waveform_node waiting for ~/start); once the recorder
    subscribes to every topic, start the waveform, record ``seconds``, and once the recorder's
    diagnostics say it has the nodes' parameters, stop the nodes, then the recorder (SIGINT
    each); return the bag folder."""
    context = rclpy.Context()
    rclpy.init(context=context)
    probe = rclpy.create_node("experiment_probe", context=context)
    pending = recorder_parameters_pending(probe)
    recorder = start(
        [
            executable("recorder_node"),
            "--ros-args",
            "-p",
            f"output_folder:={folder}",
            "-p",
            "bag_name:=experiment",
        ]
    )
    processes = [
        start(
            [executable(n)]
            + (["--ros-args", "-p", "autostart:=false"] if n == "waveform_node" else [])
        )
        for n in nodes
    ]
    try:
        wait_for(
            lambda: all(probe.count_subscribers(t) > 0 for t in topics),
            30,
            what=f"the recorder to subscribe to {topics}",
        )
        client = probe.create_client(Trigger, "/waveform_node/start")
        assert client.wait_for_service(timeout_sec=30)
        future = client.call_async(Trigger.Request())
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(probe)
        executor.spin_until_future_complete(future, timeout_sec=30)
        assert future.result().success, future.result().message
        time.sleep(seconds)  # the experiment's length, not a wait for a condition
        wait_for_recorder_parameters(pending, lambda: executor.spin_once(timeout_sec=0.05))
        executor.remove_node(probe)
    finally:
        results = [stop(p) for p in processes] + [stop(recorder)]
        probe.destroy_node()
        rclpy.try_shutdown(context=context)
    assert [status for status, _, _ in results] == [0] * len(results), [
        err for _, _, err in results
    ]
    check_bag(folder / "experiment")  # what rosbag2 decodes of it (test/rosbag2_yaml.py)
    return folder / "experiment"


def test_recorder_records_waveform_node_with_its_parameters(tmp_path):
    bag = record(tmp_path, ["waveform_node"], ["/voltage_cmd", "/generator_output"], 1.5)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    custom = meta["custom_data"]
    assert custom["pfh_ros.parameters:/waveform_node.amplitude_pp"] == "15.0"
    assert custom["pfh_ros.parameters:/waveform_node.amplifier_gain"] == "10.0"
    assert custom["pfh_ros.drops.total"] == "0"
    with BagReader(bag) as reader:
        counts = {t: reader.topics[t].message_count for t in ("/voltage_cmd", "/generator_output")}
        values = {t: [v.data for _, v in reader.decoded([t])] for t in counts}
    assert counts["/voltage_cmd"] >= 1000  # 1.5 s at 1 kHz
    assert counts["/voltage_cmd"] == pytest.approx(counts["/generator_output"], rel=0.01)
    assert max(values["/voltage_cmd"]) - min(values["/voltage_cmd"]) == pytest.approx(
        150.0, rel=0.01
    )
    assert max(values["/generator_output"]) == pytest.approx(15.0, rel=0.01)


@pytest.mark.skipif(
    _installed("actuator_node") is None,
    reason="the actuator_node executable is not installed (not merged yet)",
)
def test_recorded_fig2_experiment_gives_table3_within_one_percent(tmp_path):
    bag = record(
        tmp_path,
        ["actuator_node", "waveform_node"],
        ["/voltage_cmd", "/generator_output", "/stage_displacements"],
        2.2,
    )
    out = subprocess.run(
        [str(VENV_BIN / "pfh-analyze"), str(bag), "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert_table3_row1(summary)


def test_closed_loop_experiment_reports_the_tracking(tmp_path):
    """pfh-experiment --servo: the position sine of experiment.yaml (8 mm pp at 1 Hz) through
    the servo on the paper's model, recorded; the output stage follows it within 1 % RMS of
    the range (the switch-on step from rest included). On simulated time (--fast), so that
    the samples do not depend on the machine's load: 2 s at 1 kHz, every one recorded."""
    out = subprocess.run(
        [
            str(VENV_BIN / "pfh-experiment"),
            "--servo",
            "--fast",
            "--duration",
            "2",
            "--output",
            str(tmp_path),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)["tracking"]
    # Samples at 1.000, 1.001, ..., 3.000 s: 2001 on each of the four topics; the tracking
    # from the first target on, after the sample at rest.
    assert report["joint"] == "pha" and report["samples"] == 2000
    assert report["range_m"] == pytest.approx(8e-3, rel=0.01)
    assert report["rms_error_percent"] < 1.0
    bags = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert (bags[0] / "fig2_tracking.png").exists()
    decoded = check_bag(bags[0])
    assert decoded.message_count == 4 * 2001
    # Every recorded node's parameters, though actuator_node answers seconds after the bag
    # began (it reported "no answer within 2.0 s" with the old parameters_timeout).
    assert decoded.custom_data["pfh_ros.parameters:/actuator_node.servo.enabled"] == "true"
    assert not [k for k in decoded.custom_data if k.endswith(".unavailable")]


def _experiment(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(VENV_BIN / "pfh-experiment"), *args], capture_output=True, text=True, timeout=120
    )


def test_a_bag_name_that_leaves_the_output_folder_is_refused(tmp_path):
    """``--name ../x`` (or any name with a path in it) is one line and status 2, before any node
    starts; nothing is written beside the output folder (issue 21)."""
    output = tmp_path / "out"
    for name in ("../x", "a/b", "..", "."):
        out = _experiment("--name", name, "--output", str(output), "--duration", "1")
        assert out.returncode == 2, out.stderr
        assert out.stderr.count("\n") == 1 and "--name" in out.stderr, out.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) in ([], ["out"])


def test_an_existing_bag_name_is_refused_before_recording(tmp_path):
    """A bag of that name in the output folder: status 2 and one line naming it, at once (the
    recorder would refuse it only after the whole recording)."""
    (tmp_path / "taken").mkdir()
    out = _experiment("--name", "taken", "--output", str(tmp_path), "--duration", "30")
    assert out.returncode == 2, out.stderr
    assert out.stderr.count("\n") == 1 and "taken" in out.stderr, out.stderr
    assert "recording" not in out.stderr


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (from /proc)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


class _Experiment:
    """pfh-experiment as a process, its stderr read line by line as it comes."""

    def __init__(self, *args: str):
        self.process = subprocess.Popen(
            [str(VENV_BIN / "pfh-experiment"), *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.process.stderr:
            self.lines.append(line)

    def wait_for_line(self, text: str, timeout: float = 120.0) -> str:
        wait_for(
            lambda: any(text in line for line in self.lines) or self.process.poll() is not None,
            timeout,
            what=f"{text!r} from pfh-experiment",
        )
        assert any(text in line for line in self.lines), "".join(self.lines)
        return next(line for line in self.lines if text in line)

    def finish(self, timeout: float = 60.0) -> tuple[int, str, str]:
        out = self.process.stdout.read()
        status = self.process.wait(timeout=timeout)
        self._reader.join(timeout=5)
        return status, out, "".join(self.lines)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGHUP, signal.SIGTERM])
def test_a_signal_to_pfh_experiment_alone_stops_its_nodes(tmp_path, sig):
    """Ctrl-C, a closed terminal or a supervisor's SIGTERM sent to pfh-experiment's process
    alone (not its group): the nodes stop (none outlives it), the bag is finished and its
    path printed, no traceback, and the status is 128 + the signal's number (issue 21)."""
    experiment = _Experiment("--duration", "60", "--output", str(tmp_path), "--name", "cut")
    try:
        experiment.wait_for_line("pfh-experiment: recording")
        nodes = _children(experiment.process.pid)
        assert len(nodes) == 3, nodes
        experiment.process.send_signal(sig)
        status, out, err = experiment.finish()
        assert status == 128 + sig, err
        assert "Traceback" not in err
        assert str(tmp_path / "cut") in out + err
        wait_for(lambda: not any(_alive(p) for p in nodes), 30, what="the nodes to exit")
        assert (tmp_path / "cut" / "metadata.yaml").is_file()  # finished, not killed
        with BagReader(tmp_path / "cut") as reader:
            assert "/stage_displacements" in reader.topics
    finally:
        for pid in _children(experiment.process.pid):
            os.kill(pid, signal.SIGKILL)
        experiment.process.kill()


def test_the_nodes_die_with_a_killed_pfh_experiment(tmp_path):
    """SIGKILL to pfh-experiment (nothing it can catch): its nodes get the parent-death
    signal (PR_SET_PDEATHSIG) and stop, the recorder finishing a readable bag."""
    experiment = _Experiment("--duration", "60", "--output", str(tmp_path), "--name", "orphan")
    try:
        experiment.wait_for_line("pfh-experiment: recording")
        nodes = _children(experiment.process.pid)
        assert len(nodes) == 3, nodes
        experiment.process.kill()
        experiment.finish()
        wait_for(lambda: not any(_alive(p) for p in nodes), 30, what="the orphaned nodes to exit")
        assert (tmp_path / "orphan" / "metadata.yaml").is_file()  # finished, not killed
        with BagReader(tmp_path / "orphan") as reader:
            assert "/stage_displacements" in reader.topics
    finally:
        for pid in nodes:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


def test_live_with_port_0_prints_the_port_it_got(tmp_path):
    """``--live`` with a foxglove_node parameter file saying port 0: the printed address has
    the port the server listens on, not 0."""
    params = tmp_path / "fox.yaml"
    params.write_text("/**:\n  ros__parameters:\n    port: 0\n")
    experiment = _Experiment(
        "--live", "--foxglove-params", str(params), "--duration", "60", "--output", str(tmp_path)
    )
    try:
        line = experiment.wait_for_line("ws://")
        port = int(re.search(r"ws://127\.0\.0\.1:(\d+)", line).group(1))
        assert port != 0

        def listening() -> bool:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=5).close()
            except ConnectionRefusedError:
                return False
            return True

        wait_for(listening, 60, what=f"foxglove_node to listen on port {port}")
        experiment.process.send_signal(signal.SIGINT)
        status, _, err = experiment.finish()
        assert status == 128 + signal.SIGINT, err
    finally:
        for pid in _children(experiment.process.pid):
            os.kill(pid, signal.SIGKILL)
        experiment.process.kill()
