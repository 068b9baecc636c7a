"""How well the servo tracked its reference: RMS and largest error, in metres and as a
percentage of the commanded range (the reference's peak to peak), offline or from a bag that
holds actuator_node's ``servo_reference`` beside ``stage_displacements``.

The reference and the stage positions of a bag are joined on their header stamps: the device
stamps both of a sample with the same instant.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pfh_ros.bag import BagError, BagReader
from pfh_ros.model.names import STAGES

JOINT_STATE = "sensor_msgs/msg/JointState"


def tracking(reference: np.ndarray, position: np.ndarray) -> dict[str, Any]:
    """RMS and largest |reference - position| (m) and as % of the reference's range."""
    reference = np.asarray(reference, dtype=float)
    error = reference - np.asarray(position, dtype=float)
    span = float(np.ptp(reference))
    rms = float(np.sqrt(np.mean(error**2)))
    largest = float(np.max(np.abs(error)))
    return {
        "samples": int(error.size),
        "range_m": span,
        "rms_error_m": rms,
        "max_error_m": largest,
        "rms_error_percent": 100.0 * rms / span if span > 0 else None,
        "max_error_percent": 100.0 * largest / span if span > 0 else None,
    }


def format_tracking(report: dict[str, Any], label: str = "") -> str:
    """The report as one line of text."""
    head = f"tracking{f' ({label})' if label else ''}: "
    rms_um, max_um = report["rms_error_m"] * 1e6, report["max_error_m"] * 1e6
    text = f"{head}RMS {rms_um:.3f} um, largest {max_um:.3f} um"
    if report["rms_error_percent"] is not None:
        text += (
            f" ({report['rms_error_percent']:.3f} % and {report['max_error_percent']:.3f} % of "
            f"the {report['range_m'] * 1e3:.4g} mm range)"
        )
    return text + f", {report['samples']} samples"


class Tracked:
    """A bag's reference and servoed stage position on the shared stamps.

    :ivar time: s since the first shared sample; :ivar reference:, :ivar position: m.
    """

    def __init__(self, time: np.ndarray, reference: np.ndarray, position: np.ndarray, joint: str):
        self.time, self.reference, self.position, self.joint = time, reference, position, joint

    @property
    def error(self) -> np.ndarray:
        return self.reference - self.position


def _first_target(wanted: np.ndarray) -> int:
    """Where the tracking begins: the recording may begin before the first target, the
    reference then holding the position the servo started from, for two samples or more, or
    for one sample left by a step (a jump of ten times the next change or more) to the first
    target. The tracking begins with the first move; else with the first sample."""
    moved = np.flatnonzero(wanted != wanted[0])
    if not moved.size:
        return 0
    first = int(moved[0])
    if first > 1:
        return first
    steps = np.abs(np.diff(wanted[:3]))
    return 1 if steps.size == 2 and steps[0] > 10 * steps[1] else 0


def read_tracking(
    path: str | Path, reference_topic: str, displacements_topic: str
) -> Tracked | None:
    """The tracking signals of the bag at ``path``, from the reference's first move on where
    it began held (a recording that began before the first target); None when it has no
    ``reference_topic``.

    :raises BagError: for a reference of another type or joint, or no shared stamps."""
    with BagReader(path) as reader:
        if reference_topic not in reader.topics:
            return None
        reader.require(reference_topic, JOINT_STATE)
        reader.require(displacements_topic, JOINT_STATE)
        reference: dict[int, float] = {}
        position: dict[int, tuple[list[str], list[float]]] = {}
        joint = None
        for message, value in reader.decoded([reference_topic, displacements_topic]):
            stamp = value.header.stamp.sec * 1_000_000_000 + value.header.stamp.nanosec
            if message.topic == reference_topic:
                if len(value.name) != 1 or len(value.position) != 1:
                    raise BagError(
                        f"{path}: {reference_topic} at log_time {message.log_time}: expected "
                        "one joint with one position"
                    )
                joint = value.name[0]
                reference[stamp] = value.position[0]
            else:
                position[stamp] = (list(value.name), list(value.position))
    shared = sorted(set(reference) & set(position))
    if len(shared) < 2:
        raise BagError(
            f"{path}: {reference_topic} and {displacements_topic} share {len(shared)} stamps; "
            "at least 2 are needed"
        )
    stage = next((s for s in STAGES if joint.endswith(s)), None)
    names = position[shared[0]][0]
    name = joint if joint in names else stage
    if name not in names:
        raise BagError(f"{path}: {displacements_topic} has no joint {joint!r}")
    i = names.index(name)
    wanted = np.array([reference[s] for s in shared])
    first = _first_target(wanted)
    shared = shared[first:]
    stamps = np.asarray(shared, dtype=np.int64)
    return Tracked(
        (stamps - stamps[0]) * 1e-9,
        wanted[first:],
        np.array([position[s][1][i] for s in shared]),
        joint,
    )
