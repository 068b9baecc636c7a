"""actuator_node's command inputs: ``voltage_cmd`` and the servo's targets (``position_cmd``,
``joint_commands``, ``joint_trajectory``), taken by the node's own threads, never the executor.

The loop thread takes every queued voltage, position and joint command per wake-up
(:meth:`Commands.take`, under the node's lock) and installs the trajectories that the
trajectory thread prepared: it waits for them in a wait set of its own, takes each
joint_trajectory raw, refuses it unread when the servo is off or it is larger than
``servo.max_trajectory_points`` could make it, else deserialises it, reads the servoed
joint's points (:func:`pfh_ros.trajectory.joint_points`), checks and interpolates them
(:meth:`pfh_ros.device.Device.prepare_trajectory`) off the loop.
Refused and clamped commands are warned about, each kind at most once per
:data:`WARNING_THROTTLE`.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from trajectory_msgs.msg import JointTrajectory

from pfh_ros.cdr import float64_value
from pfh_ros.drive.outcome import Outcome
from pfh_ros.nodes.common import NotSpun, SubscriptionClosed, Waiter, drain
from pfh_ros.ros2_control import servo_target
from pfh_ros.servo import PreparedTrajectory
from pfh_ros.trajectory import TrajectoryError, joint_points

if TYPE_CHECKING:
    import contextlib

    from rclpy.node import Node
    from rclpy.subscription import Subscription

    from pfh_ros.device import Device

#: Depth of the command queue. Commands beyond it are overwritten oldest first: the latest wins.
COMMAND_DEPTH = 10
#: At most one warning about refused or clamped commands per this many seconds.
WARNING_THROTTLE = 1.0
#: The trajectory thread's longest wait for a joint_trajectory (wall ns): it wakes when one
#: comes, or :meth:`Commands.stop` wakes it (it polled every 5 ms, 200 wake-ups a second
#: that each took the GIL beside the loop thread).
TRAJECTORY_WAIT_NS = 1_000_000_000
#: The most bytes a joint_trajectory point of the three joints takes serialised (positions,
#: velocities, accelerations and efforts of three joints, their lengths, the time): a message
#: larger than this many per allowed point is refused before it is deserialised.
TRAJECTORY_BYTES_PER_POINT = 4 * (4 + 3 * 8) + 8 + 8


class Commands:
    """The command subscriptions of one configured actuator_node and its trajectory thread
    (started by :meth:`start`); see the module docstring. ``lock`` is the node's lock around
    the ``device``."""

    def __init__(self, node: Node, device: Device, lock: contextlib.AbstractContextManager):
        self._node = node
        self._device = device
        self._lock = lock
        qos = QoSProfile(depth=COMMAND_DEPTH, reliability=ReliabilityPolicy.RELIABLE)

        def subscribe(msg_type: type, topic: str, raw: bool = False) -> Subscription:
            # The executor never calls this subscription's callback (see common.NotSpun).
            return node.create_subscription(
                msg_type, topic, lambda msg: None, qos, callback_group=NotSpun(), raw=raw
            )

        # The Float64 commands are taken raw and read with cdr.float64_value: in lockstep one
        # comes every sample, and taken as a message it costs the loop 26 us against 8 raw.
        self._voltage = subscribe(Float64, "voltage_cmd", raw=True)
        # The servo's inputs, taken by the loop thread as voltage_cmd is: (subscription, taker)
        self._targets = [
            (subscribe(Float64, "position_cmd", raw=True), self._position),
            (subscribe(JointState, "joint_commands"), self._joint_commands),
        ]
        # Trajectories are taken raw, sized, deserialised and converted by a thread of their
        # own; the loop only installs the result (self._trajectories).
        self._trajectory = subscribe(JointTrajectory, "joint_trajectory", raw=True)
        self._trajectories: queue.SimpleQueue = queue.SimpleQueue()
        self._trajectory_waiter = Waiter(node.context, [self._trajectory])
        #: The instant a trajectory's stamp is checked against (ns): the node's clock, or, with
        #: the node as the clock, its simulated time
        #: (:meth:`pfh_ros.nodes.simclock.SimClock.now_ns`), which a controller under
        #: use_sim_time stamps with.
        self.now_ns: Callable[[], int] = lambda: node.get_clock().now().nanoseconds
        self._running = True
        self._thread = threading.Thread(
            target=self._receive_trajectories, name="actuator_trajectories", daemon=True
        )

    @property
    def subscriptions(self) -> list[Subscription]:
        """The subscriptions the loop takes from (what a simulated clock waits on)."""
        return [self._voltage] + [sub for sub, _ in self._targets]

    @property
    def started(self) -> bool:
        """The trajectory thread runs."""
        return self._thread.is_alive()

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        """Ask the trajectory thread to stop (:meth:`join` waits for it)."""
        self._running = False
        self._trajectory_waiter.wake()

    def join(self) -> None:
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    # -- the loop's side --------------------------------------------------------------------

    def take(self, now: int, ready: Sequence[Subscription] | None = None) -> set[str]:
        """Take every queued command (under the lock) from the subscriptions in ``ready``
        (None: all; a simulated clock's wait says which have messages), warning about refused
        and clamped ones; returns the command topics that had messages."""
        last: dict[Outcome, float] = {}
        warnings: list[str | None] = []
        topics = set()

        def command(data: bytes, info: Any) -> None:
            value = float64_value(data)
            last[self._device.command(value, now)] = value

        if (ready is None or self._voltage in ready) and drain(self._voltage, command):
            topics.add("voltage_cmd")
        for subscription, take in self._targets:
            if ready is not None and subscription not in ready:
                continue
            if drain(subscription, lambda msg, info, take=take: warnings.append(take(msg, now))):
                topics.add(subscription.topic_name.rsplit("/", 1)[-1])
        while not self._trajectories.empty():
            warnings.append(self._install(self._trajectories.get_nowait(), now))
            topics.add("joint_trajectory")
        refused = last.get(Outcome.REFUSED)
        clamped = last.get(Outcome.CLAMPED)
        in_servo = last.get(Outcome.REFUSED_IN_SERVO)
        if refused is not None:
            self._node.get_logger().warning(
                f"voltage_cmd {refused!r} refused: not a finite number; "
                "the last valid command stays",
                throttle_duration_sec=WARNING_THROTTLE,
            )
        for text in filter(None, warnings):
            self._node.get_logger().warning(text, throttle_duration_sec=WARNING_THROTTLE)
        if in_servo is not None:
            self._node.get_logger().warning(
                f"voltage_cmd {in_servo!r} V refused: servo mode is on "
                "(switch it off with ~/servo)",
                throttle_duration_sec=WARNING_THROTTLE,
            )
        if clamped is not None:
            s = self._device.settings
            self._node.get_logger().warning(
                f"voltage_cmd {clamped!r} V clamped to [{s.v_min:g}, {s.v_max:g}] V",
                throttle_duration_sec=WARNING_THROTTLE,
            )
        return topics

    def refuse_all(self) -> set[str]:
        """Inactive: every queued command taken and refused, with a warning."""
        topics = set()
        if drain(self._voltage, lambda msg, info: None):
            topics.add("voltage_cmd")
        for subscription, _ in self._targets:
            if drain(subscription, lambda msg, info: None):
                topics.add(subscription.topic_name.rsplit("/", 1)[-1])
        while not self._trajectories.empty():
            self._trajectories.get_nowait()
            topics.add("joint_trajectory")
        if topics:
            self._node.get_logger().warning(
                f"{', '.join(sorted(topics))} refused: the node is inactive (ros2 lifecycle set "
                f"{self._node.get_fully_qualified_name()} activate)",
                throttle_duration_sec=WARNING_THROTTLE,
            )
        return topics

    def _position(self, data: bytes, now: int) -> str | None:
        """A position_cmd, serialized (under the lock): the target; a warning text if it is
        not taken."""
        position = float64_value(data)
        outcome = self._device.position_command(position, now)
        return outcome.target_warning(f"position_cmd {position!r} m")

    def _joint_commands(self, msg: JointState, now: int) -> str | None:
        """topic_based_ros2_control's commands (under the lock): the servoed joint's position,
        read as :func:`pfh_ros.ros2_control.servo_target` reads TopicBasedSystem's message;
        the other joints are ignored (they follow it)."""
        joint = self._device.servoed_joint
        target = servo_target(msg.name, msg.position, joint, self._device.settings.joint_names)
        if isinstance(target, str):
            self._device.refuse_target()
            return f"joint_commands refused: {target}"
        outcome = self._device.position_command(target, now)
        return outcome.target_warning(f"joint_commands for {joint}")

    def _install(self, prepared: PreparedTrajectory, now: int) -> str | None:
        """A trajectory the trajectory thread prepared (in the loop, under the lock): installed
        from the present state; a warning text saying why if it is not taken."""
        outcome = self._device.install_trajectory(prepared, now)
        what = f"joint_trajectory of {len(prepared.trajectory.knots) - 1} points"
        if outcome is Outcome.REFUSED:
            return f"{what} refused: {self._device.servo.refusal}"
        return outcome.target_warning(what)

    # -- the trajectory thread ----------------------------------------------------------------

    def _receive_trajectories(self) -> None:
        """The trajectory thread's body, until :meth:`stop`."""
        while self._running:
            try:
                if self._trajectory_waiter.wait(TRAJECTORY_WAIT_NS):
                    drain(self._trajectory, self._take_trajectory)
            except SubscriptionClosed:
                return

    def _take_trajectory(self, data: bytes, info: Any) -> None:
        device = self._device
        limit = device.servo_settings.max_trajectory_points
        why = ""
        if not device.servo.on:
            why = "servo mode is off"
        elif len(data) > TRAJECTORY_BYTES_PER_POINT * limit:
            why = (
                f"{len(data)} bytes, more than servo.max_trajectory_points ({limit}) points "
                "can take"
            )
        else:
            try:
                points, stamp = joint_points(
                    deserialize_message(data, JointTrajectory),
                    device.servoed_joint,
                    device.settings.joint_names,
                    limit,
                )
                self._trajectories.put(device.prepare_trajectory(points, stamp, self.now_ns()))
                return
            except TrajectoryError as exc:
                why = str(exc)
        with self._lock:
            device.refuse_target()
        self._node.get_logger().warning(
            f"joint_trajectory refused: {why}", throttle_duration_sec=WARNING_THROTTLE
        )
