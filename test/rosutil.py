"""Helpers for tests that use DDS: an isolated ROS domain per test run, nodes started as
processes, and waiting on conditions instead of sleeping.

Isolation: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a ``ROS_DOMAIN_ID`` that no other
test run on this machine holds (a lock file per domain id, held for the whole run).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import queue
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

_LOCK_DIR = Path("/tmp/pfh_ros_test_domains")
_held_lock = None


def isolate_ros_domain() -> int:
    """Claim a free ROS_DOMAIN_ID (1..101) for this process and its children, set the
    environment for localhost-only discovery, and return the id."""
    global _held_lock
    if _held_lock is not None:
        return int(os.environ["ROS_DOMAIN_ID"])
    _LOCK_DIR.mkdir(exist_ok=True)
    start = os.getpid() % 101
    for i in range(101):
        domain = 1 + (start + i) % 101
        handle = open(_LOCK_DIR / f"{domain}.lock", "w")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        _held_lock = handle
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        return domain
    raise RuntimeError("no free ROS_DOMAIN_ID in 1..101")


def executable(name: str) -> str:
    """The console script ``name`` of the venv running the tests."""
    path = Path(sys.executable).parent / name
    if not path.exists():
        found = shutil.which(name)
        if found is None:
            raise FileNotFoundError(f"console script {name!r} is not installed")
        return found
    return str(path)


def start(command: list[str], **kwargs) -> subprocess.Popen:
    """Start a process in the isolated domain, capturing its output as text."""
    isolate_ros_domain()
    return subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ),
        **kwargs,
    )


def stop(
    process: subprocess.Popen, sig: int = signal.SIGINT, timeout: float = 30.0
) -> tuple[int, str, str]:
    """Send ``sig``, wait for the exit and return (status, stdout, stderr); kill on time-out
    (long enough for a loaded machine: the tests of launch's 5 s use :func:`wait_exit`)."""
    if process.poll() is None:
        process.send_signal(sig)
    try:
        out, err = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        out, err = process.communicate()
    return process.returncode, out, err


def wait_for(
    condition: Callable[[], object],
    timeout: float,
    spin: Callable[[], None] | None = None,
    what: str = "condition",
) -> object:
    """Poll ``condition`` (spinning ``spin`` between polls) until it is truthy; fail on
    time-out."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        result = condition()
        if result:
            return result
        if spin is not None:
            spin()
        else:
            time.sleep(0.01)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


class Lines:
    """A text stream (a process's stderr) read line by line in a thread, so that a wait for a
    line has a time-out even when the process neither writes nor exits."""

    def __init__(self, stream):
        self.lines: list[str] = []
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._ended = False
        threading.Thread(target=self._read, args=(stream,), daemon=True).start()

    def _read(self, stream) -> None:
        for line in stream:
            self._queue.put(line)
        self._queue.put(None)

    def wait(self, predicate: Callable[[str], bool], timeout: float, what: str) -> str | None:
        """The first line to come that ``predicate`` accepts; None if the stream ends first;
        AssertionError naming ``what`` after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while not self._ended:
            try:
                line = self._queue.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError(
                    f"timed out after {timeout} s waiting for {what}:\n{self.text}"
                ) from None
            if line is None:
                self._ended = True
                break
            self.lines.append(line)
            if predicate(line):
                return line
        return None

    def rest(self, timeout: float) -> str:
        """Everything, once the stream has ended (within ``timeout`` s)."""
        self.wait(lambda _: False, timeout, "the end of the output")
        return self.text

    @property
    def text(self) -> str:
        return "".join(self.lines)


@contextlib.contextmanager
def spinning_node(name: str):
    """A node of the test in its own context and the isolated domain, spun by an executor in a
    thread for as long as the ``with`` lasts."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    isolate_ros_domain()
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node(name, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    thread = threading.Thread(target=_spin_past_destroyed, args=(executor,), daemon=True)
    thread.start()
    try:
        yield node
    finally:
        executor.shutdown()
        thread.join(timeout=10)  # the spinning thread must be gone before the node is destroyed
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def _spin_past_destroyed(executor) -> None:
    """``executor.spin()``, spun again after an ``InvalidHandle``. A test destroys its
    subscriptions from its own thread while this one builds a wait set from them, and rclpy's
    executor guards every entity against that but a waitable's ``add_to_wait_set`` (rclpy 7,
    executors.py ``_wait_for_ready_callbacks``): a subscription's QoS event handler destroyed
    in between raises there and ends ``spin``. The next wait set is built afresh without it."""
    from rclpy.exceptions import InvalidHandle

    while True:
        try:
            executor.spin()
            return
        except InvalidHandle:
            continue


#: One signal of a supervisor's burst: (delay in s after the previous one, signal, True to send
#: it to the whole process group as a terminal does, False to the process alone as launch does).
Burst = list[tuple[float, int, bool]]


def deliver(process: subprocess.Popen, burst: Burst) -> None:
    """Send a burst of signals to ``process`` (started with ``start_new_session=True``, so that
    its process group is its own). A process that has exited but is not yet waited for still
    takes them, harmlessly."""
    for delay, sig, group in burst:
        if delay:
            time.sleep(delay)
        if group:
            os.killpg(process.pid, sig)
        else:
            os.kill(process.pid, sig)


def wait_exit(process: subprocess.Popen, timeout: float) -> tuple[int, str, str]:
    """Wait up to ``timeout`` s for the exit and return (status, stdout, stderr); past it the
    process group is SIGKILLed, as a supervisor ends it, and the status is -9."""
    try:
        out, err = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        out, err = process.communicate()
    return process.returncode, out, err


def recorder_parameters_pending(node, recorder: str = "recorder_node") -> list[str]:
    """A subscription of ``node`` to /diagnostics that collects the recorder's
    ``parameters_pending`` values as they come (the nodes whose parameters it still awaits;
    the last one empty: it has them all; see :func:`wait_for_recorder_parameters`)."""
    from diagnostic_msgs.msg import DiagnosticArray

    values: list[str] = []

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith(f"{recorder}: recorder"):
                values.extend(kv.value for kv in status.values if kv.key == "parameters_pending")

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)
    return values


def wait_for_recorder_parameters(pending: list[str], spin: Callable[[], None]) -> None:
    """Until the latest of ``pending`` (:func:`recorder_parameters_pending`) is empty, the
    recorder having stored the nodes' parameters: a run shorter than the parameter requests'
    round trips would stop the nodes before they answered."""
    wait_for(
        lambda: pending and pending[-1] == "",
        60,
        spin,
        "the recorder to store the nodes' parameters",
    )
