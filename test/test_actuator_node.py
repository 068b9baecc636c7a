"""actuator_node over real DDS: the installed console script started as a process, driven and
observed from this one, in an isolated ROS domain (test/rosutil.py). Expectations come from the
model core's static and sampled values, from analytic shapes and from the issue's rules."""

from __future__ import annotations

import math
import os
import signal
import sys
import textwrap
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import rclpy
import rosutil
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger
from support import installed_env

from pfh_ros.cdr import clock_ns
from pfh_ros.model.linear import ActuatorModel
from pfh_ros.model.params import load_params
from pfh_ros.nodes.common import NotSpun, drain

pytestmark = pytest.mark.ros

PARAMS = load_params()
T_EM = PARAMS.transformer_ratio  # N/V: the PSA effort per applied volt
DT = 1e-3  # the default rate_hz is 1000
#: The stack loaded by a 500 kg reflected mass (docs/nonideal.md), zeta ~ 0.47: a step
#: response that 1 kHz samples resolve.
SLOW_MODEL = {"psa_mass": 500.0, "psa_damping": 1.5e5}
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
START_NS = 10**9  # clock.start_time 1.0 s
#: The probe's subscriptions to the node's three sample topics: the clock waits for them
#: (clock.start_subscribers counts /clock's too).
PROBE_SUBSCRIPTIONS = 3


def clock_args(**settings) -> list[str]:
    """The node as the clock (docs/simtime.md), holding its first sample until the probe has
    subscribed: ``clock_args(start_paused=True, lockstep_enabled=True, ...)``."""
    values = {"publish": True, "start_subscribers": PROBE_SUBSCRIPTIONS, **settings}
    args = []
    for key, value in values.items():
        section = "lockstep" if key.startswith("lockstep_") else "clock"
        name = key.removeprefix("lockstep_")
        text = str(value).lower() if isinstance(value, bool) else repr(value)
        args += ["-p", f"{section}.{name}:={text}"]
    return args + ["-p", "realtime_priority:=0"]


#: A clock that stands until the probe steps it (Probe.step), each step as fast as it goes.
STEPPED = clock_args(start_paused=True, real_time_factor=0.0)


@dataclass(frozen=True)
class Received:
    stamp_ns: int
    received_ns: int
    names: tuple[str, ...]
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    effort: tuple[float, float, float]

    @property
    def voltage(self) -> float:
        """The applied voltage, from the PSA force T_em * V."""
        return self.effort[0] / T_EM


class Probe:
    """The test's end of the wire: commands the actuator and records what it publishes."""

    def __init__(self, node_name: str = "actuator_node"):
        self.node = rclpy.create_node(f"probe_{uuid.uuid4().hex[:8]}")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.samples: list[Received] = []
        self.voltages: list[float] = []
        self.currents: list[float] = []
        self.diagnostics: list[dict] = []
        self.joints = self.node.create_subscription(
            JointState, "stage_displacements", self._on_joints, RELIABLE
        )
        self.node.create_subscription(
            Float64, "applied_voltage", lambda m: self.voltages.append(m.data), RELIABLE
        )
        self.node.create_subscription(
            Float64, "drive_current", lambda m: self.currents.append(m.data), RELIABLE
        )
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)
        self.commands = self.node.create_publisher(Float64, "voltage_cmd", QoSProfile(depth=10))
        self.clock = self.node.create_publisher(Clock, "/clock", 10)
        self.reset_client = self.node.create_client(Trigger, f"/{node_name}/reset")
        self.enable_client = self.node.create_client(SetBool, f"/{node_name}/enable")
        self.step_client = self.node.create_client(Trigger, f"/{node_name}/step")
        self.parameters = AsyncParameterClient(self.node, node_name)

    def _on_joints(self, msg: JointState) -> None:
        self.samples.append(
            Received(
                msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec,
                time.time_ns(),
                tuple(msg.name),
                tuple(msg.position),
                tuple(msg.velocity),
                tuple(msg.effort),
            )
        )

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.diagnostics.append(
                {
                    "level": status.level[0],
                    "message": status.message,
                    "name": status.name,
                    "hardware_id": status.hardware_id,
                    **{kv.key: kv.value for kv in status.values},
                }
            )

    def spin(self) -> None:
        self.executor.spin_once(timeout_sec=0.005)

    def wait(self, condition, timeout: float = 10.0, what: str = "condition"):
        return rosutil.wait_for(condition, timeout, self.spin, what)

    def connect(self, samples: bool = True) -> None:
        """Wait for discovery both ways (and for the first samples)."""
        self.wait(
            lambda: self.commands.get_subscription_count() > 0, 60.0, "actuator_node to subscribe"
        )
        if samples:
            self.wait(lambda: len(self.samples) > 5, 60.0, "the first samples")

    def send(self, volts: float) -> int:
        """Publish a command; returns the instant it was sent (ns, system clock)."""
        sent = time.time_ns()
        self.commands.publish(Float64(data=volts))
        return sent

    def drive(self, volts: float, settle: int = 20, applied: float | None = None) -> Received:
        """Command ``volts`` and wait until ``settle`` samples have applied it (or ``applied``)."""
        start = len(self.samples)
        self.send(volts)
        applied = volts if applied is None else applied
        self.wait(
            lambda: sum(abs(s.voltage - applied) < 1e-9 for s in self.samples[start:]) >= settle,
            what=f"{settle} samples at {applied} V",
        )
        return self.samples[-1]

    def more(self, count: int) -> list[Received]:
        start = len(self.samples)
        self.wait(lambda: len(self.samples) >= start + count, what=f"{count} more samples")
        return self.samples[start:]

    def call(self, client, request):
        self.wait(lambda: client.service_is_ready(), what=f"service {client.srv_name}")
        future = client.call_async(request)
        self.wait(future.done, what=f"reply of {client.srv_name}")
        return future.result()

    def set_parameters(self, **values):
        self.wait(lambda: self.parameters.services_are_ready(), what="parameter services")
        future = self.parameters.set_parameters([Parameter(k, value=v) for k, v in values.items()])
        self.wait(future.done, what="set_parameters reply")
        return future.result().results

    def get_parameter(self, name: str):
        future = self.parameters.get_parameters([name])
        self.wait(future.done, what="get_parameters reply")
        return parameter_value_to_python(future.result().values[0])

    def next_diagnostics(self, condition=lambda d: True, timeout: float = 10.0) -> dict:
        start = len(self.diagnostics)
        return self.wait(
            lambda: next((d for d in self.diagnostics[start:] if condition(d)), None),
            timeout,
            "diagnostics",
        )

    def paused_with(self, published: int) -> dict:
        """The first diagnostics that say the clock is paused with ``published`` samples out."""
        return self.next_diagnostics(
            lambda d: (
                d.get("clock_state") == "paused" and int(d["samples_published"]) == published
            ),
            30.0,
        )

    def taken(self, commands: int) -> dict:
        """The first diagnostics that count ``commands`` commands taken (on a paused clock
        they act from the next step)."""
        return self.next_diagnostics(lambda d: d["commands"] == str(commands), 30.0)

    def step(self, count: int) -> list[Received]:
        """``count`` steps of a node started with :data:`STEPPED` (the first ``~/step`` also
        publishes the sample at rest at start_time before them); returns every sample they
        published, the stream being complete from the first (clock.start_subscribers)."""
        start = len(self.samples)
        (result,) = self.set_parameters(**{"clock.step_count": count})
        assert result.successful, result.reason
        answer = self.call(self.step_client, Trigger.Request())
        assert answer.success, answer.message
        expected = start + count + (start == 0)
        self.wait(lambda: len(self.samples) >= expected, 30.0, f"{count} stepped samples")
        self.paused_with(expected)
        assert len(self.samples) == expected
        return self.samples[start:]

    def close(self) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()


@pytest.fixture(scope="module", autouse=True)
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


@pytest.fixture
def probe():
    p = Probe()
    yield p
    p.close()


@pytest.fixture
def actuator(tmp_path):
    """Start the installed actuator_node: ``actuator(*ros_args, model={...}, settings={...})``
    (the dicts go through a --params-file). Stopped with SIGINT at the end; it must exit 0."""
    started = []

    def launch(
        *ros_args: str, model: dict | None = None, settings: dict | None = None, command=None
    ):
        args = list(ros_args)
        if model or settings:
            path = tmp_path / f"params_{len(started)}.yaml"
            section = dict(settings or {}, **({"model": model} if model else {}))
            path.write_text(yaml.safe_dump({"/**": {"ros__parameters": section}}))
            args = ["--params-file", str(path), *args]
        proc = rosutil.start(
            [*(command or [rosutil.executable("actuator_node")]), "--ros-args", *args]
        )
        started.append(proc)
        return proc

    yield launch
    for proc in started:
        status, _, err = rosutil.stop(proc)
        assert status == 0 and "Traceback" not in err, err


# -- the hand-made serialisation of the hot path ------------------------------------------------


# -- behaviour against the model core -------------------------------------------------------------


def test_steady_state_of_every_stage_matches_the_core(actuator, probe):
    actuator()
    probe.connect()
    last = probe.drive(100.0)
    model = ActuatorModel(PARAMS)
    gains = np.array(PARAMS.stage_gains)
    assert last.names == ("psa", "apa", "pha")
    np.testing.assert_allclose(last.position, model.static_gain * 100.0 * gains, rtol=0.005)
    np.testing.assert_allclose(last.effort, T_EM * 100.0 / gains, rtol=0.005)
    np.testing.assert_allclose(last.velocity, 0.0, atol=1e-9)
    probe.wait(
        lambda: probe.voltages and probe.voltages[-1] == 100.0, what="applied_voltage 100 V"
    )


def test_the_sampled_step_response_matches_the_core_at_the_same_rate(actuator, probe):
    """On a stepped clock: every sample of the step, none missed however busy the machine."""
    actuator(*STEPPED, model=SLOW_MODEL)
    probe.connect(samples=False)
    before = probe.step(1)[-1]
    assert before.voltage == 0.0 and before.position[0] == 0.0  # at rest until the step
    probe.send(150.0)
    probe.taken(1)
    step = probe.step(300)
    core = (
        ActuatorModel(PARAMS.replace(**SLOW_MODEL))
        .discretise(DT)
        .simulate(np.full(301, 150.0))
        .record[1:, 1]
    )
    assert [s.stamp_ns for s in step] == [before.stamp_ns + k * 10**6 for k in range(1, 301)]
    assert all(s.voltage == pytest.approx(150.0) for s in step)
    x = np.array([s.position[0] for s in step])
    np.testing.assert_allclose(x, core[:300], rtol=0, atol=1e-6 * PARAMS.d33 * 150.0)
    assert x.max() > 1.15 * PARAMS.d33 * 150.0  # the overshoot of zeta ~ 0.47


def test_with_a_non_ideal_effect_the_step_response_is_the_non_ideal_core(actuator, probe):
    loaded = {"output_piston_mass": 2e-3}  # reflected to ~50 Hz at the stack (docs/nonideal.md)
    actuator(*STEPPED, model=loaded)
    probe.connect(samples=False)
    probe.step(1)
    probe.send(100.0)
    probe.taken(1)
    step = probe.step(150)
    from pfh_ros.model.nonideal import NonidealModel

    core = NonidealModel(PARAMS.replace(**loaded)).discretise(DT).simulate(np.full(151, 100.0))
    scale = np.abs(core.stages.position).max(axis=0)  # each stage against its own stroke
    got = np.array([s.position for s in step])
    np.testing.assert_allclose(got / scale, core.stages.position[1:151] / scale, atol=1e-6)
    # the drive current of the step's first sample: charging C by 100 V in one step, and motion
    probe.wait(lambda: len(probe.currents) == len(probe.samples), what="drive_current samples")
    np.testing.assert_allclose(max(probe.currents), core.current.max(), rtol=1e-6)


def test_stamps_follow_the_clock_on_the_sample_grid(actuator, probe):
    """The stamps on the 1 ms grid, and the model's time keeps up with the clock: measured on
    the node's own publish times (the source timestamps, not when this test got round to a
    sample, which a busy machine delays)."""
    # (header stamp, source timestamp) of each sample; the stamp is its first field, as the
    # time of a rosgraph_msgs/Clock is
    published: list[tuple[int, int]] = []
    raw = probe.node.create_subscription(
        JointState,
        "stage_displacements",
        lambda _: None,
        RELIABLE,
        callback_group=NotSpun(),
        raw=True,
    )
    actuator()
    probe.connect()

    def take() -> bool:
        drain(raw, lambda data, info: published.append((clock_ns(data), info["source_timestamp"])))
        return len(published) >= 1500

    probe.wait(take, what="1500 samples")
    window = published[:1500]
    stamps = np.array([stamp for stamp, _ in window])
    assert np.all(np.diff(stamps) % 10**6 == 0) and np.all(np.diff(stamps) > 0)
    # after N seconds of clock time the model has advanced N seconds: the delay from a
    # sample's instant to its publication does not grow. The least delay of the first and of
    # the last 300 samples (0.3 s each, 0.9 s apart at least): a busy machine delays some
    # samples, not every one of 300 in a row, and a drift of 2.2 % or more still fails.
    delay = np.array([source - stamp for stamp, source in window]) / 1e9
    assert delay.min() >= 0
    assert abs(delay[-300:].min() - delay[:300].min()) < 0.02


# -- bad commands -------------------------------------------------------------------------------


def test_nan_and_inf_are_refused_counted_and_the_last_command_stays(actuator, probe):
    proc = actuator()
    probe.connect()
    probe.drive(80.0)
    for bad in (math.nan, math.inf, -math.inf):
        probe.send(bad)
    diagnostics = probe.next_diagnostics(lambda d: d["refused_commands"] == "3")
    # WARN at least (a busy machine may add an ERROR for missed samples to the same window)
    assert diagnostics["level"] >= 1 and "commands refused" in diagnostics["message"]
    assert all(s.voltage == pytest.approx(80.0) for s in probe.more(50))
    status, _, err = rosutil.stop(proc)
    assert status == 0
    assert 1 <= err.count("refused: not a finite number") <= 2  # throttled: at most one a second


def test_out_of_range_commands_are_clamped_and_counted(actuator, probe):
    actuator()
    probe.connect()
    probe.drive(200.0, applied=150.0)
    probe.drive(-30.0, applied=0.0)
    diagnostics = probe.next_diagnostics(lambda d: d["clamped_commands"] == "2")
    assert diagnostics["commands"] == "2"


def test_the_slew_limit_ramps_the_applied_voltage_at_the_limit(actuator, probe):
    actuator(*STEPPED, settings={"slew_rate_limit": 1000.0})
    probe.connect(samples=False)
    probe.step(1)
    probe.send(100.0)
    probe.taken(1)
    ramp = probe.step(120)
    # 1000 V/s at 1 kHz: 1 V per step, from the first step the command acts in, up to 100 V
    np.testing.assert_allclose(
        [s.voltage for s in ramp], np.minimum(100.0, 1.0 + np.arange(120)), atol=1e-6
    )


# -- services -----------------------------------------------------------------------------------


def test_disable_holds_zero_volts_until_enabled_again(actuator, probe):
    actuator()
    probe.connect()
    probe.drive(100.0)
    reply = probe.call(probe.enable_client, SetBool.Request(data=False))
    assert reply.success
    probe.wait(lambda: probe.samples[-1].voltage == 0.0, what="0 V")
    probe.send(120.0)
    later = probe.more(200)
    assert all(s.voltage == 0.0 for s in later) and abs(later[-1].position[2]) < 1e-12
    diagnostics = probe.next_diagnostics(lambda d: d["enabled"] == "false")
    assert diagnostics["level"] >= 1 and "drive disabled" in diagnostics["message"]
    assert probe.call(probe.enable_client, SetBool.Request(data=True)).success
    probe.wait(
        lambda: probe.samples[-1].voltage == pytest.approx(120.0), what="120 V after enable"
    )


def test_reset_brings_the_model_to_rest(actuator, probe):
    actuator()
    probe.connect()
    assert probe.drive(100.0).position[2] > 0.006
    assert probe.call(probe.reset_client, Trigger.Request()).success
    probe.wait(lambda: probe.samples[-1].position == (0.0, 0.0, 0.0), what="rest")
    assert all(s.position == (0.0, 0.0, 0.0) and s.voltage == 0.0 for s in probe.more(200))


# -- watchdog -----------------------------------------------------------------------------------


def test_watchdog_hold_keeps_the_last_command_and_reports_an_error(actuator, probe):
    actuator(*STEPPED, settings={"command_timeout": 0.3, "timeout_action": "hold"})
    probe.connect(samples=False)
    probe.step(1)
    probe.send(70.0)
    probe.taken(1)
    assert all(s.voltage == pytest.approx(70.0) for s in probe.step(300))
    assert probe.paused_with(len(probe.samples))["watchdog"] == "ok"
    assert all(s.voltage == pytest.approx(70.0) for s in probe.step(100))
    diagnostics = probe.paused_with(len(probe.samples))
    assert diagnostics["watchdog"] == "tripped"
    assert diagnostics["level"] == 2 and "watchdog" in diagnostics["message"]


def test_watchdog_zero_drives_to_zero_after_the_timeout(actuator, probe):
    """On a stepped clock the watchdog's times are simulated: the command taken at the instant
    the clock stands at, 0 V from the first sample more than the timeout after it."""
    actuator(*STEPPED, settings={"command_timeout": 0.3, "timeout_action": "zero"})
    probe.connect(samples=False)
    taken_at = probe.step(1)[-1].stamp_ns
    probe.send(70.0)
    probe.taken(1)
    after = probe.step(400)
    on = [s.stamp_ns - taken_at for s in after if s.voltage == pytest.approx(70.0)]
    off = [s.stamp_ns - taken_at for s in after if s.voltage == 0.0]
    assert on == [k * 10**6 for k in range(1, 301)]  # up to the timeout, 0.3 s, included
    assert off == [k * 10**6 for k in range(301, 401)]
    probe.send(40.0)  # a new command clears the watchdog
    probe.taken(2)
    assert all(s.voltage == pytest.approx(40.0) for s in probe.step(10))


# -- parameters ---------------------------------------------------------------------------------


def test_a_refused_parameter_change_gives_the_reason_and_keeps_the_old_value(actuator, probe):
    actuator()
    probe.connect()
    (result,) = probe.set_parameters(v_max=-5.0)
    assert (
        not result.successful
        and result.reason.startswith("v_max:")
        and "above v_min" in result.reason
    )
    # The schema's range is a FloatingPointRange too, so rclpy refuses it first, in its words.
    (result,) = probe.set_parameters(**{"model.psa_mass": -1.0})
    assert (
        not result.successful
        and "model.psa_mass" in result.reason
        and "out of range" in result.reason
        and "1e-06" in result.reason
    )
    (result,) = probe.set_parameters(timeout_action="brake")
    assert not result.successful and "one of hold, zero" in result.reason
    assert (
        probe.get_parameter("v_max") == 150.0
        and probe.get_parameter("model.psa_mass") == PARAMS.psa_mass
    )
    probe.drive(200.0, applied=150.0)  # the old limit still applies


def test_an_accepted_model_change_continues_without_a_jump(actuator, probe):
    actuator(model=SLOW_MODEL)
    probe.connect()
    held = probe.drive(75.0, settle=400).position
    # The damping does not move the equilibrium: a model started again from rest would ring
    # through zero at ~50 Hz; the rebound one stays where it is.
    (result,) = probe.set_parameters(**{"model.psa_damping": 3.0e5})
    assert result.successful
    np.testing.assert_allclose([s.position for s in probe.more(200)], [held] * 200, rtol=1e-9)
    results = probe.set_parameters(**{"model.d33": 2 * PARAMS.d33}, joint_prefix="pfh_")
    assert [r.successful for r in results] == [True, True]
    probe.wait(
        lambda: probe.samples[-1].names == ("pfh_psa", "pfh_apa", "pfh_pha"), what="the new names"
    )
    probe.more(400)
    np.testing.assert_allclose(probe.samples[-1].position, 2 * np.array(held), rtol=0.005)


def fifo_threads(pid: int) -> int:
    return sum(
        os.sched_getscheduler(int(t.name)) == os.SCHED_FIFO
        for t in Path(f"/proc/{pid}/task").iterdir()
    )


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root or an rtprio limit")
def test_the_loop_thread_runs_under_sched_fifo_unless_told_not_to(actuator, probe):
    proc = actuator()
    probe.connect()
    assert fifo_threads(proc.pid) == 1  # the loop thread, and only it
    (result,) = probe.set_parameters(realtime_priority=0)
    assert result.successful
    probe.more(10)
    assert fifo_threads(proc.pid) == 0


# -- start and stop -----------------------------------------------------------------------------


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_ends_the_node_cleanly(actuator, probe, sig):
    proc = actuator()
    probe.connect()
    status, _, err = rosutil.stop(proc, sig)
    assert status == 0 and "Traceback" not in err, err


@pytest.mark.parametrize(
    "args, settings, words",
    [
        (["-p", "rate_hz:=-5.0"], None, "rate_hz"),
        (["-p", "rate_hz:=1000"], None, "rate_hz"),
        ([], {"v_max": -5.0}, "v_max: -5.0 is out of range: must be above v_min"),
        (
            [],
            {"model": {"psa_mass": 0.0}},
            "model.psa_mass out of range",  # rclpy checks the descriptor range first
        ),
        ([], {"timeout_action": "brake"}, "timeout_action: 'brake' is not allowed"),
        ([], {"rate": 10.0}, "rate: unknown parameter"),
    ],
    ids=[
        "out-of-range",
        "integer-for-double",
        "v_max-below-v_min",
        "model-mass",
        "choice",
        "unknown",
    ],
)
def test_a_bad_parameter_at_start_exits_non_zero_with_one_line(tmp_path, args, settings, words):
    if settings is not None:
        path = tmp_path / "bad.yaml"
        path.write_text(yaml.safe_dump({"/**": {"ros__parameters": settings}}))
        args = ["--params-file", str(path)]
    proc = rosutil.start([rosutil.executable("actuator_node"), "--ros-args", *args])
    _, err = proc.communicate(timeout=30)
    lines = err.strip().splitlines()
    assert (
        proc.returncode != 0
        and len(lines) == 1
        and lines[0].startswith("error:")
        and words in lines[0]
    ), err


def test_an_unparsable_parameter_file_exits_non_zero_without_a_traceback(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("/**:\n  ros__parameters:\n    v_max: [1\n")
    proc = rosutil.start(
        [rosutil.executable("actuator_node"), "--ros-args", "--params-file", str(path)]
    )
    _, err = proc.communicate(timeout=30)
    assert proc.returncode != 0 and "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("error:") and str(path) in err


# -- load and clocks ----------------------------------------------------------------------------

FLOOD = textwrap.dedent("""
    import sys, time, rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64
    rclpy.init()
    node = rclpy.create_node("flood")
    pub = node.create_publisher(
        Float64, "voltage_cmd", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    )
    while pub.get_subscription_count() == 0:
        time.sleep(0.01)
    rate, seconds = 20000, float(sys.argv[1])
    start = time.monotonic()
    for k in range(int(rate * seconds)):
        pub.publish(Float64(data=60.0 + (k % 90)))
        ahead = start + (k + 1) / rate - time.monotonic()
        if ahead > 0.001:
            time.sleep(ahead)
    pub.publish(Float64(data=42.0))
    print(int(rate * seconds), time.monotonic() - start, flush=True)
    time.sleep(1.0)
    node.destroy_node()
    rclpy.shutdown()
""")


def test_a_command_flood_does_not_stall_the_loop_and_the_latest_wins(actuator, probe):
    actuator()
    probe.connect()
    start = len(probe.samples)
    flood = rosutil.start([sys.executable, "-c", FLOOD, "1.5"])
    probe.wait(
        lambda: flood.poll() is not None or probe.samples[-1].voltage == pytest.approx(42.0),
        30.0,
        "the end of the flood",
    )
    probe.wait(
        lambda: probe.samples[-1].voltage == pytest.approx(42.0), 10.0, "the flood's last command"
    )
    out, err = flood.communicate(timeout=30)
    assert flood.returncode == 0, err
    samples = probe.samples[start:]
    begin = next(i for i, s in enumerate(samples) if s.voltage >= 60.0)
    end = next(i for i, s in enumerate(samples) if s.voltage == pytest.approx(42.0))
    during = np.array([s.stamp_ns for s in samples[begin : end + 1]])
    # samples kept coming while the commands poured in, and the commands did act: a loop the
    # flood starves misses the samples of most of it; a busy machine's stalls (a 0.57 s one
    # beside scripts/busyloop) leave gaps in less than half of it
    gaps = np.diff(during) / 1e9
    missed = gaps[gaps > 0.05].sum()
    assert missed < 0.5 * (during[-1] - during[0]) / 1e9, (
        f"{missed:.3f} s without samples in {len(during)} samples; flood: {out}"
    )
    assert len({round(s.voltage) for s in samples[begin:end]}) > 10


def test_with_use_sim_time_the_model_follows_clock(actuator, probe):
    actuator("-p", "use_sim_time:=true")
    probe.connect(samples=False)
    probe.wait(lambda: probe.clock.get_subscription_count() > 0, what="/clock subscriber")
    # Whether the node's writer has matched the probe's reader when the first samples go out
    # cannot be seen from here: move the clock 1 ms at a time until a sample is heard. From
    # that one on, the reliable stream is complete (the history holds 100 samples, each step
    # below publishes 10).
    t0 = 100 * 10**9
    k = 0

    def heard() -> bool:
        nonlocal k
        if probe.samples:
            return True
        probe.clock.publish(Clock(clock=Time(nanoseconds=t0 + k * 10**6).to_msg()))
        k += 1
        return False

    probe.wait(heard, 30.0, "a first sample")
    first = probe.samples[0].stamp_ns
    base = t0 + (k - 1) * 10**6  # the last instant sent
    for j in range(1, 51):  # 0.5 s of simulated time in 10 ms steps, faster than real time
        tick = Clock(clock=Time(nanoseconds=base + j * 10**7).to_msg())
        # /clock is best effort: an instant is sent again until its samples are heard
        probe.wait(
            lambda j=j, tick=tick: (
                probe.samples[-1].stamp_ns >= base + j * 10**7 or probe.clock.publish(tick)
            ),
            what=f"the samples up to /clock {j * 10} ms",
        )
    stamps = [s.stamp_ns for s in probe.samples]
    # every sample from the first heard on, once, in order
    assert stamps == list(range(first, base + 5 * 10**8 + 1, 10**6))


# -- the colcon install -------------------------------------------------------------------------


def test_the_colcon_installed_executable_starts_and_publishes(actuator, probe, colcon_install):
    executable = colcon_install / "pfh_ros" / "lib" / "pfh_ros" / "actuator_node"
    assert executable.is_file()
    env = installed_env(
        colcon_install
    )  # what `source install/setup.bash` gives; env(1) execs the node
    actuator(
        command=[
            "env",
            *(f"{k}={env[k]}" for k in ("PYTHONPATH", "AMENT_PREFIX_PATH")),
            str(executable),
        ]
    )
    probe.connect()
    assert probe.drive(100.0).position[0] == pytest.approx(PARAMS.d33 * 100.0, rel=0.005)
