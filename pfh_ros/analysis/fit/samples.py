"""A recording on the model's time grid: what the fit compares the model with."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pfh_ros.analysis.fit.settings import FitError, FitSettings
from pfh_ros.analysis.recording import FLOAT64, Recording, read_recording
from pfh_ros.bag import BagReader
from pfh_ros.model.names import STAGES


@dataclass
class Samples:
    """A recording on the model's time grid: the voltage at every step of ``dt`` (held between
    samples), and where each displacement sample falls on it.

    :ivar voltage: V, shape ``(M,)``, the grid from the first sample to the last.
    :ivar index: grid step of each displacement sample, shape ``(N,)``.
    :ivar measured: m, shape ``(N, S)``, one column per measured stage.
    """

    voltage: np.ndarray
    index: np.ndarray
    measured: np.ndarray
    stages: tuple[str, ...]
    dt: float
    source: str

    @property
    def stroke(self) -> np.ndarray:
        """Peak-to-peak of each measured stage (m)."""
        return np.ptp(self.measured, axis=0)

    @property
    def columns(self) -> list[int]:
        """The measured stages' columns in :data:`~pfh_ros.model.names.STAGES` order."""
        return [STAGES.index(s) for s in self.stages]


def load_samples(
    path: str | Path,
    displacements_topic: str,
    voltage_topics: Sequence[str],
    stages: Sequence[str] | None,
    settings: FitSettings,
) -> Samples:
    """The recording of the bag at ``path`` on the model's grid (see :func:`samples_from`).

    ``stages`` None: every stage of the JointState, or ``float64_stage`` for a Float64 topic.

    :raises BagError: what :func:`~pfh_ros.analysis.recording.read_recording` raises.
    :raises FitError: what :func:`samples_from` raises.
    """
    if stages is None:
        with BagReader(path) as reader:
            info = reader.topics.get(displacements_topic)
        if info is not None and info.type == FLOAT64:
            stages = (settings.float64_stage,)
    recording = read_recording(path, displacements_topic, voltage_topics, stages, "nearest")
    return samples_from(recording, settings, str(path))


def samples_from(recording: Recording, settings: FitSettings, source: str = "") -> Samples:
    """Put ``recording`` on a uniform grid at its median sample interval; the voltage of a
    sample acts over the step that ends at it, and over a gap of missing samples before it.

    :raises FitError: too few samples, a constant voltage, irregular sampling.
    """
    t, source = recording.time, source or recording.source
    n = t.size
    if n < settings.min_samples:
        raise FitError(
            f"{source}: {n} displacement samples; at least {settings.min_samples} are needed"
        )
    for what, values in (("voltage", recording.voltage), ("displacement", recording.positions)):
        bad = np.nonzero(~np.isfinite(values))[0]
        if bad.size:
            raise FitError(
                f"{source}: {bad.size} {what} samples are not finite numbers (the first, "
                f"{values.flat[np.flatnonzero(~np.isfinite(values))[0]]}, at "
                f"{t[bad[0]]:.6g} s): they cannot be fitted"
            )
    still = [st for st, pp in zip(recording.stages, np.ptp(recording.positions, axis=0),
                                  strict=True) if not pp > 0.0]  # fmt: skip
    if still:
        raise FitError(
            f"{source}: the displacement of {', '.join(still)} does not change (constant at "
            f"{recording.positions[0, recording.stages.index(still[0])]:.6g} m): a sensor that "
            "is not connected cannot be fitted"
        )
    span = float(np.ptp(recording.voltage))
    if span < settings.min_voltage_span:
        raise FitError(
            f"{source}: the voltage spans {span:.3g} V; a drive of at least "
            f"{settings.min_voltage_span:g} V peak to peak is needed to see the model"
        )
    steps = np.diff(t)
    dt = float(np.median(steps))
    if not dt > 0.0:
        raise FitError(f"{source}: the displacement samples have no time between them")
    position = (t - t[0]) / dt
    index = np.rint(position).astype(np.int64)
    off = np.abs(position - index)
    back = np.nonzero(np.diff(t) <= 0.0)[0]
    if back.size:
        k = int(back[0]) + 1
        step = t[k] - t[k - 1]
        raise FitError(
            f"{source}: sample {k} is stamped {step * 1e3:.4g} ms after the one before it "
            f"({step / dt:.3g} steps of {dt * 1e3:.4g} ms): the stamps must increase"
        )
    if off.max() > settings.sampling_tolerance or np.any(np.diff(index) < 1):
        worst = int(np.argmax(off))
        raise FitError(
            f"{source}: sample {worst} lies {off[worst]:.2f} steps off the {dt * 1e3:.4g} ms grid "
            f"(at most {settings.sampling_tolerance:g}): the sampling is irregular"
        )
    # Sample k's voltage acts over the step before it; across missing samples, the voltage of
    # the sample after the gap (as actuator_node steps a late wake-up: its command from the first).
    voltage = recording.voltage[np.searchsorted(index, np.arange(index[-1] + 1))]
    return Samples(voltage, index, recording.positions.copy(), recording.stages, dt, source)


def longest_hold(samples: Samples, tolerance: float) -> float:
    """The longest time (s) the voltage stays within ``tolerance`` of a value."""
    v = samples.voltage
    best, start = 0, 0
    for k in range(1, v.size + 1):
        if k == v.size or abs(v[k] - v[start]) > tolerance:
            best = max(best, k - 1 - start)
            start = k
    return best * samples.dt
