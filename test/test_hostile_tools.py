"""Hostile input to the tools and the device (issue 9, findings 2, 4, 5 and 6): every one ends
with exit status 2 and one line naming the file, key or option, or is refused with the old
state kept; never a traceback, a NaN published or printed, or memory exhausted."""

import dataclasses
import errno
import json
import math
import os
import signal
import subprocess

import numpy as np
import pytest
import yaml
from support import VENV_BIN

from pfh_ros.analysis import simulation
from pfh_ros.bag import BagError, BagWriter, WriterOptions, repair
from pfh_ros.cli import bag as bag_cli
from pfh_ros.cli import sim as sim_cli
from pfh_ros.config import ConfigError, config_path
from pfh_ros.device import Device
from pfh_ros.device_settings import load_actuator_file
from pfh_ros.drive.diagnostics import ERROR, diagnose
from pfh_ros.model.params import load_params

T0 = 1_700_000_000_000_000_000
MS = 1_000_000


def one_line_error(capsys, run):
    """Run a tool's main in-process; its exit status and its one stderr line."""
    try:
        status = run()
    except SystemExit as exit_:
        status = exit_.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.strip().count("\n") == 0, err
    return status, err.strip()


@pytest.fixture
def small_bag(tmp_path, make_cdr):
    bag = tmp_path / "small"
    with BagWriter(
        bag, WriterOptions(compression="zstd", chunk_size=2048, flush_period=1.0, fsync=False)
    ) as writer:
        writer.add_topic("/stage_displacements", "sensor_msgs/msg/JointState")
        for i in range(300):
            writer.write("/stage_displacements", make_cdr("joint", i)[0], T0 + i, T0 + i)
    return bag


# -- finding 4: one line instead of a traceback -----------------------------------------------


def test_metadata_yaml_of_random_bytes_is_one_line_and_repair_rewrites_it(small_bag, capsys):
    (small_bag / "metadata.yaml").write_bytes(np.random.default_rng(1).bytes(500))
    status, err = one_line_error(capsys, lambda: bag_cli.main(["info", str(small_bag)]))
    assert status == 2 and "metadata.yaml" in err and "not a YAML text file" in err
    assert bag_cli.main(["repair", str(small_bag)]) == 0
    assert bag_cli.main(["info", str(small_bag)]) == 0
    assert "Messages:          300" in capsys.readouterr().out


def test_repair_of_a_file_shorter_than_a_footer_is_one_line(tmp_path, capsys):
    short = tmp_path / "short.mcap"
    short.write_bytes(b"\x89MCAP0\r\n\x01\x00\x00")
    for command in ("repair", "info"):
        status, err = one_line_error(capsys, lambda c=command: bag_cli.main([c, str(short)]))
        assert status == 2 and str(short) in err


@pytest.mark.parametrize(
    "content, words",
    [
        (b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe", "not a YAML text file"),
        (b"[" * 100_000, "nested too deeply"),
        (
            b"/**:\n  ros__parameters:\n    model: [1, 2\n    rate_hz: 3\n",
            "not valid YAML at line",
        ),
    ],
    ids=["binary", "nested-brackets", "syntax"],
)
def test_pfh_sim_params_that_are_not_yaml_are_one_line(tmp_path, capsys, content, words):
    path = tmp_path / "params.yaml"
    path.write_bytes(content)
    status, err = one_line_error(capsys, lambda: sim_cli.main(["--params", str(path)]))
    assert status == 2 and str(path) in err and words in err


def test_a_closed_pipe_ends_the_tools_quietly(small_bag):
    # `true` exits before the tool writes: its write finds the pipe closed.
    for command in (f"{VENV_BIN}/pfh-bag info {small_bag}", f"{VENV_BIN}/pfh-sim"):
        out = subprocess.run(
            ["bash", "-c", f"set -o pipefail; {command} | true"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert out.returncode == 0 and "Traceback" not in out.stderr, out.stderr
        assert "BrokenPipeError" not in out.stderr


# -- finding 5: bounded work ------------------------------------------------------------------


@pytest.mark.parametrize("args", [["--rate", "1e8"], ["--duration", "1e5"]])
def test_a_run_too_long_for_memory_is_refused_before_allocating(capsys, args):
    status, err = one_line_error(capsys, lambda: sim_cli.main(args))
    assert status == 2 and "MAX_SAMPLES" in err and str(simulation.MAX_SAMPLES) in err


# -- finding 6: outputs, parameter files, repair on a full disk ---------------------------------


@pytest.mark.parametrize("option", ["--plot", "--loop", "--bode", "--csv"])
@pytest.mark.parametrize("target", ["/dev/full", "missing-folder/out.png"])
def test_an_output_that_cannot_be_written_exits_2(tmp_path, capsys, option, target):
    path = target if target.startswith("/") else str(tmp_path / target)
    status, err = one_line_error(capsys, lambda: sim_cli.main([option, path]))
    assert status == 2 and path in err and "cannot write" in err


def node_verdict(path):
    """What actuator_node makes of a parameter file: True if it starts (it logs "active:",
    the lifecycle's activation that autostart reaches), False if it exits with an error (no
    traceback)."""
    import rosutil

    process = rosutil.start(
        [rosutil.executable("actuator_node"), "--ros-args", "--params-file", str(path)]
    )
    err = rosutil.Lines(process.stderr)
    try:
        started = err.wait(lambda line: "active: publishing" in line, 60, "the start or exit")
        if started:
            process.send_signal(signal.SIGINT)
        status = process.wait(timeout=60)
        text = err.rest(10)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    if started:
        assert status == 0, text
        return True
    assert status == 2 and "Traceback" not in text, text
    return False


def config_with(change):
    """config/actuator.yaml as YAML text after ``change(document)``."""
    document = yaml.safe_load(config_path("actuator.yaml").read_text())
    change(document)
    return yaml.safe_dump(document)


@pytest.mark.parametrize(
    "document",
    [
        config_with(lambda d: d.update(extra_key=1)),
        config_with(lambda d: d["/**"]["ros__parameters"].update(rate_hz=0.0)),
        "",
        config_with(lambda d: d["/**"]["ros__parameters"].update(not_a_parameter=1.0)),
        "/**:\n  ros__parameters:\n    model:\n      d33: 1.0e-7\n",
    ],
    ids=["unknown-top-level-key", "rate-zero", "empty", "unknown-parameter", "one-override"],
)
@pytest.mark.ros
def test_pfh_sim_and_actuator_node_agree_on_parameter_files(tmp_path, document):
    path = tmp_path / "params.yaml"
    path.write_text(document)
    try:
        load_actuator_file(path)
        sim_accepts = True
    except ConfigError as exc:
        assert str(path) in str(exc) and "\n" not in str(exc)
        sim_accepts = False
    assert sim_accepts == node_verdict(path)


def test_a_repair_that_fails_on_a_full_disk_leaves_nothing_that_blocks_a_retry(
    small_bag, monkeypatch
):
    file = small_bag / "small_0.mcap"
    whole = file.read_bytes()
    file.write_bytes(whole[: len(whole) // 2])
    damaged = file.read_bytes()

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)  # the repaired file's last step: the disk is full
    with pytest.raises(BagError, match="No space left on device"):
        repair(small_bag)
    assert not file.with_name("small_0.mcap.repairing").exists()
    assert file.read_bytes() == damaged  # nothing lost
    monkeypatch.undo()
    file.with_name("small_0.mcap.repairing").write_bytes(b"")  # a stale one from a crash
    report = repair(small_bag)
    assert report.repaired == [file] and 0 < report.message_count < 300


# -- finding 2: finite but absurd model values ------------------------------------------------


@pytest.mark.parametrize(
    "key, value",
    [
        ("psa_stiffness", 1.0e308),
        ("d33", 1.0e308),
        ("flexure_gain", 1.0e308),
        ("psa_mass", 5e-324),
    ],
)
def test_absurd_model_values_are_out_of_the_physical_range(key, value, tmp_path, capsys):
    with pytest.raises(ConfigError, match=f"model.{key}: .* is out of range: must be >= "):
        load_params().replace(**{key: value})
    document = yaml.safe_load(config_path("actuator.yaml").read_text())
    document["/**"]["ros__parameters"]["model"][key] = value
    path = tmp_path / "absurd.yaml"
    path.write_text(yaml.safe_dump(document))
    status, err = one_line_error(capsys, lambda: sim_cli.main(["--json", "--params", str(path)]))
    assert status == 2 and f"model.{key}" in err
    assert capsys.readouterr().out == ""  # no table of NaN, no invalid JSON


def test_pfh_sim_json_is_valid_json():
    out = subprocess.run(
        [str(VENV_BIN / "pfh-sim"), "--json"], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0
    summary = json.loads(out.stdout, parse_constant=lambda name: pytest.fail(name))
    assert summary["stages"]


def device_settings():
    params, settings = load_actuator_file(config_path("actuator.yaml"))
    return params, settings.replace(realtime_priority=0)


def unchecked(params, **changes):
    """Parameters that bypass the schema, as a bug or a future loader might make them."""
    return dataclasses.replace(params, **changes)


def test_a_model_that_cannot_be_stepped_is_never_swapped_in():
    params, settings = device_settings()
    with pytest.raises(ConfigError, match="not finite"):
        Device(unchecked(params, psa_mass=5e-324), settings)
    device = Device(params, settings)
    device.command(100.0, T0)
    device.tick(T0)
    before = device.tick(T0 + 10 * MS)[-1]
    for bad in (unchecked(params, psa_stiffness=1e308), unchecked(params, psa_mass=5e-324)):
        with pytest.raises(ConfigError, match="model"):
            device.reconfigure(bad)
        assert device.params == params
    after = device.tick(T0 + 20 * MS)
    assert after and all(math.isfinite(x) for s in after for x in s.position)
    assert after[-1].position[0] == pytest.approx(before.position[0], rel=1e-6)


def test_a_state_that_is_not_finite_is_withheld_as_an_error_until_reset():
    params, settings = device_settings()
    device = Device(params, settings)
    device.tick(T0)
    assert device.tick(T0 + MS)
    device._stepper.q3 = math.nan  # what a defect in the model would leave
    assert device.tick(T0 + 5 * MS) == []
    level, message, values = diagnose(device.status(T0 + 5 * MS), None)
    assert level == ERROR and "not finite" in message
    assert dict(values)["withheld_samples"] == "4"
    device.reset()
    samples = device.tick(T0 + 6 * MS)
    assert samples and all(math.isfinite(x) for s in samples for x in s.position)


@pytest.mark.ros
def test_set_parameters_refuses_absurd_values_and_the_node_keeps_publishing():
    import time

    import rclpy
    from rclpy.parameter import Parameter

    from pfh_ros.cdr import JointStateBytes
    from pfh_ros.nodes.actuator_node import ActuatorNode

    context = rclpy.Context()
    rclpy.init(context=context)
    published = []
    try:
        node = ActuatorNode(start_loop=False, context=context)
        outputs = node._outputs
        outputs.joint_bytes = type("Keep", (JointStateBytes,), {"pack": lambda self, t, *a: a})(
            node._device.settings.joint_names
        )
        outputs.joints = type("Sink", (), {"publish": staticmethod(published.append)})()
        node.cycle()
        for name, value in (("model.psa_stiffness", 1e308), ("model.psa_mass", 5e-324)):
            result = node.set_parameters([Parameter(name, Parameter.Type.DOUBLE, value)])[0]
            assert not result.successful
            assert node.get_parameter(name).value == getattr(load_params(), name[6:])
        time.sleep(0.01)
        node.cycle()
        assert len(published) >= 2
        assert all(math.isfinite(x) for arrays in published for x in arrays[0])
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
