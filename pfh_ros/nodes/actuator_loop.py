"""actuator_node's real-time loop: a dedicated thread that steps the device to the clock and
publishes its samples.

Loop design (measured: docs/benchmarks.md, bench/bench_actuator.py): the thread, under
SCHED_FIFO where the system grants ``realtime_priority``, sleeps to the absolute deadline of
each sample on the node's clock, takes every queued command
(:meth:`pfh_ros.nodes.actuator_commands.Commands.take`), steps the device to the clock and
publishes pre-serialized messages (a late wake-up publishes the samples it stepped through, see
:meth:`pfh_ros.device.Device.tick`). Under ``clock.publish`` the device is the clock and the
thread runs :class:`pfh_ros.nodes.simclock.SimClock` instead. If the loop dies of an error,
the node logs FATAL and exits with status 1.
"""

from __future__ import annotations

import os
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from pfh_ros.cdr import JointStateBytes, float64_bytes
from pfh_ros.drive.output import Sample
from pfh_ros.drive.timelock import MAX_CATCH_UP
from pfh_ros.nodes.simclock import SimClock

if TYPE_CHECKING:
    import contextlib

    from rclpy.node import Node
    from rclpy.publisher import Publisher
    from rclpy.subscription import Subscription

    from pfh_ros.device import Device
    from pfh_ros.nodes.actuator_commands import Commands
    from pfh_ros.simtime import ClockSettings

#: History depth of the published topics: how far a reliable subscriber may fall behind
#: (10 ms at 10 kHz) before it loses samples.
PUBLISH_DEPTH = 100
#: The same as the clock (clock.publish): a clock as fast as the machine allows may run 1 s
#: ahead of a lagging recorder at 10 kHz before it loses samples.
CLOCK_PUBLISH_DEPTH = 10000


def reference_bytes(joint: str) -> JointStateBytes:
    """servo_reference: the servoed joint's reference position and velocity (effort empty)."""
    return JointStateBytes([joint], ("position", "velocity"))


class Outputs:
    """The sample publishers (``stage_displacements``, ``applied_voltage``, ``drive_current``,
    ``servo_reference``), each sample pre-serialized; ``deep`` gives them the clock's depth."""

    def __init__(self, node: Node, device: Device, deep: bool):
        reliable = QoSProfile(
            depth=CLOCK_PUBLISH_DEPTH if deep else PUBLISH_DEPTH,
            reliability=ReliabilityPolicy.RELIABLE,
        )
        self.joints = node.create_publisher(JointState, "stage_displacements", reliable)
        self._applied = node.create_publisher(Float64, "applied_voltage", reliable)
        self._current = node.create_publisher(Float64, "drive_current", reliable)
        self._reference = node.create_publisher(JointState, "servo_reference", reliable)
        self.rebind(device)

    @property
    def publishers(self) -> list[Publisher]:
        """The publishers of every sample (a simulated clock counts their subscribers)."""
        return [self.joints, self._applied, self._current]

    def rebind(self, device: Device) -> None:
        """The joint names as the device's settings give them now."""
        self.joint_bytes = JointStateBytes(device.settings.joint_names)
        self._reference_bytes = reference_bytes(device.servoed_joint)

    def publish(self, samples: Sequence[Sample]) -> None:
        for sample in samples:
            self.joints.publish(
                self.joint_bytes.pack(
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


class Loop:
    """The loop thread of one configured actuator_node (started by :meth:`start`); see the
    module docstring. Inactive (:attr:`active` false) it steps the device, refuses every
    command and publishes nothing. ``failed`` is called (from the loop thread) once the loop
    died of an error."""

    def __init__(
        self,
        node: Node,
        device: Device,
        lock: contextlib.AbstractContextManager,
        commands: Commands,
        clock: ClockSettings,
        failed: Callable[[], None],
    ):
        self._node = node
        self._device = device
        self._lock = lock
        self._commands = commands
        self._failed = failed
        self._clock = node.get_clock()
        self.outputs = Outputs(node, device, clock.clock.publish)
        self.active = False
        self._last_cycle = time.monotonic_ns()
        self.sim = (
            SimClock(
                node,
                clock,
                device,
                lock,
                self.take,
                self.publish,
                commands.subscriptions,
                self.outputs.publishers,
            )
            if clock.clock.publish
            else None
        )
        self._running = True
        self._wake = threading.Event()
        self._jump = self._clock.create_jump_callback(
            JumpThreshold(
                min_forward=Duration(nanoseconds=1), min_backward=Duration(nanoseconds=-1)
            ),
            post_callback=lambda jump: self._wake.set(),
        )
        self._thread = threading.Thread(target=self._run, name="actuator_loop", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        """Stop the loop and trajectory threads (and the simulated clock)."""
        self._running = False
        self._commands.stop()
        self._wake.set()
        if self.sim is not None:
            self.sim.stop()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._commands.join()
        if self.sim is not None and self._node.context.ok():
            self.sim.flush()
        self._jump.unregister()

    def _run(self) -> None:
        priority = None
        try:
            if self.sim is not None:  # simulated time: no deadline to meet, no SCHED_FIFO
                self.sim.run()
            while self._running and self.sim is None:
                if priority != self._device.settings.realtime_priority:
                    priority = self._device.settings.realtime_priority
                    self._set_priority(priority)
                self.cycle()
                self._sleep()
        except Exception:  # noqa: BLE001 - a fault after shutdown began is the shutdown itself
            if self._running and self._node.context.ok():
                self._node.get_logger().fatal(
                    "loop stopped by an error:\n" + traceback.format_exc()
                )
                self._failed()

    def _set_priority(self, priority: int) -> None:
        """Put the calling (loop) thread under SCHED_FIFO at ``priority``, or back to the
        normal scheduler for 0; where the system refuses, say so and carry on."""
        policy = os.SCHED_FIFO if priority > 0 else os.SCHED_OTHER
        try:
            os.sched_setscheduler(0, policy, os.sched_param(priority))
        except OSError as exc:
            self._node.get_logger().warning(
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
            self.take(now)
            samples = self._device.tick(now, every=simulated, stalled=stalled)
        self.publish(samples)

    def take(self, now: int, ready: Sequence[Subscription] | None = None) -> set[str]:
        """Every queued command taken (under the lock), from the subscriptions in ``ready``
        (None: all), refused while inactive; returns the command topics that had messages."""
        if not self.active:
            return self._commands.refuse_all()
        return self._commands.take(now, ready)

    def publish(self, samples: Sequence[Sample]) -> None:
        """The samples published; none while inactive (the outputs held)."""
        if self.active:
            self.outputs.publish(samples)
