"""What the live view computes, without ROS: the URDF to serve, the frames of its links from
joint positions (as Foxglove FrameTransforms), the per-channel throttle, and whether a host
name stays on this machine.

foxglove_node (:mod:`pfh_ros.nodes.foxglove_node`) serves these to the Foxglove app. The stages
move by micrometres (the stack's 20 µm) up to centimetres (the piston's 10 mm); a scale per
joint multiplies the motion shown, never the published positions.
"""

from __future__ import annotations

import ipaddress
import math
import xml.etree.ElementTree as ElementTree
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from foxglove import messages

from pfh_ros.config import ConfigError, config_path

Vector = tuple[float, float, float]
Quaternion = tuple[float, float, float, float]  # x, y, z, w

#: The package's robot description (``urdf/``).
URDF = "pfh_actuator.urdf"
_MOVING = ("prismatic", "revolute", "continuous")
_KINDS = _MOVING + ("fixed", "floating", "planar")


class UrdfError(ValueError):
    """A robot description that cannot be used; the message names what is wrong."""


@dataclass(frozen=True)
class Joint:
    """One URDF joint: its kind, the links it joins, its origin (m, rad) and its axis."""

    name: str
    kind: str
    parent: str
    child: str
    xyz: Vector
    rpy: Vector
    axis: Vector


@dataclass(frozen=True)
class Frame:
    """A child link's pose in its parent's frame: translation (m) and rotation."""

    parent: str
    child: str
    translation: Vector
    rotation: Quaternion


def _vector(element: ElementTree.Element | None, attribute: str, default: Vector) -> Vector:
    if element is None or attribute not in element.attrib:
        return default
    try:
        values = tuple(float(v) for v in element.attrib[attribute].split())
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise UrdfError(f"{attribute}={element.attrib[attribute]!r} is not three numbers")
    return values  # type: ignore[return-value]


def parse_joints(text: str) -> list[Joint]:
    """The joints of a URDF document, in file order; a malformed document is a UrdfError."""
    try:
        robot = ElementTree.fromstring(text)
    except ElementTree.ParseError as exc:
        raise UrdfError(f"not XML: {exc}") from None
    if robot.tag != "robot":
        raise UrdfError(f"the root element is <{robot.tag}>, not <robot>")
    links = {link.get("name") for link in robot.findall("link")}
    joints = []
    for element in robot.findall("joint"):
        name, kind = element.get("name", ""), element.get("type", "")
        if kind not in _KINDS:
            raise UrdfError(f"joint {name!r}: type {kind!r} is not a URDF joint type")
        parent, child = element.find("parent"), element.find("child")
        if parent is None or child is None:
            raise UrdfError(f"joint {name!r}: needs a <parent> and a <child>")
        ends = parent.get("link", ""), child.get("link", "")
        for end in ends:
            if end not in links:
                raise UrdfError(f"joint {name!r}: link {end!r} is not defined")
        origin = element.find("origin")
        axis = _vector(element.find("axis"), "xyz", (1.0, 0.0, 0.0))
        norm = math.sqrt(sum(a * a for a in axis))
        if kind in _MOVING and norm == 0.0:
            raise UrdfError(f"joint {name!r}: the axis is zero")
        joints.append(
            Joint(
                name=name,
                kind=kind,
                parent=ends[0],
                child=ends[1],
                xyz=_vector(origin, "xyz", (0.0, 0.0, 0.0)),
                rpy=_vector(origin, "rpy", (0.0, 0.0, 0.0)),
                axis=tuple(a / norm for a in axis) if norm else axis,  # type: ignore[arg-type]
            )
        )
    return joints


def quaternion_from_rpy(roll: float, pitch: float, yaw: float) -> Quaternion:
    """URDF's fixed-axis roll, pitch, yaw (about x, then y, then z; rad) as a quaternion."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def _multiply(a: Quaternion, b: Quaternion) -> Quaternion:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def _rotate(q: Quaternion, v: Vector) -> Vector:
    x, y, z, _ = _multiply(_multiply(q, (*v, 0.0)), (-q[0], -q[1], -q[2], q[3]))
    return (x, y, z)


def frames(
    joints: list[Joint], positions: Mapping[str, float], scales: Mapping[str, float]
) -> list[Frame]:
    """The pose of every joint's child link in its parent's frame.

    A prismatic joint moves its child by ``scale * position`` (m) along its axis, a revolute or
    continuous one turns it by ``scale * position`` (rad) about it, the axis taken in the frame
    of the joint's origin as URDF defines it. A joint missing from ``positions`` stays at 0;
    one missing from ``scales`` is shown at scale 1.
    """
    result = []
    for joint in joints:
        rotation = quaternion_from_rpy(*joint.rpy)
        translation = joint.xyz
        if joint.kind in _MOVING:
            q = positions.get(joint.name, 0.0) * scales.get(joint.name, 1.0)
            if joint.kind == "prismatic":
                step = _rotate(rotation, tuple(a * q for a in joint.axis))  # type: ignore[arg-type]
                translation = tuple(o + s for o, s in zip(joint.xyz, step, strict=True))  # type: ignore[assignment]
            else:
                s = math.sin(q / 2)
                turn = (joint.axis[0] * s, joint.axis[1] * s, joint.axis[2] * s, math.cos(q / 2))
                rotation = _multiply(rotation, turn)
        result.append(Frame(joint.parent, joint.child, translation, rotation))
    return result


def frame_transforms(links: Sequence[Frame], stamp_ns: int) -> messages.FrameTransforms:
    """The frames as the Foxglove message the 3D panel reads, stamped ``stamp_ns``."""
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    return messages.FrameTransforms(
        transforms=[
            messages.FrameTransform(
                timestamp=messages.Timestamp(sec, nsec),
                parent_frame_id=f.parent,
                child_frame_id=f.child,
                translation=messages.Vector3(
                    x=f.translation[0], y=f.translation[1], z=f.translation[2]
                ),
                rotation=messages.Quaternion(
                    x=f.rotation[0], y=f.rotation[1], z=f.rotation[2], w=f.rotation[3]
                ),
            )
            for f in links
        ]
    )


def description_path(file_name: str) -> Path:
    """The URDF to serve: ``file_name``, or the package's when it is empty."""
    if not file_name:
        return config_path(URDF, kind="urdf")
    path = Path(file_name).expanduser()
    if not path.is_file():
        raise ConfigError("robot_description_file", f"{file_name!r}: no such file")
    return path


class RateLimiter:
    """Lets through at most ``max_rate_hz`` messages per second (0: every message), judged on
    the messages' own timestamps (ns): a message passes if at least one period has gone by
    since the last one that passed."""

    def __init__(self, max_rate_hz: float):
        self._period_ns = round(1e9 / max_rate_hz) if max_rate_hz > 0 else 0
        self._last_ns: int | None = None

    def allow(self, stamp_ns: int) -> bool:
        """Whether the message stamped ``stamp_ns`` passes; a passing message resets the clock."""
        if self._period_ns == 0:
            return True
        if self._last_ns is not None and 0 <= stamp_ns - self._last_ns < self._period_ns:
            return False
        self._last_ns = stamp_ns
        return True


def is_loopback(host: str) -> bool:
    """Whether a server bound to ``host`` is reachable from this machine only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
