"""Whether the live view slows the device: actuator_node at 1 kHz, three ways in one run.

- ``alone``: actuator_node by itself, the baseline;
- ``bridge``: foxglove_node beside it, no client connected (the bridge then subscribes to
  nothing: it only watches the graph);
- ``client``: a Foxglove client connected and subscribed to every channel the bridge offers
  (stage_displacements, applied_voltage, drive_current, /diagnostics, /tf, /robot_description).

For each: the CPU of actuator_node and of foxglove_node (from /proc, user + system time over
the window, in % of one core), the lateness of the actuator's samples (the publisher's source
timestamp minus the sample's instant, taken by this process from a raw subscription), the
fraction published more than one period late, and the actuator's own counts of late and
missed samples from its /diagnostics. Ratios are against ``alone``.

    .venv/bin/python bench/bench_foxglove.py                  # 30 s per case
    .venv/bin/python bench/bench_foxglove.py --duration 10    # a quick look
"""

from __future__ import annotations

import argparse
import json
import socket
import struct
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "test"))
import rosutil  # noqa: E402
from timing import cpu_seconds, percentile, ratio  # noqa: E402

CASES = ("alone", "bridge", "client")
WARM_UP = 2.0  # s between the start of the nodes (and the client) and the window
PERIOD_NS = 1_000_000  # actuator_node's default rate_hz is 1000


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Observer:
    """A raw subscription to stage_displacements and /diagnostics, drained by a thread."""

    def __init__(self, node):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        from pfh_ros.nodes.common import NotSpun

        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.joints = node.create_subscription(
            JointState, "stage_displacements", print, qos, callback_group=NotSpun(), raw=True
        )
        self.diagnostics: list = []
        node.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append, 10)
        self.lateness: list[int] = []
        self.recording = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._drain, daemon=True)

    def start(self):
        self._thread.start()

    def _drain(self):
        handle = self.joints.handle
        while not self._stop.is_set():
            with handle:
                got = handle.take_message(self.joints.msg_type, True)
            if got is None:
                time.sleep(0.0005)
                continue
            data, info = got
            sec, nsec = struct.unpack_from("<iI", data, 4)
            if self.recording:
                self.lateness.append(info["source_timestamp"] - (sec * 1_000_000_000 + nsec))

    def stop(self):
        self._stop.set()
        self._thread.join()


def actuator_counts(diagnostics: list) -> dict[str, int]:
    """The actuator's latest late/missed sample counters."""
    for array in reversed(diagnostics):
        for status in array.status:
            values = {kv.key: kv.value for kv in status.values}
            if "late_samples" in values:
                return {k: int(values[k]) for k in ("late_samples", "missed_samples")}
    return {"late_samples": -1, "missed_samples": -1}


def run_case(case: str, duration: float, executor, node) -> dict:
    from test_foxglove_node import FoxgloveClient

    observer = Observer(node)
    observer.start()
    actuator = rosutil.start([rosutil.executable("actuator_node")])
    processes = [actuator]
    bridge = client = None
    if case != "alone":
        port = free_port()
        bridge = rosutil.start(
            [rosutil.executable("foxglove_node"), "--ros-args", "-p", f"port:={port}"]
        )
        processes.append(bridge)
    try:
        rosutil.wait_for(
            lambda: observer.diagnostics, 30, lambda: executor.spin_once(timeout_sec=0.05)
        )
        if case == "client":
            client = FoxgloveClient(port)
            topics = ("/stage_displacements", "/applied_voltage", "/drive_current")
            client.wait(lambda: all(t in client.channels for t in topics), what="channels")
            for topic in (*topics, "/diagnostics", "/tf", "/robot_description"):
                if topic in client.channels:
                    client.subscribe(topic)
        end = time.monotonic() + WARM_UP
        while time.monotonic() < end:
            (client.pump(0.05) if client else executor.spin_once(timeout_sec=0.05))
        before = {p.pid: cpu_seconds(p.pid) for p in processes}
        counts_before = actuator_counts(observer.diagnostics)
        start = time.monotonic()
        observer.recording = True
        received = 0
        while time.monotonic() - start < duration:
            executor.spin_once(timeout_sec=0.01)
            if client:
                client.pump(0.01)
        observer.recording = False
        elapsed = time.monotonic() - start
        if client:
            received = sum(len(v) for v in client.data.values())
        cpu = {p.pid: 100.0 * (cpu_seconds(p.pid) - before[p.pid]) / elapsed for p in processes}
        counts_after = actuator_counts(observer.diagnostics)
    finally:
        if client:
            client.close()
        for process in processes:
            rosutil.stop(process)
        observer.stop()
        node.destroy_subscription(observer.joints)
    lateness = np.array(observer.lateness, dtype=float) / 1e3  # µs
    return {
        "case": case,
        "actuator_cpu_percent": cpu[actuator.pid],
        "bridge_cpu_percent": cpu[bridge.pid] if bridge else 0.0,
        "samples": int(lateness.size),
        "lateness_p50_us": percentile(lateness, 50),
        "lateness_p99_us": percentile(lateness, 99),
        "lateness_max_us": float(lateness.max()),
        "late_fraction": float(np.mean(lateness > PERIOD_NS / 1e3)),
        "actuator_late_samples": counts_after["late_samples"] - counts_before["late_samples"],
        "actuator_missed_samples": counts_after["missed_samples"]
        - counts_before["missed_samples"],
        "client_messages_per_s": received / elapsed if client else 0.0,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=30.0, help="s measured per case")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args()
    rosutil.isolate_ros_domain()
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    rclpy.init()
    node = rclpy.create_node("bench_foxglove")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        results = [run_case(case, args.duration, executor, node) for case in CASES]
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    base = results[0]
    print(f"actuator_node at 1 kHz, {args.duration:g} s per case (ratios against 'alone')")
    print(
        f"{'case':8} {'actuator CPU %':>15} {'bridge CPU %':>13} {'late p50 us':>12} "
        f"{'p99 us':>9} {'max us':>9} {'late >1 period':>15} {'missed':>7} {'client msg/s':>13}"
    )
    for r in results:
        cpu_ratio = ratio(r["actuator_cpu_percent"], base["actuator_cpu_percent"])
        print(
            f"{r['case']:8} {r['actuator_cpu_percent']:7.1f} ({cpu_ratio:>5}) "
            f"{r['bridge_cpu_percent']:13.1f} {r['lateness_p50_us']:12.0f} "
            f"{r['lateness_p99_us']:9.0f} {r['lateness_max_us']:9.0f} "
            f"{100 * r['late_fraction']:14.2f}% {r['actuator_missed_samples']:7d} "
            f"{r['client_messages_per_s']:13.0f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
