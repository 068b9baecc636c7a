"""actuator_node as a managed node, driven over lifecycle_msgs as ``ros2 lifecycle`` drives it
(ros2/ros2cli ros2lifecycle/ros2lifecycle/api/__init__.py: ``<node>/get_state`` for ``get``;
for ``set``, ``<node>/get_available_transitions`` filtered by the current state, then
``<node>/change_state`` with that transition), and stopped by SIGINT in every state as launch
and a terminal deliver it. Also its robot description, as robot_state_publisher offers it."""

import signal
import time

import pytest
import rosutil
from lifecycle_msgs.msg import State
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
from rcl_interfaces.msg import Log
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosutil import deliver, wait_exit
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from support import REPO

pytestmark = pytest.mark.ros

NODE = "/actuator_node"
CTRL_C = [(0.0, signal.SIGINT, True), (0.03, signal.SIGINT, False)]  # terminal, then launch
DESCRIPTION_QOS = QoSProfile(  # robot_state_publisher's robot_description
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


@pytest.fixture(scope="module")
def ros():
    with rosutil.spinning_node("lifecycle_probe") as node:
        yield node


def call(node, client, request, timeout=20.0):
    rosutil.wait_for(client.service_is_ready, timeout, what=f"{client.srv_name}")
    future = client.call_async(request)
    rosutil.wait_for(future.done, timeout, what=f"{client.srv_name} reply")
    return future.result()


def get_state(node) -> str:
    """``ros2 lifecycle get /actuator_node``."""
    client = node.create_client(GetState, f"{NODE}/get_state")
    try:
        return call(node, client, GetState.Request()).current_state.label
    finally:
        node.destroy_client(client)


def set_state(node, label: str) -> bool:
    """``ros2 lifecycle set /actuator_node <label>``."""
    states = {"unconfigured": State.PRIMARY_STATE_UNCONFIGURED}
    states.update(inactive=State.PRIMARY_STATE_INACTIVE, active=State.PRIMARY_STATE_ACTIVE)
    available = node.create_client(GetAvailableTransitions, f"{NODE}/get_available_transitions")
    change = node.create_client(ChangeState, f"{NODE}/change_state")
    try:
        current = get_state(node)
        response = call(node, available, GetAvailableTransitions.Request())
        (transition,) = [
            d.transition
            for d in response.available_transitions
            if d.transition.label == label and d.start_state.label == current
        ]
        return call(node, change, ChangeState.Request(transition=transition)).success
    finally:
        node.destroy_client(available)
        node.destroy_client(change)


def stamp(msg: JointState) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class Listener:
    def __init__(self, node):
        self.node = node
        self.samples: list[JointState] = []
        self.applied: list[float] = []
        self.descriptions: list[str] = []
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.subs = [
            node.create_subscription(
                JointState, "stage_displacements", self.samples.append, reliable
            ),
            node.create_subscription(
                Float64, "applied_voltage", lambda m: self.applied.append(m.data), reliable
            ),
            node.create_subscription(
                String,
                "robot_description",
                lambda m: self.descriptions.append(m.data),
                DESCRIPTION_QOS,
            ),
        ]
        self.warnings: list[str] = []
        self.subs.append(
            node.create_subscription(
                Log,
                "/rosout",
                lambda m: self.warnings.append(m.msg) if m.level == Log.WARN else None,
                QoSProfile(
                    depth=1000,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL,
                ),
            )
        )
        self.voltage = node.create_publisher(Float64, "voltage_cmd", 10)

    def close(self):
        for sub in self.subs:
            self.node.destroy_subscription(sub)
        self.node.destroy_publisher(self.voltage)


def start(*args):
    return rosutil.start(
        [rosutil.executable("actuator_node"), "--ros-args", "-p", "realtime_priority:=0", *args],
        start_new_session=True,
    )


def test_the_transitions_as_ros2_lifecycle_drives_them(ros):
    process = start("-p", "autostart:=false")
    listen = Listener(ros)
    try:
        assert get_state(ros) == "unconfigured"
        assert ros.count_publishers("/stage_displacements") == 0

        assert set_state(ros, "configure")
        assert get_state(ros) == "inactive"
        rosutil.wait_for(lambda: listen.descriptions, 20, what="the robot description")
        rosutil.wait_for(lambda: listen.voltage.get_subscription_count() > 0, 20, what="match")
        listen.voltage.publish(Float64(data=100.0))  # refused with a warning: inactive
        # in the node's queue (acknowledged) before the activation, which refuses what it holds
        assert listen.voltage.wait_for_all_acked(Duration(seconds=20))
        time.sleep(0.5)  # a window in which an inactive node publishes nothing
        assert listen.samples == []

        assert set_state(ros, "activate")
        assert get_state(ros) == "active"
        rosutil.wait_for(
            lambda: any("voltage_cmd refused: the node is inactive" in w for w in listen.warnings),
            20,
            what="the refusal of the command sent while inactive",
        )
        rosutil.wait_for(
            lambda: len(listen.samples) > 20 and len(listen.applied) > 20,
            20,
            what="samples once active",
        )
        assert max(listen.applied) == 0.0  # the command refused while inactive was not taken
        listen.voltage.publish(Float64(data=100.0))
        rosutil.wait_for(lambda: listen.applied[-1] == 100.0, 20, what="100 V applied")

        assert set_state(ros, "deactivate")
        deactivated = time.time_ns()  # the node's clock is the system clock
        assert get_state(ros) == "inactive"
        time.sleep(0.5)  # outputs held: nothing stamped after the transition arrives
        assert max(stamp(m) for m in listen.samples) < deactivated

        assert set_state(ros, "activate")  # the drive back on, the command kept
        rosutil.wait_for(lambda: listen.applied[-1] == 100.0, 20, what="100 V after activate")

        assert set_state(ros, "deactivate") and set_state(ros, "cleanup")
        assert get_state(ros) == "unconfigured"
        rosutil.wait_for(
            lambda: ros.count_publishers("/stage_displacements") == 0, 20, what="cleanup"
        )
        assert set_state(ros, "configure") and set_state(ros, "activate")  # again, from scratch
        rosutil.wait_for(lambda: listen.applied[-1] == 0.0, 20, what="a fresh device at 0 V")
        assert set_state(ros, "shutdown")
        assert get_state(ros) == "finalized"
    finally:
        listen.close()
        deliver(process, CTRL_C)
        status, _, err = wait_exit(process, 10.0)
    assert status == 0 and "Traceback" not in err, err
    assert "voltage_cmd refused: the node is inactive" in err


@pytest.mark.parametrize(
    "transitions, state",
    [
        ([], "unconfigured"),
        (["configure"], "inactive"),
        (["configure", "activate"], "active"),
        (["configure", "activate", "deactivate"], "inactive"),
        (["shutdown"], "finalized"),
    ],
    ids=["unconfigured", "inactive", "active", "deactivated", "finalized"],
)
def test_ctrl_c_in_every_state_stops_cleanly(ros, transitions, state):
    process = start("-p", "autostart:=false")
    try:
        for label in transitions:
            assert set_state(ros, label)
        assert get_state(ros) == state
    finally:
        deliver(process, CTRL_C)
        status, _, err = wait_exit(process, 10.0)
    assert status == 0 and "Traceback" not in err, err


def test_autostart_is_active_at_once_and_offers_the_installed_urdf(ros):
    """``ros2 run pfh_ros actuator_node`` as before: active, and its description on
    robot_description (transient local, as robot_state_publisher offers it) is the installed
    urdf/pfh_actuator.urdf; remapped, the ros2_control block names the topics it uses."""
    process = start()
    remapped = start(
        "-r",
        "__node:=remapped_actuator",
        "-r",
        "__ns:=/other",
        "-r",
        "stage_displacements:=/joint_states",
    )
    listen = Listener(ros)
    other = []
    sub = ros.create_subscription(
        String, "/other/robot_description", lambda m: other.append(m.data), DESCRIPTION_QOS
    )
    try:
        assert get_state(ros) == "active"
        rosutil.wait_for(lambda: listen.samples and listen.descriptions, 30, what="description")
        assert listen.descriptions[0] == (REPO / "urdf" / "pfh_actuator.urdf").read_text()
        rosutil.wait_for(lambda: other, 30, what="the remapped node's description")
        assert '<param name="joint_states_topic">/joint_states</param>' in other[0]
        assert '<param name="joint_commands_topic">/other/joint_commands</param>' in other[0]
    finally:
        ros.destroy_subscription(sub)
        listen.close()
        results = []
        for p in (process, remapped):
            deliver(p, CTRL_C)
            results.append(wait_exit(p, 10.0))
    for status, _, err in results:
        assert status == 0 and "Traceback" not in err, err
