"""Measure waveform_node's publishing rate: start it as a process, drain ``voltage_cmd`` in this
process and report the messages received against those expected, the publisher's periods
(from the DDS source timestamps) and the node's CPU time.

    .venv/bin/python bench/bench_waveform_rate.py [--rate-hz 1000.0] [--seconds 5.0]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from std_msgs.msg import Float64
from timing import cpu_seconds, percentile


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate-hz", type=float, default=1000.0)
    parser.add_argument("--seconds", type=float, default=5.0)
    args = parser.parse_args()
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 101))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    node_exe = Path(sys.executable).parent / "waveform_node"
    process = subprocess.Popen([str(node_exe), "--ros-args", "-p", f"rate_hz:={args.rate_hz}"])
    rclpy.init()
    node = rclpy.create_node("waveform_rate_probe")
    sub = node.create_subscription(Float64, "voltage_cmd", lambda msg: None, 1000)
    stamps = []
    try:
        deadline = time.monotonic() + 20.0
        while not stamps and time.monotonic() < deadline:
            _drain(sub, stamps)
            time.sleep(0.0005)
        stamps.clear()
        cpu_start, wall_start = cpu_seconds(process.pid), time.monotonic()
        end = wall_start + args.seconds
        while time.monotonic() < end:
            _drain(sub, stamps)
            time.sleep(0.0005)
        cpu = (cpu_seconds(process.pid) - cpu_start) / (time.monotonic() - wall_start)
    finally:
        process.send_signal(signal.SIGINT)
        process.wait(10)
        node.destroy_node()
        rclpy.try_shutdown()
    source = np.array(stamps, dtype=np.int64)
    periods_us = np.diff(source) / 1e3
    span = (source[-1] - source[0]) / 1e9
    expected = span * args.rate_hz + 1
    print(
        f"rate {args.rate_hz:g} Hz, {span:.3f} s: "
        f"{len(source)} messages of {expected:.0f} expected "
        f"({100 * len(source) / expected:.2f} %); period p50 {percentile(periods_us, 50):.0f} us, "
        f"p99 {percentile(periods_us, 99):.0f} us, max {periods_us.max():.0f} us; "
        f"gaps > 1.5 periods: {int(np.sum(periods_us > 1.5e6 / args.rate_hz))}; "
        f"node CPU {100 * cpu:.0f} %"
    )
    return 0


def _drain(sub, stamps: list) -> None:
    with sub.handle:
        while True:
            taken = sub.handle.take_message(Float64, False)
            if taken is None:
                return
            stamps.append(taken[1]["source_timestamp"])


if __name__ == "__main__":
    sys.exit(main())
