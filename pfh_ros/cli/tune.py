"""``pfh-tune``: the servo's gains designed from an actuator parameter file.

The design is :func:`pfh_ros.tune.design`; this module parses the command line, prints the
gains and the loop's margins, writes the ``servo`` section that actuator_node loads and, where
asked, the loop's Bode diagram and the closed loop's step response.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pfh_ros.cli.fit import _number
from pfh_ros.cli.output import closed_stdout_ok
from pfh_ros.config import ConfigError
from pfh_ros.device_settings import load_actuator_file
from pfh_ros.servo import SERVO_SPECS, load_servo_settings
from pfh_ros.tune import Design, design, load_tune_settings


def build_parser() -> argparse.ArgumentParser:
    """The ``pfh-tune`` argument parser."""
    parser = argparse.ArgumentParser(
        prog="pfh-tune",
        description="Design the servo's gains from an actuator parameter file (pfh-fit's "
        "output included) for the margins of config/tune.yaml, and write the servo section "
        "actuator_node loads (--params-file).",
    )
    parser.add_argument(
        "params", type=Path, nargs="+", metavar="PARAMS", help="actuator parameter file(s)"
    )
    parser.add_argument("--out", type=Path, metavar="FILE.yaml", help="write the servo section")
    parser.add_argument(
        "--settings", type=Path, metavar="FILE", help="design settings (default: tune.yaml)"
    )
    parser.add_argument("--bode", type=Path, metavar="OUT.png", help="the loop's Bode diagram")
    parser.add_argument("--step", type=Path, metavar="OUT.png", help="the closed-loop step")
    parser.add_argument("--json", action="store_true", help="print the design as JSON")
    return parser


def servo_file(section: dict[str, Any], header: Sequence[str]) -> str:
    """The ``servo`` keys of ``section`` that actuator_node declares, as a parameter file
    (``/**: ros__parameters: servo:``), ``header`` as comments."""
    lines = [f"# {h}" for h in header]
    lines += ["/**:", "  ros__parameters:", "    servo:"]
    for name, value in section.items():
        if name in SERVO_SPECS:
            spec = SERVO_SPECS[name]
            text = f"      {name}: {_number(value)}"
            comment = f"{spec.unit:<8}  {spec.description}" if spec.unit else spec.description
            lines.append(f"{text:<43} # {comment}")
    return "\n".join(lines) + "\n"


def report(result: Design) -> dict[str, Any]:
    """The design as a JSON-ready mapping."""
    m = result.margins
    return {
        "servo": result.servo_section(),
        "margins": {
            "phase_margin_deg": m.phase_margin,
            "gain_margin_db": m.gain_margin,
            "gain_crossover_hz": m.gain_crossover,
            "phase_crossover_hz": m.phase_crossover,
            "max_sensitivity": m.max_sensitivity,
        },
    }


def format_report(data: dict[str, Any]) -> str:
    """The design as lines of text."""
    m = data["margins"]
    lines = ["servo:"] + [f"  {k}: {_number(v)}" for k, v in data["servo"].items()]
    lines.append(
        f"margins: phase {m['phase_margin_deg']:.1f} deg at {m['gain_crossover_hz']:.1f} Hz, "
        f"gain {m['gain_margin_db']:.1f} dB at {m['phase_crossover_hz']:.1f} Hz, "
        f"sensitivity peak {m['max_sensitivity']:.2f}"
    )
    return "\n".join(lines)


@closed_stdout_ok
def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``pfh-tune``; bad input exits 2 with one line on stderr."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        settings = load_tune_settings(args.settings)
        params, device = load_actuator_file(*args.params)
        stage = load_servo_settings(*args.params).stage
        dt = 1.0 / device.rate_hz
        result = design(params, stage, dt, settings, device.v_min, device.v_max)
        data = report(result)
        if args.out:
            names = ", ".join(str(p) for p in args.params)
            args.out.write_text(
                servo_file(
                    data["servo"],
                    [
                        f"Designed by pfh-tune from {names} at {device.rate_hz:g} Hz: "
                        + format_report(data).splitlines()[-1],
                        "The servo section of config/actuator.yaml: actuator_node "
                        "(--params-file) reads it.",
                    ],
                )
            )
        if args.bode or args.step:
            from pfh_ros.analysis.plots import plot_servo_loop

            plot_servo_loop(
                params, stage, result, dt, settings.delay_samples, args.bode, args.step
            )
    except (ConfigError, ValueError, OSError) as exc:
        parser.exit(2, f"pfh-tune: error: {' '.join(str(exc).split())}\n")
    print(json.dumps(data, indent=2) if args.json else format_report(data))
    return 0


if __name__ == "__main__":
    sys.exit(main())
