"""The quantities of the paper's Table 3 from sampled signals, and their printed forms.

``table3`` takes a voltage record and the per-stage displacement records (a simulation or a
recording alike) and returns the JSON-ready summary that ``pfh-sim --json`` prints.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from pfh_ros.model.names import STAGES


def peak_to_peak(x: np.ndarray) -> float:
    """The range of ``x``: max - min."""
    x = np.asarray(x, dtype=float)
    return float(np.max(x) - np.min(x))


def offset(x: np.ndarray) -> float:
    """The centre of the swing, (max + min) / 2: the paper's 'offset'."""
    x = np.asarray(x, dtype=float)
    return float(0.5 * (np.max(x) + np.min(x)))


def table3(voltage: np.ndarray, positions: np.ndarray) -> dict[str, Any]:
    """Table 3 of the paper for one record.

    ``voltage``: shape ``(N,)`` in V; ``positions``: shape ``(N, 3)`` in m, stages in the
    order of :data:`~pfh_ros.model.names.STAGES`. Per stage: peak to peak (m), offset (m),
    sensitivity (pp displacement per pp volt, m/V) and amplification (pp over the previous
    stage's pp; 1 for the PSA). A ratio of swings where either is zero (a constant drive) is None.
    """
    voltage = np.asarray(voltage, dtype=float)
    positions = np.asarray(positions, dtype=float)
    if (
        positions.ndim != 2
        or positions.shape[1] != len(STAGES)
        or positions.shape[0] != voltage.shape[0]
    ):
        raise ValueError(
            f"positions: expected shape ({voltage.shape[0]}, {len(STAGES)}), got {positions.shape}"
        )
    pp_v = _swing(voltage)
    stages: dict[str, dict[str, float | None]] = {}
    previous = None
    for name, column in zip(STAGES, positions.T, strict=True):
        pp = peak_to_peak(column)
        stages[name] = {
            "pp_m": pp,
            "offset_m": offset(column),
            "sensitivity_m_per_v": None if pp_v is None else pp / pp_v,
            "amplification": 1.0
            if name == STAGES[0]
            else (None if previous is None else pp / previous),
        }
        previous = _swing(column)
    return {
        "voltage": {"pp_v": peak_to_peak(voltage), "offset_v": offset(voltage)},
        "stages": stages,
    }


def _swing(x: np.ndarray) -> float | None:
    """The peak to peak of a record, or None where it is rounding noise (below 1e-9 of the
    record's magnitude): a constant record has no swing to divide by."""
    pp = peak_to_peak(x)
    return pp if pp > 1e-9 * float(np.max(np.abs(x))) else None


def hysteresis_width(voltage: np.ndarray, positions: np.ndarray, trim: float = 0.01) -> np.ndarray:
    """Loop width of one cycle of a periodic record: the largest difference between the
    falling and the rising branch at equal voltage, over the peak-to-peak displacement.

    ``voltage``: shape ``(N,)`` (V) covering one cycle; ``positions``: ``(N,)`` or ``(N, k)``
    (one width per column). ``trim``: the fraction of the voltage range left out at each end,
    where the branches meet. Returns an array of ``k`` widths.
    """
    v = np.asarray(voltage, dtype=float)
    x = np.asarray(positions, dtype=float).reshape(v.size, -1)
    rising = np.diff(v, append=v[-1]) > 0
    falling = np.diff(v, append=v[-1]) < 0
    if rising.sum() < 2 or falling.sum() < 2:
        raise ValueError("voltage: the record must rise and fall (one cycle of a periodic drive)")
    span = np.ptp(v)
    grid = np.linspace(v.min() + trim * span, v.max() - trim * span, 1001)
    widths = []
    for column in x.T:
        branches = []
        for mask in (rising, falling):
            order = np.argsort(v[mask])
            branches.append(np.interp(grid, v[mask][order], column[mask][order]))
        pp = np.ptp(column)
        widths.append(float(np.max(np.abs(branches[1] - branches[0])) / pp) if pp > 0 else 0.0)
    return np.array(widths)


#: How each stage is printed: (label, unit name, metres per unit).
DISPLAY_UNITS = {
    "psa": ("PSA", "um", 1e-6),
    "apa": ("APA", "um", 1e-6),
    "pha": ("PHA", "mm", 1e-3),
}


def format_table3(summary: Mapping[str, Any]) -> str:
    """A text table in the layout of the paper's Table 3."""
    v = summary["voltage"]
    lines = [
        f"drive: {v['pp_v']:.2f} Vpp, offset {v['offset_v']:.2f} V",
        f"{'stage':<6}{'displacement':>16}{'offset':>16}{'sensitivity':>16}{'amplification':>15}",
    ]
    for name, row in summary["stages"].items():
        label, unit, scale = DISPLAY_UNITS[name]
        sensitivity, amplification = row["sensitivity_m_per_v"], row["amplification"]
        lines.append(
            f"{label:<6}{row['pp_m'] / scale:>11.4f} {unit} pp"
            f"{row['offset_m'] / scale:>11.4f} {unit}"
            + (f"{sensitivity * 1e6:>11.4f} um/V" if sensitivity is not None else f"{'n/a':>16}")
            + (f"{amplification:>15.3f}" if amplification is not None else f"{'n/a':>15}")
        )
    if "loop_width" in summary:
        lines.append(
            "loop width (last cycle, of the pp stroke): "
            + ", ".join(
                f"{DISPLAY_UNITS[name][0]} {width:.2%}"
                for name, width in summary["loop_width"].items()
            )
        )
    if summary.get("effects"):
        lines.append("non-ideal effects: " + ", ".join(summary["effects"]))
    return "\n".join(lines)
