"""pfh-experiment --fast: how much faster than real time it runs, and each node's CPU.

Runs ``pfh-experiment --fast --duration S`` (the paper's experiment on simulated time, in
lockstep with waveform_node, recorded) ``--repeat`` times. Printed for each run: the run
phase's wall time (from its "running" line to its "done" line), simulated seconds per wall
second (the baseline is real time: x1 is the experiment as it takes without --fast), and each
node's CPU time per sample over the whole run, its start-up (about 1 s each) included; a
second duration (``--short``) subtracts the start-up: its CPU per sample from the difference.

    .venv/bin/python bench/bench_experiment_fast.py                # 5 s, then 1 s, once
    .venv/bin/python bench/bench_experiment_fast.py --seconds 10 --repeat 2
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "test"))
import rosutil  # noqa: E402
from timing import cpu_seconds  # noqa: E402

RATE = 1000.0  # Hz, actuator_node's rate_hz (config/actuator.yaml)
NODES = ("actuator_node", "waveform_node", "recorder_node")


def _node_of(pid: int) -> str | None:
    try:
        words = Path(f"/proc/{pid}/cmdline").read_text().split("\0")
    except OSError:
        return None
    return next((w for w in words if w in NODES), None)


def run(seconds: float) -> dict:
    """One run: the run phase's wall seconds and each node's CPU seconds (the last reading
    of its /proc before it ended)."""
    with tempfile.TemporaryDirectory() as folder:
        command = [
            str(ROOT / ".venv" / "bin" / "pfh-experiment"),
            *("--fast", "--duration", str(seconds), "--output", folder, "--json"),
        ]
        process = subprocess.Popen(
            command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        marks: dict[str, float] = {}
        errors: list[str] = []

        def read() -> None:
            for line in process.stderr:
                errors.append(line)
                for mark in ("running", "done at"):
                    if f"pfh-experiment: {mark}" in line:
                        marks.setdefault(mark, time.perf_counter())

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        cpu: dict[str, float] = {}
        children = Path(f"/proc/{process.pid}/task/{process.pid}/children")
        while process.poll() is None:
            try:
                pids = [int(p) for p in children.read_text().split()]
            except OSError:
                pids = []
            for pid in pids:
                name = _node_of(pid)
                try:
                    if name:
                        cpu[name] = cpu_seconds(pid)
                except OSError:
                    pass
            time.sleep(0.05)
        process.stdout.read()
        reader.join()
    if process.returncode or len(marks) != 2:
        raise SystemExit("".join(errors[-20:]) or f"pfh-experiment: status {process.returncode}")
    return {"wall": marks["done at"] - marks["running"], "cpu": cpu}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="--duration of each run")
    parser.add_argument("--short", type=float, default=1.0, help="the start-up run's duration")
    parser.add_argument("--repeat", type=int, default=1, help="runs of --seconds")
    args = parser.parse_args()
    rosutil.isolate_ros_domain()
    load = os.getloadavg()[0]
    short = run(args.short)
    runs = [run(args.seconds) for _ in range(args.repeat)]
    samples = (args.seconds - args.short) * RATE
    print(
        f"pfh-experiment --fast --duration {args.seconds:g} (start-up from --duration "
        f"{args.short:g}); load average {load:.1f} at the start, {os.getloadavg()[0]:.1f} "
        "at the end"
    )
    print(
        f"{'run':>4} {'wall s':>7} {'vs real time':>12}  CPU ms per sample, start-up aside: "
        + " ".join(f"{n:>14}" for n in NODES)
    )
    for i, r in enumerate(runs, 1):
        per_sample = [(r["cpu"][n] - short["cpu"][n]) / samples * 1e3 for n in NODES]
        print(
            f"{i:>4} {r['wall']:7.2f} {'x%.3f' % (args.seconds / r['wall']):>12}  "
            + " " * 33
            + " ".join(f"{v:14.2f}" for v in per_sample)
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
