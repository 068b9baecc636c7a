"""The servo's tracking and its cost, side by side in one run: today's strategies and the
servo designed from the model (pfh-tune) with the friction feed-forward.

Reach: in 0..150 V the seal's friction leaves each plant less than its static stroke.
:func:`reachable` measures the range a plant's servoed stage reaches (a slow triangle over the
full drive range, as ``pfh-sim --waveform triangle --amplitude-pp 150 --offset 75
--frequency 0.2`` runs it, its last cycle); the goals are stated for sines inside it.

Tracking (the servo core offline, one step per sample at actuator_node's 1 kHz, as the device
runs it): sines on the output stage at 5 Hz and 1 Hz, % of the sine's range, RMS and largest
error over the last ``--measure`` seconds (the start-up transient left out):

- ``90 % reach``: 90 % of what (b) reaches, about the middle of it: the goals;
- ``8 mm pp``: issue 18's first sine, 8 mm pp about 5.05 mm, and ``8 mm @centre``: 8 mm pp
  about the middle of (b)'s reach; both beyond the stroke of (b). Beside the plain error the
  error against the reference clipped to the plant's reach (``clipped``: what the servo costs)
  and the RMS of what the clipping takes off the reference (``stroke``: what the stroke
  costs), both % of the sine's range.

On plant (a): hysteresis (Bouc-Wen), creep and the output piston's mass of
``config/actuator_realistic.yaml``, seal friction off (and fluid, leakage, drive off); plant
(b): the full realistic preset; (b) without Coulomb friction shows what the seal friction
costs. Each under: open loop through the inverse static gain (no feedback); the PID alone (no
feed-forward); the PID with the static-gain and inverse-dynamics feed-forward; the PID with the
inverse hysteresis too (today's default); the design of :func:`pfh_ros.tune.design` on (b) with
the Coulomb feed-forward (``new``: the servo section of actuator_realistic.yaml, anti-windup
``reach``); the same with the anti-windup ``conditional`` it had before; the same designed with
the mode filter; the new gains with a disturbance observer instead of the feed-forward.
Today's strategies are the servo as it was before issue 18 (:data:`BEFORE`).

Robustness: today's default, ``new`` and the observer, configured for (b), driving (b) with
the Coulomb friction at 50 % and 150 % and d33 at -10 % and +10 %, at 5 Hz, on one common sine:
90 % of the range every one of those plants reaches, about its middle; and the 8 mm sines
(beyond the stroke), plain and clipped to each plant's own reach. Step: 4 mm (3 to 7 mm) on
(b) after a hold, overshoot and the time to stay within 1 % of the step.

CPU: actuator_node at 1 kHz as a process, open loop (the baseline) and in servo mode, on the
paper's model and on the realistic preset; printed as % of a core and as the ratio to the
baseline of the same run.

    .venv/bin/python bench/bench_servo.py                  # 3 s per tracking run, 10 s of CPU each
    .venv/bin/python bench/bench_servo.py --cpu-seconds 0  # tracking only
    .venv/bin/python bench/bench_servo.py --cpu-seconds 0 --sine reach  # one of the sines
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
    """The lowest and highest position (m) of the servoed stage on ``params`` under a triangle
    over the whole drive range (``V_MIN`` .. ``V_MAX``) from rest at mid-range, slow enough to
    be quasi-static, over its last cycle: the range the output reaches within the drive's
    limits (the seal's friction and the hysteresis included)."""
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
    return float(position.min()), float(position.max())


#: Share of a plant's reach the goals' sines span.
REACH_SHARE = 0.9
#: --sine's names of the sines of :func:`sines`; those beyond the stroke of (b).
SINE_NAMES = {"reach": "90 % reach", "8mm": "8 mm pp", "centred": "8 mm @centre"}
BEYOND = ("8 mm pp", "8 mm @centre")


def within(low: float, high: float, share: float = REACH_SHARE) -> tuple[float, float]:
    """A sine's peak to peak and centre (m): ``share`` of ``low .. high`` about its middle."""
    return share * (high - low), 0.5 * (low + high)


def sines(reach: tuple[float, float]) -> dict[str, tuple[float, float]]:
    """The tracking sines (pp, centre; m) for (b) reaching ``reach`` (low, high; m)."""
    return {
        "90 % reach": within(*reach),
        "8 mm pp": (8e-3, 5.05e-3),
        "8 mm @centre": (8e-3, 0.5 * (reach[0] + reach[1])),
    }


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


def sine(size: tuple[float, float], frequency: float, seconds: float) -> np.ndarray:
    """``size`` (pp, centre; m) from its bottom at ``frequency`` over ``seconds``."""
    pp, offset = size
    t = np.arange(int(round(seconds / DT))) * DT
    return offset - 0.5 * pp * np.cos(2 * np.pi * frequency * t)


def track(
    plant,
    strategy,
    size: tuple[float, float],
    frequency: float,
    seconds: float,
    measure: float,
    configured=None,
    reach: tuple[float, float] | None = None,
) -> dict:
    """The tracking of a sine; with the plant's ``reach`` (low, high; m) also the error
    against the reference clipped to it and what the clipping takes off (``clipped``), and the
    same for the reference clipped to where the stage stood while the drive sat at its limits
    in this run (``limit``), % of the range."""
    reference = sine(size, frequency, seconds)
    result = run(plant, strategy, reference, configured=configured)
    kept = np.arange(reference.size) * DT >= seconds - measure
    report = tracking(result.reference[kept], result.position[kept])
    report["voltage_range_v"] = [float(result.voltage.min()), float(result.voltage.max())]
    if reach is not None:
        r, y, v = result.reference[kept], result.position[kept], result.voltage[kept]
        span = report["range_m"]
        top, bottom = y[v >= V_MAX], y[v <= V_MIN]
        limit = (bottom.min() if bottom.size else -np.inf, top.max() if top.size else np.inf)
        for name, ends in (("clipped", reach), ("limit", limit)):
            clipped = np.clip(r, *ends)
            report[f"{name}_rms_percent"] = 100 * rms(clipped - y) / span
            report[f"{name}_stroke_rms_percent"] = 100 * rms(r - clipped) / span
        report["limit_m"] = [float(e) for e in limit]
    return report


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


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


def mm(reach: tuple[float, float]) -> str:
    return f"{reach[0] * 1e3:.3f} .. {reach[1] * 1e3:.3f} mm"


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
    new = DEFAULTS
    filtered = designed(0.7)
    observer = (DEFAULTS.replace(friction="none"), 60.0)
    strategies = {
        **TODAY,
        "new": new,
        "new, anti-windup conditional": new.replace(anti_windup="conditional"),
        "new + mode filter": filtered,
        "new gains + observer, no FF": observer,
    }
    for name, s in (
        ("new (actuator_realistic.yaml's servo)", new),
        ("with the mode filter", filtered),
    ):
        print(
            f"{name}: kp {s.kp:g}, ki {s.ki:g}, kd {s.kd:g}, friction {s.friction}, "
            f"mode filter {s.mode_filter_damping:g}, anti-windup {s.anti_windup}"
        )
    reach = {name: reachable(params) for name, params in {**PLANTS, **MISMATCHES}.items()}
    print(f"\nreach of the output stage within {V_MIN:g} .. {V_MAX:g} V (slow triangle)")
    for name, r in reach.items():
        print(f"  {name:<30}{mm(r)}  ({(r[1] - r[0]) * 1e3:.3f} mm pp)")
    b = reach["(b) realistic preset"]
    common = (max(reach[m][0] for m in MISMATCHES), min(reach[m][1] for m in MISMATCHES))
    sizes = sines(b)
    chosen = [SINE_NAMES[name] for name in args.sine or SINE_NAMES]
    results: dict = {
        "reach_m": reach,
        "common_reach_m": common,
        "sines_m": {name: sizes[name] for name in chosen},
        "tracking": {},
        "robustness": {},
        "step": {},
        "cpu": {},
    }
    for size in chosen:
        pp, centre = sizes[size]
        beyond = size in BEYOND
        label = "beyond the stroke of (b)" if beyond else "the goals"
        print(
            f"\ntracking of {size} ({pp * 1e3:.3f} mm pp about {centre * 1e3:.3f} mm, {label}) "
            "on the output stage, % of the range"
        )
        if beyond:
            print(
                "  clipped: against the reference clipped to the plant's reach; limit: clipped\n"
                "  to where the stage stood while the drive sat at its limits in the run;\n"
                "  stroke: what the clipping takes off the reference (RMS), to the reach and to\n"
                "  new's limit"
            )
        extra = f"{'clipped':>9}{'limit':>8}" if beyond else ""
        print(
            f"{'plant':<30}{'strategy':<32}{'5 Hz RMS':>9}{'max':>8}{extra}"
            f"{'1 Hz RMS':>10}{'max':>8}{extra}"
        )
        for plant, params in PLANTS.items():
            for name, strategy in strategies.items():
                row = {
                    f: track(
                        params,
                        strategy,
                        sizes[size],
                        f,
                        args.seconds,
                        args.measure,
                        reach=reach[plant] if beyond else None,
                    )
                    for f in (5.0, 1.0)
                }
                results["tracking"][f"{size} / {plant} / {name}"] = row
                cells = ""
                for f in (5.0, 1.0):
                    r = row[f]
                    width = 9 if f == 5.0 else 10
                    cells += f"{r['rms_error_percent']:>{width}.3f}{r['max_error_percent']:>8.3f}"
                    if beyond:
                        cells += f"{r['clipped_rms_percent']:>9.3f}{r['limit_rms_percent']:>8.3f}"
                print(f"{plant:<30}{name:<32}{cells}")
            if beyond:
                ours = results["tracking"][f"{size} / {plant} / new"]
                cells = ""
                for f in (5.0, 1.0):
                    width = 26 if f == 5.0 else 27
                    cells += f"{ours[f]['clipped_stroke_rms_percent']:>{width}.3f}"
                    cells += f"{ours[f]['limit_stroke_rms_percent']:>8.3f}"
                print(f"{plant:<30}{'stroke':<32}{cells}")
        if beyond:
            wide_run = run(REALISTIC, new, sine(sizes[size], 5.0, args.seconds), (-100.0, 250.0))
            low, high = wide_run.voltage.min(), wide_run.voltage.max()
            print(f"(b), new, 5 Hz: unlimited, the servo asks {low:.1f} .. {high:.1f} V")
            results["tracking"][f"{size} / voltage asked unlimited"] = [float(low), float(high)]
    common_size = within(*common)
    print(
        "\nrobustness on (b), designed on (b) as configured: 5 Hz RMS, % of the range; the "
        f"common sine: {common_size[0] * 1e3:.3f} mm pp about {common_size[1] * 1e3:.3f} mm "
        f"({REACH_SHARE:.0%} of {mm(common)}, what every plant here reaches); the 8 mm sines "
        "beyond the stroke, plain / clipped to the plant's reach / clipped where the drive's "
        "limits left the stage"
    )
    rows = {"common": common_size} | {name: sizes[name] for name in chosen if name in BEYOND}
    print(f"{'mismatch':<16}{'sine':<15}{'today':>25}{'new':>25}{'observer':>25}   reaches")
    for mismatch, params in MISMATCHES.items():
        for size, dims in rows.items():
            clip = reach[mismatch] if size in BEYOND else None
            row = {
                name: track(
                    params, strategy, dims, 5.0, args.seconds, args.measure, REALISTIC, clip
                )
                for name, strategy in (("today", BEFORE), ("new", new), ("observer", observer))
            }
            results["robustness"][f"{mismatch} / {size}"] = row
            cells = ""
            for name in ("today", "new", "observer"):
                r = row[name]
                cell = f"{r['rms_error_percent']:.3f}"
                if clip is not None:
                    cell += f" / {r['clipped_rms_percent']:.3f} / {r['limit_rms_percent']:.3f}"
                cells += f"{cell:>25}"
            print(f"{mismatch:<16}{size:<15}{cells}   {mm(reach[mismatch])}")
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
