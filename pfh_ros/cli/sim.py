"""``pfh-sim``: the actuator simulated offline, with the paper's Table 3 and Fig. 2.

Every default comes from ``config/``: the drive from ``waveform.yaml`` (the generator's
signal times the amplifier gain), the model from ``actuator.yaml``, the run from ``sim.yaml``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pfh_ros.analysis.simulation import (
    ServoSimulation,
    SimSettings,
    Simulation,
    model_label,
    simulate,
    simulate_servo,
    small_signal_responses,
)
from pfh_ros.analysis.summary import format_table3
from pfh_ros.analysis.tracking import format_tracking
from pfh_ros.cli.output import closed_stdout_ok
from pfh_ros.config import ConfigError
from pfh_ros.device_settings import DeviceSettings, load_actuator_file
from pfh_ros.model.names import HOLDS, STAGES
from pfh_ros.model.params import HYSTERESIS_MODELS, ActuatorParams
from pfh_ros.servo import load_servo_settings
from pfh_ros.waveform.shapes import KINDS, Waveform, load_drive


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
        "--servo",
        action="store_true",
        help="run the servo (servo.* of the parameter file) on a position waveform of the drive's "
        "shape and frequency; prints the tracking instead of the table (rate: actuator_node's)",
    )
    parser.add_argument(
        "--position-pp", type=float, metavar="M", help="--servo: peak to peak (default: sim.yaml)"
    )
    parser.add_argument(
        "--position-offset", type=float, metavar="M", help="--servo: offset (default: sim.yaml)"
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


def _write_csv(path: Path, run: Simulation) -> None:
    """Every sample of ``run``: time, drive voltage and each stage's position, velocity and
    force."""
    stages = run.stages
    header = ",".join(
        ["t_s", "voltage_v"]
        + [f"{s}_position_m" for s in STAGES]
        + [f"{s}_velocity_m_per_s" for s in STAGES]
        + [f"{s}_force_n" for s in STAGES]
    )
    try:
        np.savetxt(
            path,
            np.column_stack(
                [run.time, run.voltage, stages.position, stages.velocity, stages.force]
            ),
            delimiter=",",
            header=header,
            comments="",
            fmt="%.10g",
        )
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(path)) from None


def _write_figures(args: argparse.Namespace, run: Simulation) -> None:
    """The Fig. 2, loop and Bode figures that ``args`` ask for."""
    drive, params = run.drive, run.params
    if args.plot:
        from pfh_ros.analysis.plots import plot_fig2

        reading = (
            "flexure loading (Sec. 2.2.2)" if params.flexure_loading else "bond graph (Fig. 1a)"
        )
        plot_fig2(
            run.time,
            run.voltage,
            run.stages.position,
            args.plot,
            f"{drive.waveform} {drive.amplitude_pp:g} Vpp, {drive.offset:g} V offset, "
            f"{drive.frequency:g} Hz; {reading}",
        )
    if args.loop:
        if run.last_cycle is None:
            raise ConfigError("--loop", "needs a periodic drive of at least one full cycle")
        from pfh_ros.analysis.plots import plot_loop

        cycle = run.last_cycle
        plot_loop(
            run.stack_voltage[cycle],
            run.stages.position[cycle],
            np.array(list(run.summary["loop_width"].values())),
            args.loop,
            f"{drive.waveform} {drive.amplitude_pp:g} Vpp, {drive.frequency:g} Hz; "
            f"{model_label(params)}",
        )
    if args.bode:
        from pfh_ros.analysis.plots import plot_bode

        frequency = np.geomspace(1.0, 1e5, 2000)
        plot_bode(
            frequency,
            small_signal_responses(params, frequency),
            args.bode,
            "small-signal response per stage",
        )


def _write_servo(args: argparse.Namespace, result: ServoSimulation) -> None:
    """``--servo``'s CSV (t, reference, position, voltage) and plot, as ``args`` ask."""
    run, shape = result.run, result.reference
    if args.csv:
        try:
            np.savetxt(
                args.csv,
                np.column_stack([result.time, run.reference, run.position, run.voltage]),
                delimiter=",",
                header="t_s,reference_m,position_m,voltage_v",
                comments="",
                fmt="%.10g",
            )
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, str(args.csv)) from None
    if args.plot:
        from pfh_ros.analysis.plots import plot_tracking

        plot_tracking(
            result.time,
            run.reference,
            run.position,
            args.plot,
            f"servo on {result.servo.stage}: {shape.waveform} {shape.amplitude_pp * 1e3:g} mm "
            f"pp, {shape.frequency:g} Hz",
        )


def run_servo(
    args: argparse.Namespace, params: ActuatorParams, device: DeviceSettings
) -> dict[str, Any]:
    """``--servo``: the servo on the model following a position waveform of the drive's shape
    and frequency; returns the tracking report and writes the CSV and plot."""
    overrides = {
        "duration": args.duration,
        "rate": args.rate if args.rate is not None else device.rate_hz,
        "discretisation": args.hold,
        "servo_position_pp": args.position_pp,
        "servo_position_offset": args.position_offset,
    }
    settings = SimSettings.load(overrides=overrides)
    shape = dataclasses.replace(
        _drive(args),
        amplitude_pp=settings.servo_position_pp,
        offset=settings.servo_position_offset,
    )
    result = simulate_servo(
        params,
        load_servo_settings(*args.params),
        shape,
        settings.duration,
        settings.rate,
        device,
        settings.discretisation,
    )
    _write_servo(args, result)
    return result.summary


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Simulate as ``args`` say; returns the Table 3 summary (the tracking with ``--servo``)
    and writes the CSV and figures."""
    params, device = load_actuator_file(*args.params)
    if args.flexure_loading:
        params = params.replace(flexure_loading=True)
    if args.hysteresis:
        params = params.replace(hysteresis_model=args.hysteresis)
    if args.servo:
        return run_servo(args, params, device)
    overrides = {"duration": args.duration, "rate": args.rate, "discretisation": args.hold}
    settings = SimSettings.load(overrides=overrides)
    result = simulate(
        params, _drive(args), settings.duration, settings.rate, settings.discretisation
    )
    if args.csv:
        _write_csv(args.csv, result)
    _write_figures(args, result)
    return result.summary


@closed_stdout_ok
def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``pfh-sim``: ``argv`` the arguments after the program's name (default:
    :data:`sys.argv`'s); returns the exit status (2 for bad options, parameters or outputs)."""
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
    if args.json:
        print(text)
    elif args.servo:
        print(format_tracking(summary, f"servo on {summary['stage']}"))
    else:
        print(format_table3(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
