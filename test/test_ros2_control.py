"""What topic_based_ros2_control's TopicBasedSystem::write sends, built from a URDF as write()
builds it, read by the device's rule (pfh_ros.ros2_control.servo_target): the installed URDF's
message and those of URDFs with other command interfaces."""

from pathlib import Path
from xml.etree import ElementTree

import pytest

from pfh_ros.ros2_control import servo_target
from pfh_ros.urdf import default_urdf

URDF = Path(__file__).resolve().parent.parent / "urdf" / "pfh_actuator.urdf"
JOINTS = ("psa", "apa", "pha")


def write_message(urdf: str, commands: dict[str, float]) -> dict[str, list]:
    """The JointState TopicBasedSystem::write publishes (PickNikRobotics/topic_based_ros2_control
    src/topic_based_system.cpp 279-305, release 0.3.0): every joint of the <ros2_control> block
    in ``name``, in the block's order (info_.joints, from the URDF by ros2_control's
    component_parser); for each joint, per command interface in its order, its command
    appended to ``position``, ``velocity`` or ``effort``. ``commands`` are the controllers'
    commands by joint (joint_commands_ starts at 0.0, lines 72-78)."""
    block = ElementTree.fromstring(urdf).find("ros2_control")
    message = {"name": [], "position": [], "velocity": [], "effort": []}
    for joint in block.findall("joint"):
        message["name"].append(joint.get("name"))
        for interface in joint.findall("command_interface"):
            if interface.get("name") in ("position", "velocity", "effort"):
                message[interface.get("name")].append(commands.get(joint.get("name"), 0.0))
    return message


def with_interfaces(interfaces: dict[str, list[str]]) -> str:
    """The installed URDF with the command interfaces ``interfaces`` by joint instead."""
    root = ElementTree.fromstring(default_urdf())
    for joint in root.find("ros2_control").findall("joint"):
        for old in joint.findall("command_interface"):
            joint.remove(old)
        for k, name in enumerate(interfaces.get(joint.get("name"), [])):
            element = ElementTree.Element("command_interface", name=name)
            joint.insert(k, element)
    return ElementTree.tostring(root, encoding="unicode")


def take(message, joint="pha"):
    return servo_target(message["name"], message["position"], joint, JOINTS)


def test_the_installed_urdf_gives_three_names_and_one_position_which_is_taken():
    message = write_message(URDF.read_text(), {"pha": 4.2e-3})
    assert message == {
        "name": ["psa", "apa", "pha"],
        "position": [4.2e-3],
        "velocity": [],
        "effort": [],
    }
    assert take(message) == 4.2e-3


@pytest.mark.parametrize(
    "interfaces, joint",
    [
        ({"psa": ["position"], "apa": ["position"], "pha": ["position"]}, "pha"),
        ({"psa": ["position"], "apa": ["position"], "pha": ["position"]}, "apa"),
        ({"pha": ["position", "velocity"]}, "pha"),
        ({"psa": ["velocity"], "pha": ["position"]}, "pha"),
        ({"apa": ["effort"], "pha": ["position"], "psa": ["velocity"]}, "pha"),
        ({"apa": ["position"]}, "apa"),
    ],
    ids=["all-position", "all-position-apa", "pha-pos-vel", "psa-vel", "mixed", "apa-only"],
)
def test_urdfs_with_other_command_interfaces_give_the_joints_command(interfaces, joint):
    message = write_message(with_interfaces(interfaces), {"psa": 1e-6, "apa": 2e-5, joint: 3e-3})
    assert take(message, joint) == 3e-3


@pytest.mark.parametrize(
    "interfaces, words",
    [
        ({"pha": ["velocity"]}, "no position"),
        ({"psa": ["position"], "pha": ["position"]}, "2 positions for 3 names"),
    ],
)
def test_messages_the_device_cannot_read_are_refused_with_the_reason(interfaces, words):
    message = write_message(with_interfaces(interfaces), {"pha": 3e-3})
    reason = take(message)
    assert isinstance(reason, str) and words in reason


def test_names_the_device_lacks_and_a_missing_joint_are_refused():
    assert "not joints of this device" in servo_target(["pha", "elbow"], [1.0, 2.0], "pha", JOINTS)
    assert "does not name 'pha'" in servo_target(["psa"], [1e-6], "pha", JOINTS)
