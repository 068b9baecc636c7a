"""waveform_node: the paper's function generator and voltage amplifier (Fig. 1b) as a ROS 2 node.

Publishes ``voltage_cmd`` (the amplifier's output, clamped to [out_min, out_max]) and
``generator_output`` (the generator's signal), std_msgs/Float64, reliable, at ``rate_hz``.
Each value is the generator's (:mod:`pfh_ros.waveform.generator`) at the clock time of publishing,
counted from the node's first valid clock reading: jitter and ``use_sim_time`` do not distort
the waveform. Services ``~/start`` and ``~/stop`` (std_srvs/Trigger) start and end a run;
``autostart`` starts one at the first valid clock reading. Every parameter is declared from
the core's specs with its default from ``config/waveform.yaml``; a run-time change is checked
with the rest of the settings and refused, with the reason, if the result is not valid.

Timing: a dedicated thread sleeps to absolute deadlines of the steady clock (rclpy's Timer
loses ticks at 1 kHz on a 2-core machine; ``Clock.sleep_until`` keeps the rate but, measured,
costs twice the CPU of this plain wait, a jump callback and an event per call). After a stall
it catches up on the missed deadlines at once, up to :data:`MAX_LAG_NS`, so the count of
messages holds. Under ``use_sim_time`` the thread still wakes at ``rate_hz`` of wall time but
publishes only when the ROS clock has advanced by a period.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from pfh_ros.config import ConfigError, ParamSpec
from pfh_ros.nodes.common import config_defaults, declare_from_specs, run
from pfh_ros.waveform.generator import (
    GENERATOR_SPECS,
    SETTING_NAMES,
    Generator,
    GeneratorSettings,
)
from pfh_ros.waveform.shapes import WAVEFORM_SPECS

NODE_NAME = "waveform_node"
CONFIG_FILE = "waveform.yaml"

NODE_SPECS: dict[str, ParamSpec] = {
    s.name: s
    for s in (
        ParamSpec(
            "rate_hz",
            float,
            "publishing rate of voltage_cmd and generator_output",
            "Hz",
            minimum=0.0,
            exclusive_minimum=True,
            maximum=10000.0,
        ),
        ParamSpec(
            "autostart",
            bool,
            "start a run at the first valid clock reading; false: wait for ~/start",
        ),
    )
}
#: Every parameter of the node.
PARAMETER_SPECS: dict[str, ParamSpec] = {**WAVEFORM_SPECS, **GENERATOR_SPECS, **NODE_SPECS}
QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: How far behind its deadlines the publishing thread may fall and still catch up (publishing
#: the missed ticks at once, each with the value at its clock time); beyond it, it skips them.
MAX_LAG_NS = 100_000_000


class WaveformNode(Node):
    """The generator and amplifier node; see the module docstring."""

    def __init__(self, **kwargs: Any):
        super().__init__(NODE_NAME, **kwargs)
        defaults = config_defaults(CONFIG_FILE)
        values = declare_from_specs(self, PARAMETER_SPECS, defaults)
        settings = GeneratorSettings.from_mapping({k: values[k] for k in SETTING_NAMES})
        self._values = values
        self._pending: tuple[dict[str, Any], GeneratorSettings] | None = None
        self._lock = threading.Lock()
        self._generator = Generator(settings)
        self._period_ns = _period_ns(values["rate_hz"])
        self._epoch_ns: int | None = None
        self._last_sim_ns: int | None = None
        self._voltage_pub = self.create_publisher(Float64, "voltage_cmd", QOS)
        self._generator_pub = self.create_publisher(Float64, "generator_output", QOS)
        self.create_service(Trigger, "~/start", self._on_start)
        self.create_service(Trigger, "~/stop", self._on_stop)
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.get_logger().info(
            f"{settings.waveform.describe()}, gain {settings.amplifier_gain:g}, "
            f"at {values['rate_hz']:g} Hz"
            + ("" if values["autostart"] else "; waiting for ~/start")
        )
        self._halt = threading.Event()
        self._thread = threading.Thread(
            target=self._loop, name="waveform_node publisher", daemon=True
        )
        self._thread.start()

    def destroy_node(self) -> None:
        """Stop the publishing thread, then destroy the node."""
        self._halt.set()
        self._thread.join()
        super().destroy_node()

    # --- time --------------------------------------------------------------------------------

    def _seconds(self, now_ns: int) -> float | None:
        """Seconds since the first valid clock reading (None while the clock reads zero: sim
        time before the first /clock message). Call with the lock held."""
        if now_ns == 0:
            return None
        if self._epoch_ns is None:
            self._epoch_ns = now_ns
            if self._values["autostart"]:
                self._generator.start(0.0)
        return (now_ns - self._epoch_ns) * 1e-9

    def _loop(self) -> None:
        deadline = time.monotonic_ns()
        while not self._halt.is_set():
            wait = deadline - time.monotonic_ns()
            if wait > 0 and self._halt.wait(wait * 1e-9):
                return
            deadline += self._period_ns
            now = time.monotonic_ns()
            if now - deadline > MAX_LAG_NS:  # stalled too long to catch up: start afresh
                deadline = now + self._period_ns
            try:
                self._tick()
            except Exception:
                if not self.context.ok():
                    return
                raise

    def _tick(self) -> None:
        clock = self.get_clock()
        now_ns = clock.now().nanoseconds
        with self._lock:
            t = self._seconds(now_ns)
            if t is None:
                return
            if clock.ros_time_is_active:
                last = self._last_sim_ns
                if last is not None and last <= now_ns < last + self._period_ns:
                    return
                self._last_sim_ns = now_ns
            out = self._generator.output(t)
        self._voltage_pub.publish(Float64(data=out.command))
        self._generator_pub.publish(Float64(data=out.generator))

    # --- services ----------------------------------------------------------------------------

    def _on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            t = self._seconds(self.get_clock().now().nanoseconds)
            if t is None:
                response.success, response.message = (
                    False,
                    "the clock has not started (use_sim_time, no /clock yet)",
                )
            elif self._generator.start(t):
                delay = self._generator.settings.start_delay
                response.success = True
                response.message = (
                    f"started; the run begins in {delay:g} s" if delay else "started"
                )
            else:
                response.success, response.message = False, "already running; call ~/stop first"
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            t = self._seconds(self.get_clock().now().nanoseconds)
            stopped = t is not None and self._generator.stop(t)
        response.success = stopped
        response.message = (
            f"stopped; output: {self._values['after']}" if stopped else "not running"
        )
        return response

    # --- parameters --------------------------------------------------------------------------

    def _check_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        # A later callback (the time source's) may still refuse the set: nothing is applied
        # until the post-set callback, and a refused set leaves nothing pending for the next.
        self._pending = None
        changes = {p.name: p.value for p in parameters if p.name in self._values}
        if not changes:
            return SetParametersResult(successful=True)
        candidate = {**self._values, **changes}
        try:
            for name in changes.keys() & NODE_SPECS.keys():
                NODE_SPECS[name].check(candidate[name], name)
            settings = GeneratorSettings.from_mapping({k: candidate[k] for k in SETTING_NAMES})
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending = (candidate, settings)
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        if self._pending is None:
            return
        candidate, settings = self._pending
        self._pending = None
        with self._lock:
            self._values = candidate
            self._period_ns = _period_ns(candidate["rate_hz"])
            t = self._seconds(self.get_clock().now().nanoseconds)
            self._generator.update(settings, 0.0 if t is None else t)


def _period_ns(rate_hz: float) -> int:
    return max(1, round(1e9 / rate_hz))


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``waveform_node [--ros-args ...]``: ``argv`` is the command line as in
    :data:`sys.argv` (default: it), whose ``--ros-args`` rclpy reads; returns the exit
    status."""
    return run(WaveformNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
