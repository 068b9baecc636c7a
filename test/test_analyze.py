"""pfh-analyze on recordings: Table 3 of the paper (the numbers recomputed from its Tables 1 and
2, docs/model.md) within 1 %, Fig. 3 from an amplitude sweep, and clear errors."""

import json

import numpy as np
import pytest
from paper import TABLE3_ROW1, assert_table3_row1
from support import run_tool

from pfh_ros.model.linear import ActuatorModel
from pfh_ros.model.params import load_params

RATE = 1000.0
JOINT_STATE = "sensor_msgs/msg/JointState"
T0 = 1_700_000_000_000_000_000


def simulate(voltage):
    model = ActuatorModel(load_params())
    trajectory = model.discretise(1.0 / RATE).simulate(voltage, x0=model.rest_state(voltage[0]))
    return trajectory.stages.position


@pytest.fixture
def write_recording(write_bag, typestore):
    """``write_recording(path, voltage, positions, voltage_topic, joint_names, reference)``: a
    bag as recorder_node writes one: JointState and Float64 per step, the sender's time as
    publish_time and a little later as log_time; with ``reference`` (m per step) also the
    servo's reference of the output stage on /servo_reference, stamped as the positions."""
    JointState = typestore.types["sensor_msgs/msg/JointState"]
    Header = typestore.types["std_msgs/msg/Header"]
    Time = typestore.types["builtin_interfaces/msg/Time"]
    Float64 = typestore.types["std_msgs/msg/Float64"]

    def write(
        path,
        voltage,
        positions,
        voltage_topic="/applied_voltage",
        joint_names=("psa", "apa", "pha"),
        reference=None,
    ):
        messages = []
        for i, (v, x) in enumerate(zip(voltage, positions, strict=True)):
            stamp = T0 + int(i * 1e9 / RATE)
            volts = typestore.serialize_cdr(Float64(data=float(v)), "std_msgs/msg/Float64")
            messages.append(
                (voltage_topic, "std_msgs/msg/Float64", bytes(volts), stamp + 40_000, stamp)
            )
            joints = JointState(
                header=Header(stamp=Time(sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id=""),
                name=list(joint_names),
                position=np.asarray(x, dtype=float),
                velocity=np.zeros(0),
                effort=np.zeros(0),
            )
            cdr = bytes(typestore.serialize_cdr(joints, "sensor_msgs/msg/JointState"))
            messages.append(
                ("/stage_displacements", JOINT_STATE, cdr, stamp + 60_000, stamp + 10_000)
            )
            if reference is not None:
                ref = JointState(
                    header=joints.header,
                    name=["pha"],
                    position=np.array([reference[i]]),
                    velocity=np.zeros(1),
                    effort=np.zeros(0),
                )
                cdr = bytes(typestore.serialize_cdr(ref, "sensor_msgs/msg/JointState"))
                messages.append(
                    ("/servo_reference", JOINT_STATE, cdr, stamp + 70_000, stamp + 20_000)
                )
        write_bag(path, messages, chunk_size=65536)

    return write


def fig2_voltage(duration=2.0):
    t = np.arange(int(duration * RATE)) / RATE
    return 75.0 + 75.0 * np.sin(2 * np.pi * t)


def pfh_analyze(*args):
    return run_tool("pfh-analyze", *args)


def test_table3_of_a_fig2_recording_within_one_percent(tmp_path, write_recording):
    voltage = fig2_voltage()
    write_recording(tmp_path / "fig2", voltage, simulate(voltage))
    plot = tmp_path / "fig2.png"
    out = pfh_analyze(tmp_path / "fig2", "--json", "--plot", plot)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert_table3_row1(summary)
    assert summary["stages"]["apa"]["amplification"] == pytest.approx(6.39, rel=0.01)
    assert summary["stages"]["pha"]["amplification"] == pytest.approx(79.02, rel=0.01)
    assert "sweep" not in summary
    assert plot.stat().st_size > 10_000 and plot.read_bytes()[:4] == b"\x89PNG"
    assert not (tmp_path / "fig2_fig3.png").exists()
    text = pfh_analyze(tmp_path / "fig2")
    assert text.returncode == 0 and "PHA" in text.stdout


def test_amplitude_sweep_gives_fig3_with_the_sensitivities(tmp_path, write_recording):
    t = np.arange(int(10.0 * RATE)) / RATE
    amplitude = 30.0 * (1 + np.floor(t / 2.0))  # 30, 60, 90, 120, 150 Vpp, two periods each
    voltage = 0.5 * amplitude * (1.0 + np.sin(2 * np.pi * t))
    write_recording(tmp_path / "sweep", voltage, simulate(voltage), voltage_topic="/voltage_cmd")
    plot = tmp_path / "sweep.png"
    out = pfh_analyze(tmp_path / "sweep", "--json", "--plot", plot)
    assert out.returncode == 0, out.stderr
    sweep = json.loads(out.stdout)["sweep"]
    assert sweep["period_s"] == pytest.approx(1.0, rel=0.01)
    assert len(sweep["points"]) >= 9
    for stage, expected in TABLE3_ROW1.items():
        fit = sweep["fit"][stage]
        assert fit["sensitivity_m_per_v"] == pytest.approx(
            expected["sensitivity_m_per_v"], rel=0.01
        )
        assert fit["r_squared"] > 0.9999
    assert (tmp_path / "sweep_fig3.png").read_bytes()[:4] == b"\x89PNG"


def test_unreadable_bags_are_clear_errors(tmp_path, write_recording):
    voltage = fig2_voltage(0.2)
    write_recording(tmp_path / "ok", voltage, simulate(voltage))
    cases = {}
    cases["missing topic"] = (["--displacements-topic", "/nothing"], "no topic '/nothing'")
    cases["wrong type"] = (
        ["--displacements-topic", "/applied_voltage"],
        "holds std_msgs/msg/Float64, not sensor_msgs/msg/JointState",
    )
    cases["no voltage"] = (["--voltage-topic", "/voltage_cmd"], "none of the voltage topics")
    for name, (args, message) in cases.items():
        out = pfh_analyze(tmp_path / "ok", *args)
        assert out.returncode == 2, name
        assert message in out.stderr, (name, out.stderr)
        assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr
    write_recording(tmp_path / "joints", voltage, simulate(voltage), joint_names=("a", "b", "c"))
    out = pfh_analyze(tmp_path / "joints")
    assert out.returncode == 2 and "not psa, apa, pha" in out.stderr
    data = (tmp_path / "ok" / "ok_0.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 2])
    out = pfh_analyze(tmp_path / "cut.mcap")
    assert out.returncode == 2 and "pfh-bag repair" in out.stderr


def test_tracking_of_a_servo_recording(tmp_path, write_recording):
    """A reference 10 um off the stage in a 5 Hz sine: RMS 10/sqrt(2) um, largest 10 um, as %
    of the reference's peak to peak."""
    voltage = fig2_voltage()
    positions = simulate(voltage)
    t = np.arange(voltage.size) / RATE
    reference = positions[:, 2] + 10e-6 * np.sin(2 * np.pi * 5.0 * t)
    write_recording(tmp_path / "servo", voltage, positions, reference=reference)
    plot = tmp_path / "servo.png"
    out = pfh_analyze(tmp_path / "servo", "--json", "--plot", plot)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)["tracking"]
    assert report["joint"] == "pha" and report["samples"] == voltage.size
    assert report["rms_error_m"] == pytest.approx(10e-6 / np.sqrt(2), rel=1e-3)
    assert report["max_error_m"] == pytest.approx(10e-6, rel=1e-3)
    span = np.ptp(reference)
    assert report["rms_error_percent"] == pytest.approx(100 * 10e-6 / np.sqrt(2) / span, rel=1e-3)
    assert (tmp_path / "servo_tracking.png").read_bytes()[:4] == b"\x89PNG"
    text = pfh_analyze(tmp_path / "servo")
    assert "tracking (servo on pha): RMS 7.07" in text.stdout


def test_tracking_begins_where_the_reference_first_moves(tmp_path, write_recording):
    """A recording that begins 300 samples before the first target, the reference holding the
    stage's rest (0 m) until a 6 mm pp sine about 5 mm: the range is the sine's 6 mm, the
    samples those of the sine, and the step to it counts (the stage stays at 0 m)."""
    n, hold = 2000, 300
    t = np.arange(n) / RATE
    reference = np.where(np.arange(n) < hold, 0.0, 5e-3 + 3e-3 * np.sin(2 * np.pi * t))
    reference[hold] = 5e-3 + 3e-3 * np.sin(2 * np.pi * t[hold])
    positions = np.zeros((n, 3))
    write_recording(tmp_path / "late", np.zeros(n), positions, reference=reference)
    report = json.loads(pfh_analyze(tmp_path / "late", "--json").stdout)["tracking"]
    sine = reference[hold:]
    assert report["samples"] == n - hold
    assert report["range_m"] == pytest.approx(np.ptp(sine), rel=1e-9)
    assert report["max_error_m"] == pytest.approx(np.abs(sine).max(), rel=1e-9)


@pytest.mark.parametrize("hold", [1, 2])
def test_one_held_sample_before_the_step_to_the_first_target_is_not_tracked(
    tmp_path, write_recording, hold
):
    """The recorder caught one sample (or two) of the servo's hold at rest before the step to
    an 8 mm pp sine about 5.05 mm: the range is the sine's 8 mm, not the 9.05 mm from 0 m
    (pfh-experiment --servo under load)."""
    n = 2000
    t = np.arange(n) / RATE
    reference = 5.05e-3 + 4e-3 * np.sin(2 * np.pi * t)
    reference[:hold] = 0.0
    write_recording(tmp_path / "late", np.zeros(n), np.zeros((n, 3)), reference=reference)
    report = json.loads(pfh_analyze(tmp_path / "late", "--json").stdout)["tracking"]
    assert report["samples"] == n - hold
    assert report["range_m"] == pytest.approx(np.ptp(reference[hold:]), rel=1e-9)
