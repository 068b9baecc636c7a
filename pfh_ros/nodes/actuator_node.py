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

This module holds the node's lifecycle and its parameters; its parts are
:mod:`~pfh_ros.nodes.actuator_loop` (the real-time loop thread and the sample publishers),
:mod:`~pfh_ros.nodes.actuator_commands` (the command subscriptions and the trajectory thread)
and :mod:`~pfh_ros.nodes.actuator_services` (the services and the diagnostics).
The executor in the main thread serves only services, parameters, the diagnostics timer and
``/clock``; it never sees the command subscriptions. That also keeps a SIGINT (a Python
exception in the main thread only) out of the conversion of a 1 kHz command stream: taken by the
executor, a position_cmd being converted when the signal came ended the node with a RuntimeError.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Sequence
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from pfh_ros import urdf
from pfh_ros.config import ACTUATOR_NODE, ConfigError
from pfh_ros.device import Device
from pfh_ros.device_settings import DEVICE_SPECS, DeviceSettings, actuator_parameters, proposed
from pfh_ros.model.params import MODEL_SPECS, SECTION, ActuatorParams
from pfh_ros.nodes.actuator_commands import Commands
from pfh_ros.nodes.actuator_loop import Loop
from pfh_ros.nodes.actuator_services import Services
from pfh_ros.nodes.common import (
    config_defaults,
    declare_from_specs,
    run,
    undeclared_overrides,
)
from pfh_ros.servo import SECTION as SERVO_SECTION
from pfh_ros.servo import SERVO_SPECS, ServoSettings
from pfh_ros.simtime import (
    CLOCK_SECTION,
    CLOCK_SPECS,
    LOCKSTEP_SECTION,
    LOCKSTEP_SPECS,
    ClockSettings,
)

NODE_NAME = ACTUATOR_NODE
MODEL_PREFIX = f"{SECTION}."
SERVO_PREFIX = f"{SERVO_SECTION}."
#: robot_description as robot_state_publisher offers it: reliable, kept for late subscribers.
DESCRIPTION_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
#: The interpreter's GIL switch interval while the node runs (s; Python's default is 5 ms): how
#: long the loop thread can wait for the GIL when the executor thread runs Python code.
GIL_SWITCH_INTERVAL = 0.0002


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
        self._enabled_before = True  # the drive's state when deactivated
        self._failure: ConfigError | None = None
        self._built: dict[str, set[Any]] = {}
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
        first = not self._commands.started
        if first:
            with self._lock:
                self._commands.refuse_all()
        with self._lock:
            self._device.set_enabled(self._enabled_before)
            self._loop.active = True
        if first:
            if self._start_loop:
                sys.setswitchinterval(GIL_SWITCH_INTERVAL)
                self._loop.start()
            self._commands.start()
        self.get_logger().info("active: publishing, taking commands")
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """The drive off (0 V applied), nothing published, commands refused."""
        with self._lock:
            self._loop.active = False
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
        self._loop.active = False
        self._loop.stop()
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
        #: The process's exit status: 1 once the loop died of an error.
        self.exit_status = 0
        self._commands = Commands(self, self._device, self._lock)
        self._loop = Loop(self, self._device, self._lock, self._commands, clock, self._failed)
        self._sim = self._loop.sim
        if self._sim is not None:  # a trajectory's stamp is on the simulated clock
            self._commands.now_ns = self._sim.now_ns
        self._outputs = self._loop.outputs
        Services(self, self._device, self._lock, self._loop)
        # As robot_state_publisher offers it: one message, kept for late subscribers.
        self._description = self.create_publisher(String, "robot_description", DESCRIPTION_QOS)
        self._publish_description()
        effects = f", non-ideal: {', '.join(params.effects)}" if params.effects else ""
        self.get_logger().info(
            f"configured: {settings.rate_hz:g} Hz, {settings.v_min:g} ... {settings.v_max:g} V, "
            + ("flexure-loaded stack" if params.flexure_loading else "bond graph of Fig. 1a")
            + effects
        )

    def _failed(self) -> None:
        """The loop died of an error (logged): the node ends with status 1."""
        self.exit_status = 1
        self.context.try_shutdown()

    def cycle(self) -> None:
        """One wake-up of the loop (:meth:`pfh_ros.nodes.actuator_loop.Loop.cycle`), for a
        caller that runs the loop itself (``start_loop=False``)."""
        self._loop.cycle()

    # -- parameters at run time -----------------------------------------------------------------

    def _proposed(
        self, parameters: list[Parameter]
    ) -> tuple[ActuatorParams | None, DeviceSettings | None, ServoSettings | None]:
        """What ``parameters`` would make of the model and the settings
        (:func:`pfh_ros.device_settings.proposed`; ConfigError if not valid)."""
        device = self._device
        changes = {p.name: p.value for p in parameters}
        return proposed(device.params, device.settings, device.servo_settings, changes)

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
            self._outputs.rebind(self._device)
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


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``actuator_node`` (``ros2 run pfh_ros actuator_node``): ``argv`` is the
    command line as in :data:`sys.argv` (default: it), whose ``--ros-args`` rclpy reads;
    returns the exit status."""
    return run(ActuatorNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
