"""What a joint_trajectory costs the loop: installing one prepared by the trajectory thread
(Device.install_trajectory) against building it in the loop (Device.trajectory), and one tick
of the servo as the unit, for trajectories of 1000 and 10000 points (servo.max_trajectory_points).

    .venv/bin/python bench/bench_trajectory.py [--repeat 5]
"""

from __future__ import annotations

import argparse

from timing import best_of, ratio

from pfh_ros.config import ACTUATOR_NODE, package_parameters
from pfh_ros.device import Device
from pfh_ros.device_settings import DEVICE_SPECS, DeviceSettings
from pfh_ros.model.params import load_params
from pfh_ros.servo import load_servo_settings
from pfh_ros.trajectory import TrajectoryPoint

T0 = 1_700_000_000 * 10**9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs of each (best is kept)")
    args = parser.parse_args()
    values = package_parameters("actuator.yaml", ACTUATOR_NODE)
    settings = DeviceSettings.from_mapping({k: values[k] for k in DEVICE_SPECS})
    device = Device(load_params(), settings, load_servo_settings())
    device.tick(T0)
    device.set_servo(True)
    step = [0]

    def one_tick() -> None:
        step[0] += 1
        device.tick(T0 + step[0] * 1_000_000)

    tick, _ = best_of(args.repeat * 100, one_tick)
    for n in (1000, 10000):
        points = [TrajectoryPoint(1e-3 * (k + 1), 4e-3, 0.0) for k in range(n)]
        built, _ = best_of(args.repeat, lambda p=points: device.trajectory(p, None, T0))
        install = float("inf")
        for _ in range(args.repeat):
            prepared = device.prepare_trajectory(points, None, T0)
            seconds, _ = best_of(1, lambda p=prepared: device.install_trajectory(p, T0))
            install = min(install, seconds)
        print(
            f"{n:6d} points: install {install * 1e3:.2f} ms ({ratio(install, tick)} a tick), "
            f"built in the loop {built * 1e3:.1f} ms ({ratio(built, tick)} a tick); "
            f"install / built {ratio(install, built)}"
        )


if __name__ == "__main__":
    main()
