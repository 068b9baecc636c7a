"""actuator_node's servo mode over real DDS (test/rosutil.py): ~/servo, position_cmd settling
within 1 %, a JointTrajectory followed at its times, joint_commands as topic_based_ros2_control
sends them, and the refused inputs counted in the diagnostics."""

from __future__ import annotations

import math
import sys
import time
import uuid

import pytest
import rclpy
import rosutil
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Log
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger
from test_actuator_node import STEPPED
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pfh_ros.config import config_path
from pfh_ros.model.params import load_params
from pfh_ros.nodes.actuator_commands import WARNING_THROTTLE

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
        self.step_client = self.node.create_client(Trigger, "/actuator_node/step")

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.diagnostics.append({kv.key: kv.value for kv in status.values})

    def spin(self) -> None:
        self.executor.spin_once(timeout_sec=0.005)

    def wait(self, condition, timeout: float = 15.0, what: str = "condition"):
        return rosutil.wait_for(condition, timeout, self.spin, what)

    def connect(self, samples: bool = True) -> None:
        for pub in (self.position, self.joint_commands, self.trajectory, self.voltage):
            self.wait(lambda pub=pub: pub.get_subscription_count() > 0, 60.0, f"{pub.topic_name}")
        if samples:
            self.wait(lambda: len(self.joints) > 5, 60.0, "the first samples")

    def step(self, count: int) -> None:
        """``count`` steps of a node started with test_actuator_node's STEPPED (the first
        ``~/step`` also publishes the sample at rest before them), every sample heard."""
        expected = len(self.joints) + count + (not self.joints)
        _set(self, "clock.step_count", count)
        self.wait(self.step_client.service_is_ready, what="~/step")
        future = self.step_client.call_async(Trigger.Request())
        self.wait(future.done, what="~/step reply")
        assert future.result().success, future.result().message
        self.wait(lambda: len(self.joints) >= expected, 30.0, f"{count} stepped samples")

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


def node_probe(*args: str, samples: bool = True):
    proc = rosutil.start(
        [rosutil.executable("actuator_node"), "--ros-args", "-p", "realtime_priority:=0", *args]
    )
    p = Probe()
    try:
        p.connect(samples)
        yield p
    finally:
        p.close()
        status, _, err = rosutil.stop(proc)
        assert status == 0 and "Traceback" not in err, err


@pytest.fixture
def probe(ros):
    yield from node_probe()


@pytest.fixture
def stepped(ros):
    """actuator_node as a paused clock that the test steps (Probe.step); the clock waits
    for the probe's subscription to stage_displacements."""
    yield from node_probe(*STEPPED, "-p", "clock.start_subscribers:=1", samples=False)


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


def _holding_1_mm(probe: Probe) -> int:
    """Servo mode on, the stage stepped to 1 mm and the servo's reference heard up to where the
    clock stands (servo_reference, reliable, is complete from the first heard); that instant
    (ns)."""
    probe.step(1)
    probe.switch(True)
    probe.position.publish(Float64(data=1e-3))
    probe.counter("position_commands", 1)
    probe.step(1000)
    assert all(abs(x - 1e-3) < 1e-5 for _, x in probe.joints[-50:]), "the stage at 1 mm"
    t0 = probe.joints[-1][0]
    probe.wait(lambda: probe.references and probe.references[-1][0] == t0, what="a reference")
    return t0


def _two_to_six_mm() -> JointTrajectory:
    """2 mm at 300 ms, 6 mm at 600 ms."""
    msg = JointTrajectory(joint_names=["pha"])
    msg.points = [
        JointTrajectoryPoint(positions=[x], time_from_start=Duration(nanosec=ms * 1_000_000))
        for x, ms in ((2e-3, 300), (6e-3, 600))
    ]
    return msg


def _stepped_references(probe: Probe, count: int, start: int, t0: int) -> dict[int, float]:
    """``count`` steps from ``t0`` (ns), the clock standing there: the reference positions
    published from ``references[start]`` on, by ms after t0, every one of them heard."""
    probe.step(count)
    probe.wait(lambda: len(probe.references) == start + count, what="every reference")
    at = {round((t - t0) / 1e6): x for t, x, _ in probe.references[start:]}
    assert sorted(at) == list(range(1, count + 1))
    return at


def test_a_trajectory_runs_at_its_times(stepped):
    """On a stepped clock: the trajectory, taken while the clock stands, starts at that
    instant, and every sample of it is published however busy the machine."""
    probe = stepped
    t0 = _holding_1_mm(probe)
    start = len(probe.references)
    probe.trajectory.publish(_two_to_six_mm())
    probe.counter("position_commands", 2)
    at = _stepped_references(probe, 700, start, t0)
    # to within 1 % of a sample's move (the start from the measured 1 mm: below 1 nm)
    assert at[300] == pytest.approx(2e-3, abs=1e-8)
    assert at[450] == pytest.approx(4e-3, abs=1e-8)
    assert min(ms for ms, x in at.items() if x == 6e-3) == 600
    assert all(abs(x - 6e-3) < 0.01 * 6e-3 for _, x in probe.joints[-50:]), "the stage at 6 mm"


def test_a_trajectory_stamped_on_the_simulated_clock_starts_at_its_stamp(stepped):
    """With actuator_node as the clock, a controller under use_sim_time stamps its trajectory
    with the simulated time the node publishes: 100 ms after where the clock stands, it is
    taken (not "ends in the past" against the wall clock) and its points come at the stamp
    plus their time_from_start, as joint_trajectory_controller times them."""
    probe = stepped
    t0 = _holding_1_mm(probe)
    msg = _two_to_six_mm()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t0 + 100_000_000, 10**9)
    start = len(probe.references)
    probe.trajectory.publish(msg)
    taken = probe.wait(
        lambda: next(
            (
                d
                for d in reversed(probe.diagnostics)
                if int(d.get("position_commands", 0)) >= 2 or int(d.get("refused_targets", 0))
            ),
            None,
        ),
        what="the trajectory taken or refused",
    )
    assert taken["refused_targets"] == "0", taken
    at = _stepped_references(probe, 800, start, t0)
    # the points at 300 and 600 ms after the stamp, to 1 % of a sample's move (13 um)
    assert at[400] == pytest.approx(2e-3, abs=1e-8)
    assert at[700] == pytest.approx(6e-3, abs=1e-8)
    assert at[699] < 6e-3 - 1e-5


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


# Hostile inputs, round two (issue 21); joint_trajectory_controller's rules (issue 20)


def _set(probe: Probe, name: str, value) -> None:
    client = probe.node.create_client(SetParameters, "/actuator_node/set_parameters")
    probe.wait(client.service_is_ready, what="set_parameters")
    future = client.call_async(
        SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    )
    probe.wait(future.done, what="set_parameters reply")
    assert future.result().results[0].successful, future.result().results[0].reason
    probe.node.destroy_client(client)


def _get(probe: Probe, name: str):
    client = probe.node.create_client(GetParameters, "/actuator_node/get_parameters")
    probe.wait(client.service_is_ready, what="get_parameters")
    future = client.call_async(GetParameters.Request(names=[name]))
    probe.wait(future.done, what="get_parameters reply")
    probe.node.destroy_client(client)
    return future.result().values[0].bool_value


def _mode(probe: Probe) -> str:
    start = len(probe.diagnostics)
    probe.wait(lambda: len(probe.diagnostics) > start + 1, what="fresh diagnostics")
    return probe.diagnostics[-1]["mode"]


def test_the_servo_service_and_servo_enabled_are_one_state(probe):
    """~/servo sets servo.enabled (one state), and setting another servo.* parameter never
    switches the mode: on by the service, then servo.kp:=0.2, still on (before: back to open
    loop with position_cmd ignored); off by the service, then servo.kd, still off."""
    probe.switch(True)
    assert _get(probe, "servo.enabled") is True
    _set(probe, "servo.kp", 0.2)
    assert _mode(probe) == "servo (pha)"
    probe.position.publish(Float64(data=3e-3))
    probe.settle(3e-3, 0.01 * 3e-3, "position_cmd to 3 mm after servo.kp")
    probe.switch(False)
    assert _get(probe, "servo.enabled") is False
    _set(probe, "servo.kd", 1e-3)
    assert _mode(probe) == "open loop"
    probe.voltage.publish(Float64(data=30.0))
    probe.counter("commands", 1)


def _two_points(value: float, field: str) -> JointTrajectory:
    msg = JointTrajectory(joint_names=["pha"])
    for t in (1, 2):
        point = JointTrajectoryPoint(positions=[4e-3], time_from_start=Duration(sec=t))
        point.velocities = [value if field == "velocities" else 0.0]
        if field == "accelerations":
            point.accelerations = [value]
        msg.points.append(point)
    return msg


@pytest.mark.parametrize("field", ["velocities", "accelerations"])
def test_a_trajectory_of_1e308_is_refused_and_the_node_keeps_publishing(probe, field):
    """Before: the cubic overflowed, NaN reached the stepper, the loop stopped with FATAL and
    the node published nothing more (and exited 0)."""
    probe.switch(True)
    probe.trajectory.publish(_two_points(1e308, field))
    probe.counter("refused_targets", 1)
    start = len(probe.joints)
    probe.wait(lambda: len(probe.joints) > start + 500, what="500 samples after it")
    assert all(math.isfinite(x) for _, x in probe.joints[start:])


def test_trajectories_jtc_rejects_are_refused_with_the_reason(probe):
    """time_from_start.nanosec 4e9, a stamp 8 s old and a moving last point: each refused,
    counted, and the WARN on /rosout says why."""
    logs: list[str] = []
    probe.node.create_subscription(Log, "/rosout", lambda m: logs.append(m.msg), 100)
    probe.switch(True)
    bad_time = _two_points(0.0, "velocities")
    bad_time.points[1].time_from_start = Duration(sec=0, nanosec=4_000_000_000)
    old = _two_points(0.0, "velocities")
    now = probe.node.get_clock().now().nanoseconds
    old.header.stamp.sec = now // 10**9 - 8
    moving = _two_points(0.0, "velocities")
    moving.points[1].velocities = [1e-3]
    for n, (msg, why) in enumerate(
        [
            (bad_time, "nanosec"),
            (old, "in the past"),
            (moving, "allow_nonzero_velocity_at_trajectory_end"),
        ],
        start=1,
    ):
        probe.trajectory.publish(msg)
        probe.counter("refused_targets", n)
        probe.wait(lambda why=why: any(why in text for text in logs), what=f"a WARN: {why}")
        # the node throttles its warnings to one per WARNING_THROTTLE s (rclpy's throttle)
        warned = time.monotonic()
        probe.wait(lambda w=warned: time.monotonic() - w > WARNING_THROTTLE, what="the throttle")


def test_a_trajectory_over_max_trajectory_points_is_refused_without_a_clock_jump(probe):
    """20000 points (servo.max_trajectory_points is 10000): refused unread, counted; no clock
    jump (before: a 30k-point trajectory stalled the loop and a gap over 1 s was reported as a
    clock jump with no missed samples)."""
    probe.switch(True)
    msg = JointTrajectory(joint_names=["pha"])
    msg.points = [
        JointTrajectoryPoint(positions=[4e-3], time_from_start=Duration(sec=k // 1000 + 1))
        for k in range(20000)
    ]
    for k, point in enumerate(msg.points):
        point.time_from_start.nanosec = (k % 1000) * 1_000_000
    probe.trajectory.publish(msg)
    values = probe.counter("refused_targets", 1)
    assert values["clock_jumps"] == "0"


def test_a_node_whose_loop_died_exits_non_zero(ros):
    """Whatever stops the loop (here a fault injected into the device's step), the node says
    FATAL and exits with status 1, so that a supervisor sees a failure (before: status 0)."""
    script = (
        "import sys\n"
        "from pfh_ros.nodes import actuator_node\n"
        "def broken(*args, **kwargs):\n"
        "    raise RuntimeError('injected fault')\n"
        "actuator_node.Device.tick = broken\n"
        "sys.exit(actuator_node.main(sys.argv))\n"
    )
    process = rosutil.start([sys.executable, "-c", script, "--ros-args"])
    status, _, err = rosutil.wait_exit(process, 60.0)
    assert status == 1, err
    assert "loop stopped by an error" in err and "injected fault" in err


def test_topic_based_ros2_controls_message_for_the_installed_urdf_moves_the_stage(probe):
    """The message TopicBasedSystem::write builds from urdf/pfh_actuator.urdf (three names,
    one position: test_ros2_control.write_message, after src/topic_based_system.cpp 279-305)
    moves the servoed stage; it was refused while the node wanted one position per name."""
    from test_ros2_control import URDF, write_message

    probe.switch(True)
    message = write_message(URDF.read_text(), {"pha": 4e-3})
    assert message["name"] == ["psa", "apa", "pha"] and message["position"] == [4e-3]
    probe.joint_commands.publish(JointState(name=message["name"], position=message["position"]))
    probe.settle(4e-3, 0.01 * 4e-3, "TopicBasedSystem's command to 4 mm")
