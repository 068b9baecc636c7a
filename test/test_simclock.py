# ruff: noqa: F811 - the fixtures actuator and probe of test_actuator_node are parameters here
"""actuator_node as the clock over real DDS (clock.*, lockstep.*; pfh_ros/nodes/simclock.py):
~/step, ~/run_to and ~/pause against sample counts and instants worked out by hand, and a
lockstep run against the servo core in another process against the same closed loop computed
offline by the core. The node is a process; each test waits on what the node reports (its
diagnostics' counts) or on matched subscriptions, never on time."""

from __future__ import annotations

import math
import select
import sys

import pytest
import rosutil
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import Log
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool, Trigger
from support import REPO
from test_actuator_node import (  # noqa: F401 - the fixtures
    PROBE_SUBSCRIPTIONS,
    START_NS,
    T_EM,
    actuator,
    clock_args,
    probe,
    ros,
)

from pfh_ros.device import Device
from pfh_ros.device_settings import actuator_parameters
from pfh_ros.nodes.common import PROGRESS_QOS

pytestmark = pytest.mark.ros


def call(probe, service: str, request=None):
    kind = SetBool if service == "pause" else Trigger
    client = probe.node.create_client(kind, f"/actuator_node/{service}")
    answer = probe.call(client, request if request is not None else kind.Request())
    assert answer.success, answer.message
    return answer


def test_n_steps_advance_exactly_n_over_rate_and_publish_exactly_n_samples(actuator, probe):
    rate, count = 3000.0, 7  # 1/3 ms steps: stamps rounded to the ns
    actuator(*clock_args(start_paused=True, step_count=count), "-p", f"rate_hz:={rate}")
    probe.connect(samples=False)
    assert "stepping 7 samples" in call(probe, "step").message  # the first sample, then 7
    probe.paused_with(1 + count)
    call(probe, "step")
    diagnostics = probe.paused_with(1 + 2 * count)
    expected = [START_NS + round(k * 1e9 / rate) for k in range(1 + 2 * count)]
    assert diagnostics["simulated_time_s"] == f"{expected[-1] / 1e9:.6f}"
    probe.wait(lambda: len(probe.samples) == len(expected), what="every sample")
    assert [s.stamp_ns for s in probe.samples] == expected
    probe.wait(lambda: len(probe.voltages) == len(probe.currents) == len(expected))


def test_run_to_stops_at_that_instant(actuator, probe):
    actuator(*clock_args(start_paused=True, run_until=1.25))
    probe.connect(samples=False)
    assert "running 250 samples to t = 1.250000 s" in call(probe, "run_to").message
    assert probe.paused_with(251)["simulated_time_s"] == "1.250000"
    probe.wait(lambda: len(probe.samples) == 251, what="every sample")
    assert probe.samples[-1].stamp_ns == 1_250_000_000
    # between two samples: to the first one after it
    assert probe.set_parameters(**{"clock.run_until": 1.2505})[0].successful
    call(probe, "run_to")
    assert probe.paused_with(252)["simulated_time_s"] == "1.251000"
    probe.wait(lambda: len(probe.samples) == 252, what="the sample after 1.2505 s")
    assert probe.samples[-1].stamp_ns == 1_251_000_000


def test_pause_holds_every_output_and_resume_carries_on(actuator, probe):
    clocks: list[int] = []
    probe.node.create_subscription(
        Clock, "/clock", lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec), 100
    )
    actuator(*clock_args(real_time_factor=1.0, start_subscribers=PROBE_SUBSCRIPTIONS + 1))
    probe.connect()
    answer = call(probe, "pause", SetBool.Request(data=True))
    # (a report sent before the pause may still be on its way: the first that says paused)
    held = probe.next_diagnostics(lambda d: d.get("clock_state") == "paused", 30.0)
    count, instant = int(held["samples_published"]), held["simulated_time_s"]
    probe.wait(
        lambda: len(probe.samples) == len(probe.voltages) == len(probe.currents) == count,
        what="the samples before the pause",
    )
    assert f"{probe.samples[-1].stamp_ns / 1e9:.6f}" == instant
    assert f"t = {instant} s" in answer.message
    # /clock is reliable and in order: once the paused instant is heard, nothing older comes
    probe.wait(lambda: clocks and f"{clocks[-1] / 1e9:.6f}" == instant, what="/clock at the pause")
    heard = len(clocks)
    probe.send(100.0)  # taken, but nothing moves while paused
    probe.taken(1)
    for _ in range(2):
        d = probe.next_diagnostics()
        assert (d["clock_state"], d["samples_published"], d["simulated_time_s"]) == (
            "paused",
            str(count),
            instant,
        )
        assert d["applied_voltage_v"] == held["applied_voltage_v"]
    assert len(probe.samples) == len(probe.voltages) == len(probe.currents) == count
    probe.wait(lambda: len(clocks) > heard, what="/clock while paused")
    assert {f"{c / 1e9:.6f}" for c in clocks[heard:]} == {instant}  # the time stands
    call(probe, "pause", SetBool.Request(data=False))
    probe.wait(lambda: len(probe.samples) > count + 5, what="samples after the resume")
    after = probe.samples[count:]
    # the command taken while paused acts over the first step after it
    assert after[0].stamp_ns == probe.samples[count - 1].stamp_ns + 10**6
    assert after[0].voltage == pytest.approx(100.0, abs=1e-9)


def offline(target: float, steps: int) -> list[tuple[int, tuple[float, ...], float]]:
    """The closed loop of the lockstep test computed by the core: the device at rest, the
    servo core's answer to sample k applied over the step from k to k + 1."""
    sys.path.insert(0, str(REPO / "test"))
    from servo_controller import controller

    servo, stage = controller(target)
    params, settings = actuator_parameters({})
    device = Device(params, settings)
    samples = device.tick(START_NS, every=True)
    for _ in range(steps):
        sample = samples[-1]
        device.command(servo.step(sample.position[stage]), sample.stamp_ns)
        samples += device.tick(device.next_deadline_ns(), every=True)
    return [(s.stamp_ns, s.position, s.effort[0] / T_EM) for s in samples]


def test_lockstep_with_the_servo_core_in_another_process_equals_the_loop_computed_offline(
    actuator, probe
):
    target, steps = 5.0e-3, 600
    controller = rosutil.start(
        [sys.executable, str(REPO / "test" / "servo_controller.py"), "5e-3"]
    )
    try:
        # the probe's subscriptions and the controller's (stage_displacements, and /clock as
        # use_sim_time subscribes it), before the first sample
        actuator(
            *clock_args(
                real_time_factor=0.0,
                start_paused=True,
                start_subscribers=PROBE_SUBSCRIPTIONS + 2,
                run_until=1.0 + steps / 1000.0,
                lockstep_enabled=True,
                lockstep_topics=["voltage_cmd"],
                lockstep_timeout=30.0,
            )
        )
        probe.connect(samples=False)
        ready, _, _ = select.select([controller.stdout], [], [], 60.0)
        assert ready and controller.stdout.readline().strip() == "ready"
        call(probe, "run_to")
        d = probe.paused_with(steps + 1)
        assert d["lockstep_timeouts"] == "0" and d["lockstep_answers"] == str(steps)
        probe.wait(lambda: len(probe.samples) == steps + 1, what="every sample")
    finally:
        rosutil.stop(controller)
    expected = offline(target, steps)
    got = [(s.stamp_ns, s.position, s.voltage) for s in probe.samples]
    assert [g[0] for g in got] == [e[0] for e in expected]
    worst = max(
        max(abs(a - b) for a, b in zip((*g[1], g[2]), (*e[1], e[2]), strict=True))
        for g, e in zip(got, expected, strict=True)
    )
    assert worst <= 1e-12
    assert expected[-1][1][2] == pytest.approx(target, rel=0.05)  # the loop did its job
    assert not math.isnan(worst)


def test_a_lost_controller_is_named_in_a_warning_and_the_clock_runs_on(actuator, probe):
    logs: list[str] = []
    probe.node.create_subscription(
        Log,
        "/rosout",
        lambda m: logs.append(m.msg) if m.level == Log.WARN else None,
        QoSProfile(
            depth=1000,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        ),
    )
    # a busy machine may keep the probe from answering for a good part of a second
    actuator(*clock_args(lockstep_enabled=True, lockstep_timeout=3.0, real_time_factor=0.0))
    probe.connect(samples=False)
    for k in range(1, 21):  # the probe answers 20 samples, then falls silent
        probe.wait(lambda k=k: len(probe.samples) >= k, what=f"sample {k}")
        probe.send(50.0)
    d = probe.next_diagnostics(lambda d: d.get("clock_state") == "lost", 30.0)
    assert d["lockstep_timeouts"] == "1" and "controller lost" in d["message"]
    assert int(d["lockstep_answers"]) == 20
    warning = probe.wait(
        lambda: next((m for m in logs if m.startswith("lockstep: no answer")), None),
        what="the warning",
    )
    assert "voltage_cmd" in warning and f"/{probe.node.get_name()}" in warning, warning
    assert int(d["samples_published"]) > 21  # it ran on


def test_the_clock_runs_at_most_max_lead_ahead_of_its_follower(actuator, probe):
    """clock.followers: as fast as it can, the clock stands max_lead (10 samples) after the
    follower's report, and each report (transient local, as recorder_node's) lets it on to
    exactly that far; the diagnostics name the follower and its lag."""
    report = probe.node.create_publisher(Clock, "/probe_progress", PROGRESS_QOS)
    actuator(*clock_args(real_time_factor=0.0, followers=["/probe_progress"], max_lead=0.0105))
    probe.connect(samples=False)
    held = probe.next_diagnostics(lambda d: d.get("clock_state") == "held", 30.0)
    assert (held["samples_published"], held["follower_lag_samples"]) == ("11", "10")
    assert held["followers"] == "/probe_progress"
    for reached in (5, 20):
        report.publish(Clock(clock=Time(sec=1, nanosec=reached * 10**6)))
        d = probe.next_diagnostics(
            lambda d, n=reached: (
                d.get("clock_state") == "held" and d["samples_published"] == str(n + 11)
            ),
            30.0,
        )
        assert d["simulated_time_s"] == f"{1 + (reached + 10) / 1000:.6f}"
    probe.wait(lambda: len(probe.samples) == 31, what="every sample up to the lead")
    assert [s.stamp_ns for s in probe.samples] == [START_NS + k * 10**6 for k in range(31)]
