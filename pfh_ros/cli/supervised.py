"""``python -m pfh_ros.cli.supervised PARENT NODE [ARGS...]``: run the node ``NODE`` (a module
of :mod:`pfh_ros.nodes`, e.g. ``recorder_node``) as its console script would, in a process
that ends when its parent, the process ``PARENT``, does. This is how pfh-experiment starts its
nodes, so that none outlives it, whatever ends it (SIGKILL included).

Where Linux's ``prctl(PR_SET_PDEATHSIG)`` is available, the node is sent SIGTERM when its parent
exits (it then stops as on any SIGTERM: the recorder finishes its bag); if the parent is gone
already when this starts, nothing runs. The signals that the parent blocks (see
:mod:`pfh_ros.nodes.stopping`) are unblocked first, as a node expects them.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import importlib
import os
import signal
import sys

#: prctl's option number for the parent-death signal (linux/prctl.h).
PR_SET_PDEATHSIG = 1


def die_with_parent(parent: int, sig: int = signal.SIGTERM) -> bool:
    """Have ``sig`` sent to this process when its parent exits; False where the system has no
    prctl. Exits at once if the parent, ``parent``, is already gone."""
    available = False
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        available = libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    if os.getppid() != parent:  # the parent died before the signal was set: nobody to serve
        raise SystemExit(0)
    return available


def main(argv: list[str] | None = None) -> int:
    """Entry point: ``argv`` as :data:`sys.argv` (default: it)."""
    argv = sys.argv if argv is None else argv
    parent, node, rest = int(argv[1]), argv[2], argv[3:]
    signal.pthread_sigmask(signal.SIG_UNBLOCK, (signal.SIGINT, signal.SIGTERM, signal.SIGHUP))
    die_with_parent(parent)
    # the node's name as the program's, so that pfh_ros.nodes takes the signals from its import on
    sys.argv = [node, *rest]
    module = importlib.import_module(f"pfh_ros.nodes.{node}")
    return module.main(sys.argv)


if __name__ == "__main__":
    sys.exit(main())
