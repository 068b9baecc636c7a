"""Sustained recording rate of recorder_node, against a baseline, in one run.

A sender process publishes sensor_msgs/JointState (3 joints) at ``--rate`` for ``--duration``
seconds; a recorder process records it; then the recorder is stopped with SIGINT and its bag is
counted. Two recorders, one after the other, on the same machine and load:

- ``recorder_node`` (raw subscriptions drained by a thread, bytes straight into the bag);
- the baseline: a typed subscription on rclpy's SingleThreadedExecutor that deserialises each
  message and writes it with ``mcap_ros2``'s writer (which serialises it again).

Printed per recorder: sent, received (in the bag), lost, received / sent, CPU % of the
recorder process (user + system over the sending time), bag MB/s; then the ratios of
recorder_node to the baseline. Run: ``.venv/bin/python bench/bench_recorder.py``
(``--duration 30`` is the figure quoted in docs/benchmarks.md; a few seconds checks it works).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from timing import ratio

TOPIC = "/bench_joints"
VENV_BIN = Path(sys.executable).parent


def sender(rate: float, duration: float) -> None:
    """Publish JointState at ``rate`` to absolute deadlines; print the count sent as JSON."""
    import rclpy
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("bench_sender")
    publisher = node.create_publisher(JointState, TOPIC, QoSProfile(depth=1000))
    deadline = time.monotonic() + 60
    while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.5)
    message = JointState(name=["psa", "apa", "pha"], position=[1e-5, 6.39e-5, 5e-3])
    total = int(rate * duration)
    start = time.monotonic()
    for i in range(total):
        ahead = start + i / rate - time.monotonic()
        if ahead > 0:
            time.sleep(ahead)
        message.position[0] = float(i)
        publisher.publish(message)
    elapsed = time.monotonic() - start
    publisher.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
    print(json.dumps({"sent": total, "elapsed": elapsed}), flush=True)
    node.destroy_node()
    rclpy.shutdown()


def baseline(output: str) -> None:
    """The baseline recorder: typed callback, deserialised message re-encoded by mcap_ros2."""
    import rclpy
    from mcap_ros2.writer import Writer
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    from pfh_ros.bag import message_definition

    rclpy.init()
    node = rclpy.create_node("bench_baseline")
    stream = open(output, "wb")
    writer = Writer(stream)
    schema = writer.register_msgdef(
        "sensor_msgs/msg/JointState", message_definition("sensor_msgs/msg/JointState")[1]
    )

    def on_message(message):
        now = time.time_ns()
        writer.write_message(TOPIC, schema, message, now, now)

    node.create_subscription(JointState, TOPIC, on_message, QoSProfile(depth=1000))
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        writer.finish()
        stream.close()
        node.destroy_node()
        rclpy.try_shutdown()


def count_messages(path: Path) -> int:
    from mcap.reader import make_reader

    from pfh_ros.bag import BagReader

    if path.is_dir():
        with BagReader(path) as reader:
            return reader.info.message_count
    with open(path, "rb") as stream:
        return make_reader(stream).get_summary().statistics.message_count


def measure(name: str, command: list[str], bag: Path, rate: float, duration: float) -> dict:
    """Run a recorder and the sender; stop the recorder; return the figures."""
    recorder = subprocess.Popen(
        command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    sent = subprocess.run(
        [sys.executable, __file__, "sender", str(rate), str(duration)],
        capture_output=True,
        text=True,
        timeout=duration + 120,
    )
    if sent.returncode != 0:
        recorder.kill()
        raise SystemExit(f"sender failed: {sent.stderr}")
    result = json.loads(sent.stdout.strip().splitlines()[-1])
    time.sleep(0.5)
    recorder.send_signal(signal.SIGINT)
    _, status, usage = os.wait4(recorder.pid, 0)
    recorder.returncode = os.waitstatus_to_exitcode(status)
    err = recorder.stderr.read()
    if recorder.returncode != 0:
        raise SystemExit(f"{name} failed ({recorder.returncode}): {err}")
    received = count_messages(bag)
    size = sum(f.stat().st_size for f in bag.rglob("*")) if bag.is_dir() else bag.stat().st_size
    return {
        "name": name,
        "sent": result["sent"],
        "received": received,
        "lost": result["sent"] - received,
        "ratio": received / result["sent"],
        "cpu_percent": 100.0 * (usage.ru_utime + usage.ru_stime) / result["elapsed"],
        "mb_per_s": size / 1e6 / result["elapsed"],
        "elapsed_s": result["elapsed"],
    }


def per_message(run: dict) -> float:
    """CPU % of a recorder per message it received."""
    return run["cpu_percent"] / max(run["received"], 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rate", type=float, default=10000.0, help="messages/s sent")
    parser.add_argument("--duration", type=float, default=30.0, help="seconds of sending")
    args = parser.parse_args()
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 101))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    with tempfile.TemporaryDirectory() as folder:
        ours = measure(
            "recorder_node",
            [
                str(VENV_BIN / "recorder_node"),
                "--ros-args",
                "-p",
                f"output_folder:={folder}",
                "-p",
                "bag_name:=ours",
                "-p",
                f"topics:=['{TOPIC}']",
                "-p",
                "parameters_from:=['']",
                "-p",
                "parameters_timeout:=0.0",
            ],
            Path(folder) / "ours",
            args.rate,
            args.duration,
        )
        base = measure(
            "baseline (typed + mcap_ros2)",
            [sys.executable, __file__, "baseline", str(Path(folder) / "base.mcap")],
            Path(folder) / "base.mcap",
            args.rate,
            args.duration,
        )
    print(
        f"{'recorder':<30}{'sent':>9}{'received':>10}{'lost':>8}{'recv/sent':>11}"
        f"{'CPU %':>8}{'MB/s':>8}"
    )
    for r in (ours, base):
        print(
            f"{r['name']:<30}{r['sent']:>9}{r['received']:>10}{r['lost']:>8}"
            f"{r['ratio']:>11.4f}{r['cpu_percent']:>8.1f}{r['mb_per_s']:>8.3f}"
        )
    print(
        f"sent at {ours['sent'] / ours['elapsed_s']:.0f} messages/s for {args.duration:g} s; "
        f"recorder_node / baseline: received {ratio(ours['received'], base['received'])}, "
        "CPU per received message " + ratio(per_message(ours), per_message(base))
    )


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "sender":
        sender(float(sys.argv[2]), float(sys.argv[3]))
    elif len(sys.argv) > 1 and sys.argv[1] == "baseline":
        baseline(sys.argv[2])
    else:
        main()
