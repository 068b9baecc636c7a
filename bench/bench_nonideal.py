"""Speed of the non-ideal model: the realistic preset's batch simulator and its stepper, beside
the paper's linear model, on the paper's drive (150 Vpp, 75 V offset, 1 Hz sine).

Printed per rate: steps per second of the batch simulator (best of --repeat), and of the
stepper driven one step per call as actuator_node does, with the CPU time per simulated
second (the share of one core the node's model would take at that rate).

    .venv/bin/python bench/bench_nonideal.py [--duration 2] [--repeat 3]
"""

from __future__ import annotations

import argparse
import functools

import numpy as np
from timing import best_of

from pfh_ros.config import config_path
from pfh_ros.model.linear import ActuatorModel
from pfh_ros.model.nonideal import NonidealModel
from pfh_ros.model.params import load_params
from pfh_ros.model.protocol import Stepper


def drive_stepper(stepper: Stepper, voltages: np.ndarray) -> None:
    """One step per command, the signals read after each, as actuator_node does."""
    for u in voltages:
        stepper.step(u)
        stepper.signals()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--duration", type=float, default=2.0, help="simulated seconds per batch run"
    )
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--rates", type=float, nargs="+", default=[1e3, 1e4, 1e6])
    args = parser.parse_args()
    realistic = NonidealModel(load_params(config_path("actuator_realistic.yaml")))
    paper = ActuatorModel(load_params())
    print(
        f"{'rate (Hz)':>10} {'model':>10} {'substeps':>9} {'batch steps/s':>14} "
        f"{'stepper steps/s':>16} {'stepper CPU %':>14}"
    )
    for rate in args.rates:
        n = int(args.duration * rate)
        t = np.arange(n) / rate
        v = 75.0 + 75.0 * np.sin(2 * np.pi * t)
        stepped = min(n, 20_000)
        for name, model in (("realistic", realistic), ("paper", paper)):
            d = model.discretise(1.0 / rate, "foh")
            rest = model.rest_state(v[0])
            d.simulate(v[:10], rest)  # compiled (the non-ideal kernel) before timing
            batch, _ = best_of(args.repeat, functools.partial(d.simulate, v, rest))
            substeps = d.n_sub if name == "realistic" else 1
            stepper = d.stepper(voltage=v[0])
            per_step = best_of(1, functools.partial(drive_stepper, stepper, v[:stepped]))[0]
            per_step /= stepped
            print(
                f"{rate:>10.0f} {name:>10} {substeps:>9} {n / batch:>14.3g} {1 / per_step:>16.3g}"
                f" {100 * per_step * rate:>13.2f}%"
            )


if __name__ == "__main__":
    main()
