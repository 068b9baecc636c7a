"""The signals of a recorded experiment and what they show: the paper's Table 3, and Fig. 3
when the drive amplitude changes over the recording (an amplitude sweep).

Reads a bag folder of recorder_node (or any rosbag2 MCAP bag, or a bare ``.mcap`` file): the
stage displacements (sensor_msgs/JointState, joints psa/apa/pha, position in m) and the voltage
at the stack (std_msgs/Float64, V). The voltage is interpolated at the displacement samples'
publish times, and :func:`pfh_ros.analysis.summary.table3` gives the same summary as
``pfh-sim``. An amplitude sweep adds ``sweep``: per drive period the peak-to-peak voltage and
displacements, and per stage a linear fit (sensitivity, intercept, R²). A bag with the servo's
reference adds ``tracking`` (:mod:`pfh_ros.analysis.tracking`).

Defaults (topics, sweep detection) live in ``config/analyze.yaml``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from scipy import stats

from pfh_ros.analysis.summary import peak_to_peak, table3
from pfh_ros.analysis.tracking import Tracked, read_tracking, tracking
from pfh_ros.bag import BagError, BagReader
from pfh_ros.model.names import STAGES
from pfh_ros.settings import Settings, param

JOINT_STATE = "sensor_msgs/msg/JointState"
FLOAT64 = "std_msgs/msg/Float64"


@dataclass(frozen=True)
class AnalyzeSettings(Settings):
    """Which topics of a recording hold the experiment, and how a sweep is recognised
    (``config/analyze.yaml``)."""

    FILE: ClassVar[str] = "analyze.yaml"

    displacements_topic: str = param("the stages' displacements (JointState)")
    voltage_topics: tuple[str, ...] = param(
        "the drive voltage at the stack (Float64), the first present in the bag used", min_length=1
    )
    servo_reference_topic: str = param(
        "the servo's reference (JointState); when the bag has it, the tracking is reported"
    )
    sweep_min_span: float = param(
        "smallest span of the drive's pp voltage, as a fraction of its largest value, for a sweep",
        minimum=0.0,
        maximum=1.0,
    )
    sweep_min_levels: int = param("fewest distinct drive levels for a sweep", minimum=2)
    sweep_level_tolerance: float = param(
        "relative difference below which two periods have the same drive level",
        minimum=0.0,
        exclusive_minimum=True,
        maximum=1.0,
    )


#: The same by name (derived from :class:`AnalyzeSettings`).
ANALYZE_SPECS = AnalyzeSettings.specs()


class Recording:
    """The voltage and the stages' displacements of a bag, on the displacement samples.

    ``time`` is in seconds since the first displacement sample, shape ``(N,)``; ``voltage`` the
    voltage at the stack (V) at those samples, shape ``(N,)``; ``positions`` the displacements
    (m), shape ``(N, len(stages))``; ``stages`` the measured stages, in
    :data:`~pfh_ros.model.names.STAGES` order; ``source`` the topic the voltage came from.
    """

    def __init__(
        self,
        time: np.ndarray,
        voltage: np.ndarray,
        positions: np.ndarray,
        source: str,
        stages: Sequence[str] = STAGES,
    ):
        self.time = time
        self.voltage = voltage
        self.positions = positions
        self.source = source
        self.tracked: Tracked | None = None
        self.stages = tuple(stages)


#: How the voltage is taken at a displacement sample: ``interpolate`` linearly in publish
#: time; ``nearest``: the voltage message nearest in publish time, the samples' instants from
#: the JointState header stamps where they are set (the instant the sample stands for).
PAIRINGS = ("interpolate", "nearest")


def read_recording(
    path: str | Path,
    displacements_topic: str,
    voltage_topics: Sequence[str],
    stages: Sequence[str] | None = STAGES,
    pairing: str = "interpolate",
) -> Recording:
    """Read the experiment's signals from the bag at ``path``.

    The displacements are a JointState (``stages``: the joints required, None: whichever of
    psa/apa/pha it has) or a Float64 of one stage (``stages`` names it). A
    :class:`~pfh_ros.bag.errors.BagError` for an unreadable bag, a missing topic, another type on
    a topic, JointState messages without the joints asked for, or fewer than two samples.
    """
    if pairing not in PAIRINGS:
        raise ValueError(f"pairing: {pairing!r} is not one of {', '.join(PAIRINGS)}")
    with BagReader(path) as reader:
        if displacements_topic not in reader.topics:
            reader.require(displacements_topic, JOINT_STATE)
        kind = reader.require(displacements_topic, reader.topics[displacements_topic].type).type
        single = kind == FLOAT64
        if single and stages is None:
            raise BagError(
                f"{path}: {displacements_topic} is a Float64: name the one stage it measures "
                f"(one of {', '.join(STAGES)})"
            )
        single = single and len(stages) == 1
        if not single:
            reader.require(displacements_topic, JOINT_STATE)
        present = [t for t in voltage_topics if t in reader.topics]
        if not present:
            raise BagError(
                f"{path}: none of the voltage topics {', '.join(voltage_topics)} is in "
                f"the bag (it has {', '.join(sorted(reader.topics))})"
            )
        voltage_topic = present[0]
        reader.require(voltage_topic, FLOAT64)
        v_time, v_value, p_time, p_value = [], [], [], []
        names, index = None, None
        chosen = tuple(stages) if stages is not None else None
        for message, value in reader.decoded([displacements_topic, voltage_topic]):
            if message.topic == voltage_topic:
                v_time.append(message.publish_time)
                v_value.append(value.data)
                continue
            if single:
                p_time.append(message.publish_time)
                p_value.append([value.data])
                continue
            if list(value.name) != names:
                names = list(value.name)
                if stages is None and chosen is None:
                    chosen = tuple(s for s in STAGES if s in names)
                missing = [s for s in (chosen or STAGES) if s not in names]
                if missing or not chosen:
                    raise BagError(
                        f"{path}: {displacements_topic} at log_time {message.log_time} "
                        f"has joints {names}, not {', '.join(missing or STAGES)}"
                    )
                index = [names.index(s) for s in chosen]
            if len(value.position) != len(names):
                raise BagError(
                    f"{path}: {displacements_topic} at log_time {message.log_time} has "
                    f"{len(value.position)} positions for {len(names)} joints"
                )
            stamp = value.header.stamp.sec * 10**9 + value.header.stamp.nanosec
            use_stamp = pairing == "nearest" and stamp > 0
            p_time.append((stamp if use_stamp else message.publish_time, message.publish_time))
            p_value.append([value.position[i] for i in index])
    for topic, times in ((displacements_topic, p_time), (voltage_topic, v_time)):
        if len(times) < 2:
            raise BagError(f"{path}: {topic} has {len(times)} messages; at least 2 are needed")
    if single:
        p_time = [(t, t) for t in p_time]
    instants = np.asarray([t[0] for t in p_time], dtype=np.int64)
    published = np.asarray([t[1] for t in p_time], dtype=np.int64)
    v_time = np.asarray(v_time, dtype=np.int64)
    order = np.argsort(v_time, kind="stable")
    v_time, v_value = v_time[order], np.asarray(v_value, dtype=float)[order]
    if pairing == "interpolate":
        voltage = np.interp(published, v_time, v_value)
    else:
        after = np.clip(np.searchsorted(v_time, published), 1, v_time.size - 1)
        nearer_before = (published - v_time[after - 1]) <= (v_time[after] - published)
        voltage = v_value[np.where(nearer_before, after - 1, after)]
    return Recording(
        (instants - instants[0]) * 1e-9,
        voltage,
        np.asarray(p_value, dtype=float),
        f"{displacements_topic} and {voltage_topic}",
        chosen if chosen is not None else STAGES,
    )


def _drive_period(time: np.ndarray, voltage: np.ndarray) -> float | None:
    """The period (s) of the strongest non-DC component of the voltage, or None if flat."""
    if len(time) < 8 or time[-1] <= 0:
        return None
    grid = np.linspace(0.0, time[-1], len(time))
    signal = np.interp(grid, time, voltage)
    spectrum = np.abs(np.fft.rfft(signal - signal.mean()))
    if spectrum[1:].max() <= 0:
        return None
    k = 1 + int(np.argmax(spectrum[1:]))
    return grid[-1] * len(grid) / (len(grid) - 1) / k


def amplitude_sweep(recording: Recording, settings: AnalyzeSettings) -> dict[str, Any] | None:
    """The Fig. 3 data of a recording whose drive amplitude varies, or None if it does not.

    Points: per whole drive period, the pp voltage and each stage's pp displacement. Fit per
    stage: pp displacement = sensitivity * pp voltage + intercept, with R².
    """
    period = _drive_period(recording.time, recording.voltage)
    if period is None:
        return None
    edges = np.arange(0.0, recording.time[-1] + 1e-12, period)
    points = []
    for start, end in zip(edges[:-1], edges[1:], strict=True):
        inside = (recording.time >= start) & (recording.time < end)
        if inside.sum() < 4:
            continue
        points.append(
            (
                peak_to_peak(recording.voltage[inside]),
                [peak_to_peak(c) for c in recording.positions[inside].T],
            )
        )
    if len(points) < settings.sweep_min_levels:
        return None
    pp_v = np.array([p[0] for p in points])
    if pp_v.max() <= 0 or (pp_v.max() - pp_v.min()) < settings.sweep_min_span * pp_v.max():
        return None
    levels = []
    for value in np.sort(pp_v):
        if not levels or value > levels[-1] * (1.0 + settings.sweep_level_tolerance):
            levels.append(value)
    if len(levels) < settings.sweep_min_levels:
        return None
    fits = {}
    pp_x = np.array([p[1] for p in points])
    for j, name in enumerate(STAGES):
        fit = stats.linregress(pp_v, pp_x[:, j])
        fits[name] = {
            "sensitivity_m_per_v": float(fit.slope),
            "intercept_m": float(fit.intercept),
            "r_squared": float(fit.rvalue**2),
        }
    return {
        "period_s": float(period),
        "points": [
            {"pp_v": float(v), **{f"{s}_pp_m": float(x) for s, x in zip(STAGES, xs, strict=True)}}
            for v, xs in points
        ],
        "fit": fits,
    }


def analyze(path: str | Path, settings: AnalyzeSettings) -> tuple[dict[str, Any], Recording]:
    """Table 3 of the recording at ``path`` (and ``sweep`` when there is one)."""
    recording = read_recording(path, settings.displacements_topic, settings.voltage_topics)
    try:
        summary = table3(recording.voltage, recording.positions)
    except ValueError as exc:
        raise BagError(f"{path}: {exc}") from None
    sweep = amplitude_sweep(recording, settings)
    if sweep is not None:
        summary["sweep"] = sweep
    tracked = read_tracking(path, settings.servo_reference_topic, settings.displacements_topic)
    if tracked is not None:
        summary["tracking"] = {
            "joint": tracked.joint,
            **tracking(tracked.reference, tracked.position),
        }
        recording.tracked = tracked
    return summary, recording


def format_sweep(sweep: dict[str, Any]) -> str:
    """The sweep's fits as text."""
    lines = [f"amplitude sweep: {len(sweep['points'])} periods of {sweep['period_s']:.4g} s"]
    for name, fit in sweep["fit"].items():
        lines.append(
            f"{name.upper():<6}sensitivity {fit['sensitivity_m_per_v'] * 1e6:.4f} um/V, "
            f"intercept {fit['intercept_m'] * 1e6:.4f} um, R^2 {fit['r_squared']:.6f}"
        )
    return "\n".join(lines)
