"""actuator_node in real time: samples delivered and late, period, CPU, command-to-sample
latency and the highest rate at which no sample is lost, for the node's loop designs side by side.

Designs (the same node and device, only the loop differs):

- ``timer``: the baseline, rclpy's plain Timer in the executor thread calling the node's cycle;
- ``thread``: the node as shipped, a dedicated thread sleeping to absolute deadlines, under the
  normal scheduler (``realtime_priority`` 0);
- ``thread-rt``: the same thread under SCHED_FIFO (``realtime_priority`` from config/, where
  the system grants it): actuator_node as it starts by default;
- ``realistic``: ``thread-rt`` with ``config/actuator_realistic.yaml`` (every non-ideal effect
  on), for its CPU beside the paper model's.

The observer is this process: it takes every message from its subscriptions per wake-up
(a wait set on the raw subscriptions) and counts distinct sample
stamps against the rate (delivered / expected). From the publisher's source timestamps it
times the period and each sample's lateness (publish time minus the sample's instant; late
when beyond one period, i.e. after the next sample was due: the node publishes what a late
wake-up stepped through, so a stall shows as late samples rather than lost ones). Every 20 ms
it sends a new voltage and times the first ``applied_voltage`` that carries it. The node's own
diagnostics give its count of missed samples and late cycles.

    .venv/bin/python bench/bench_actuator.py         # 60 s at 1 kHz, 20 s per searched rate
    .venv/bin/python bench/bench_actuator.py --duration 5 --search-duration 3   # a quick look
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "test"))
import rosutil  # noqa: E402
from timing import cpu_seconds, percentile, ratio  # noqa: E402

from pfh_ros.config import config_path  # noqa: E402

DESIGNS = ("timer", "thread", "thread-rt", "realistic")
COMMAND_PERIOD = 0.02  # s between latency probes
WARM_UP = 1.0  # s of samples flowing before measuring
LATENCY_GIVE_UP = 0.5  # s after which an unanswered latency probe is dropped


def serve_timer() -> None:
    """The baseline node: actuator_node's cycle on rclpy's plain Timer, in the executor thread."""
    from pfh_ros.nodes.actuator_node import ActuatorNode
    from pfh_ros.nodes.common import run

    class TimerActuatorNode(ActuatorNode):
        def __init__(self):
            super().__init__(start_loop=False)
            period = 1.0 / self._device.settings.rate_hz
            self.create_timer(period, self.cycle)
            # Start the time lock half a period before the timer's first tick, so that the
            # ticks fall midway between sample instants: the timer's jitter then has half a
            # period either way before a sample goes out late (the fairest phase for it).
            with self._lock:
                self._device.tick(time.time_ns() + round(period * 1e9) // 2)

    raise SystemExit(run(TimerActuatorNode))


class Observer:
    """Raw subscriptions drained per wake-up of a wait set, and a command publisher."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.callback_groups import CallbackGroup
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64

        class Never(CallbackGroup):  # keeps the subscriptions out of any executor
            def can_execute(self, entity):
                return False

            def beginning_execution(self, entity):
                return False

            def ending_execution(self, entity):
                pass

        self.Float64 = Float64
        self.node = rclpy.create_node("bench_observer")
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        group = Never()
        self.joints = self.node.create_subscription(
            JointState, "stage_displacements", lambda m: None, qos, callback_group=group, raw=True
        )
        self.applied = self.node.create_subscription(
            Float64, "applied_voltage", lambda m: None, qos, callback_group=group, raw=True
        )
        self.diagnostics = self.node.create_subscription(
            DiagnosticArray, "/diagnostics", lambda m: None, 10, callback_group=group
        )
        self.commands = self.node.create_publisher(Float64, "voltage_cmd", QoSProfile(depth=10))
        self.JointState, self.DiagnosticArray = JointState, DiagnosticArray
        self.wait_set = _rclpy.WaitSet(2, 0, 0, 0, 0, 0, self.node.context.handle)

    def wait(self, timeout_s: float) -> None:
        ws = self.wait_set
        ws.clear_entities()
        ws.add_subscription(self.joints.handle)
        ws.add_subscription(self.applied.handle)
        ws.wait(int(timeout_s * 1e9))

    def take_joints(self):
        """(stamp_ns, source_timestamp_ns) of every queued JointState."""
        out = []
        while (taken := self.joints.handle.take_message(self.JointState, True)) is not None:
            sec, nanosec = struct.unpack_from("<iI", taken[0], 4)
            out.append((sec * 10**9 + nanosec, taken[1]["source_timestamp"]))
        return out

    def take_applied(self):
        out = []
        while (taken := self.applied.handle.take_message(self.Float64, True)) is not None:
            out.append(struct.unpack_from("<d", taken[0], 4)[0])
        return out

    def node_counters(self) -> dict:
        """The last diagnostics values the node published (its own count of missed samples)."""
        last = {}
        while (
            taken := self.diagnostics.handle.take_message(self.DiagnosticArray, False)
        ) is not None:
            for status in taken[0].status:
                last = {kv.key: kv.value for kv in status.values}
        return last

    def close(self):
        self.node.destroy_node()


def measure(observer: Observer, design: str, rate: float, seconds: float, latency: bool) -> dict:
    """Start the node in ``design`` at ``rate``, observe it for ``seconds``, stop it."""
    args = ["--ros-args", "-p", f"rate_hz:={rate!r}"]
    if design == "timer":
        command = [sys.executable, str(Path(__file__).resolve()), "--serve-timer", *args]
    else:
        command = [rosutil.executable("actuator_node"), *args]
        if design == "thread":
            command += ["-p", "realtime_priority:=0"]
        if design == "realistic":
            command += ["--params-file", str(config_path("actuator_realistic.yaml"))]
    proc = rosutil.start(command)
    try:
        start = time.monotonic()
        observer.node_counters()
        while not observer.take_joints() or observer.commands.get_subscription_count() == 0:
            if proc.poll() is not None or time.monotonic() - start > 30:
                raise RuntimeError(
                    f"{design} node did not start: "
                    f"{proc.stderr.read() if proc.poll() is not None else ''}"
                )
            observer.wait(0.1)
        end_warm = time.monotonic() + WARM_UP
        while time.monotonic() < end_warm:
            observer.wait(0.01)
            observer.take_joints()
            observer.take_applied()
        cpu0, wall0 = cpu_seconds(proc.pid), time.monotonic()
        before = observer.node_counters()
        stamps, sources, latencies = [], [], []
        volts, pending, next_command = (60.0, 90.0), None, wall0
        k = 0
        end = wall0 + seconds
        while (now := time.monotonic()) < end:
            if pending is not None and now - pending[1] / 1e9 > LATENCY_GIVE_UP:
                pending = None  # never answered: no latency to count
            if latency and pending is None and now >= next_command:
                k += 1
                pending = (volts[k % 2], time.monotonic_ns())
                observer.commands.publish(observer.Float64(data=pending[0]))
                next_command = now + COMMAND_PERIOD
            observer.wait(0.002 if latency else 0.01)
            for stamp, source in observer.take_joints():
                stamps.append(stamp)
                sources.append(source)
            for value in observer.take_applied():
                if pending is not None and value == pending[0]:
                    latencies.append((time.monotonic_ns() - pending[1]) / 1e9)
                    pending = None
            if not latency:
                time.sleep(0.0005)  # fewer wake-ups of the observer: the node has the machine
        cpu = (cpu_seconds(proc.pid) - cpu0) / (time.monotonic() - wall0)
        after = observer.node_counters()
    finally:
        status, _, err = rosutil.stop(proc)
    if status != 0:
        raise RuntimeError(f"{design} node exited with {status}: {err}")
    stamps, first = np.unique(np.array(stamps, dtype=np.int64), return_index=True)
    sources = np.array(sources, dtype=np.int64)
    expected = int(round((stamps[-1] - stamps[0]) * rate / 1e9)) + 1 if stamps.size else 0
    periods = np.diff(np.sort(sources)) / 1e9
    # how long after its instant each sample went out: late once the next one was due
    lateness = (sources[first] - stamps) / 1e9
    return {
        "design": design,
        "rate_hz": rate,
        "seconds": seconds,
        "delivered": int(stamps.size),
        "expected": expected,
        "late": int(np.sum(lateness > 1.0 / rate)),
        "cpu_percent": 100 * cpu,
        "lateness_p50_s": percentile(lateness, 50),
        "lateness_p99_s": percentile(lateness, 99),
        "lateness_max_s": float(lateness.max()) if lateness.size else float("nan"),
        "period_p50_s": percentile(periods, 50),
        "period_p99_s": percentile(periods, 99),
        "period_max_s": float(periods.max()) if periods.size else float("nan"),
        "latency_p50_s": percentile(latencies, 50),
        "latency_p99_s": percentile(latencies, 99),
        "latency_samples": len(latencies),
        "node_missed": int(after.get("missed_samples", 0)) - int(before.get("missed_samples", 0)),
        "node_late_cycles": int(after.get("late_cycles", 0)) - int(before.get("late_cycles", 0)),
        "node_worst_lateness_s": float(after.get("worst_lateness_s", "nan")),
    }


def on_time(run: dict, tolerance: float) -> bool:
    """A rate is held when every sample arrived and at most ``tolerance`` of them went out late."""
    return run["delivered"] == run["expected"] and run["late"] <= tolerance * run["expected"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--duration", type=float, default=60.0, help="seconds observed at 1 kHz (default 60)"
    )
    parser.add_argument(
        "--search-duration",
        type=float,
        default=20.0,
        help="seconds observed per rate of the search (default 20)",
    )
    parser.add_argument(
        "--rates",
        default="1000,2000,5000,10000,20000",
        help="rates tried in the search, ascending; it stops at the first that loses a sample",
    )
    parser.add_argument(
        "--late-tolerance",
        type=float,
        default=0.01,
        help="fraction of samples that may go out late (after the next was due) for a rate "
        "to count as held (default 0.01)",
    )
    parser.add_argument(
        "--designs", default=",".join(DESIGNS), help=f"loop designs among {', '.join(DESIGNS)}"
    )
    parser.add_argument("--json", action="store_true", help="print the results as one JSON object")
    parser.add_argument("--serve-timer", action="store_true", help=argparse.SUPPRESS)
    args, _ = parser.parse_known_args()
    if args.serve_timer:
        sys.argv = [sys.argv[0], *sys.argv[sys.argv.index("--ros-args") :]]
        serve_timer()

    import rclpy

    rosutil.isolate_ros_domain()
    rclpy.init(args=[])
    observer = Observer()
    designs = args.designs.split(",")
    results: dict = {"main": {}, "search": {}}
    try:
        for design in designs:
            results["main"][design] = measure(
                observer, design, 1000.0, args.duration, latency=True
            )
            results["search"][design] = []
            for rate in (float(r) for r in args.rates.split(",")):
                run = measure(observer, design, rate, args.search_duration, latency=False)
                results["search"][design].append(run)
                if run["delivered"] < run["expected"]:
                    break
    finally:
        observer.close()
        rclpy.try_shutdown()
    for design in designs:
        runs = results["search"][design]
        complete = [r["rate_hz"] for r in runs if r["delivered"] == r["expected"]]
        held = [r["rate_hz"] for r in runs if on_time(r, args.late_tolerance)]
        results["main"][design]["max_complete_rate_hz"] = max(complete, default=0.0)
        results["main"][design]["max_rate_hz"] = max(held, default=0.0)
    if args.json:
        print(json.dumps(results, indent=1))
        return
    report(results, designs, args)


def report(results: dict, designs: list[str], args) -> None:
    rows = [
        (
            "delivered / expected",
            lambda r: (
                f"{r['delivered']}/{r['expected']} "
                f"({100 * r['delivered'] / max(r['expected'], 1):.3f} %)"
            ),
        ),
        (
            "late (> 1 period)",
            lambda r: f"{r['late']} ({100 * r['late'] / max(r['expected'], 1):.3f} %)",
        ),
        ("lateness p50 (ms)", lambda r: f"{r['lateness_p50_s'] * 1e3:.3f}"),
        ("lateness p99 (ms)", lambda r: f"{r['lateness_p99_s'] * 1e3:.3f}"),
        ("lateness max (ms)", lambda r: f"{r['lateness_max_s'] * 1e3:.3f}"),
        ("period p50 (ms)", lambda r: f"{r['period_p50_s'] * 1e3:.3f}"),
        ("period p99 (ms)", lambda r: f"{r['period_p99_s'] * 1e3:.3f}"),
        ("period max (ms)", lambda r: f"{r['period_max_s'] * 1e3:.3f}"),
        ("node: missed (late cycles)", lambda r: f"{r['node_missed']} ({r['node_late_cycles']})"),
        ("node: worst lateness, run (ms)", lambda r: f"{r['node_worst_lateness_s'] * 1e3:.3f}"),
        ("CPU (% of a core)", lambda r: f"{r['cpu_percent']:.1f}"),
        ("cmd->sample latency p50 (ms)", lambda r: f"{r['latency_p50_s'] * 1e3:.3f}"),
        (
            "cmd->sample latency p99 (ms)",
            lambda r: f"{r['latency_p99_s'] * 1e3:.3f}  (n={r['latency_samples']})",
        ),
        ("highest rate, none lost (Hz)", lambda r: f"{r['max_complete_rate_hz']:g}"),
        ("  and <= tolerance late (Hz)", lambda r: f"{r['max_rate_hz']:g}"),
    ]
    main = results["main"]
    print(
        f"actuator_node at 1 kHz for {args.duration:g} s; "
        f"search {args.rates} Hz, {args.search_duration:g} s each"
    )
    print(f"{'':30s}" + "".join(f"{d:>28s}" for d in designs))
    for label, fmt in rows:
        print(f"{label:30s}" + "".join(f"{fmt(main[d]):>28s}" for d in designs))
    if "timer" in designs:
        print("ratios to the timer baseline:")
        for d in (d for d in designs if d != "timer"):
            m, b = main[d], main["timer"]
            lost = lambda r: r["expected"] - r["delivered"]  # noqa: E731
            print(
                f"  {d}: samples lost {lost(m)} vs {lost(b)}; "
                f"late {ratio(m['late'], max(b['late'], 1))}; "
                f"lateness p99 {ratio(m['lateness_p99_s'], b['lateness_p99_s'])}; "
                f"period p99 {ratio(m['period_p99_s'], b['period_p99_s'])}; "
                f"CPU {ratio(m['cpu_percent'], b['cpu_percent'])}; "
                f"latency p99 {ratio(m['latency_p99_s'], b['latency_p99_s'])}; "
                f"rate none lost "
                f"{ratio(m['max_complete_rate_hz'], max(b['max_complete_rate_hz'], 1))}"
            )
    print(
        "search (delivered / expected, late; held = all delivered, "
        f"<= {100 * args.late_tolerance:g} % late):"
    )
    for d in designs:
        print(
            f"  {d}: "
            + ", ".join(
                f"{r['rate_hz']:g} Hz {100 * r['delivered'] / max(r['expected'], 1):.2f} % "
                f"{100 * r['late'] / max(r['expected'], 1):.2f} % late"
                for r in results["search"][d]
            )
        )


if __name__ == "__main__":
    main()
