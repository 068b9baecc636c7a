"""The simulated clock's pure core (pfh_ros/simtime.py): pacing, pause, step, run-to-time,
lockstep and the recorder's simulated log times, against counts worked out by hand and a
seeded sample of message orders. No DDS."""

from __future__ import annotations

import random

import pytest

from pfh_ros.cli.experiment import FAST_START, fast_samples
from pfh_ros.config import ConfigError
from pfh_ros.device import Device
from pfh_ros.device_settings import actuator_parameters
from pfh_ros.simtime import (
    COMMAND_TOPICS,
    ClockSettings,
    Pacer,
    SimStamper,
    State,
)

RATE = 1000.0
PERIOD_NS = 1_000_000


def settings(**changes) -> ClockSettings:
    values = {
        "clock.publish": True,
        "clock.real_time_factor": 0.0,
        "clock.period": 0.0,
        "clock.start_time": 1.0,
        "clock.start_paused": False,
        "clock.start_subscribers": 0,
        "clock.followers": [""],
        "clock.max_lead": 0.1,
        "clock.step_count": 1,
        "clock.run_until": 0.0,
        "lockstep.enabled": False,
        "lockstep.topics": [""],
        "lockstep.answer_every": 1,
        "lockstep.timeout": 1.0,
    }
    values.update({k.replace("__", "."): v for k, v in changes.items()})
    return ClockSettings.from_mapping(values)


def started(**changes) -> Pacer:
    pacer = Pacer(settings(**changes), RATE)
    pacer.start()
    return pacer


def run(pacer: Pacer, wall_ns: int, until_ns: int, tick_ns: int = 10_000) -> int:
    """Steps taken while a wall clock goes from ``wall_ns`` to ``until_ns`` in ``tick_ns``."""
    steps = 0
    while wall_ns < until_ns:
        while (count := pacer.decide(wall_ns).count) > 0:
            pacer.stepped(count)
            steps += count
        wall_ns += tick_ns
    return steps


def test_the_settings_refuse_lockstep_without_the_clock_and_unknown_topics():
    with pytest.raises(ConfigError, match="lockstep.enabled: lockstep needs clock.publish"):
        settings(clock__publish=False, lockstep__enabled=True)
    with pytest.raises(ConfigError, match=r"lockstep.topics\[0\]: 'cmd' is not allowed"):
        settings(lockstep__topics=["cmd"])
    with pytest.raises(ConfigError, match="clock.start_time: 0.0 is out of range"):
        settings(clock__start_time=0.0)
    s = settings(lockstep__enabled=True, lockstep__topics=["voltage_cmd", "voltage_cmd"])
    assert s.answer_topics == ("voltage_cmd",)
    assert settings().answer_topics == COMMAND_TOPICS
    assert ClockSettings.from_mapping(s.as_flat()) == s


@pytest.mark.parametrize("factor", [0.5, 1.0, 3.0, 10.0])
def test_the_real_time_factor_paces_simulated_seconds_per_wall_second(factor):
    pacer = started(clock__real_time_factor=factor)
    wall = 2 * 10**9  # s of wall time
    steps = run(pacer, 0, wall)
    # factor * rate steps per wall second, to one step at either end
    assert abs(steps - factor * RATE * 2) <= 1


def test_a_stall_is_not_caught_up_in_a_burst():
    pacer = started(clock__real_time_factor=1.0)
    assert run(pacer, 0, 100_000_000) == pytest.approx(100, abs=1)
    burst = 0
    while pacer.decide(1_000_000_000).step:  # 0.9 s later: at most the lag's worth at once
        pacer.stepped()
        burst += 1
    assert burst <= 1


def test_factor_zero_always_steps_and_a_pause_holds():
    pacer = started()
    assert all(pacer.decide(0).step for _ in range(100))
    pacer.pause()
    assert pacer.state is State.PAUSED
    assert run(pacer, 0, 10**9) == 0
    pacer.resume()
    assert pacer.decide(0).step


def test_nothing_steps_before_the_clock_starts():
    pacer = Pacer(settings(), RATE)
    assert pacer.state is State.STARTING
    assert run(pacer, 0, 10**8) == 0


@pytest.mark.parametrize("count", [1, 7, 1000])
def test_step_n_takes_exactly_n_steps_then_pauses(count):
    pacer = started(clock__real_time_factor=1.0, clock__start_paused=True)
    pacer.step(count)
    assert pacer.state is State.STEPPING
    assert run(pacer, 0, 2 * 10**9) == count  # at the real-time factor, 1 kHz
    assert pacer.state is State.PAUSED


@pytest.mark.parametrize(
    ("rate", "start_ns", "target_ns", "steps"),
    [
        (1000.0, 10**9, 10**9 + 5_000_000, 5),  # on the grid
        (1000.0, 10**9, 10**9 + 5_000_001, 6),  # just after a sample: the next one
        (1000.0, 10**9, 10**9, 0),  # already there
        (1000.0, 10**9, 10**8, 0),  # in the past
        (3000.0, 10**9, 10**9 + 10**6, 3),  # 1/3 ms steps, rounded stamps: the third lands on it
        (7.0, 10**9, 10**9 + 2 * 10**9, 14),
    ],
)
def test_run_to_stops_at_the_first_sample_at_or_after_the_instant(
    rate, start_ns, target_ns, steps
):
    pacer = Pacer(settings(clock__start_paused=True), rate)
    pacer.start()

    def stamp(i: int) -> int:  # the device's stamps: anchor + round(i / rate)
        return start_ns + round(i * 1e9 / rate)

    assert pacer.run_to(target_ns, stamp) == steps
    assert run(pacer, 0, 10**9) == steps
    assert steps == 0 or stamp(steps) >= target_ns > stamp(steps - 1)


def test_lockstep_waits_for_an_answer_after_every_sample():
    pacer = started(lockstep__enabled=True, lockstep__timeout=0.5)
    pacer.answer("voltage_cmd")
    for k in range(20):
        assert pacer.decide(k).step
        pacer.stepped()
        decision = pacer.decide(k)
        assert not decision.step and decision.until_ns == k + 500_000_000
        assert pacer.state is State.WAITING
        pacer.answer("stage_displacements")  # not a command topic: no answer
        assert not pacer.decide(k).step
        pacer.answer(COMMAND_TOPICS[k % len(COMMAND_TOPICS)])  # any command topic answers
    assert pacer.answers == 20  # the last answer waits for the next step


def test_lockstep_with_a_set_of_topics_wants_one_message_on_each():
    pacer = started(lockstep__enabled=True, lockstep__topics=["voltage_cmd", "position_cmd"])
    pacer.answer("voltage_cmd")
    pacer.answer("voltage_cmd")
    assert not pacer.decide(0).step
    pacer.answer("joint_commands")  # not in the set
    assert not pacer.decide(0).step
    pacer.answer("position_cmd")
    assert pacer.decide(0).step


def test_answer_every_n_samples_waits_only_at_those():
    pacer = started(lockstep__enabled=True, lockstep__answer_every=10)
    waits = []
    for k in range(50):
        if not pacer.decide(0).step:
            waits.append(k)
            pacer.answer("voltage_cmd")
            assert pacer.decide(0).step
        pacer.stepped()
    assert waits == [0, 10, 20, 30, 40]


@pytest.mark.parametrize("seed", range(5))
def test_awaiting_says_when_only_an_answer_lets_the_clock_step(seed):
    """What the node's loop relies on to skip taking commands after a step: while
    ``awaiting``, no decision within the time-out steps, whatever the wall time; the answer
    then lets it step. Seeded sequences of steps, answers, pauses and time-outs."""
    rng = random.Random(seed)
    pacer = started(
        lockstep__enabled=True,
        lockstep__answer_every=rng.choice([1, 3]),
        lockstep__timeout=0.5,
    )
    wall, awaited = 0, 0
    for _ in range(300):
        action = rng.random()
        if action < 0.1:
            pacer.pause() if rng.random() < 0.5 else pacer.resume()
        elif action < 0.15:
            wall += 600_000_000  # beyond the time-out: lost, the clock runs on
        elif action < 0.5:
            pacer.answer("voltage_cmd")
        if pacer.awaiting:
            awaited += 1
            for later in (wall, wall + 499_000_000):
                assert not pacer.decide(later).step
            pacer.answer("position_cmd")
            assert not pacer.awaiting and pacer.decide(wall).step
        decision = pacer.decide(wall)
        if decision.step:
            pacer.stepped(decision.count)
    assert awaited > 20


def test_a_lost_controller_is_named_once_the_clock_runs_on_and_an_answer_regains_it():
    pacer = started(
        lockstep__enabled=True,
        lockstep__topics=["voltage_cmd", "position_cmd"],
        lockstep__timeout=0.25,
    )
    pacer.answer("position_cmd")
    assert not pacer.decide(0).step
    assert not pacer.decide(249_999_999).step
    lost = pacer.decide(250_000_000)
    assert lost.step and lost.lost == ("voltage_cmd",)
    assert pacer.state is State.LOST and pacer.timeouts == 1
    for _ in range(5):  # lost: no waiting, and no second warning
        pacer.stepped()
        decision = pacer.decide(300_000_000)
        assert decision.step and decision.lost == ()
    pacer.answer("voltage_cmd")
    pacer.answer("position_cmd")
    regained = pacer.decide(300_000_000)
    assert regained.step and regained.regained
    pacer.stepped()
    assert not pacer.decide(300_000_000).step  # in lockstep again
    assert pacer.state is State.WAITING


@pytest.mark.parametrize("lead_s, expected", [(0.1, 100), (0.0105, 10), (0.0001, 1)])
def test_the_clock_runs_at_most_max_lead_ahead_of_its_slowest_follower(lead_s, expected):
    """max_lead of simulated time (whole samples, at least one) ahead of the slowest report;
    a follower not heard from yet is at the start; a report lets the clock on by as much."""
    pacer = started(clock__followers=["/a", "/b", "/a", ""], clock__max_lead=lead_s)
    assert pacer.settings.clock.followers == ("/a", "/b")
    assert run(pacer, 0, 10_000_000) == expected
    assert pacer.decide(0).count == 0 and pacer.state is State.HELD
    assert pacer.follower_lag == expected
    pacer.follow("/a", 50)
    assert pacer.decide(0).count == 0  # /b is still at the start
    pacer.follow("/b", 30)
    pacer.follow("/other", 10_000)  # not a follower: ignored
    assert run(pacer, 0, 10_000_000) == 30
    assert pacer.follower_lag == expected
    pacer.follow("/b", 20)  # an older report changes nothing
    assert pacer.decide(0).count == 0
    pacer.follow("/a", 10_000)
    pacer.follow("/b", 10_000)
    assert pacer.decide(0).count > 0 and pacer.state is State.RUNNING


def test_followers_hold_a_lockstep_clock_after_its_answer():
    """In lockstep the answer comes first; a follower behind still holds the next step."""
    pacer = started(lockstep__enabled=True, clock__followers=["/rec"], clock__max_lead=0.002)
    for _ in range(2):
        pacer.answer("voltage_cmd")
        assert pacer.decide(0).count == 1
        pacer.stepped(1)
    pacer.answer("voltage_cmd")
    assert pacer.decide(0).count == 0 and pacer.state is State.HELD
    pacer.follow("/rec", 1)
    assert pacer.decide(0).count == 1


def test_the_device_stepped_n_times_advances_exactly_n_over_rate():
    """The node steps the device to its next deadline: N steps are N samples, N/rate_hz."""
    for rate in (1000.0, 3000.0, 4096.0, 7.0):
        params, device_settings = actuator_parameters({"rate_hz": rate})
        device = Device(params, device_settings)
        start = 10**9
        assert [s.stamp_ns for s in device.tick(start, every=True)] == [start]
        stamps = []
        for _ in range(3 * int(rate)):
            samples = device.tick(device.next_deadline_ns(), every=True)
            assert len(samples) == 1
            stamps.append(samples[0].stamp_ns)
        assert stamps[-1] - start == 3 * 10**9
        assert stamps == [start + round(k * 1e9 / rate) for k in range(1, 3 * int(rate) + 1)]


# -- the recorder's simulated log times ---------------------------------------------------------


def trace(rng: random.Random, samples: int) -> list[tuple[int, int, str, int]]:
    """A lockstep run as the system clock sees it: (source ns, sim ns, topic, k). The device
    sends /clock k then its outputs of k; the controller answers after it has seen /clock k,
    before the device sends /clock k+1."""
    wall, out = 1_000_000, []
    for k in range(samples):
        sim = 10**9 + k * PERIOD_NS
        for topic in ("/clock", "stage_displacements", "applied_voltage", "voltage_cmd"):
            wall += rng.randint(1, 200_000)
            out.append((wall, sim, topic, k))
    return out


def test_the_log_time_is_the_simulated_time_the_message_was_sent_in_whatever_order_it_is_taken():
    rng = random.Random(19)
    misses = 0
    for _ in range(50):
        messages = trace(rng, 200)
        # each topic arrives in order, the topics interleaved at random (separate queues)
        queues = {t: [m for m in messages if m[2] == t] for t in {m[2] for m in messages}}
        stamper: SimStamper[tuple[str, int]] = SimStamper()
        logged = []
        while any(queues.values()):
            topic = rng.choice([t for t, q in queues.items() if q])
            for _ in range(rng.randint(1, 5)):
                if queues[topic]:
                    source, sim, name, k = queues[topic].pop(0)
                    if name == "/clock":
                        stamper.clock(source, sim)
                    else:
                        stamper.add(source, (name, k))
            logged += stamper.release()
        logged += stamper.flush()
        expected = {(m[2], m[3]): m[1] for m in messages if m[2] != "/clock"}
        got = {item: log for log, item in logged}
        misses += got != expected or len(logged) != len(expected)
    assert misses == 0


def test_a_message_is_held_until_a_later_clock_and_the_first_clock_times_the_early_ones():
    stamper: SimStamper[str] = SimStamper()
    stamper.add(5, "early")
    assert stamper.release() == []
    stamper.clock(10, 1000)
    stamper.add(12, "a")
    assert stamper.release() == [(1000, "early")]
    stamper.clock(20, 2000)
    stamper.add(25, "b")
    assert stamper.release() == [(1000, "a")]
    assert stamper.flush() == [(2000, "b")]
    assert SimStamper().flush() == []


@pytest.mark.parametrize(
    ("duration", "rate"),
    [(2.0, 1000.0), (0.5005, 1000.0), (0.3, 1000.0), (1.0, 7.0), (0.1, 3000.0)],
)
def test_a_fast_experiment_expects_the_samples_run_to_gives(duration, rate):
    # pfh-experiment --fast waits for that many messages per topic: the first sample and the
    # steps that ~/run_to takes from the start to the end (0.5005 s at 1 kHz once hung it).
    pacer = Pacer(settings(clock__start_paused=True), rate)
    pacer.start()
    start_ns = round(FAST_START * 1e9)

    def stamp(i: int) -> int:
        return start_ns + round(i * 1e9 / rate)

    steps = pacer.run_to(round((FAST_START + duration) * 1e9), stamp)
    assert fast_samples(duration, rate) == steps + 1
