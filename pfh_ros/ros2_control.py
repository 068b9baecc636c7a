"""What topic_based_ros2_control sends, read as the device takes it (pure, no rclpy).

``TopicBasedSystem::write`` (PickNikRobotics/topic_based_ros2_control,
``src/topic_based_system.cpp``) publishes a sensor_msgs/JointState with *every* joint of its
``<ros2_control>`` block in ``name``, in the block's order, and in ``position`` (``velocity``,
``effort``) one value for each joint that has a position (velocity, effort) command interface,
in the same order. So with the installed URDF (a position command interface on the servoed joint
only) the message is three names and one position, and a standard JointState (one position per
name) comes from a URDF that gives every joint one. :func:`servo_target` reads the servoed
joint's position from either.
"""

from __future__ import annotations

from collections.abc import Sequence


def servo_target(
    names: Sequence[str], positions: Sequence[float], joint: str, known: Sequence[str]
) -> float | str:
    """The position ``joint`` is commanded to, or the reason the message is refused.

    ``known`` are the device's joint names. Taken: one position per name (the joint's), or a
    single position with the joint among the names (TopicBasedSystem's message when the joint
    is the only one with a position command interface, the installed URDF's case). Refused:
    a name the device does not have, the joint missing, no position (the joint has only other
    command interfaces), or several positions for more names (several joints with a position
    command interface: which is the joint's cannot be told).
    """
    unknown = [n for n in names if n not in known]
    if unknown:
        return f"names {unknown} are not joints of this device ({', '.join(known)})"
    if joint not in names:
        return f"it does not name {joint!r}, the servoed joint"
    if len(positions) == len(names):
        return float(positions[list(names).index(joint)])
    if len(positions) == 1:
        return float(positions[0])
    if not positions:
        return (
            f"no position: give {joint!r} a position command interface in the URDF (this "
            "device takes positions only)"
        )
    return (
        f"{len(positions)} positions for {len(names)} names: topic_based_ros2_control sends "
        "one per joint with a position command interface; give only "
        f"{joint!r} one in the URDF"
    )
