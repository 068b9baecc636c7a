"""The servo's tracking and its cost, side by side in one run: today's strategies and the
servo designed from the model (pfh-tune) with the friction feed-forward.

Tracking (the servo core offline, one step per sample at actuator_node's 1 kHz, as the device
runs it): sines on the output stage at 5 Hz and 1 Hz: 8 mm pp about mid-stroke (issue 18's
goals; its bottom is below what (b) reaches with 0..150 V, the voltage it asks is printed
after each table), 6 mm pp about 5.6 mm, and 8 mm pp about the centre of the range (b)
reaches within 0..150 V (:func:`reachable`: a slow triangle over the full range, as
``pfh-sim --waveform triangle --amplitude-pp 150 --offset 75 --frequency 0.2`` runs it). On

- plant (a): hysteresis (Bouc-Wen), creep and the output piston's mass of
  ``config/actuator_realistic.yaml``, seal friction off (and fluid, leakage, drive off);
- plant (b): the full realistic preset; (b) without Coulomb friction shows what the seal
  friction costs;

each under: open loop through the inverse static gain (no feedback); the PID alone (no
feed-forward); the PID with the static-gain and inverse-dynamics feed-forward; the PID with
the inverse hysteresis too (today's default); the design of :func:`pfh_ros.tune.design` on
(b) with the Coulomb feed-forward (``new``: the servo section of actuator_realistic.yaml); the
same designed with the mode filter (``new + mode filter``). Today's strategies are the servo as
it was before issue 18 (:data:`BEFORE`). RMS and largest error as % of the
sine's range, over the last ``--measure`` seconds (the start-up transient left out).

Robustness: today's default and ``new``, configured for (b), driving (b) with the Coulomb
friction at 50 % and 150 % and d33 at -10 % and +10 %, at 5 Hz, with the range each plant
reaches within 0..150 V (:func:`reachable`). Step: 4 mm (3 to 7 mm) on (b)
after a hold, overshoot and the time to stay within 1 % of the step.

CPU: actuator_node at 1 kHz as a process, open loop (the baseline) and in servo mode, on the
paper's model and on the realistic preset; printed as % of a core and as the ratio to the
baseline of the same run.

    .venv/bin/python bench/bench_servo.py                  # 3 s per tracking run, 10 s of CPU each
    .venv/bin/python bench/bench_servo.py --cpu-seconds 0  # tracking only
    .venv/bin/python bench/bench_servo.py --cpu-seconds 0 --sine centred  # one of the sines
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.signal import cont2discrete, place_poles

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "test"))
import rosutil  # noqa: E402
from timing import cpu_seconds, ratio  # noqa: E402

from pfh_ros.analysis.simulation import simulate as simulate_drive  # noqa: E402
from pfh_ros.analysis.summary import offset, peak_to_peak  # noqa: E402
from pfh_ros.analysis.tracking import tracking  # noqa: E402
from pfh_ros.config import config_path  # noqa: E402
from pfh_ros.model.factory import make_model  # noqa: E402
from pfh_ros.model.params import load_params  # noqa: E402
from pfh_ros.servo import Servo, ServoRun, ServoSettings, load_servo_settings, simulate  # noqa: E402
from pfh_ros.trajectory import MotionProfile  # noqa: E402
from pfh_ros.tune import design, load_tune_settings  # noqa: E402
from pfh_ros.waveform.shapes import load_drive  # noqa: E402

DT = 1e-3
V_MIN, V_MAX = 0.0, 150.0
REALISTIC = load_params(config_path("actuator_realistic.yaml"))
DEFAULTS = load_servo_settings(config_path("actuator_realistic.yaml"))


def reachable(params, frequency: float = 0.2, cycles: int = 3) -> tuple[float, float]:
    """The servoed stage's peak to peak and centre (m) on ``params`` under a triangle over the
    whole drive range (``V_MIN`` .. ``V_MAX``) from rest at mid-range, slow enough to be
    quasi-static, over its last cycle: the range the output reaches within the drive's limits
    (the seal's friction and the hysteresis included)."""
    drive = load_drive()[0].replace(
        waveform="triangle",
        amplitude_pp=V_MAX - V_MIN,
        offset=0.5 * (V_MIN + V_MAX),
        frequency=frequency,
        phase_deg=0.0,
    )
    run = simulate_drive(params, drive, cycles / frequency, 1.0 / DT)
    last = run.time >= run.time[-1] - 1.0 / frequency
    position = run.stages.position[last, DEFAULTS.stage_index]
    return peak_to_peak(position), offset(position)


REACHED_PP, CENTRE = reachable(REALISTIC)
SINES = {
    "8 mm pp": (8e-3, 5.05e-3),
    "6 mm pp": (6e-3, 5.6e-3),
    f"8 mm @{CENTRE * 1e3:.2f}": (8e-3, CENTRE),
}
#: --sine's names for the sizes.
SINE_NAMES = dict(zip(("8mm", "6mm", "centred"), SINES, strict=True))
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
MISMATCHES = {
    "Coulomb 50 %": REALISTIC.replace(seal_coulomb_friction=0.5 * REALISTIC.seal_coulomb_friction),
    "Coulomb 150 %": REALISTIC.replace(
        seal_coulomb_friction=1.5 * REALISTIC.seal_coulomb_friction
    ),
    "d33 -10 %": REALISTIC.replace(d33=0.9 * REALISTIC.d33),
    "d33 +10 %": REALISTIC.replace(d33=1.1 * REALISTIC.d33),
}
#: The servo as it was before issue 18 (config/actuator.yaml's hand-tuned gains, no friction
#: compensation, a step toward position_cmd), and the realistic preset's own, by pfh-tune.
BEFORE = load_servo_settings().replace(
    kp=0.1,
    ki=20.0,
    kd=5.0e-4,
    derivative_filter=1.0e-3,
    max_velocity=0.0,
    max_acceleration=0.0,
    friction="none",
    mode_filter_damping=0.0,
)
TODAY = {
    "open loop, inverse static gain": dict(
        kp=0.0, ki=0.0, kd=0.0, feedforward="static", inverse_dynamics=False
    ),
    "PID alone": dict(feedforward="none", inverse_dynamics=False),
    "PID + static/dynamic FF": dict(feedforward="static"),
    "PID + inverse hysteresis FF": dict(),
}


class Observed(Servo):
    """The servo with a disturbance observer on the nominal model (the lowest mode at unit
    static gain, sampled with a zero-order hold, with a constant input disturbance d): an
    extended-state observer (poles at ``observer_hz``) estimates d from the measurement and
    the metres asked, and d is taken off what is asked. The comparison the friction
    feed-forward was chosen against; it wraps the servo's inverse hysteresis (which sees the
    final demand) and reads the sample's measurement the servo keeps."""

    def __init__(self, settings, params, observer_hz: float):
        super().__init__(settings, params, DT, V_MIN, V_MAX)
        mode = make_model(params).lowest_mode()
        wn, zeta = mode.angular_frequency, mode.damping_ratio
        a = np.array([[0.0, 1.0], [-wn * wn, -2 * zeta * wn]])
        b = np.array([[0.0], [wn * wn]])
        ad, bd, *_ = cont2discrete((a, b, np.eye(2), np.zeros((2, 1))), DT)
        self.f = np.block([[ad, bd], [np.zeros((1, 2)), np.ones((1, 1))]])
        self.g = np.concatenate([bd[:, 0], [0.0]])
        poles = np.exp(-2 * np.pi * observer_hz * DT * np.array([1.0, 1.1, 1.2]))
        self.l = place_poles(self.f.T, np.array([[1.0], [0.0], [0.0]]), poles).gain_matrix[0]
        self.x = np.zeros(3)
        self.inner, self.compensator = self.compensator, self
        self.asked = 0.0

    def start(self, position, voltage, reference=None):
        super().start(position, voltage, reference)
        self.x = np.array([position, 0.0, position - self.gain * self.inner.reset(voltage)])

    def reset(self, voltage):
        return self.inner.reset(voltage)

    def voltage_for(self, effective):
        self.asked = effective * self.gain - self.x[2]
        return self.inner.voltage_for(self.asked / self.gain)

    def commit(self, voltage):
        self.inner.commit(voltage)
        y = self._previous  # this sample's measurement
        self.x = self.f @ self.x + self.g * self.asked + self.l * (y - self.x[0])


def designed(mode_filter_damping: float) -> ServoSettings:
    """The servo pfh-tune designs on (b) (with the mode filter's damping given)."""
    settings = load_tune_settings().replace(mode_filter_damping=mode_filter_damping)
    section = design(REALISTIC, DEFAULTS.stage, DT, settings, V_MIN, V_MAX).servo_section()
    return DEFAULTS.replace(**section)


def run(plant, strategy, reference: np.ndarray, v_range=(V_MIN, V_MAX), configured=None):
    """One offline run on ``plant`` of the servo configured with ``configured`` (default: the
    plant's own parameters); ``strategy`` is changes to :data:`BEFORE`, whole settings, or
    (settings, observer's Hz) for :class:`Observed`."""
    if isinstance(strategy, tuple):
        return run_observed(plant, configured or plant, *strategy, reference)
    settings = strategy if isinstance(strategy, ServoSettings) else BEFORE.replace(**strategy)
    return simulate(configured or plant, settings, reference, DT, *v_range, plant=plant)


def run_observed(plant, configured, settings, hz: float, reference: np.ndarray) -> ServoRun:
    """:class:`Observed` on ``plant`` as :func:`pfh_ros.servo.simulate` runs the servo."""
    servo = Observed(settings, configured, hz)
    return simulate(configured, settings, reference, DT, V_MIN, V_MAX, plant=plant, servo=servo)


def sine(size: str, frequency: float, seconds: float) -> np.ndarray:
    pp, offset = SINES[size]
    t = np.arange(int(round(seconds / DT))) * DT
    return offset - 0.5 * pp * np.cos(2 * np.pi * frequency * t)


def track(
    plant, strategy, size: str, frequency: float, seconds: float, measure: float, configured=None
) -> dict:
    reference = sine(size, frequency, seconds)
    result = run(plant, strategy, reference, configured=configured)
    kept = np.arange(reference.size) * DT >= seconds - measure
    report = tracking(result.reference[kept], result.position[kept])
    report["voltage_range_v"] = [float(result.voltage.min()), float(result.voltage.max())]
    return report


def step(strategy, profile: tuple[float, float]) -> dict:
    """A 4 mm step from 3 mm on (b) after 0.5 s of hold, through the motion profile."""
    hold, after, low, high = 500, 300, 3e-3, 7e-3
    motion = MotionProfile(DT, *profile, low)
    motion.set_target(high)
    reference = np.concatenate(
        [np.full(hold, low), [motion.step().position for _ in range(after)]]
    )
    result = run(REALISTIC, strategy, reference)
    moved = result.position[hold:] - low
    outside = np.nonzero(np.abs(moved - (high - low)) > 0.01 * (high - low))[0]
    return {
        "overshoot_percent": 100 * max(0.0, moved.max() / (high - low) - 1.0),
        "settling_ms": (outside[-1] + 1) * DT * 1e3 if outside.size else 0.0,
        "settled": bool(outside.size == 0 or outside[-1] + 1 < after),
    }


def node_cpu(servo: bool, realistic: bool, seconds: float) -> float:
    """% of a core actuator_node uses at 1 kHz (after 4 s of warm-up)."""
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
    parser.add_argument(
        "--sine",
        action="append",
        choices=SINE_NAMES,
        help="run only this sine (repeatable; default: all)",
    )
    args = parser.parse_args()
    sizes = [SINE_NAMES[name] for name in args.sine or SINE_NAMES]
    new = DEFAULTS
    filtered = designed(0.7)
    observer = (DEFAULTS.replace(friction="none"), 60.0)
    strategies = {
        **TODAY,
        "new": new,
        "new + mode filter": filtered,
        "new gains + observer, no FF": observer,
    }
    for name, s in (
        ("new (actuator_realistic.yaml's servo)", new),
        ("with the mode filter", filtered),
    ):
        print(
            f"{name}: kp {s.kp:g}, ki {s.ki:g}, kd {s.kd:g}, friction {s.friction}, "
            f"mode filter {s.mode_filter_damping:g}"
        )
    low, high = CENTRE - 0.5 * REACHED_PP, CENTRE + 0.5 * REACHED_PP
    print(
        f"(b) reaches {low * 1e3:.3f} .. {high * 1e3:.3f} mm within {V_MIN:g} .. {V_MAX:g} V "
        f"(a {REACHED_PP * 1e3:.3f} mm pp triangle's last cycle): centre {CENTRE * 1e3:.3f} mm"
    )
    results: dict = {
        "reachable_m": [low, high],
        "tracking": {},
        "robustness": {},
        "step": {},
        "cpu": {},
    }
    for size in sizes:
        print(f"\ntracking of {size} sines on the output stage, % of the range")
        print(f"{'plant':<30}{'strategy':<32}{'5 Hz RMS':>9}{'max':>8}{'1 Hz RMS':>10}{'max':>8}")
        for plant, params in PLANTS.items():
            for name, strategy in strategies.items():
                row = {
                    f: track(params, strategy, size, f, args.seconds, args.measure)
                    for f in (5.0, 1.0)
                }
                results["tracking"][f"{size} / {plant} / {name}"] = row
                five, one = row[5.0], row[1.0]
                print(
                    f"{plant:<30}{name:<32}{five['rms_error_percent']:>9.3f}"
                    f"{five['max_error_percent']:>8.3f}{one['rms_error_percent']:>10.3f}"
                    f"{one['max_error_percent']:>8.3f}"
                )
        wide = track(REALISTIC, new, size, 5.0, args.seconds, args.measure)
        wide_run = run(REALISTIC, new, sine(size, 5.0, args.seconds), (-100.0, 250.0))
        low, high = wide_run.voltage.min(), wide_run.voltage.max()
        print(
            f"(b), new, 5 Hz: the drive used {wide['voltage_range_v'][0]:.1f} .. "
            f"{wide['voltage_range_v'][1]:.1f} V; unlimited, the servo asks {low:.1f} .. "
            f"{high:.1f} V"
        )
        results["tracking"][f"{size} / voltage asked unlimited"] = [float(low), float(high)]
    print("\nrobustness on (b), designed on (b) as configured: 5 Hz RMS, % of the range")
    print(f"{'mismatch':<16}{'size':<15}{'today':>9}{'new':>9}{'observer':>10}   reaches")
    for mismatch, params in MISMATCHES.items():
        pp, centre = reachable(params)
        reach = f"{(centre - pp / 2) * 1e3:.2f} .. {(centre + pp / 2) * 1e3:.2f} mm"
        results["robustness"][f"{mismatch} / reachable_m"] = [centre - pp / 2, centre + pp / 2]
        for size in sizes:
            row = {
                name: track(params, strategy, size, 5.0, args.seconds, args.measure, REALISTIC)
                for name, strategy in (("today", BEFORE), ("new", new), ("observer", observer))
            }
            results["robustness"][f"{mismatch} / {size}"] = row
            print(
                f"{mismatch:<16}{size:<15}{row['today']['rms_error_percent']:>9.3f}"
                f"{row['new']['rms_error_percent']:>9.3f}"
                f"{row['observer']['rms_error_percent']:>10.3f}   {reach}"
            )
    print("\n4 mm step on (b) (3 to 7 mm): overshoot, time to stay within 1 %")
    profiles = {
        "today (a step)": ({}, (BEFORE.max_velocity, BEFORE.max_acceleration)),
        "new (its profile)": (new, (new.max_velocity, new.max_acceleration)),
    }
    for name, (strategy, profile) in profiles.items():
        result = step(strategy, profile)
        results["step"][name] = result
        settled = f"{result['settling_ms']:.0f} ms" if result["settled"] else "not in 300 ms"
        print(f"{name:<20} overshoot {result['overshoot_percent']:6.2f} %   settles {settled}")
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
