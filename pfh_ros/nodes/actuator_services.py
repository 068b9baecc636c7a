"""actuator_node's services (``~/reset``, ``~/enable``, ``~/servo``) and its ``/diagnostics``,
served by the executor in the node's main thread.

The status and its OK/WARN/ERROR rules are the pure core's
(:meth:`pfh_ros.device.Device.status`, :func:`pfh_ros.drive.diagnostics.diagnose`); this
module only asks for them under the node's lock and publishes them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.parameter import Parameter
from rclpy.time import Time
from std_srvs.srv import SetBool, Trigger

from pfh_ros.drive.diagnostics import ERROR, OK, WARN, Status, diagnose
from pfh_ros.servo import SECTION as SERVO_SECTION

if TYPE_CHECKING:
    import contextlib

    from rclpy.node import Node

    from pfh_ros.device import Device
    from pfh_ros.nodes.actuator_loop import Loop

DIAGNOSTICS_DEPTH = 10
#: How often the diagnostics are published (s).
DIAGNOSTICS_PERIOD = 1.0
_LEVELS = {OK: DiagnosticStatus.OK, WARN: DiagnosticStatus.WARN, ERROR: DiagnosticStatus.ERROR}


class Services:
    """The services and the diagnostics timer of one configured actuator_node; ``loop`` tells
    whether the node is active and whether it is the clock."""

    def __init__(
        self, node: Node, device: Device, lock: contextlib.AbstractContextManager, loop: Loop
    ):
        self._node = node
        self._device = device
        self._lock = lock
        self._loop = loop
        self._last_status: Status | None = None
        self._diagnostics = node.create_publisher(
            DiagnosticArray, "/diagnostics", DIAGNOSTICS_DEPTH
        )
        node.create_service(Trigger, "~/reset", self._on_reset)
        node.create_service(SetBool, "~/enable", self._on_enable)
        node.create_service(SetBool, "~/servo", self._on_servo)
        node.create_timer(DIAGNOSTICS_PERIOD, self.publish_diagnostics)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            self._device.reset()
        response.success, response.message = True, "model at rest, command 0 V"
        return response

    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        with self._lock:
            if not self._loop.active:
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
        parameter = Parameter(f"{SERVO_SECTION}.enabled", value=request.data)
        result = self._node.set_parameters([parameter])[0]
        response.success = result.successful
        if not result.successful:
            response.message = result.reason
            return response
        response.message = (
            f"servo on: {self._device.servoed_joint} holds its position; command it by "
            "position_cmd, joint_commands or joint_trajectory"
            if request.data
            else "servo off: voltage_cmd drives the stage, the applied voltage held"
        )
        return response

    def publish_diagnostics(self) -> None:
        sim = self._loop.sim
        now = self._node.get_clock().now() if sim is None else Time(nanoseconds=sim.now_ns())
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
                name=f"{self._node.get_fully_qualified_name()}: actuator",
                message=message,
                hardware_id=self._device.settings.hardware_id,
                values=[KeyValue(key=k, value=v) for k, v in values],
            )
        ]
        self._diagnostics.publish(array)
