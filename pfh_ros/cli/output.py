"""What every tool does with its standard output: a reader that goes away is not an error.

``pfh-bag info BAG | head`` closes the pipe before the tool has written everything; Python
then raises BrokenPipeError at the next write (or at the final flush). :func:`closed_stdout_ok`
wraps a tool's ``main`` so that this ends the tool quietly with status 0, as the reader asked
for no more.
"""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable, Sequence

Main = Callable[[Sequence[str] | None], int]


def closed_stdout_ok(main: Main) -> Main:
    """``main`` with a closed standard output (BrokenPipeError) ending it with status 0."""

    @functools.wraps(main)
    def wrapper(argv: Sequence[str] | None = None) -> int:
        try:
            status = main(argv)
            sys.stdout.flush()
        except BrokenPipeError:
            # The interpreter flushes stdout again at exit: point it at /dev/null first.
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            return 0
        return status

    return wrapper
