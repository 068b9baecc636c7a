"""actuator_node's robot description, as robot_state_publisher offers it (std_msgs/String on
robot_description, reliable, transient local, depth 1: a subscriber that comes late still gets
it): the installed urdf/pfh_actuator.urdf for the defaults, and, remapped and namespaced, a
ros2_control block that names the topics the node really uses."""

import signal

import pytest
import rosutil
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosutil import deliver, wait_exit
from std_msgs.msg import String
from support import REPO

pytestmark = pytest.mark.ros

CTRL_C = [(0.0, signal.SIGINT, True), (0.03, signal.SIGINT, False)]  # terminal, then launch
DESCRIPTION_QOS = QoSProfile(  # robot_state_publisher's robot_description
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


def start(*args):
    return rosutil.start(
        [rosutil.executable("actuator_node"), "--ros-args", "-p", "realtime_priority:=0", *args],
        start_new_session=True,
    )


def test_the_description_is_the_installed_urdf_and_names_the_nodes_topics():
    plain = start()
    remapped = start("-r", "__ns:=/other", "-r", "stage_displacements:=/joint_states")
    received: dict[str, list[str]] = {"/robot_description": [], "/other/robot_description": []}
    with rosutil.spinning_node("description_probe") as node:
        try:
            # Created once the nodes publish: a late subscriber, as RViz often is.
            rosutil.wait_for(
                lambda: (
                    node.count_publishers("/robot_description")
                    and node.count_publishers("/other/robot_description")
                ),
                30,
                what="the robot_description publishers",
            )
            subs = [
                node.create_subscription(
                    String, topic, lambda m, got=got: got.append(m.data), DESCRIPTION_QOS
                )
                for topic, got in received.items()
            ]
            rosutil.wait_for(lambda: all(received.values()), 30, what="both descriptions")
            for sub in subs:
                node.destroy_subscription(sub)
        finally:
            results = []
            for process in (plain, remapped):
                deliver(process, CTRL_C)
                results.append(wait_exit(process, 10.0))
    for status, _, err in results:
        assert status == 0 and "Traceback" not in err, err
    assert received["/robot_description"][0] == (REPO / "urdf" / "pfh_actuator.urdf").read_text()
    other = received["/other/robot_description"][0]
    assert '<param name="joint_states_topic">/joint_states</param>' in other
    assert '<param name="joint_commands_topic">/other/joint_commands</param>' in other
