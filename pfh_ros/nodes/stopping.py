"""How a node process stops: the first SIGINT, SIGTERM or SIGHUP asks for one shutdown, and every
later one is ignored ("already stopping").

Supervisors deliver their signals in bursts: on Ctrl-C the terminal sends SIGINT to the whole
process group and ``ros2 launch`` then sends each node its own SIGINT a few milliseconds later
(SIGTERM after 5 s, SIGKILL after 5 s more); systemd and ``docker stop`` send SIGTERM and may
repeat it; a closed terminal or ssh session sends SIGHUP. rclpy's own handlers turn a SIGINT
into a KeyboardInterrupt wherever the main thread happens to be (inside ``destroy_node()`` for
the second one of a burst) and shut the context down under the node's threads.

Here the three signals are blocked in the main thread before anything else starts, so that
every thread started later (rclpy's, Fast DDS's, numpy's, the nodes' own) has them blocked
too, and one thread takes them with ``sigwait``: no Python signal handler interrupts the main
thread, ever. Before :func:`pfh_ros.nodes.common.run` is reached, while the node's module
imports rclpy, numpy and scipy (one to several seconds on a busy machine), nothing has started
and the first signal ends the process at once with status 0. From then on it is recorded and
wakes ``run``'s executor (which otherwise sleeps: no polling), the node's ``destroy_node()``
stops its threads and finishes its work while the context is still valid, and the status is 0.

A program that calls ``run`` itself (``pfh-bag play``) may have threads from before that do
not block the signals; a Python handler records what reaches them in the same way. Child
processes inherit the blocked signals: a node that starts one unblocks them in it
(``preexec_fn=lambda: signal.pthread_sigmask(signal.SIG_UNBLOCK, SIGNALS)``). This module
imports no rclpy. The interpreter's start and the rclpy wheels' re-exec come before any
pfh_ros code and keep Python's defaults (about 0.1 s after the exec).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from types import FrameType

#: The signals that ask for a shutdown.
SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
_reason: str | None = None
_deferred = False
_taker: threading.Thread | None = None
_wake: Callable[[], None] | None = None


def catch(deferred: bool) -> None:
    """Take SIGINT, SIGTERM and SIGHUP over, from the main thread (elsewhere: only ``deferred``
    is set). ``deferred`` False: the first one ends the process at once with status 0, for the
    time before anything has started; True (from then on): the first one is recorded for
    :func:`reason`. Later ones are ignored in either case."""
    global _deferred, _taker
    _deferred = _deferred or deferred
    if _taker is not None or threading.current_thread() is not threading.main_thread():
        return
    signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
    for number in SIGNALS:
        signal.signal(number, _on_signal)
    _taker = threading.Thread(target=_take_signals, name="signals", daemon=True)
    _taker.start()


def _take_signals() -> None:
    while True:
        _take(signal.sigwait(SIGNALS))


def _on_signal(signum: int, frame: FrameType | None) -> None:
    """For a thread that was started before :func:`catch` and so does not block the signals."""
    _take(signum)


def _take(signum: int) -> None:
    if _reason is None and not _deferred:
        os._exit(0)
    request(signal.Signals(signum).name)


def request(reason: str) -> None:
    """Ask for a shutdown from any thread (a node that has finished its work), as a signal
    does; the first reason is kept."""
    global _reason
    if _reason is not None:
        return
    _reason = reason
    wake = _wake
    if wake is not None:
        wake()


def when_requested(wake: Callable[[], None]) -> None:
    """Have ``wake`` called (in the thread that asks) when a shutdown is asked for, or now if
    one was already; it may be called twice."""
    global _wake
    _wake = wake
    if _reason is not None:
        wake()


def reason() -> str | None:
    """Why a shutdown was asked for (``"SIGINT"``, ``"SIGTERM"``, ``"SIGHUP"`` or the reason
    given to :func:`request`), or None while none was."""
    return _reason


def started_as_node(argv: list[str] | None = None, orig_argv: list[str] | None = None) -> bool:
    """True when this process was started to run one of the nodes: by its executable (the
    console script or the colcon-installed file that ``ros2 run`` and launch start, named like
    the node's module ``pfh_ros/nodes/<name>_node.py``) or by ``python -m
    pfh_ros.nodes.<name>_node``. A program that merely imports the nodes (a test, a tool)
    keeps its own signal handling."""
    argv = sys.argv if argv is None else argv
    orig_argv = sys.orig_argv if orig_argv is None else orig_argv
    if not argv:
        return False
    if argv[0] == "-m":
        module = _module_after_m(orig_argv[1:])
        prefix = __package__ + "."
        return module is not None and module.startswith(prefix) and _is_node(module[len(prefix) :])
    return _is_node(Path(argv[0]).name)


def _module_after_m(options: list[str]) -> str | None:
    for i, option in enumerate(options):
        if option == "-m":
            return options[i + 1] if i + 1 < len(options) else None
        if option.startswith("-m"):
            return option[2:]
    return None


def _is_node(name: str) -> bool:
    return name.endswith("_node") and Path(__file__).with_name(name + ".py").is_file()
