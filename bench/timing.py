"""What the benchmarks share: CPU time of a process, percentiles, best-of timing and ratios.

A benchmark measures its subject and a baseline in the same run and prints their ratio
(:func:`ratio`): a single run on a shared machine is an order of magnitude, the ratio is the
figure to compare.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np


def cpu_seconds(pid: int) -> float:
    """User plus system CPU time of process ``pid`` so far, in seconds (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def percentile(values: Sequence[float], q: float) -> float:
    """The ``q`` th percentile of ``values``; NaN for none."""
    return float(np.percentile(values, q)) if len(values) else float("nan")


def best_of(repeat: int, fn: Callable[[], Any]) -> tuple[float, Any]:
    """The shortest wall-clock time of ``repeat`` calls of ``fn`` in seconds, and the last
    call's result."""
    best, result = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - start)
    return best, result


def ratio(value: float, baseline: float) -> str:
    """``value / baseline`` as printed by the benchmarks, e.g. ``x0.36``; ``x-`` when the
    baseline is zero."""
    return f"x{value / baseline:.2f}" if baseline else "x-"
