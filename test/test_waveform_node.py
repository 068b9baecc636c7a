"""waveform_node over DDS: in this process under a test-driven /clock (use_sim_time), so that
every published value can be checked against the waveform worked out by hand at its instant;
and as a process: bad parameters at start, the paper's drive, and the paper's Fig. 2
experiment run live with actuator_node."""

from __future__ import annotations

import math
import signal

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Time
from paper import assert_table3_row1
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rosgraph_msgs.msg import Clock
from rosutil import executable, start, stop, wait_for
from scipy import signal as scipy_signal
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger
from test_waveforms import SHAPE_CASES

from pfh_ros.analysis.summary import table3
from pfh_ros.config import ConfigError
from pfh_ros.model.names import STAGES
from pfh_ros.nodes.waveform_node import WaveformNode

pytestmark = pytest.mark.ros

T0 = 1000.0  # s, the simulated clock when a test's node first reads it (ns: values to ~1e-6 V)
TWO_PI = 2.0 * math.pi


@pytest.fixture(scope="module")
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


class Bench:
    """waveform_node in this process on a simulated clock, and a probe node that drives the
    clock, records both topics and calls the node's services and parameter service."""

    def __init__(self, context, **parameters):
        overrides = [Parameter("use_sim_time", value=True)] + [
            Parameter(k, value=v) for k, v in parameters.items()
        ]
        self.node = WaveformNode(context=context, parameter_overrides=overrides)
        self.probe = rclpy.create_node("probe", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.probe)
        self.voltage: list[float] = []
        self.generator: list[float] = []
        self.probe.create_subscription(
            Float64, "voltage_cmd", lambda m: self.voltage.append(m.data), 1000
        )
        self.probe.create_subscription(
            Float64, "generator_output", lambda m: self.generator.append(m.data), 1000
        )
        self.clock = self.probe.create_publisher(Clock, "/clock", 10)
        self.t = 0.0  # the clock's last instant after T0 (s)
        self.parameters = AsyncParameterClient(self.probe, "waveform_node")

    def spin(self) -> None:
        self.executor.spin_once(timeout_sec=0.002)

    def set_clock(self, seconds: float) -> None:
        ns = round(seconds * 1e9)
        self.clock.publish(Clock(clock=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)))

    def begin(self) -> tuple[float, float]:
        """Hold the clock at T0 until the node has published; its first (voltage, generator)."""

        def published():
            self.set_clock(T0)
            return self.voltage and self.generator

        wait_for(published, 10.0, self.spin, "the first message after the clock started")
        return self.voltage[0], self.generator[0]

    def held_at(self, t: float) -> None:
        """Move the clock to T0 + t, until the node reads it, and find nothing published."""

        def clock_read() -> bool:
            self.set_clock(T0 + t)
            return self.node.get_clock().now().nanoseconds == round((T0 + t) * 1e9)

        wait_for(clock_read, 10.0, self.spin, "the node to read the clock")
        for _ in range(20):
            self.spin()
        assert self.voltage == self.generator == []

    def released_at(self, t: float) -> None:
        """The hold over, the clock at T0 + t, the instant it was held at, until the node
        publishes its first value on both topics; then 250 ms on: that the run began with it
        (the sine a quarter period on). The node sees the hold end on this /clock or, if the
        match came after it, SIM_WAIT_NS later on its own: at the instant it holds either way.
        :meth:`at` counts the values from the voltage's, which comes second."""
        self.set_clock(T0 + t)
        wait_for(lambda: self.voltage and self.generator, 10.0, self.spin, "the first message")
        assert self.generator == [pytest.approx(sine(0.0), abs=1e-6)]
        self.t = t
        assert self.at(t + 0.25)[1] == pytest.approx(sine(0.25), abs=1e-6)

    def at(self, t: float) -> tuple[float, float]:
        """Move the clock to T0 + t; the (voltage, generator) the node publishes for it, the
        last of the values for every 1 ms period since the previous instant (the default rate)
        and the one at t, or the one at t alone after a jump beyond 1 s."""
        before, now = round((T0 + self.t) * 1e9), round((T0 + t) * 1e9)
        assert now - before >= 1_000_000, "a test moves the clock a period or more"
        ticks = -(-(now - before) // 1_000_000) if now - before <= 10**9 else 1
        expected = len(self.voltage) + ticks
        self.t = t
        self.set_clock(T0 + t)
        wait_for(
            lambda: len(self.voltage) >= expected and len(self.generator) >= expected,
            5.0,
            self.spin,
            f"the {ticks} values up to t = {t} s",
        )
        assert len(self.voltage) == len(self.generator) == expected
        return self.voltage[-1], self.generator[-1]

    def call(self, service: str) -> Trigger.Response:
        client = self.probe.create_client(Trigger, f"/waveform_node/{service}")
        wait_for(lambda: client.service_is_ready(), 5.0, self.spin, f"service {service}")
        future = client.call_async(Trigger.Request())
        wait_for(future.done, 5.0, self.spin, f"the answer of {service}")
        self.probe.destroy_client(client)
        return future.result()

    def set(self, **values):
        """Set parameters through the node's parameter service, atomically; the result."""
        wait_for(
            lambda: self.parameters.services_are_ready(), 5.0, self.spin, "the parameter services"
        )
        future = self.parameters.set_parameters_atomically(
            [Parameter(k, value=v) for k, v in values.items()]
        )
        wait_for(future.done, 5.0, self.spin, "the parameter service's answer")
        return future.result().result

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.probe.destroy_node()


@pytest.fixture
def bench(context):
    benches = []

    def make(**parameters) -> Bench:
        benches.append(Bench(context, **parameters))
        return benches[-1]

    yield make
    for b in benches:
        b.close()


def sine(
    t: float, amplitude_pp: float = 15.0, offset: float = 7.5, cycles_per_s: float = 1.0
) -> float:
    return offset + amplitude_pp / 2 * math.sin(TWO_PI * cycles_per_s * t)


# --- values at the published instants -------------------------------------------------------


def test_default_is_the_papers_drive_at_every_published_instant(bench):
    b = bench()
    assert b.begin() == pytest.approx((75.0, 7.5))
    for t in (0.001, 0.1, 0.25, 0.4, 0.5, 0.75, 0.9, 1.25, 7.3):
        voltage, generator = b.at(t)
        assert generator == pytest.approx(sine(t), abs=1e-6)
        assert voltage == pytest.approx(10.0 * sine(t), abs=1e-5)


def test_a_clock_in_coarse_steps_gets_a_value_at_every_period_of_its_time(bench):
    """A clock faster than real time that moves 10 ms at a time (actuator_node's clock.period):
    rate_hz of simulated time, each value the waveform's at its own instant."""
    b = bench()
    b.begin()
    for k in range(1, 51):
        b.at(k * 0.01)
    instants = np.arange(501) * 1e-3
    assert len(b.generator) == 501
    assert np.allclose(b.generator, [sine(t) for t in instants], atol=1e-6, rtol=0)
    assert np.allclose(b.voltage, 10.0 * np.array(b.generator), atol=1e-5, rtol=0)


def test_the_thread_takes_clock_and_use_sim_time_can_change_at_run_time(bench):
    """Under use_sim_time no /clock subscription is the executor's (rclpy's time source had it
    take each /clock, the largest CPU cost per sample of pfh-experiment --fast): the node's
    thread takes it. use_sim_time set false puts the node on the steady clock, without any
    /clock; set true again, on /clock."""
    b = bench()
    b.begin()
    clock = [s for s in b.node.subscriptions if s.topic_name == "/clock"]
    assert len(clock) == 1 and not clock[0].callback_group.can_execute(clock[0])
    assert b.at(0.25)[1] == pytest.approx(sine(0.25), abs=1e-6)
    assert b.set(use_sim_time=False).successful
    count = len(b.generator)
    wait_for(lambda: len(b.generator) > count + 50, 10.0, b.spin, "values on the steady clock")
    assert all(s.topic_name != "/clock" for s in b.node.subscriptions)
    assert b.set(use_sim_time=True).successful

    def follows() -> bool:
        b.set_clock(T0 + 0.3)
        return b.generator[-1] == pytest.approx(sine(0.3), abs=1e-6)

    wait_for(follows, 10.0, b.spin, "the value at the clock's instant")


def test_start_subscribers_holds_the_first_message_until_the_topics_have_them(bench):
    b = bench(start_subscribers=3)  # the probe's subscriptions are one on each topic
    b.held_at(0.005)
    b.probe.create_subscription(Float64, "voltage_cmd", lambda m: None, 10)
    # the run begins when the hold ends, so its subscribers get it from its first value
    b.released_at(0.005)


def test_start_topics_hold_the_first_message_until_one_is_heard_and_another_node_subscribes(
    bench,
):
    """The stage's topic as the launch file names it: published by the device once it is
    active, subscribed to by the recorder; heard before the recorder is there, here."""
    b = bench(start_topics=["start_probe"])
    b.held_at(0.005)
    stage = b.probe.create_publisher(JointState, "start_probe", 10)
    wait_for(lambda: stage.get_subscription_count(), 10.0, b.spin, "the node's subscription")
    stage.publish(JointState())
    wait_for(
        lambda: all(s.topic_name != "/start_probe" for s in b.node.subscriptions),
        10.0,
        b.spin,
        "the node's subscription destroyed once a message is heard",
    )
    b.held_at(0.006)  # nobody else subscribes yet
    b.probe.create_subscription(JointState, "start_probe", lambda m: None, 10)
    b.released_at(0.006)


def test_a_start_while_the_first_message_is_held_begins_the_run_with_it(bench):
    b = bench(autostart=False, start_subscribers=3)
    b.held_at(0.005)
    answer = b.call("start")
    assert answer.success, answer.message
    assert not b.call("start").success
    b.held_at(0.5)
    b.probe.create_subscription(Float64, "voltage_cmd", lambda m: None, 10)
    b.released_at(0.5)


@pytest.mark.parametrize("kind", sorted(SHAPE_CASES))
def test_every_shape_at_the_published_instants(bench, kind):
    changes, points = SHAPE_CASES[kind]
    b = bench(**changes, out_min=-1000.0, out_max=1000.0)
    points = sorted(points)
    assert points[0][0] == 0.0
    assert b.begin() == pytest.approx((10.0 * points[0][1], points[0][1]), abs=1e-6)
    for t, expected in points[1:]:
        voltage, generator = b.at(t)
        assert generator == pytest.approx(expected, abs=1e-6), t
        assert voltage == pytest.approx(10.0 * expected, abs=1e-5), t


def test_chirp_at_the_published_instants(bench):
    b = bench(
        waveform="chirp",
        amplitude_pp=2.0,
        offset=0.0,
        chirp_start_frequency=1.0,
        chirp_end_frequency=30.0,
        chirp_time=2.0,
        chirp_sweep="logarithmic",
        out_min=-100.0,
    )
    b.begin()
    for t in (0.013, 0.5, 1.1, 1.7, 1.95):
        expected = float(scipy_signal.chirp(t, 1.0, 2.0, 30.0, method="logarithmic", phi=-90.0))
        assert b.at(t)[1] == pytest.approx(expected, abs=1e-6)


def test_file_at_the_published_instants(bench, tmp_path):
    path = tmp_path / "wave.csv"
    path.write_text("time_s, voltage_v\n0.0, 0.0\n0.1, 10.0\n0.4, 4.0\n")
    b = bench(waveform="file", file_path=str(path))
    assert b.begin() == pytest.approx((0.0, 0.0))
    for t, expected in [
        (0.05, 5.0),
        (0.1, 10.0),
        (0.25, 7.0),
        (0.45, 5.0),
        (0.8, 0.0),
        (1.35, 9.0),
    ]:
        assert b.at(t) == pytest.approx((10.0 * expected, expected)), t


# --- changes at run time ----------------------------------------------------------------------


def test_frequency_change_at_run_time_keeps_the_phase_continuous(bench):
    b = bench()
    b.begin()
    _, before = b.at(0.3)
    assert b.set(frequency=3.0).successful
    assert b.node.get_parameter("frequency").value == 3.0
    _, just_after = b.at(0.301)
    # 1 ms later at 3 Hz: the phase moved 3 ms worth of the old frequency, no jump.
    assert just_after == pytest.approx(7.5 + 7.5 * math.sin(TWO_PI * (0.3 + 0.003)), abs=1e-6)
    assert abs(just_after - before) < 0.2
    for t in (0.42, 0.9, 2.05):
        assert b.at(t)[1] == pytest.approx(
            7.5 + 7.5 * math.sin(TWO_PI * (0.3 + 3.0 * (t - 0.3))), abs=1e-6
        )


def test_amplitude_sweep_levels_and_hold_times(bench):
    levels = [1.5, 6.0, 15.0]
    b = bench(sweep_amplitudes_pp=levels, sweep_cycles=2, frequency=2.0)
    b.begin()
    # 2 cycles at 2 Hz per level: level i from i s to (i + 1) s, peaks at 1/8 and 5/8 s into
    # each cycle pair's halves, troughs at 3/8 and 7/8.
    for i, amplitude in enumerate(levels):
        for quarter, sign in ((0.125, 1.0), (0.375, -1.0), (0.625, 1.0), (0.875, -1.0)):
            voltage, generator = b.at(i + quarter)
            assert generator == pytest.approx(7.5 + sign * amplitude / 2, abs=1e-6), (i, quarter)
            assert voltage == pytest.approx(10.0 * generator)
    # The sweep ends after the last level's 2 cycles; the output holds the last value (phase 6).
    assert b.at(2.999)[1] == pytest.approx(7.5 - 7.5 * math.sin(TWO_PI * 0.002), abs=1e-6)
    for t in (3.0, 3.125, 9.0):
        assert b.at(t) == pytest.approx((75.0, 7.5), abs=1e-6)


def test_start_stop_services_and_start_delay(bench):
    b = bench(autostart=False, start_delay=0.5, phase_deg=90.0, after="offset")
    assert b.begin() == pytest.approx((75.0, 7.5))  # idle: at the offset
    assert b.at(1.0) == pytest.approx((75.0, 7.5))
    assert not b.call("stop").success  # nothing to stop
    answer = b.call("start")
    assert answer.success and "0.5 s" in answer.message
    assert not b.call("start").success  # already started
    assert b.at(1.2)[1] == pytest.approx(7.5)  # waiting out the delay
    assert b.at(1.5)[1] == pytest.approx(15.0)  # the run: cos from the peak
    assert b.at(1.75)[1] == pytest.approx(7.5 + 7.5 * math.cos(TWO_PI * 0.25), abs=1e-6)
    assert b.at(1.9)[1] == pytest.approx(7.5 + 7.5 * math.cos(TWO_PI * 0.4), abs=1e-6)
    assert b.call("stop").success
    assert b.at(2.0) == pytest.approx((75.0, 7.5))  # after: offset
    assert b.call("start").success  # a new run, from the beginning
    assert b.at(2.5)[1] == pytest.approx(15.0)


def test_cycles_then_hold(bench):
    b = bench(cycles=2, frequency=4.0, phase_deg=90.0)
    b.begin()
    assert b.at(0.49)[1] == pytest.approx(7.5 + 7.5 * math.cos(TWO_PI * 4.0 * 0.49), abs=1e-6)
    for t in (0.5, 0.6, 3.0):
        assert b.at(t)[1] == pytest.approx(15.0)  # held at the end: phase 2 + 1/4


# --- bad input at run time: refused, the reason returned, the old value kept -----------------

RUN_TIME_BAD = [
    (dict(frequency=-1.0), "frequency", "> 0.0 Hz"),
    (dict(frequency=0.0), "frequency", "> 0.0 Hz"),
    (dict(frequency=2), "", "Wrong parameter type"),  # refused by rclpy, whose reason has no name
    (dict(duty_cycle=0.0), "duty_cycle", "> 0.0 and < 1.0"),
    (dict(duty_cycle=1.5), "duty_cycle", "out of range"),  # refused by rclpy's range
    (dict(amplitude_pp=-1.0), "amplitude_pp", ">= 0.0 V"),
    (dict(waveform="cosine"), "waveform", "one of sine"),
    (dict(waveform="file"), "file_path", "required"),
    (dict(file_path="/nonexistent/wave.csv"), "file_path", "cannot read"),
    (dict(out_min=150.0), "out_max", "out_min < out_max"),
    (dict(out_max=-1.0), "out_max", "out_min < out_max"),
    (dict(sweep_amplitudes_pp=[1.0, -1.0]), "sweep_amplitudes_pp[1]", ">= 0.0 V"),
    (dict(cycles=3, duration=2.0), "duration", "cannot be combined with cycles"),
    (dict(rate_hz=0.0), "rate_hz", "rate_hz"),
    (dict(after="float"), "after", "one of hold, offset, zero"),
]


def test_bad_input_at_run_time_is_refused_and_the_old_value_kept(bench, tmp_path):
    malformed = tmp_path / "bad.csv"
    malformed.write_text("0.0, 1.0\n0.1, volts\n")
    cases = RUN_TIME_BAD + [
        (dict(waveform="file", file_path=str(malformed)), "file_path", "line 2")
    ]
    b = bench()
    b.begin()
    before = {
        name: b.node.get_parameter(name).value for changes, _, _ in cases for name in changes
    }
    for changes, key, words in cases:
        result = b.set(**changes)
        assert not result.successful, changes
        assert key in result.reason and words in result.reason, (changes, result.reason)
        for name in changes:
            assert b.node.get_parameter(name).value == before[name], name
    # The waveform went on unchanged.
    assert b.at(0.2) == pytest.approx((10.0 * sine(0.2), sine(0.2)), abs=1e-5)


@pytest.mark.parametrize(
    "parameters, key",
    [
        (dict(frequency=-1.0), "frequency"),
        (dict(duty_cycle=0.0), "duty_cycle"),
        (dict(amplitude_pp=-0.5), "amplitude_pp"),
        (dict(waveform="noise"), "waveform"),
        (dict(waveform="file", file_path="/nonexistent/wave.csv"), "file_path"),
        (dict(out_min=10.0, out_max=10.0), "out_max"),
        (dict(sweep_amplitudes_pp=[-1.0]), "sweep_amplitudes_pp[0]"),
        (dict(waveform="ramp", cycles=1), "cycles"),
    ],
)
def test_bad_input_in_process_at_start_is_refused(context, parameters, key):
    own = rclpy.Context()  # the half-built node goes with it
    rclpy.init(context=own)
    try:
        with pytest.raises(ConfigError) as info:
            WaveformNode(
                context=own,
                parameter_overrides=[Parameter(k, value=v) for k, v in parameters.items()],
            )
    finally:
        rclpy.try_shutdown(context=own)
    assert info.value.key == key


# --- as a process ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "arguments, words",
    [
        (["-p", "frequency:=-1.0"], "frequency: -1.0 is out of range: must be > 0.0 Hz"),
        (["-p", "duty_cycle:=1.5"], "duty_cycle"),
        (
            ["-p", "waveform:=noise"],
            "waveform: 'noise' is not allowed: must be one of sine, square",
        ),
        (
            ["-p", "waveform:=file", "-p", "file_path:=/nonexistent/wave.csv"],
            "file_path: /nonexistent/wave.csv: cannot read: No such file or directory",
        ),
    ],
)
def test_bad_input_at_start_exits_2_with_one_line(context, arguments, words):
    process = start([executable("waveform_node"), "--ros-args", *arguments])
    try:
        _, err = process.communicate(timeout=30.0)
    finally:
        stop(process)
    lines = err.strip().splitlines()
    assert process.returncode == 2
    assert len(lines) == 1 and lines[0].startswith("error: ") and words in lines[0], err


class Drain:
    """Takes every queued message from subscriptions, without an executor (as actuator_node's
    loop does)."""

    def __init__(self, node, topics: dict[str, type], depth: int = 1000):
        self.subscriptions = {
            name: node.create_subscription(kind, name, lambda m: None, depth)
            for name, kind in topics.items()
        }
        self.received: list[tuple[str, object]] = []

    def __call__(self) -> None:
        for name, sub in self.subscriptions.items():
            with sub.handle:
                while (taken := sub.handle.take_message(sub.msg_type, False)) is not None:
                    self.received.append((name, taken[0]))

    def count(self, name: str) -> int:
        return sum(1 for n, _ in self.received if n == name)


def _span(drain: Drain, name: str) -> float:
    values = [m.data for n, m in drain.received if n == name]
    return float(np.ptp(values)) if values else 0.0


def _stamped_span(drain: Drain, name: str) -> float:
    stamps = [m.header.stamp for n, m in drain.received if n == name]
    if not stamps:
        return 0.0
    first, last = stamps[0], stamps[-1]
    return (last.sec - first.sec) + 1e-9 * (last.nanosec - first.nanosec)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_the_executable_publishes_the_papers_drive_and_exits_cleanly(context, sig):
    probe = rclpy.create_node("drive_probe", context=context)
    drain = Drain(probe, {"voltage_cmd": Float64, "generator_output": Float64})
    process = start([executable("waveform_node")])
    try:
        wait_for(
            lambda: drain() or drain.count("voltage_cmd"),
            30.0,
            what="voltage_cmd from waveform_node",
        )
        drain.received.clear()
        # A full period has been heard once both signals span their range; on a busy machine
        # that takes longer than the period, so wait on what arrived, not on the wall clock
        # (a drive of the wrong amplitude times out here or fails the range check below).
        wait_for(
            lambda: (
                drain()
                or (
                    _span(drain, "voltage_cmd") >= 148.5
                    and _span(drain, "generator_output") >= 14.85
                )
            ),
            30.0,
            what="a full period of voltage_cmd and generator_output",
        )
    finally:
        status, _, err = stop(process, sig)
        probe.destroy_node()
    voltage = np.array([m.data for n, m in drain.received if n == "voltage_cmd"])
    generator = np.array([m.data for n, m in drain.received if n == "generator_output"])
    assert np.ptp(voltage) == pytest.approx(150.0, rel=0.01)
    assert 0.5 * (voltage.max() + voltage.min()) == pytest.approx(75.0, rel=0.01)
    assert np.ptp(generator) == pytest.approx(15.0, rel=0.01)
    assert status == 0, err


# --- the paper's Fig. 2, live: waveform_node drives actuator_node -----------------------------


#: The live Fig. 2 on simulated time: actuator_node's clock from FIG2_START to FIG2_END, in
#: lockstep with waveform_node (one voltage_cmd a sample), as ``pfh-experiment --fast`` runs it
#: (docs/simtime.md); two periods and a bit, the same on a quiet machine as on a busy one.
FIG2_START, FIG2_END, FIG2_SAMPLES = 1.0, 3.2, 2201


def test_fig2_live_with_actuator_node_gives_table3(context):
    probe = rclpy.create_node("fig2_probe", context=context)
    # deep enough for the whole run: the clock does not wait for this probe
    drain = Drain(
        probe, {"voltage_cmd": Float64, "stage_displacements": JointState}, FIG2_SAMPLES + 100
    )
    # the service client on a node of its own: an executor spinning the probe would take the
    # drain's messages (its callbacks discard them)
    caller = rclpy.create_node("fig2_caller", context=context)
    run_to = caller.create_client(Trigger, "/actuator_node/run_to")
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(caller)
    actuator = start(
        [
            executable("actuator_node"),
            "--ros-args",
            *(
                arg
                for value in (
                    "realtime_priority:=0",
                    "clock.publish:=true",
                    "clock.real_time_factor:=0.0",
                    f"clock.start_time:={FIG2_START!r}",
                    "clock.start_paused:=true",
                    # the probe's stage_displacements and waveform_node's /clock
                    "clock.start_subscribers:=2",
                    f"clock.run_until:={FIG2_END!r}",
                    "lockstep.enabled:=true",
                    "lockstep.topics:=[voltage_cmd]",
                )
                for arg in ("-p", value)
            ),
        ]
    )
    # its first message waits for actuator_node's and the probe's voltage_cmd subscriptions
    waveform = start(
        [
            executable("waveform_node"),
            "--ros-args",
            *("-p", "use_sim_time:=true", "-p", "start_subscribers:=2"),
        ]
    )
    try:
        wait_for(run_to.service_is_ready, 60.0, lambda: executor.spin_once(timeout_sec=0.05))
        future = run_to.call_async(Trigger.Request())
        wait_for(future.done, 60.0, lambda: executor.spin_once(timeout_sec=0.05))
        assert future.result().success, future.result().message
        wait_for(
            lambda: (
                drain()
                or drain.count("stage_displacements") >= FIG2_SAMPLES
                and drain.count("voltage_cmd") >= FIG2_SAMPLES - 1
            ),
            120.0,
            what=f"{FIG2_SAMPLES} samples of stage_displacements and their commands",
        )
    finally:
        results = [stop(p) for p in (waveform, actuator)]
        executor.shutdown()
        caller.destroy_node()
        probe.destroy_node()
    stamps = [m.header.stamp for n, m in drain.received if n == "stage_displacements"]
    assert (stamps[0].sec, stamps[0].nanosec) == (int(FIG2_START), 0)
    assert _stamped_span(drain, "stage_displacements") == pytest.approx(FIG2_END - FIG2_START)
    # In lockstep the device steps to sample k + 1 under the answer to sample k: each sample
    # after the first is paired with the command before it by their order on each topic. Not
    # by their arrival across the two: under load the commands came after every sample (fc33).
    commands = [m.data for n, m in drain.received if n == "voltage_cmd"]
    samples = [m for n, m in drain.received if n == "stage_displacements"][1:]
    count = min(len(commands), len(samples))
    positions = [
        [dict(zip(m.name, m.position, strict=True))[s] for s in STAGES] for m in samples[:count]
    ]
    summary = table3(np.array(commands[:count]), np.array(positions))
    assert_table3_row1(summary)
    assert [status for status, _, _ in results] == [0, 0], [err for _, _, err in results]
