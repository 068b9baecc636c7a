"""``pfh-sim``: the actuator simulated offline, with the paper's Table 3 and Fig. 2.

Every default comes from ``config/``: the drive from ``waveform.yaml`` (the generator's
signal times the amplifier gain), the model from ``actuator.yaml``, the run from ``sim.yaml``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from pfh_ros.analysis.summary import format_table3, hysteresis_width, table3
from pfh_ros.cli.output import closed_stdout_ok
from pfh_ros.config import ConfigError, ParamSpec, check_mapping, load_settings
from pfh_ros.device import check_discretisation, load_actuator_file
from pfh_ros.model.linear import HOLDS, STAGES, ActuatorModel
from pfh_ros.model.params import HYSTERESIS_MODELS
from pfh_ros.model.protocol import make_model
from pfh_ros.waveform.shapes import KINDS, Waveform, load_drive

SIM_SPECS: dict[str, ParamSpec] = {
    s.name: s
    for s in (
        ParamSpec("duration", float, "simulated time", "s", minimum=0.0, exclusive_minimum=True),
        ParamSpec(
            "rate",
            float,
            "simulation rate, the step being 1/rate",
            "Hz",
            minimum=0.0,
            exclusive_minimum=True,
            maximum=1e8,
        ),
        ParamSpec("discretisation", str, "input hold between samples", choices=HOLDS),
    )
}


#: The most samples one run may have (duration * rate): a run holds about 120 bytes a sample
#: (measured: 1e6 samples peak at 220 MB), so this bounds it near 600 MB; longer runs are
#: refused before anything is allocated.
MAX_SAMPLES = 5_000_000


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pfh-sim",
        description="Simulate the piezo-flexural-hydraulic actuator offline and print the "
        "paper's Table 3. Options left out take their values from the package's config/ files.",
    )
    parser.add_argument("--waveform", choices=KINDS, help="drive shape (default: waveform.yaml)")
    parser.add_argument(
        "--amplitude-pp",
        type=float,
        metavar="V",
        help="drive amplitude at the stack, peak to peak "
        "(default: waveform.yaml x amplifier gain)",
    )
    parser.add_argument(
        "--offset", type=float, metavar="V", help="drive offset at the stack (default: as above)"
    )
    parser.add_argument(
        "--frequency", type=float, metavar="HZ", help="drive frequency (default: waveform.yaml)"
    )
    parser.add_argument(
        "--duration", type=float, metavar="S", help="simulated time (default: sim.yaml)"
    )
    parser.add_argument(
        "--rate", type=float, metavar="HZ", help="simulation rate (default: sim.yaml)"
    )
    parser.add_argument(
        "--hold", choices=HOLDS, help="input hold between samples (default: sim.yaml)"
    )
    parser.add_argument(
        "--params",
        type=Path,
        action="append",
        default=[],
        metavar="FILE",
        help="actuator parameter file laid over actuator.yaml; give it again to lay another "
        "over that (e.g. actuator_realistic.yaml)",
    )
    parser.add_argument(
        "--flexure-loading",
        action="store_true",
        help="let the flexure stiffness load the stack (Section 2.2.2 of the paper)",
    )
    parser.add_argument(
        "--hysteresis",
        choices=HYSTERESIS_MODELS,
        help="override the parameter file's hysteresis model (default: as the file says)",
    )
    parser.add_argument("--csv", type=Path, metavar="OUT", help="write every sample to a CSV file")
    parser.add_argument("--plot", type=Path, metavar="OUT.png", help="write a Fig. 2-like PNG")
    parser.add_argument(
        "--loop",
        type=Path,
        metavar="OUT.png",
        help="write the hysteresis loop (each stage against the stack voltage, last cycle)",
    )
    parser.add_argument(
        "--bode",
        type=Path,
        metavar="OUT.png",
        help="write the Bode diagram of each stage (small signal, with the paper's model)",
    )
    parser.add_argument(
        "--json", action="store_true", help="print one JSON object instead of the table"
    )
    return parser


def _drive(args: argparse.Namespace) -> Waveform:
    generator, gain = load_drive()
    drive = generator.scaled(gain)
    changes = {
        "waveform": args.waveform,
        "amplitude_pp": args.amplitude_pp,
        "offset": args.offset,
        "frequency": args.frequency,
    }
    return dataclasses.replace(drive, **{k: v for k, v in changes.items() if v is not None})


def run(args: argparse.Namespace) -> dict:
    """Simulate as ``args`` say; returns the Table 3 summary and writes the CSV and plot."""
    settings = load_settings(SIM_SPECS, "sim.yaml")
    overrides = {"duration": args.duration, "rate": args.rate, "discretisation": args.hold}
    settings = check_mapping(
        SIM_SPECS, {**settings, **{k: v for k, v in overrides.items() if v is not None}}
    )
    params, _ = load_actuator_file(*args.params)
    if args.flexure_loading:
        params = params.replace(flexure_loading=True)
    if args.hysteresis:
        params = params.replace(hysteresis_model=args.hysteresis)
    drive = _drive(args)
    check_discretisation(
        make_model(params).discretise(1.0 / settings["rate"], settings["discretisation"])
    )
    samples = round(settings["duration"] * settings["rate"])
    if samples > MAX_SAMPLES:
        raise ConfigError(
            "duration",
            f"{settings['duration']!r} s at {settings['rate']!r} Hz is {samples} samples, more "
            f"than the {MAX_SAMPLES} one run may hold (MAX_SAMPLES): shorten it or lower the rate",
        )
    if samples < 2:
        raise ConfigError(
            "duration",
            f"{settings['duration']!r} s at {settings['rate']!r} Hz gives fewer than 2 samples",
        )
    t = np.arange(samples) / settings["rate"]
    voltage = drive(t)
    # Start at rest under the first sample's voltage, as after a long hold: no switch-on ringing.
    model = make_model(params)
    discrete = model.discretise(1.0 / settings["rate"], settings["discretisation"])
    trajectory = discrete.simulate(voltage, model.rest_state(voltage[0]))
    stack_voltage = trajectory.stack_voltage
    stages = trajectory.stages
    summary = table3(voltage, stages.position)
    summary["effects"] = list(params.effects)
    cycle = t >= t[-1] - 1.0 / drive.frequency - 0.5 / settings["rate"]
    rises = np.diff(stack_voltage[cycle])
    if (
        t[-1] >= 1.0 / drive.frequency
        and np.count_nonzero(rises > 0) > 1
        and np.count_nonzero(rises < 0) > 1
    ):
        widths = hysteresis_width(stack_voltage[cycle], stages.position[cycle])
        summary["loop_width"] = dict(zip(STAGES, widths.tolist()))
    if args.csv:
        header = ",".join(
            ["t_s", "voltage_v"]
            + [f"{s}_position_m" for s in STAGES]
            + [f"{s}_velocity_m_per_s" for s in STAGES]
            + [f"{s}_force_n" for s in STAGES]
        )
        try:
            np.savetxt(
                args.csv,
                np.column_stack([t, voltage, stages.position, stages.velocity, stages.force]),
                delimiter=",",
                header=header,
                comments="",
                fmt="%.10g",
            )
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, str(args.csv)) from None
    if args.plot:
        from pfh_ros.analysis.plots import plot_fig2

        reading = (
            "flexure loading (Sec. 2.2.2)" if params.flexure_loading else "bond graph (Fig. 1a)"
        )
        plot_fig2(
            t,
            voltage,
            stages.position,
            args.plot,
            f"{drive.waveform} {drive.amplitude_pp:g} Vpp, {drive.offset:g} V offset, "
            f"{drive.frequency:g} Hz; {reading}",
        )
    label = ", ".join(params.effects) if params.effects else "paper's model"
    if args.loop:
        if "loop_width" not in summary:
            raise ConfigError("--loop", "needs a periodic drive of at least one full cycle")
        from pfh_ros.analysis.plots import plot_loop

        plot_loop(
            stack_voltage[cycle],
            stages.position[cycle],
            np.array(list(summary["loop_width"].values())),
            args.loop,
            f"{drive.waveform} {drive.amplitude_pp:g} Vpp, {drive.frequency:g} Hz; {label}",
        )
    if args.bode:
        from pfh_ros.analysis.plots import plot_bode

        frequency = np.geomspace(1.0, 1e5, 2000)
        responses = {"paper's model": ActuatorModel(params).frequency_response(frequency)}
        if params.effects:
            responses[f"configured ({label})"] = model.frequency_response(frequency)
        plot_bode(frequency, responses, args.bode, "small-signal response per stage")
    return summary


@closed_stdout_ok
def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        summary = run(args)
        text = json.dumps(summary, indent=2, allow_nan=False) if args.json else None
    except ConfigError as exc:
        parser.exit(2, f"pfh-sim: error: {exc}\n")
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        parser.exit(2, f"pfh-sim: error: {where}cannot write: {exc.strerror or exc}\n")
    except ValueError:
        parser.exit(2, "pfh-sim: error: the simulation gave a value that is not finite\n")
    print(text if args.json else format_table3(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
