"""actuator_node as the clock: how much faster than real time, beside the real-time run.

Each run is actuator_node at 1 kHz as the clock (clock.publish) for ``--seconds`` of
simulated time (started paused, then ~/run_to), most with recorder_node under use_sim_time
recording stage_displacements and applied_voltage: the wall time from the call until /clock
reaches the end, and the bag's message count against every sample (nothing lost: the clock
follows the recorder's ~/recorded_until). Printed: simulated seconds per wall second, and the
ratio to the real-time run (real_time_factor 1, with the recorder) of the same invocation.

- real time: real_time_factor 1 (the baseline);
- free-running: real_time_factor 0, the paper's model, then the realistic preset;
- lockstep: real_time_factor 0 in servo mode, a PID in another process (this file with
  ``--controller``) answering every stage_displacements sample with a position_cmd, spun by
  rclpy's SingleThreadedExecutor, then by its EventsExecutor, then without an executor (each
  sample taken raw in a wait set, as actuator_node takes its commands); every sample
  answered (the node's lockstep_answers), none timed out. First the two processes alone
  (the issue's lockstep goal: a controller in another process), then with the recorder as
  well (three processes on the machine's cores).

Each process's CPU time over the run is printed too, per sample: the load of other work
changes it less than the wall time.

    .venv/bin/python bench/bench_simtime.py               # 20 s of simulated time per run
    .venv/bin/python bench/bench_simtime.py --seconds 5 --lockstep-only --executor events
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "test"))
import rosutil  # noqa: E402
from timing import cpu_seconds, ratio  # noqa: E402

from pfh_ros.bag import BagReader  # noqa: E402
from pfh_ros.cdr import clock_ns  # noqa: E402
from pfh_ros.config import config_path  # noqa: E402
from pfh_ros.nodes.common import NotSpun, SubscriptionClosed, Waiter, drain  # noqa: E402

RATE = 1000.0
START = 1.0  # s, clock.start_time
#: The subscriptions the clock waits for: this bench's to /clock, the recorder's to two topics
#: and to /clock twice.
BENCH_SUBSCRIPTIONS, RECORDER_SUBSCRIPTIONS = 1, 4
#: The PID's target for the output stage (m) and its gains (per m of error, per m s, m/s).
TARGET, KP, KI, KD = 5.0e-3, 0.2, 20.0, 0.0
#: The lockstep controllers (see :func:`controller`) and their names in the table.
CONTROLLERS = {"single": "SingleThreaded", "events": "EventsExecutor", "waitset": "wait set"}
#: Their subscriptions that the clock waits for: stage_displacements, and /clock under
#: use_sim_time (the wait set's reads no time).
PID_SUBSCRIPTIONS = {"single": 2, "events": 2, "waitset": 1}


class Pid:
    """The bench's PID on the output stage's position: a position_cmd for each sample."""

    def __init__(self) -> None:
        self.integral, self.previous, self.dt = 0.0, None, 1.0 / RATE

    def __call__(self, position: float) -> float:
        error = TARGET - position
        self.integral += error * self.dt
        derivative = 0.0 if self.previous is None else (error - self.previous) / self.dt
        self.previous = error
        return TARGET + KP * error + KI * self.integral + KD * derivative


def controller(kind: str) -> int:
    """The lockstep bench's controller: a :class:`Pid`, its output a position_cmd, one per
    stage_displacements sample. ``single`` and ``events`` are the README's way, a
    subscription callback under use_sim_time, spun by rclpy's SingleThreadedExecutor (what
    ``rclpy.spin`` uses) or its EventsExecutor (rclpy.experimental, its loop in C++) by
    ``spin_once`` in a loop: its ``spin()`` stopped calling back after about 50 samples
    under use_sim_time here (rclpy 7.1, busy in its C++ loop), ``spin_once`` never did.
    ``waitset`` is written as actuator_node takes its commands: no executor, each sample
    taken raw in an rcl wait set of its own and read by :meth:`JointStateBytes.unpack` (the
    first one deserialised for the joint names), the command published serialized."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from pfh_ros.cdr import JointStateBytes, float64_bytes

    rclpy.init(args=[])
    timed = [Parameter("use_sim_time", value=True)] if kind != "waitset" else []
    node = rclpy.create_node("pid_controller", parameter_overrides=timed)
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    command = node.create_publisher(Float64, "position_cmd", reliable)
    pid = Pid()
    try:
        if kind == "waitset":
            samples = node.create_subscription(
                JointState,
                "stage_displacements",
                lambda _: None,
                reliable,
                callback_group=NotSpun(),
                raw=True,
            )
            waiter, layout = Waiter(node.context, [samples]), []

            def on_raw(data: bytes, _: object) -> None:
                if not layout:
                    layout.append(JointStateBytes(deserialize_message(data, JointState).name))
                command.publish(float64_bytes(pid(layout[0].unpack(data)[0][2])))

            while command.get_subscription_count() == 0:
                time.sleep(0.01)
            print("ready", flush=True)
            while rclpy.ok():
                waiter.wait(100_000_000)
                drain(samples, on_raw)
            return 0
        node.create_subscription(
            JointState,
            "stage_displacements",
            lambda msg: command.publish(Float64(data=pid(msg.position[2]))),
            reliable,
        )
        executor = EventsExecutor() if kind == "events" else SingleThreadedExecutor()
        executor.add_node(node)
        while command.get_subscription_count() == 0:
            executor.spin_once(timeout_sec=0.01)
        print("ready", flush=True)
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException, SubscriptionClosed):
        pass
    finally:
        rclpy.try_shutdown()
    return 0


def run(
    seconds: float,
    factor: float,
    preset: bool = False,
    lockstep: str = "",
    record: bool = True,
    clock_period: float = 0.01,
) -> dict:
    """One run, in lockstep with the controller on executor ``lockstep`` (``single``,
    ``events``) if given, with the recorder if ``record``; wall seconds, messages recorded
    against expected (None without the recorder), lockstep counts."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import Trigger

    end_ns = round((START + seconds) * 1e9)
    folder = Path(tempfile.mkdtemp(prefix="bench_simtime_"))
    recorder = None
    if record:
        recorder = rosutil.start(
            [
                rosutil.executable("recorder_node"),
                "--ros-args",
                "-p",
                "use_sim_time:=true",
                "-p",
                f"output_folder:={folder}",
                "-p",
                "bag_name:=run",
                "-p",
                'topics:=["stage_displacements", "applied_voltage"]',
                "-p",
                "queue_depth:=10000",
                "-p",
                'parameters_from:=[""]',
            ]
        )
    pid = None
    subscriptions = BENCH_SUBSCRIPTIONS + (RECORDER_SUBSCRIPTIONS if record else 0)
    subscriptions += PID_SUBSCRIPTIONS[lockstep] if lockstep else 0
    args = [
        "-p",
        "clock.publish:=true",
        "-p",
        f"clock.real_time_factor:={factor!r}",
        "-p",
        f"clock.period:={clock_period!r}",
        "-p",
        "clock.start_paused:=true",
        "-p",
        f"clock.run_until:={START + seconds!r}",
        "-p",
        f"clock.start_subscribers:={subscriptions}",
        "-p",
        "realtime_priority:=0",
    ]
    if record:  # never more than 0.1 s ahead of the recorder: nothing lost at any load
        args += ["-p", "clock.followers:=[/recorder_node/recorded_until]"]
    if preset:
        args = ["--params-file", str(config_path("actuator_realistic.yaml")), *args]
    if lockstep:
        args += ["-p", "servo.enabled:=true", "-p", "lockstep.enabled:=true"]
        args += ["-p", "lockstep.topics:=[position_cmd]", "-p", "lockstep.timeout:=5.0"]
        pid = rosutil.start([sys.executable, __file__, "--controller", lockstep])
    actuator = rosutil.start([rosutil.executable("actuator_node"), "--ros-args", *args])
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench_simtime", context=context)
    # /clock taken raw by this thread in a wait set of its own, not by the executor: spinning
    # an executor for each /clock (and every millisecond) took this process as much CPU as
    # the controller's, on the same cores as the nodes measured.
    clock: list[int] = []
    clock_subscription = node.create_subscription(
        Clock, "/clock", lambda _: None, 10, callback_group=NotSpun(), raw=True
    )
    clock_waiter = Waiter(context, [clock_subscription])

    def take_clock() -> None:
        clock_waiter.wait(100_000_000)
        drain(clock_subscription, lambda data, _: clock.append(clock_ns(data)))

    diagnostics: dict[str, str] = {}

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith("actuator_node: actuator"):
                diagnostics.update({kv.key: kv.value for kv in status.values})

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)

    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)

    def spin_once() -> None:
        executor.spin_once(timeout_sec=0.001)

    try:
        if pid is not None:
            line = pid.stdout.readline().strip()
            if line != "ready":
                raise RuntimeError(f"the controller did not start: {line!r}")
        client = node.create_client(Trigger, "/actuator_node/run_to")
        rosutil.wait_for(client.service_is_ready, 120.0, spin_once, "actuator_node's ~/run_to")
        # the clock is held at its start until the recorder (and the controller) subscribe
        rosutil.wait_for(lambda: clock, 120.0, take_clock, "the held /clock")
        processes = [p for p in (actuator, recorder, pid) if p is not None]
        cpu = {p.pid: cpu_seconds(p.pid) for p in processes}
        future = client.call_async(Trigger.Request())
        started = time.perf_counter()
        rosutil.wait_for(future.done, 60.0, spin_once, "the answer of ~/run_to")
        rosutil.wait_for(lambda: clock[-1] >= end_ns, 3600.0, take_clock, "the end")
        wall = time.perf_counter() - started
        cpu = {p.pid: cpu_seconds(p.pid) - cpu[p.pid] for p in processes}
        if lockstep:
            rosutil.wait_for(
                lambda: (
                    diagnostics.get("clock_state") == "paused"
                    and diagnostics.get("lockstep_answered") == "true"
                ),
                30.0,
                spin_once,
                "the paused clock's diagnostics",
            )
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        for process in (actuator, pid, recorder):
            if process is not None:
                rosutil.stop(process)
    samples = round(seconds * RATE) + 1
    recorded = None
    if record:
        with BagReader(folder / "run") as bag:
            recorded = sum(1 for _ in bag.messages())
    return {
        "wall": wall,
        "cpu": [None if p is None else cpu[p.pid] for p in (actuator, recorder, pid)],
        "factor": seconds / wall,
        "recorded": recorded,
        "expected": 2 * samples,
        "answers": diagnostics.get("lockstep_answers"),
        "timeouts": diagnostics.get("lockstep_timeouts"),
        "samples": samples,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated s per run")
    parser.add_argument(
        "--lockstep-only", action="store_true", help="only the real-time and lockstep runs"
    )
    parser.add_argument(
        "--executor",
        choices=CONTROLLERS,
        action="append",
        help="the lockstep PID's executor (repeatable; default: each)",
    )
    parser.add_argument(
        "--clock-period",
        type=float,
        default=0.01,
        help="clock.period of every run (s; 0 = /clock at every sample)",
    )
    parser.add_argument("--controller", choices=CONTROLLERS, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.controller:
        return controller(args.controller)
    rosutil.isolate_ros_domain()
    seconds, load, period = args.seconds, os.getloadavg()[0], args.clock_period
    baseline = run(min(seconds, 5.0), 1.0, clock_period=period)
    rows = [("real time (real_time_factor 1)", baseline, "")]
    if not args.lockstep_only:
        rows += [
            ("free-running, paper's model", run(seconds, 0.0, clock_period=period), ">= 10"),
            (
                "free-running, realistic preset",
                run(seconds, 0.0, preset=True, clock_period=period),
                ">= 3",
            ),
        ]
    for record in (False, True):
        rows += [
            (
                f"lockstep, PID, {name}{', recorder' if record else ''}",
                run(seconds, 0.0, lockstep=executor, record=record, clock_period=period),
                ">= 2",
            )
            for executor, name in CONTROLLERS.items()
            if executor in (args.executor or CONTROLLERS)
        ]
    print(
        f"{seconds:g} s of simulated time at {RATE:g} Hz per run (the real-time run: "
        f"{min(seconds, 5.0):g} s), /clock every {period:g} s; load average {load:.1f} at "
        f"the start, {os.getloadavg()[0]:.1f} at the end"
    )
    print(
        f"{'run':42} {'wall s':>7} {'sim s/wall s':>12} {'vs real time':>12} {'goal':>6} "
        f"{'CPU ms/sample: actuator, recorder, controller':>46}  recorded/expected  answers"
    )
    for name, r, goal in rows:
        answered = "" if r["answers"] is None else f"{r['answers']}/{r['samples'] - 1}"
        if r["timeouts"] not in (None, "0"):
            answered += f" ({r['timeouts']} time-outs)"
        cpu = ", ".join("–" if c is None else f"{c / r['samples'] * 1e3:.3f}" for c in r["cpu"])
        recorded = "–" if r["recorded"] is None else f"{r['recorded']}/{r['expected']}"
        print(
            f"{name:42} {r['wall']:7.2f} {r['factor']:12.2f} "
            f"{ratio(r['factor'], baseline['factor']):>12} {goal:>6} {cpu:>46}  "
            f"{recorded:17} {answered}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
