"""A controller in a process of its own, written as the README's example is (a subscription
callback and a publisher, under use_sim_time): the project's servo core (pfh_ros.servo's
ServoController, the stage pha of config/actuator.yaml's servo section) toward a target,
answering each stage_displacements sample with one voltage_cmd.

    python test/servo_controller.py TARGET_M

It prints ``ready`` once its publisher has matched a subscription (actuator_node's), so that
its first answer cannot be lost to discovery, and runs until SIGINT.
"""

from __future__ import annotations

import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from pfh_ros.device_settings import actuator_parameters
from pfh_ros.servo import ServoController, load_servo_settings


def controller(target: float) -> tuple[ServoController, int]:
    """The servo core as the test computes it offline: started at rest, then the target."""
    params, device = actuator_parameters({})
    settings = load_servo_settings()
    servo = ServoController(settings, params, device.period, device.v_min, device.v_max)
    servo.start(0.0, 0.0, 0.0)
    servo.set_target(target)
    return servo, settings.stage_index


def main() -> int:
    servo, stage = controller(float(sys.argv[1]))
    rclpy.init(args=[])
    node = rclpy.create_node(
        "servo_controller", parameter_overrides=[Parameter("use_sim_time", value=True)]
    )
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    command = node.create_publisher(Float64, "voltage_cmd", reliable)
    node.create_subscription(
        JointState,
        "stage_displacements",
        lambda m: command.publish(Float64(data=servo.step(m.position[stage]))),
        reliable,
    )
    try:
        while command.get_subscription_count() == 0:
            rclpy.spin_once(node, timeout_sec=0.01)
        print("ready", flush=True)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
