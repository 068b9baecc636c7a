"""The servo's tracking and its cost, side by side in one run.

Tracking (the servo core offline, :func:`pfh_ros.servo.simulate`, one step per sample at
actuator_node's 1 kHz, as the device runs it): sines of 8 mm pp about mid-stroke on the output
stage at 5 Hz and 1 Hz, on

- plant (a): hysteresis (Bouc-Wen), creep and the output piston's mass of
  ``config/actuator_realistic.yaml``, seal friction off (and fluid, leakage, drive off);
- plant (b): the full realistic preset; (b) without Coulomb friction shows what the seal
  friction costs;

each under: open loop through the inverse static gain (no feedback); the PID alone (no
feed-forward); the PID with the static-gain and inverse-dynamics feed-forward; the PID with
the inverse hysteresis too (the default). RMS and largest error as % of the 8 mm range, over
the last ``--measure`` seconds (the start-up transient left out).

CPU: actuator_node at 1 kHz as a process, open loop (the baseline) and in servo mode, on the
paper's model and on the realistic preset; printed as % of a core and as the ratio to the
baseline of the same run.

    .venv/bin/python bench/bench_servo.py                  # 3 s per tracking run, 10 s of CPU each
    .venv/bin/python bench/bench_servo.py --cpu-seconds 0  # tracking only
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "test"))
import rosutil  # noqa: E402
from timing import cpu_seconds, ratio  # noqa: E402

from pfh_ros.analysis.tracking import tracking  # noqa: E402
from pfh_ros.config import config_path  # noqa: E402
from pfh_ros.model.params import load_params  # noqa: E402
from pfh_ros.servo import load_servo_settings, simulate  # noqa: E402

DT = 1e-3
PP, OFFSET = 8e-3, 5.05e-3
REALISTIC = load_params(config_path("actuator_realistic.yaml"))
PLANTS = {
    "(a) hysteresis+creep+load": REALISTIC.replace(
        seal_coulomb_friction=0.0,
        seal_viscous_friction=0.0,
        fluid_bulk_modulus=0.0,
        leakage_clearance=0.0,
        drive_resistance=0.0,
        drive_current_limit=0.0,
    ),
    "(b) realistic preset": REALISTIC,
    "(b) without Coulomb friction": REALISTIC.replace(seal_coulomb_friction=0.0),
}
DEFAULTS = load_servo_settings()
STRATEGIES = {
    "open loop, inverse static gain": dict(
        kp=0.0, ki=0.0, kd=0.0, feedforward="static", inverse_dynamics=False
    ),
    "PID alone": dict(feedforward="none", inverse_dynamics=False),
    "PID + static/dynamic FF": dict(feedforward="static"),
    "PID + inverse hysteresis FF": dict(),
}


def track(params, changes: dict, frequency: float, seconds: float, measure: float) -> dict:
    settings = DEFAULTS.replace(**changes)
    t = np.arange(int(round(seconds / DT))) * DT
    reference = OFFSET - 0.5 * PP * np.cos(2 * np.pi * frequency * t)
    run = simulate(params, settings, reference, DT, 0.0, 150.0)
    kept = t >= seconds - measure
    report = tracking(run.reference[kept], run.position[kept])
    report["range_m"] = PP
    report["rms_error_percent"] = 100 * report["rms_error_m"] / PP
    report["max_error_percent"] = 100 * report["max_error_m"] / PP
    return report


def node_cpu(servo: bool, realistic: bool, seconds: float) -> float:
    """% of a core actuator_node uses at 1 kHz (after 2 s of warm-up)."""
    args = ["--ros-args", "-p", "realtime_priority:=0"]
    if realistic:
        args += ["--params-file", str(config_path("actuator_realistic.yaml"))]
    if servo:
        args += ["-p", "servo.enabled:=true"]
    proc = rosutil.start([rosutil.executable("actuator_node"), *args])
    try:
        time.sleep(4.0)  # start-up: imports, the model's compilation, discovery
        cpu0, wall0 = cpu_seconds(proc.pid), time.monotonic()
        time.sleep(seconds)
        return 100 * (cpu_seconds(proc.pid) - cpu0) / (time.monotonic() - wall0)
    finally:
        rosutil.stop(proc)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="simulated time per run")
    parser.add_argument("--measure", type=float, default=2.0, help="last seconds measured")
    parser.add_argument("--cpu-seconds", type=float, default=10.0, help="0: skip the CPU part")
    parser.add_argument("--json", type=Path, help="also write the results there")
    args = parser.parse_args()
    results: dict = {"tracking": {}, "cpu": {}}
    print(f"tracking of {PP * 1e3:g} mm pp sines on the output stage, % of the range")
    print(f"{'plant':<30}{'strategy':<32}{'5 Hz RMS':>9}{'max':>8}{'1 Hz RMS':>10}{'max':>8}")
    for plant, params in PLANTS.items():
        for name, changes in STRATEGIES.items():
            row = {f: track(params, changes, f, args.seconds, args.measure) for f in (5.0, 1.0)}
            results["tracking"][f"{plant} / {name}"] = row
            five, one = row[5.0], row[1.0]
            print(
                f"{plant:<30}{name:<32}{five['rms_error_percent']:>9.3f}"
                f"{five['max_error_percent']:>8.3f}{one['rms_error_percent']:>10.3f}"
                f"{one['max_error_percent']:>8.3f}"
            )
    if args.cpu_seconds > 0:
        rosutil.isolate_ros_domain()
        print(f"\nactuator_node at 1 kHz, CPU over {args.cpu_seconds:g} s (% of a core)")
        for realistic in (False, True):
            model = "realistic preset" if realistic else "paper's model"
            base = node_cpu(False, realistic, args.cpu_seconds)
            servo = node_cpu(True, realistic, args.cpu_seconds)
            results["cpu"][model] = {"open_loop": base, "servo": servo}
            print(
                f"{model:<18} open loop {base:6.1f}   servo {servo:6.1f}   "
                f"servo/open loop {ratio(servo, base)}"
            )
    if args.json:
        args.json.write_text(json.dumps(results, indent=2, default=str))


if __name__ == "__main__":
    main()
