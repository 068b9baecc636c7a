"""actuator_node: the simulated actuator as a real-time ROS 2 device.

A thin adapter of :class:`pfh_ros.device.Device` to ROS: parameters (the model's ``model.*``
keys, the servo's ``servo.*`` and the node's settings, one schema each, defaults from
``config/actuator.yaml``), the ``voltage_cmd`` subscription, the ``stage_displacements`` /
``applied_voltage`` / ``drive_current`` / ``/diagnostics`` publishers, the model's URDF on
``robot_description`` (transient local, as robot_state_publisher offers it) and the ``~/reset``
/ ``~/enable`` services. A managed (lifecycle) node: see :class:`ActuatorNode`; ``autostart``
(the default) configures and activates it at start.

Servo mode (``~/servo``, std_srvs/SetBool, or the parameter ``servo.enabled``): the servo of
:mod:`pfh_ros.servo` drives the stage ``servo.stage`` toward targets from ``position_cmd``
(std_msgs/Float64, m), ``joint_commands`` (sensor_msgs/JointState as topic_based_ros2_control
sends it: every joint's name, a position for those with a position command interface; see
:mod:`pfh_ros.ros2_control`) or ``joint_trajectory``
(trajectory_msgs/JointTrajectory, interpolated as joint_trajectory_controller does; a zero
stamp starts now). ``servo_reference`` (sensor_msgs/JointState) carries the reference position
and velocity of every sample. voltage_cmd is refused (and counted) while the servo is on.

Loop design (measured: docs/benchmarks.md, bench/bench_actuator.py): a dedicated thread, under
SCHED_FIFO where the system grants ``realtime_priority``, sleeps to the absolute deadline of
each sample on the node's clock, takes every queued command from the subscriptions (voltage
and the servo's targets; trajectories are taken raw, bounded, deserialised and converted by a
thread of their own, the loop only installs them), steps the device to the clock and publishes
pre-serialized messages (a late wake-up publishes the samples it stepped through, see
:meth:`pfh_ros.device.Device.tick`). If the loop dies of an error, the node logs FATAL and
exits with status 1.
The executor in the main thread serves only services, parameters, the diagnostics timer and
``/clock``; it never sees the command subscriptions. That also keeps a SIGINT (a Python
exception in the main thread only) out of the conversion of a 1 kHz command stream: taken by the
executor, a position_cmd being converted when the signal came ended the node with a RuntimeError.
"""

from __future__ import annotations

import dataclasses
import math
import os
import queue
import sys
import threading
import time
import traceback
from collections.abc import Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from pfh_ros import urdf
from pfh_ros.cdr import JointStateBytes, float64_bytes
from pfh_ros.config import ACTUATOR_NODE, ConfigError
from pfh_ros.device import Device
from pfh_ros.device_settings import DEVICE_SPECS, DeviceSettings, actuator_parameters
from pfh_ros.drive.diagnostics import ERROR, OK, WARN, Status, diagnose
from pfh_ros.drive.outcome import Outcome
from pfh_ros.drive.output import Sample
from pfh_ros.drive.timelock import MAX_CATCH_UP
from pfh_ros.model.params import MODEL_SPECS, SECTION, ActuatorParams
from pfh_ros.nodes.common import (
    NotSpun,
    SubscriptionClosed,
    config_defaults,
    declare_from_specs,
    drain,
    run,
    undeclared_overrides,
)
from pfh_ros.nodes.simclock import SimClock
from pfh_ros.ros2_control import servo_target
from pfh_ros.servo import SECTION as SERVO_SECTION
from pfh_ros.servo import SERVO_SPECS, PreparedTrajectory, ServoSettings
from pfh_ros.simtime import (
    CLOCK_SECTION,
    CLOCK_SPECS,
    LOCKSTEP_SECTION,
    LOCKSTEP_SPECS,
    ClockSettings,
)
from pfh_ros.trajectory import TrajectoryError, TrajectoryPoint, duration_s, stamp_ns

NODE_NAME = ACTUATOR_NODE
MODEL_PREFIX = f"{SECTION}."
SERVO_PREFIX = f"{SERVO_SECTION}."
#: History depth of the published topics: how far a reliable subscriber may fall behind
#: (10 ms at 10 kHz) before it loses samples.
PUBLISH_DEPTH = 100
#: The same as the clock (clock.publish): a clock as fast as the machine allows may run 1 s
#: ahead of a lagging recorder at 10 kHz before it loses samples.
CLOCK_PUBLISH_DEPTH = 10000
#: Depth of the command queue. Commands beyond it are overwritten oldest first: the latest wins.
COMMAND_DEPTH = 10
DIAGNOSTICS_DEPTH = 10
#: robot_description as robot_state_publisher offers it: reliable, kept for late subscribers.
DESCRIPTION_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
#: How often the diagnostics are published (s).
DIAGNOSTICS_PERIOD = 1.0
#: The interpreter's GIL switch interval while the node runs (s; Python's default is 5 ms): how
#: long the loop thread can wait for the GIL when the executor thread runs Python code.
GIL_SWITCH_INTERVAL = 0.0002
#: At most one warning about refused or clamped commands per this many seconds.
WARNING_THROTTLE = 1.0
#: The trajectory thread's sleep while no joint_trajectory is queued (s).
TRAJECTORY_POLL_PERIOD = 0.005
#: The most bytes a joint_trajectory point of the three joints takes serialised (positions,
#: velocities, accelerations and efforts of three joints, their lengths, the time): a message
#: larger than this many per allowed point is refused before it is deserialised.
TRAJECTORY_BYTES_PER_POINT = 4 * (4 + 3 * 8) + 8 + 8
_LEVELS = {OK: DiagnosticStatus.OK, WARN: DiagnosticStatus.WARN, ERROR: DiagnosticStatus.ERROR}


def reference_bytes(joint: str) -> JointStateBytes:
    """servo_reference: the servoed joint's reference position and velocity (effort empty)."""
    return JointStateBytes([joint], ("position", "velocity"))


class ActuatorNode(LifecycleNode):
    """The actuator device, a managed node; see the module docstring. ``start_loop=False``
    leaves the loop to the caller (e.g. a benchmark that drives :meth:`cycle` from another
    timer).

    The lifecycle's transitions: configure reads and checks the parameters, builds the model
    and creates the topics, services and threads (the loop steps, publishing nothing);
    activate publishes and takes commands; deactivate switches the drive off (0 V applied, as
    ``~/enable false``), holds the outputs and refuses commands with a warning; cleanup takes
    all of that down again; shutdown does it from any state. With ``autostart`` (the default)
    the node configures and activates itself at start, as an unmanaged node; a bad parameter
    then ends it with the error, as it always did.
    """

    def __init__(self, node_name: str = NODE_NAME, start_loop: bool = True, **kwargs: Any):
        # The overrides declared as given, so that undeclared_overrides reads them.
        kwargs.setdefault("automatically_declare_parameters_from_overrides", True)
        super().__init__(node_name, **kwargs)
        defaults = config_defaults(self, "actuator.yaml")
        for specs, prefix in self._sections():
            declare_from_specs(self, specs, defaults, prefix)
        self._start_loop = start_loop
        self._device: Device | None = None
        self._active = False
        self._enabled_before = True  # the drive's state when deactivated
        self._failure: ConfigError | None = None
        self._built: dict[str, set[Any]] = {}
        self._clock = self.get_clock()
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._autostarting = self.get_parameter("autostart").value
        if self._autostarting:
            # A loop that dies at its first step shuts the context down, and the transition
            # then fails in rcl: the node ends with the loop's status 1, not activated.
            try:
                self.trigger_configure()
                if self._device is None:
                    raise self._failure or ConfigError("autostart", "configure failed")
                if self.context.ok():
                    self.trigger_activate()
            except _rclpy.RCLError:
                if self.context.ok():
                    raise
            self._autostarting = False
        else:
            name = self.get_fully_qualified_name()
            self.get_logger().info(
                f"unconfigured (autostart false): ros2 lifecycle set {name} configure, then "
                "activate"
            )

    @staticmethod
    def _sections() -> list[tuple[dict[str, Any], str]]:
        """Every parameter schema of the node with its prefix."""
        return [
            (MODEL_SPECS, MODEL_PREFIX),
            (DEVICE_SPECS, ""),
            (SERVO_SPECS, SERVO_PREFIX),
            (CLOCK_SPECS, f"{CLOCK_SECTION}."),
            (LOCKSTEP_SPECS, f"{LOCKSTEP_SECTION}."),
        ]

    def _entities(self) -> dict[str, set[Any]]:
        """The node's publishers, subscriptions, services and timers."""
        return {
            kind: set(getattr(self, kind))
            for kind in ("publishers", "subscriptions", "services", "timers")
        }

    # -- the lifecycle ------------------------------------------------------------------------

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Read and check the parameters, build the model, create the topics, services and
        threads (started by the first activation; deactivated, the loop steps the model and
        publishes nothing)."""
        before = self._entities()
        try:
            self._build()
        except ConfigError as exc:
            self._failure = exc
            if not self._autostarting:  # else the start ends with it, as one line
                self.get_logger().error(f"configure failed: {exc}")
            return TransitionCallbackReturn.FAILURE
        after = self._entities()
        self._built = {kind: after[kind] - before[kind] for kind in after}
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Publish and take commands; the drive as it was before the deactivation. The first
        activation starts the threads (commands queued before it refused), so that a
        simulated clock's first sample goes out active."""
        first = not self._receiver.is_alive()
        if first:
            with self._lock:
                self._refuse_all()
        with self._lock:
            self._device.set_enabled(self._enabled_before)
            self._active = True
        if first:
            if self._start_loop:
                sys.setswitchinterval(GIL_SWITCH_INTERVAL)
                self._thread.start()
            self._receiver.start()
        self.get_logger().info("active: publishing, taking commands")
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """The drive off (0 V applied), nothing published, commands refused."""
        with self._lock:
            self._active = False
            self._enabled_before = self._device.drive.enabled
            self._device.set_enabled(False)
        self.get_logger().info("inactive: drive off (0 V), outputs held, commands refused")
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop the threads, take the topics and services down, drop the model."""
        self._take_down()
        self.get_logger().info("unconfigured")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """From any state: as cleanup."""
        self._take_down()
        return TransitionCallbackReturn.SUCCESS

    def _take_down(self) -> None:
        """Undo :meth:`_build`: the threads stopped, what it created destroyed."""
        if self._device is None:
            return
        self._active = False
        self._stop()
        destroy = {
            "publishers": self.destroy_publisher,
            "subscriptions": self.destroy_subscription,
            "services": self.destroy_service,
            "timers": self.destroy_timer,
        }
        for kind, entities in self._built.items():
            for entity in entities:
                destroy[kind](entity)
        self._built = {}
        self._device = None

    def _build(self) -> None:
        """What configure makes (a ConfigError, before anything is created, for a bad
        parameter)."""
        values = {
            prefix + k: self.get_parameter(prefix + k).value
            for specs, prefix in self._sections()
            for k in specs
        }
        model = {k: values[MODEL_PREFIX + k] for k in MODEL_SPECS}
        device = {k: values[k] for k in DEVICE_SPECS}
        servo = ServoSettings.from_mapping(
            {k: values[SERVO_PREFIX + k] for k in SERVO_SPECS}, SERVO_PREFIX
        )
        clock_values = {
            f"{section}.{k}": values[f"{section}.{k}"]
            for section, specs in (
                (CLOCK_SECTION, CLOCK_SPECS),
                (LOCKSTEP_SECTION, LOCKSTEP_SPECS),
            )
            for k in specs
        }
        clock = self._clock_settings(clock_values)
        # A parameter given to this node that it does not declare is a typo that rclpy would
        # silently ignore: actuator_parameters refuses it, as it refuses it in a file.
        undeclared = undeclared_overrides(
            self,
            [MODEL_PREFIX + k for k in MODEL_SPECS]
            + list(DEVICE_SPECS)
            + [SERVO_PREFIX + k for k in SERVO_SPECS]
            + list(clock_values),
        )
        params, settings = actuator_parameters(
            {**{MODEL_PREFIX + k: v for k, v in model.items()}, **device, **undeclared}
        )
        self._device = Device(params, settings, servo)
        if servo.enabled:
            self._device.set_servo(True)
        self._lock = threading.Lock()

        reliable = QoSProfile(
            depth=CLOCK_PUBLISH_DEPTH if clock.clock.publish else PUBLISH_DEPTH,
            reliability=ReliabilityPolicy.RELIABLE,
        )
        self._joints = self.create_publisher(JointState, "stage_displacements", reliable)
        self._applied = self.create_publisher(Float64, "applied_voltage", reliable)
        self._current = self.create_publisher(Float64, "drive_current", reliable)
        self._diagnostics = self.create_publisher(
            DiagnosticArray, "/diagnostics", DIAGNOSTICS_DEPTH
        )
        # The executor never calls this subscription's callback (see common.NotSpun).
        self._commands = self.create_subscription(
            Float64,
            "voltage_cmd",
            lambda msg: None,
            QoSProfile(depth=COMMAND_DEPTH, reliability=ReliabilityPolicy.RELIABLE),
            callback_group=NotSpun(),
        )
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(SetBool, "~/enable", self._on_enable)
        self.create_service(SetBool, "~/servo", self._on_servo)
        command_qos = QoSProfile(depth=COMMAND_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        # The servo's inputs, taken by the loop thread as voltage_cmd is: (subscription, taker)
        self._targets = [
            (
                self.create_subscription(
                    t, name, lambda msg: None, command_qos, callback_group=NotSpun()
                ),
                take,
            )
            for name, t, take in (
                ("position_cmd", Float64, self._position),
                ("joint_commands", JointState, self._joint_commands),
            )
        ]
        # Trajectories are taken raw, sized, deserialised and converted by a thread of their
        # own; the loop only installs the result (self._trajectories).
        self._trajectory_subscription = self.create_subscription(
            JointTrajectory,
            "joint_trajectory",
            lambda msg: None,
            command_qos,
            callback_group=NotSpun(),
            raw=True,
        )
        self._trajectories: queue.SimpleQueue = queue.SimpleQueue()
        #: The process's exit status: 1 once the loop died of an error.
        self.exit_status = 0
        self._last_cycle = time.monotonic_ns()
        self._reference = self.create_publisher(JointState, "servo_reference", reliable)
        self._sim = (
            SimClock(
                self,
                clock,
                self._device,
                self._lock,
                self._take,
                self._publish_samples,
                [self._commands] + [sub for sub, _ in self._targets],
                [self._joints, self._applied, self._current],
            )
            if clock.clock.publish
            else None
        )
        self._last_status: Status | None = None
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics)

        self._joint_bytes = JointStateBytes(settings.joint_names)
        self._reference_bytes = reference_bytes(self._servoed_joint())
        # As robot_state_publisher offers it: one message, kept for late subscribers.
        self._description = self.create_publisher(String, "robot_description", DESCRIPTION_QOS)
        self._publish_description()
        self._running = True
        self._wake = threading.Event()
        self._jump = self._clock.create_jump_callback(
            JumpThreshold(
                min_forward=Duration(nanoseconds=1), min_backward=Duration(nanoseconds=-1)
            ),
            post_callback=lambda jump: self._wake.set(),
        )
        self._thread = threading.Thread(target=self._loop, name="actuator_loop", daemon=True)
        self._receiver = threading.Thread(
            target=self._receive_trajectories, name="actuator_trajectories", daemon=True
        )
        effects = f", non-ideal: {', '.join(params.effects)}" if params.effects else ""
        self.get_logger().info(
            f"configured: {settings.rate_hz:g} Hz, {settings.v_min:g} ... {settings.v_max:g} V, "
            + ("flexure-loaded stack" if params.flexure_loading else "bond graph of Fig. 1a")
            + effects
        )

    # -- the real-time loop -------------------------------------------------------------------

    def _loop(self) -> None:
        priority = None
        try:
            if self._sim is not None:  # simulated time: no deadline to meet, no SCHED_FIFO
                self._sim.run()
            while self._running and self._sim is None:
                if priority != self._device.settings.realtime_priority:
                    priority = self._device.settings.realtime_priority
                    self._set_priority(priority)
                self.cycle()
                self._sleep()
        except Exception:  # noqa: BLE001 - a fault after shutdown began is the shutdown itself
            if self._running and self.context.ok():
                self.get_logger().fatal("loop stopped by an error:\n" + traceback.format_exc())
                self.exit_status = 1
                self.context.try_shutdown()

    def _set_priority(self, priority: int) -> None:
        """Put the calling (loop) thread under SCHED_FIFO at ``priority``, or back to the
        normal scheduler for 0; where the system refuses, say so and carry on."""
        policy = os.SCHED_FIFO if priority > 0 else os.SCHED_OTHER
        try:
            os.sched_setscheduler(0, policy, os.sched_param(priority))
        except OSError as exc:
            self.get_logger().warning(
                f"realtime_priority {priority} not granted ({exc.strerror}): the loop runs under "
                "the normal scheduler and may miss samples on a busy machine; set "
                "realtime_priority 0 to silence this"
            )

    def _sleep(self) -> None:
        """Until the next sample is due on the node's clock: a sleep to the absolute deadline
        on the system clock; under ``use_sim_time``, until ``/clock`` moves."""
        if self._clock.ros_time_is_active:
            self._wake.wait(0.1)
            self._wake.clear()
            return
        with self._lock:
            deadline = self._device.next_deadline_ns()
        if deadline is None:  # the clock has not started yet
            self._wake.wait(0.01)
            return
        remaining = (deadline - time.time_ns()) / 1e9
        if remaining > 0:
            time.sleep(remaining)

    def cycle(self) -> None:
        """One wake-up: take every queued command, step the device to the clock, publish
        (under ``use_sim_time`` every sample the clock passed, else the latest)."""
        simulated = self._clock.ros_time_is_active
        # Without use_sim_time the node's clock is the system clock, which time_ns() reads cheaper.
        now = self._clock.now().nanoseconds if simulated else time.time_ns()
        if now == 0:  # use_sim_time and no /clock yet
            return
        # the loop itself did not run for longer than the time lock catches up: a stall of
        # this process (missed samples), not a jump of the clock
        monotonic = time.monotonic_ns()
        stalled = not simulated and monotonic - self._last_cycle > MAX_CATCH_UP * 1e9
        self._last_cycle = monotonic
        with self._lock:
            self._take(now)
            samples = self._device.tick(now, every=simulated, stalled=stalled)
        self._publish_samples(samples)

    def _take(self, now: int) -> set[str]:
        """Take every queued command (under the lock), warning about refused and clamped
        ones; returns the command topics that had messages."""
        last: dict[Outcome, float] = {}
        warnings: list[str | None] = []
        topics = set()
        if not self._active:
            return self._refuse_all()

        def command(msg: Float64, info: Any) -> None:
            last[self._device.command(msg.data, now)] = msg.data

        if drain(self._commands, command):
            topics.add("voltage_cmd")
        for subscription, take in self._targets:
            if drain(subscription, lambda msg, info, take=take: warnings.append(take(msg, now))):
                topics.add(subscription.topic_name.rsplit("/", 1)[-1])
        while not self._trajectories.empty():
            warnings.append(self._install(self._trajectories.get_nowait(), now))
            topics.add("joint_trajectory")
        refused = last.get(Outcome.REFUSED)
        clamped = last.get(Outcome.CLAMPED)
        in_servo = last.get(Outcome.REFUSED_IN_SERVO)
        if refused is not None:
            self.get_logger().warning(
                f"voltage_cmd {refused!r} refused: not a finite number; "
                "the last valid command stays",
                throttle_duration_sec=WARNING_THROTTLE,
            )
        for text in filter(None, warnings):
            self.get_logger().warning(text, throttle_duration_sec=WARNING_THROTTLE)
        if in_servo is not None:
            self.get_logger().warning(
                f"voltage_cmd {in_servo!r} V refused: servo mode is on "
                "(switch it off with ~/servo)",
                throttle_duration_sec=WARNING_THROTTLE,
            )
        if clamped is not None:
            s = self._device.settings
            self.get_logger().warning(
                f"voltage_cmd {clamped!r} V clamped to [{s.v_min:g}, {s.v_max:g}] V",
                throttle_duration_sec=WARNING_THROTTLE,
            )
        return topics

    def _refuse_all(self) -> set[str]:
        """Inactive: every queued command taken and refused, with a warning."""
        topics = set()
        if drain(self._commands, lambda msg, info: None):
            topics.add("voltage_cmd")
        for subscription, _ in self._targets:
            if drain(subscription, lambda msg, info: None):
                topics.add(subscription.topic_name.rsplit("/", 1)[-1])
        while not self._trajectories.empty():
            self._trajectories.get_nowait()
            topics.add("joint_trajectory")
        if topics:
            self.get_logger().warning(
                f"{', '.join(sorted(topics))} refused: the node is inactive (ros2 lifecycle set "
                f"{self.get_fully_qualified_name()} activate)",
                throttle_duration_sec=WARNING_THROTTLE,
            )
        return topics

    def _publish_samples(self, samples: Sequence[Sample]) -> None:
        if not self._active:  # outputs held
            return
        for sample in samples:
            self._joints.publish(
                self._joint_bytes.pack(
                    sample.stamp_ns, sample.position, sample.velocity, sample.effort
                )
            )
            self._applied.publish(float64_bytes(sample.voltage))
            self._current.publish(float64_bytes(sample.current))
            if sample.reference is not None:
                position, velocity = sample.reference
                self._reference.publish(
                    self._reference_bytes.pack(sample.stamp_ns, (position,), (velocity,))
                )

    # -- services and diagnostics -------------------------------------------------------------

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            self._device.reset()
        response.success, response.message = True, "model at rest, command 0 V"
        return response

    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        with self._lock:
            if not self._active:
                response.success = False
                response.message = "the node is inactive: the drive stays off until activate"
                return response
            self._device.set_enabled(request.data)
        response.success = True
        response.message = "drive enabled" if request.data else "drive disabled: 0 V applied"
        return response

    def _on_servo(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        """Servo mode on or off: the service sets the parameter ``servo.enabled``, the one
        switch (so that both always agree)."""
        result = self.set_parameters([Parameter(SERVO_PREFIX + "enabled", value=request.data)])[0]
        response.success = result.successful
        if not result.successful:
            response.message = result.reason
            return response
        response.message = (
            f"servo on: {self._servoed_joint()} holds its position; command it by position_cmd, "
            "joint_commands or joint_trajectory"
            if request.data
            else "servo off: voltage_cmd drives the stage, the applied voltage held"
        )
        return response

    def _servoed_joint(self) -> str:
        return self._device.settings.joint_prefix + self._device.servo_settings.stage

    @staticmethod
    def _outcome_warning(outcome: Outcome, what: str) -> str | None:
        reason = {
            Outcome.REFUSED: "not a finite number or not a followable trajectory",
            Outcome.NOT_SERVO: "servo mode is off",
            Outcome.CLAMPED: "beyond the reachable stroke, clamped",
        }.get(outcome)
        return None if reason is None else f"{what}: {reason}"

    def _position(self, msg: Float64, now: int) -> str | None:
        """A position_cmd (under the lock): the target; a warning text if it is not taken."""
        outcome = self._device.position_command(msg.data, now)
        return self._outcome_warning(outcome, f"position_cmd {msg.data!r} m")

    def _joint_commands(self, msg: JointState, now: int) -> str | None:
        """topic_based_ros2_control's commands (under the lock): the servoed joint's position,
        read as :func:`pfh_ros.ros2_control.servo_target` reads TopicBasedSystem's message;
        the other joints are ignored (they follow it)."""
        joint = self._servoed_joint()
        target = servo_target(msg.name, msg.position, joint, self._device.settings.joint_names)
        if isinstance(target, str):
            self._device.refuse_target()
            return f"joint_commands refused: {target}"
        outcome = self._device.position_command(target, now)
        return self._outcome_warning(outcome, f"joint_commands for {joint}")

    def _receive_trajectories(self) -> None:
        """The trajectory thread: takes each joint_trajectory raw, refuses it unread when the
        servo is off or it is larger than ``servo.max_trajectory_points`` could make it, else
        deserialises and converts it (:meth:`_points`), checks and interpolates it
        (:meth:`~pfh_ros.device.Device.prepare_trajectory`) and queues it for the loop."""
        while self._running:
            try:
                taken = drain(self._trajectory_subscription, self._take_trajectory)
            except SubscriptionClosed:
                return
            if not taken:
                time.sleep(TRAJECTORY_POLL_PERIOD)

    def _take_trajectory(self, data: bytes, info: Any) -> None:
        limit = self._device.servo_settings.max_trajectory_points
        why = ""
        if not self._device.servo.on:
            why = "servo mode is off"
        elif len(data) > TRAJECTORY_BYTES_PER_POINT * limit:
            why = (
                f"{len(data)} bytes, more than servo.max_trajectory_points ({limit}) points "
                "can take"
            )
        else:
            try:
                points, stamp = self._points(deserialize_message(data, JointTrajectory))
                now = self._clock.now().nanoseconds
                self._trajectories.put(self._device.prepare_trajectory(points, stamp, now))
                return
            except TrajectoryError as exc:
                why = str(exc)
        with self._lock:
            self._device.refuse_target()
        self.get_logger().warning(
            f"joint_trajectory refused: {why}", throttle_duration_sec=WARNING_THROTTLE
        )

    def _points(self, msg: JointTrajectory) -> tuple[list[TrajectoryPoint], int | None]:
        """The servoed joint's points and the stamp (ns; None for 0 = now) of a
        joint_trajectory; TrajectoryError if it names other joints, has more points than
        ``servo.max_trajectory_points`` or times that builtin_interfaces does not allow."""
        joint = self._servoed_joint()
        known = set(self._device.settings.joint_names)
        if any(n not in known for n in msg.joint_names) or joint not in msg.joint_names:
            raise TrajectoryError(
                f"it must name {joint!r} and only joints of {', '.join(sorted(known))}"
            )
        limit = self._device.servo_settings.max_trajectory_points
        if len(msg.points) > limit:
            raise TrajectoryError(
                f"points: {len(msg.points)}, more than servo.max_trajectory_points {limit}"
            )
        i = list(msg.joint_names).index(joint)

        def field(values: Sequence[float]) -> float | None:
            return float(values[i]) if len(values) > i else None

        points = [
            TrajectoryPoint(
                duration_s(
                    p.time_from_start.sec,
                    p.time_from_start.nanosec,
                    f"points[{k}].time_from_start",
                ),
                float(p.positions[i]) if len(p.positions) > i else math.nan,
                field(p.velocities),
                field(p.accelerations),
            )
            for k, p in enumerate(msg.points)
        ]
        stamp = stamp_ns(msg.header.stamp.sec, msg.header.stamp.nanosec)
        return points, stamp or None

    def _install(self, prepared: PreparedTrajectory, now: int) -> str | None:
        """A trajectory the trajectory thread prepared (in the loop, under the lock): installed
        from the present state; a warning text saying why if it is not taken."""
        outcome = self._device.install_trajectory(prepared, now)
        what = f"joint_trajectory of {len(prepared.trajectory.knots) - 1} points"
        if outcome is Outcome.REFUSED:
            return f"{what} refused: {self._device.servo.refusal}"
        return self._outcome_warning(outcome, what)

    def _publish_diagnostics(self) -> None:
        sim = self._sim
        now = self._clock.now() if sim is None else Time(nanoseconds=sim.now_ns())
        with self._lock:
            status = self._device.status(now.nanoseconds)
            clock = [] if sim is None else sim.diagnostics()
            lost = None if sim is None else sim.level_warning()
        level, message, values = diagnose(status, self._last_status)
        self._last_status = status
        values += clock
        if lost is not None:
            message = lost if level == OK else f"{message}; {lost}"
            level = max(level, WARN)
        array = DiagnosticArray()
        array.header.stamp = now.to_msg()
        array.status = [
            DiagnosticStatus(
                level=_LEVELS[level],
                name=f"{self.get_fully_qualified_name()}: actuator",
                message=message,
                hardware_id=self._device.settings.hardware_id,
                values=[KeyValue(key=k, value=v) for k, v in values],
            )
        ]
        self._diagnostics.publish(array)

    # -- parameters at run time -----------------------------------------------------------------

    def _proposed(
        self, parameters: list[Parameter]
    ) -> tuple[ActuatorParams | None, DeviceSettings | None, ServoSettings | None]:
        """The model parameters and settings that ``parameters`` would give, validated by the
        core as a start would be (ConfigError naming the parameter if not, or saying that the
        model could not be stepped); None for a part they leave alone."""
        current = {
            **{MODEL_PREFIX + k: v for k, v in self._device.params.as_dict().items()},
            **dataclasses.asdict(self._device.settings),
        }
        servo_changes = {
            p.name[len(SERVO_PREFIX) :]: p.value
            for p in parameters
            if p.name.startswith(SERVO_PREFIX) and p.name[len(SERVO_PREFIX) :] in SERVO_SPECS
        }
        servo = self._device.servo_settings.replace(**servo_changes) if servo_changes else None
        changes = {p.name: p.value for p in parameters if p.name in current}
        if not changes:
            return None, None, servo
        params, settings = actuator_parameters({**current, **changes})
        model_changed = any(name.startswith(MODEL_PREFIX) for name in changes)
        device_changed = any(not name.startswith(MODEL_PREFIX) for name in changes)
        return params if model_changed else None, settings if device_changed else None, servo

    def _clock_settings(self, values: dict[str, Any]) -> ClockSettings:
        """The clock's settings from ``clock.*`` and ``lockstep.*``, validated: a device that
        is the clock cannot follow one (use_sim_time)."""
        clock = ClockSettings.from_mapping(values)
        if clock.clock.publish and self.get_parameter("use_sim_time").value:
            raise ConfigError(
                f"{CLOCK_SECTION}.publish", "not with use_sim_time: the node is the clock"
            )
        return clock

    def _proposed_clock(self, parameters: list[Parameter]) -> ClockSettings | None:
        """The clock settings that ``parameters`` would give (None if they leave them alone);
        ConfigError if not valid. clock.publish is set at start only."""
        sections = (f"{CLOCK_SECTION}.", f"{LOCKSTEP_SECTION}.")
        changes = {p.name: p.value for p in parameters if p.name.startswith(sections)}
        if not changes:
            return None
        current = self._sim.settings if self._sim is not None else None
        key = f"{CLOCK_SECTION}.publish"
        if key in changes and changes[key] != (current is not None and current.clock.publish):
            raise ConfigError(key, "set at start only (it decides what the loop follows)")
        if current is None:
            return None
        return self._clock_settings({**current.as_flat(), **changes})

    def _check_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        if self._device is None:  # unconfigured: configure checks them
            return SetParametersResult(successful=True)
        try:
            self._proposed(parameters)
            self._proposed_clock(parameters)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        if self._device is None:  # unconfigured: configure reads them
            return
        params, settings, servo = self._proposed(parameters)
        clock = self._proposed_clock(parameters)
        if self._sim is not None and (clock is not None or settings is not None):
            with self._lock:
                self._sim.rebind(clock or self._sim.settings, settings)
        if params is None and settings is None and servo is None:
            return
        switch = any(p.name == SERVO_PREFIX + "enabled" for p in parameters)
        with self._lock:
            self._device.reconfigure(params, settings, servo)
            if switch and servo.enabled != self._device.servo.on:
                self._device.set_servo(servo.enabled)
            self._joint_bytes = JointStateBytes(self._device.settings.joint_names)
            self._reference_bytes = reference_bytes(self._servoed_joint())
        self._publish_description()

    def _publish_description(self) -> None:
        """The URDF of the model as it is now on ``robot_description``, its ros2_control
        topics the names this node uses (remappings and namespace applied)."""
        device = self._device
        self._description.publish(
            String(
                data=urdf.generate(
                    device.params,
                    device.settings.v_min,
                    device.settings.v_max,
                    device.settings.joint_prefix,
                    device.servo_settings,
                    commands_topic=self.resolve_topic_name("joint_commands"),
                    states_topic=self.resolve_topic_name("stage_displacements"),
                )
            )
        )

    def destroy_node(self) -> None:
        """Stop the threads, then the node (a SIGINT in any state ends here)."""
        self._take_down()
        super().destroy_node()

    def _stop(self) -> None:
        """Stop the loop and trajectory threads (and the simulated clock)."""
        self._running = False
        self._wake.set()
        if self._sim is not None:
            self._sim.stop()
        for thread in (self._thread, self._receiver):
            if thread.is_alive():
                thread.join(timeout=2.0)
        if self._sim is not None and self.context.ok():
            self._sim.flush()
        self._jump.unregister()


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``actuator_node`` (``ros2 run pfh_ros actuator_node``): ``argv`` is the
    command line as in :data:`sys.argv` (default: it), whose ``--ros-args`` rclpy reads;
    returns the exit status."""
    return run(ActuatorNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
