"""Logged experiments with the project's own nodes as processes: recorder_node records
waveform_node (and actuator_node, where installed), the bag holds their parameters, and
pfh-analyze gives the paper's Table 3 from a recorded Fig. 2 experiment."""

import json
import subprocess
import time

import pytest
import rclpy
import yaml
from paper import assert_table3_row1
from rclpy.executors import SingleThreadedExecutor
from rosbag2_yaml import check_bag
from rosutil import executable, start, stop, wait_for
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
    subscribes to every topic, start the waveform, record ``seconds``, stop the nodes, then the
    recorder (SIGINT each); return the bag folder."""
    context = rclpy.Context()
    rclpy.init(context=context)
    probe = rclpy.create_node("experiment_probe", context=context)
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
        executor.remove_node(probe)
        assert future.result().success, future.result().message
        time.sleep(seconds)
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
    the range (the switch-on step from rest included)."""
    out = subprocess.run(
        [
            str(VENV_BIN / "pfh-experiment"),
            "--servo",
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
    assert report["joint"] == "pha" and report["samples"] > 1500
    assert report["range_m"] == pytest.approx(8e-3, rel=0.01)
    assert report["rms_error_percent"] < 1.0
    bags = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert (bags[0] / "fig2_tracking.png").exists()
    assert check_bag(bags[0]).message_count > 1500
