"""actuator_node's servo mode over real DDS (test/rosutil.py): ~/servo, position_cmd settling
within 1 %, a JointTrajectory followed at its times, joint_commands as topic_based_ros2_control
sends them, and the refused inputs counted in the diagnostics."""

from __future__ import annotations

import math
import uuid

import pytest
import rclpy
import rosutil
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import SetBool
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pfh_ros.config import config_path
from pfh_ros.model.params import load_params

pytestmark = pytest.mark.ros

PARAMS = load_params()
STROKE = PARAMS.d33 * 150.0 * PARAMS.stage_gains[2]
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def stamp(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


class Probe:
    def __init__(self):
        self.node = rclpy.create_node(f"probe_{uuid.uuid4().hex[:8]}")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.joints: list[tuple[int, float]] = []
        self.references: list[tuple[int, float, float]] = []
        self.diagnostics: list[dict] = []
        self.node.create_subscription(
            JointState,
            "stage_displacements",
            lambda m: self.joints.append((stamp(m), m.position[2])),
            RELIABLE,
        )
        self.node.create_subscription(
            JointState,
            "servo_reference",
            lambda m: self.references.append((stamp(m), m.position[0], m.velocity[0])),
            RELIABLE,
        )
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)
        depth = QoSProfile(depth=10)
        self.voltage = self.node.create_publisher(Float64, "voltage_cmd", depth)
        self.position = self.node.create_publisher(Float64, "position_cmd", depth)
        self.joint_commands = self.node.create_publisher(JointState, "joint_commands", depth)
        self.trajectory = self.node.create_publisher(JointTrajectory, "joint_trajectory", depth)
        self.servo = self.node.create_client(SetBool, "/actuator_node/servo")

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.diagnostics.append({kv.key: kv.value for kv in status.values})

    def spin(self) -> None:
        self.executor.spin_once(timeout_sec=0.005)

    def wait(self, condition, timeout: float = 15.0, what: str = "condition"):
        return rosutil.wait_for(condition, timeout, self.spin, what)

    def connect(self) -> None:
        for pub in (self.position, self.joint_commands, self.trajectory, self.voltage):
            self.wait(lambda pub=pub: pub.get_subscription_count() > 0, 20.0, f"{pub.topic_name}")
        self.wait(lambda: len(self.joints) > 5, what="the first samples")

    def switch(self, on: bool) -> None:
        self.wait(self.servo.service_is_ready, what="~/servo")
        future = self.servo.call_async(SetBool.Request(data=on))
        self.wait(future.done, what="~/servo reply")
        assert future.result().success

    def settle(self, target: float, tolerance: float, what: str) -> None:
        start = len(self.joints)
        self.wait(
            lambda: (
                len(self.joints) - start > 50
                and all(abs(x - target) < tolerance for _, x in self.joints[-50:])
            ),
            what=what,
        )

    def counter(self, key: str, at_least: int = 1) -> dict:
        return self.wait(
            lambda: next(
                (d for d in reversed(self.diagnostics) if int(d.get(key, 0)) >= at_least), None
            ),
            what=f"diagnostics {key} >= {at_least}",
        )

    def close(self) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()


@pytest.fixture(scope="module")
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


def node_probe(*args: str):
    proc = rosutil.start(
        [rosutil.executable("actuator_node"), "--ros-args", "-p", "realtime_priority:=0", *args]
    )
    p = Probe()
    try:
        p.connect()
        yield p
    finally:
        p.close()
        status, _, err = rosutil.stop(proc)
        assert status == 0 and "Traceback" not in err, err


@pytest.fixture
def probe(ros):
    yield from node_probe()


@pytest.fixture
def realistic(ros):
    """actuator_node on the realistic preset, with the servo its file carries (pfh-tune's)."""
    yield from node_probe("--params-file", str(config_path("actuator_realistic.yaml")))


def test_position_cmd_settles_within_one_percent_on_the_realistic_preset(realistic):
    realistic.switch(True)
    target = 6e-3
    realistic.position.publish(Float64(data=target))
    realistic.settle(target, 0.01 * target, "the stage within 1 % of 6 mm")
    values = realistic.wait(
        lambda: next(
            (d for d in reversed(realistic.diagnostics) if d.get("mode") == "servo (pha)"), None
        ),
        what="diagnostics in servo mode",
    )
    assert values["servo_friction_compensation"] == "on"


def test_a_trajectory_is_tracked_within_two_percent_on_the_realistic_preset(realistic):
    realistic.switch(True)
    realistic.position.publish(Float64(data=3e-3))
    realistic.settle(3e-3, 0.01 * 3e-3, "the stage at 3 mm")
    msg = JointTrajectory(joint_names=["pha"])
    msg.points = [
        JointTrajectoryPoint(
            positions=[7e-3],
            velocities=[0.0],
            time_from_start=Duration(sec=0, nanosec=400_000_000),
        )
    ]
    start = len(realistic.references)
    realistic.trajectory.publish(msg)
    realistic.settle(7e-3, 0.01 * 7e-3, "the stage at 7 mm")
    # the reference and the stage are published with the same stamp each sample; the tracking
    # as pfh-analyze reports it: the RMS error over the move as a share of its range (the
    # largest, at the breakaway from stiction, is about 3 %: docs/servo.md)
    # (a loaded machine may miss samples: the move is judged on those published, which must
    # span it)
    positions = dict(realistic.joints)
    pairs = [(x, x - positions[t]) for t, x, _ in realistic.references[start:] if t in positions]
    moving = [e for x, e in pairs if 3e-3 < x < 7e-3]
    assert min(x for x, _ in pairs) < 3.2e-3 and max(x for x, _ in pairs) > 6.8e-3
    assert len(moving) > 20
    assert math.sqrt(sum(e * e for e in moving) / len(moving)) < 0.02 * 4e-3


def test_position_cmd_settles_within_one_percent(probe):
    probe.switch(True)
    target = 4e-3
    probe.position.publish(Float64(data=target))
    probe.settle(target, 0.01 * target, "the stage within 1 % of 4 mm")
    probe.wait(lambda: probe.references and probe.references[-1][1] == target, what="reference")


def test_a_trajectory_runs_at_its_times(probe):
    probe.switch(True)
    probe.position.publish(Float64(data=1e-3))
    probe.settle(1e-3, 1e-5, "the stage at 1 mm")
    msg = JointTrajectory(joint_names=["pha"])
    msg.points = [
        JointTrajectoryPoint(
            positions=[2e-3], time_from_start=Duration(sec=0, nanosec=300_000_000)
        ),
        JointTrajectoryPoint(
            positions=[6e-3], time_from_start=Duration(sec=0, nanosec=600_000_000)
        ),
    ]
    start = len(probe.references)
    probe.trajectory.publish(msg)
    probe.settle(6e-3, 0.01 * 6e-3, "the stage at 6 mm")
    refs = probe.references[start:]
    moving = next(i for i, r in enumerate(refs) if r[1] > 1e-3 + 1e-12)
    t0 = refs[moving - 1][0]  # the trajectory's start: the last sample at 1 mm
    at = {round((t - t0) / 1e6): x for t, x, _ in refs}
    assert at[300] == pytest.approx(2e-3, abs=2e-3 / 300 * 1.5)
    assert at[450] == pytest.approx(4e-3, abs=4e-3 / 300 * 1.5)
    arrival = min(ms for ms, x in at.items() if x == 6e-3)
    assert abs(arrival - 600) <= 1


def test_refused_inputs_are_counted(probe):
    probe.voltage.publish(Float64(data=50.0))
    probe.wait(lambda: probe.diagnostics, what="diagnostics")
    probe.switch(True)
    probe.voltage.publish(Float64(data=50.0))
    probe.counter("refused_in_servo")
    probe.joint_commands.publish(JointState(name=["nope"], position=[1e-3]))
    probe.counter("refused_targets", 1)
    probe.joint_commands.publish(JointState(name=["pha"], position=[math.nan]))
    probe.counter("refused_targets", 2)
    probe.position.publish(Float64(data=2 * STROKE))
    probe.counter("clamped_targets", 1)
    probe.joint_commands.publish(JointState(name=["pha"], position=[3e-3]))
    probe.settle(3e-3, 0.01 * 3e-3, "joint_commands to 3 mm")
    values = probe.counter("position_commands", 2)
    assert values["mode"] == "servo (pha)"
