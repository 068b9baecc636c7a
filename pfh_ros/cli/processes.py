"""The node processes a tool starts (pfh-experiment's): each under
:mod:`pfh_ros.cli.supervised`, all in one process group of their own, stopped with SIGINT in
reverse order of start, and whatever is left in the group killed on every exit path."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from pfh_ros.nodes import stopping


def node_command(
    module: str, params: list[Path], *overrides: str, remaps: Sequence[str] = ()
) -> list[str]:
    """The command that starts node ``module`` under :mod:`pfh_ros.cli.supervised` (which ends
    it when this process dies) with the parameter files, ``-p`` overrides and ``-r`` remaps."""
    command = [sys.executable, "-m", "pfh_ros.cli.supervised", str(os.getpid()), module]
    command.append("--ros-args")
    for path in params:
        command += ["--params-file", str(path)]
    for override in overrides:
        command += ["-p", override]
    for remap in remaps:
        command += ["-r", remap]
    return command


class Interrupted(Exception):
    """A signal asked pfh-experiment to stop (its name: ``reason``)."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def check_interrupted() -> None:
    """Raise :class:`Interrupted` once a signal has asked this process to stop."""
    if stopping.reason() is not None:
        raise Interrupted(stopping.reason())


class Nodes:
    """The experiment's node processes, in one process group of their own, stopped with SIGINT
    in reverse order of start; whatever is left in the group then is killed."""

    def __init__(self, stop_timeout: float):
        self.processes: list[tuple[str, subprocess.Popen]] = []
        self.stop_timeout = stop_timeout
        self.group = 0

    def start(self, name: str, command: list[str]) -> None:
        process = subprocess.Popen(command, stdin=subprocess.DEVNULL, process_group=self.group)
        self.group = self.group or process.pid
        self.processes.append((name, process))

    def failed(self) -> str | None:
        for name, process in self.processes:
            if process.poll() is not None:
                return f"{name} exited with status {process.returncode}"
        return None

    def stop(self, first: Sequence[str] = ()) -> dict[str, int]:
        """SIGINT to the nodes named in ``first``, then to the rest; each one's exit status."""
        order = [p for p in self.processes if p[0] in first] + [
            p for p in reversed(self.processes) if p[0] not in first
        ]
        status = {}
        for name, process in order:
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
            try:
                status[name] = process.wait(timeout=self.stop_timeout)
            except subprocess.TimeoutExpired:
                process.kill()
                status[name] = process.wait()
        if self.group:
            try:
                os.killpg(self.group, signal.SIGKILL)
            except ProcessLookupError:  # the group is empty: every node has exited
                pass
        return status

    def spin_until(self, executor: Any, done: Callable[[], bool], deadline: float) -> bool:
        """Spin ``executor`` until ``done()`` or the ``time.monotonic()`` deadline (then
        False); a node's exit (RuntimeError naming it) or a signal (:class:`Interrupted`)
        raises."""
        while not done():
            check_interrupted()
            failure = self.failed()
            if failure:
                raise RuntimeError(failure)
            if time.monotonic() > deadline:
                return False
            executor.spin_once(timeout_sec=0.05)
        return True
