"""Speed of the batch simulator against scipy's solve_ivp (LSODA) on the same drive.

The drive is the paper's: 150 Vpp, 75 V offset, 1 Hz sine, 10 s sampled at 10 kHz (1e5 steps).
solve_ivp integrates the continuous model with the continuous sine (rtol 1e-9, in scaled units
so that one tolerance suits both states) and reports at the same instants; the batch simulator
runs the exact first-order-hold discretisation. Printed: steps per second of each, their ratio,
and the largest difference in stack displacement relative to the stroke.

    .venv/bin/python bench/bench_sim.py [--repeat 20]
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy import integrate
from timing import best_of, ratio

from pfh_ros.model.linear import ActuatorModel
from pfh_ros.model.params import load_params


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--repeat", type=int, default=20, help="runs of the batch simulator (best is kept)"
    )
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=10_000.0)
    args = parser.parse_args()

    model = ActuatorModel(load_params())
    samples = int(args.duration * args.rate)
    t = np.arange(samples) / args.rate
    drive = lambda time_s: 75.0 + 75.0 * np.sin(2 * np.pi * time_s)  # noqa: E731
    voltage = drive(t)
    x0 = model.rest_state(voltage[0])
    discrete = model.discretise(1.0 / args.rate, "foh")

    batch_s, trajectory = best_of(args.repeat, lambda: discrete.simulate(voltage, x0))

    w = 2 * np.pi * model.natural_frequency
    scale = np.array(
        [model.params.psa_mass * w * model.static_gain * 100.0, model.static_gain * 100.0]
    )
    a = model.A * scale[None, :] / scale[:, None] / w
    b = model.B[:, 0] / scale / w
    ivp_s, solution = best_of(
        1,
        lambda: integrate.solve_ivp(
            lambda tau, x: a @ x + b * drive(tau / w),
            (0.0, t[-1] * w),
            x0 / scale,
            method="LSODA",
            t_eval=t * w,
            rtol=1e-9,
            atol=1e-11,
        ),
    )
    reference = solution.y[1] * scale[1]

    stroke = np.ptp(reference)
    difference = np.max(np.abs(trajectory.record[:, 1] - reference)) / stroke
    batch_rate, ivp_rate = samples / batch_s, samples / ivp_s
    print(f"drive: 150 Vpp 1 Hz sine, {args.duration:g} s at {args.rate:g} Hz = {samples} steps")
    print(
        f"batch simulator (foh, lfilter): {batch_rate:12.4g} steps/s  "
        f"({batch_s * 1e3:.3f} ms, best of {args.repeat})"
    )
    print(
        f"solve_ivp LSODA rtol 1e-9:      {ivp_rate:12.4g} steps/s  "
        f"({ivp_s * 1e3:.1f} ms, {solution.nfev} evaluations)"
    )
    print(f"ratio batch / solve_ivp:        {ratio(batch_rate, ivp_rate):>12s}")
    print(f"largest difference:             {difference:12.3g} of the stroke")


if __name__ == "__main__":
    main()
