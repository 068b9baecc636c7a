"""``ros2 launch pfh_ros experiment.launch.py`` as launch would run it (test/launch_emulation.py,
from launch_ros's node.py and launch's execute_local.py): the colcon install's executables with
the command lines launch_ros builds, all started at once, stopped by a Ctrl-C as a terminal and
launch deliver it. The bag holds the experiment from the waveform's first sample, the
parameters of every node it recorded, and is what rosbag2 decodes."""

import os
import signal
import subprocess
import time

import pytest
import rclpy
import yaml
from launch_emulation import commands, load
from rclpy.executors import SingleThreadedExecutor
from rosbag2_yaml import check_bag
from rosgraph_msgs.msg import Clock
from rosutil import (
    deliver,
    isolate_ros_domain,
    recorder_parameters_pending,
    wait_exit,
    wait_for,
    wait_for_recorder_parameters,
)
from support import REPO, installed_env

from pfh_ros.bag import BagReader
from pfh_ros.nodes.common import PROGRESS_QOS

pytestmark = pytest.mark.ros

LAUNCH = REPO / "launch" / "experiment.launch.py"
RECORDED = 3.0  # s of the experiment, start_delay included
CTRL_C = [(0.0, signal.SIGINT, True), (0.03, signal.SIGINT, False)]  # terminal, then launch
#: The sine of config/waveform.yaml at its start: offset 7.5 V, sin(0) = 0.
FIRST_GENERATOR_VALUE = 7.5
START_DELAY = 0.5  # s, the launch file's
FAST_START = 1.0  # s, actuator_node's clock.start_time with fast:=true


def launched(install, tmp_path, files, **arguments):
    """Start the launch file's nodes as launch does; returns {name: process}, the parameter
    files written added to ``files``."""
    prefix = install / "pfh_ros"
    nodes = commands(load(LAUNCH, prefix), prefix, {"output_folder": str(tmp_path), **arguments})
    isolate_ros_domain()
    env = installed_env(install)
    for node in nodes:  # rcl has read them by the time the node is up; launch leaves them
        files.extend(node.files)
    return {
        n.name: subprocess.Popen(
            n.command,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            start_new_session=True,
        )
        for n in nodes
    }


def stop_all(processes):
    """Ctrl-C under launch for every node, then their exits (SIGKILL past launch's 5 + 5 s)."""
    for process in processes.values():
        if process.poll() is None:
            deliver(process, CTRL_C)
    return {name: wait_exit(p, 10.0) for name, p in processes.items()}


def run_experiment(install, tmp_path, stage_topic="/stage_displacements", **arguments):
    """The launched experiment for RECORDED s after the waveform's publisher is matched by the
    recorder and actuator_node (with fast:=true RECORDED s of simulated time, until the
    recorder's ~/recorded_until says it has taken them), then until the recorder's diagnostics
    say it has every node's parameters; returns the bag folder."""
    context = rclpy.Context()
    rclpy.init(context=context)
    probe = rclpy.create_node("launch_probe", context=context)
    recorded = []
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    pending = recorder_parameters_pending(probe)
    if arguments.get("fast") == "true":
        probe.create_subscription(
            Clock,
            "/recorder_node/recorded_until",
            lambda m: recorded.append(m.clock.sec + m.clock.nanosec * 1e-9),
            PROGRESS_QOS,
        )
    files = []
    processes = launched(install, tmp_path, files, **arguments)
    try:
        wait_for(
            lambda: (
                probe.count_subscribers("/voltage_cmd") >= 2
                and probe.count_subscribers("/generator_output") >= 1
                and probe.count_subscribers(stage_topic) >= 1
                or any(p.poll() is not None for p in processes.values())
            ),
            60,
            what="the recorder and actuator_node on the waveform's topics",
        )
        if arguments.get("fast") == "true":
            wait_for(
                lambda: recorded and recorded[-1] >= FAST_START + RECORDED,
                600,
                lambda: executor.spin_once(timeout_sec=0.05),
                "the recorder to take RECORDED s of simulated time",
            )
        else:
            time.sleep(RECORDED)  # the experiment's length, not a wait for a condition
        wait_for_recorder_parameters(pending, lambda: executor.spin_once(timeout_sec=0.05))
    finally:
        results = stop_all(processes)
        for file in files:
            os.unlink(file)
        executor.shutdown()
        probe.destroy_node()
        rclpy.try_shutdown(context=context)
    assert {n: r[0] for n, r in results.items()} == dict.fromkeys(results, 0), {
        n: r[2][-3000:] for n, r in results.items()
    }
    (bag,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    return bag


def check_whole_experiment(bag, stage_topic="/stage_displacements"):
    """The bag from the waveform's first sample, with every recorded node's parameters."""
    check_bag(bag)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    custom = meta["custom_data"]
    for node in ("/actuator_node", "/waveform_node"):
        assert f"pfh_ros.parameters:{node}.unavailable" not in custom, custom
    assert custom["pfh_ros.parameters:/actuator_node.model.d33"] == "1.334e-07"
    assert custom["pfh_ros.parameters:/waveform_node.start_subscribers"] == "3"
    with BagReader(bag) as reader:
        generator = [(m, v.data) for m, v in reader.decoded(["/generator_output"])]
        voltage = [m.log_time for m, _ in reader.decoded(["/voltage_cmd"])]
        stage = [m.log_time for m, _ in reader.decoded([stage_topic])]
    # Every value the waveform published, from its first: no gap in its sequence numbers.
    assert [m.sequence for m, _ in generator] == list(range(1, len(generator) + 1))
    # The first value, held for start_delay, then the run from the sine's beginning.
    assert generator[0][1] == FIRST_GENERATOR_VALUE
    run = next(i for i, (_, value) in enumerate(generator) if value != FIRST_GENERATOR_VALUE)
    assert generator[run][1] > FIRST_GENERATOR_VALUE
    # Bounds a busy machine cannot break (it only delays; a tick late past 100 ms is skipped,
    # never added): the run is published start_delay after the first value or later (the
    # publish times), with at most start_delay of 1 kHz samples before it, and lasts.
    first, begun, last = (generator[i][0].publish_time for i in (0, run, -1))
    assert begun - first >= (START_DELAY - 0.1) * 1e9
    assert run <= START_DELAY * 1000 + 100
    assert last - begun >= 0.4 * (RECORDED - START_DELAY) * 1e9
    # The stage before the run: waveform_node waits until the graph shows the recorder's
    # subscription and it has heard the stage itself (start_topics: actuator_node publishes);
    # start_delay covers the recorder's match to actuator_node's writer.
    assert stage[0] < generator[run][0].log_time
    assert abs(len(voltage) - len(generator)) <= 1  # the stop may fall between the two
    assert stage[-1] >= voltage[-1] - 500_000_000  # the stage recorded to the end


def test_the_launch_file_records_the_whole_experiment(colcon_install, tmp_path):
    check_whole_experiment(run_experiment(colcon_install, tmp_path))


def test_joint_states_topic_remaps_the_stage_displacements(colcon_install, tmp_path):
    """On simulated time (fast:=true), so that what the bag holds does not depend on the
    machine's load; the wall-clock launch is the test above."""
    bag = run_experiment(
        colcon_install, tmp_path, "/joint_states", joint_states_topic="/joint_states", fast="true"
    )
    check_whole_experiment(bag, "/joint_states")
    with BagReader(bag) as reader:
        assert "/stage_displacements" not in reader.topics


def test_the_command_lines_are_launch_ros_ones(colcon_install, tmp_path):
    prefix = colcon_install / "pfh_ros"
    nodes = {n.name: n for n in commands(load(LAUNCH, prefix), prefix, {"autostart": "false"})}
    assert list(nodes) == ["recorder_node", "actuator_node", "waveform_node"]
    waveform = nodes["waveform_node"].command
    assert waveform[:4] == [
        str(prefix / "lib" / "pfh_ros" / "waveform_node"),
        "--ros-args",
        "-r",
        "__node:=waveform_node",
    ]
    assert waveform[4:6] == ["--params-file", str(prefix / "share/pfh_ros/config/waveform.yaml")]
    written = yaml.safe_load(open(waveform[7]))
    assert written == {
        "/waveform_node": {
            "ros__parameters": {
                "autostart": False,
                "use_sim_time": False,
                "start_subscribers": 3,
                "start_topics": ["stage_displacements"],
                "start_delay": 0.5,
            }
        }
    }
    for node in nodes.values():
        for file in node.files:
            os.unlink(file)


def test_fast_runs_the_experiment_on_simulated_time(colcon_install, tmp_path):
    """fast:=true: actuator_node the clock in lockstep on voltage_cmd at the given factor, the
    other two under use_sim_time (docs/simtime.md); by default all of it off."""
    prefix = colcon_install / "pfh_ros"

    def parameters(given):
        nodes = commands(load(LAUNCH, prefix), prefix, given)
        out = {
            n.name: yaml.safe_load(open(n.files[-1]))[f"/{n.name}"]["ros__parameters"]
            for n in nodes
        }
        for node in nodes:
            for file in node.files:
                os.unlink(file)
        return out

    fast = parameters({"fast": "true", "real_time_factor": "5.0"})
    actuator = fast["actuator_node"]
    assert actuator["clock.publish"] is True and actuator["lockstep.enabled"] is True
    assert actuator["clock.real_time_factor"] == 5.0
    assert actuator["lockstep.topics"] == ["voltage_cmd"]
    assert fast["recorder_node"]["use_sim_time"] is True
    assert fast["waveform_node"]["use_sim_time"] is True
    default = parameters({})
    assert default["actuator_node"]["clock.publish"] is False
    assert default["recorder_node"]["use_sim_time"] is False


def test_managed_starts_actuator_node_as_a_lifecycle_node_left_unconfigured(colcon_install):
    prefix = colcon_install / "pfh_ros"
    description = load(LAUNCH, prefix)
    plain = {n.name: n for n in commands(description, prefix)}
    managed = {n.name: n for n in commands(description, prefix, {"managed": "true"})}
    assert list(managed) == list(plain) == ["recorder_node", "actuator_node", "waveform_node"]
    command = managed["actuator_node"].command
    file = managed["actuator_node"].files[-1]
    assert command[-4:] == [
        "--params-file",
        str(file),
        "-r",
        "stage_displacements:=stage_displacements",
    ]
    assert yaml.safe_load(file.read_text()) == {
        "/actuator_node": {"ros__parameters": {"autostart": False}}
    }
    # without it, the installed actuator.yaml's autostart (true) holds
    assert len(plain["actuator_node"].files) == len(managed["actuator_node"].files) - 1
    for written in plain["actuator_node"].files:
        assert "autostart" not in written.read_text()
    for node in [*plain.values(), *managed.values()]:
        for written in node.files:
            os.unlink(written)
