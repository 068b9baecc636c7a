"""``pfh-fit``: the actuator model calibrated from a recording (voltage and displacement).

The fit is :mod:`pfh_ros.analysis.fit`; this module checks the command line, reads the bags,
prints the report (a table, or ``--json``: one object), writes the parameter file and the plot.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pfh_ros.analysis.fit import MODELS, FitError, FitSettings, fit, load_samples
from pfh_ros.analysis.recording import AnalyzeSettings
from pfh_ros.bag import BagError
from pfh_ros.cli.output import closed_stdout_ok
from pfh_ros.config import ConfigError
from pfh_ros.device_settings import load_actuator_file
from pfh_ros.model.names import STAGES
from pfh_ros.model.params import MODEL_SPECS, ActuatorParams


def format_report(report: dict[str, Any]) -> str:
    """The report as a table."""
    interval = f"{100 * report['confidence']:g} % interval"
    lines = [
        f"pfh-fit: {report['source']}, {report['samples']} samples at {report['rate_hz']:g} Hz, "
        f"stages {', '.join(report['stages'])}, model {report['model']}",
        f"{'parameter':<28}{'value':>14}{interval:>30}  {'unit':<10}determined",
    ]

    def row(e: dict[str, Any]) -> str:
        value = "-" if e["value"] is None else f"{e['value']:.6g}"
        interval = (
            f"[{e['ci_low']:.6g}, {e['ci_high']:.6g}]" if e["ci_low"] is not None else e["note"]
        )
        flag = "yes" if e["determined"] else "no"
        if e["ci_low"] is None:
            return f"{e['name']:<28}{value:>14}  {flag:<4}{interval}"
        note = f"  {e['note']}" if e["note"] else ""
        return f"{e['name']:<28}{value:>14}{interval:>30}  {e['unit']:<10}{flag}{note}"

    lines += [row(e) for e in report["parameters"]]
    lines.append("derived")
    lines += [row(e) for e in report["derived"]]
    for name, value in report["sensor_offsets_m"].items():
        lines.append(f"{'sensor offset ' + name:<28}{value:>14.6g}  m")
    for which, errors in report["rms"].items():
        for stage, e in errors.items():
            lines.append(
                f"RMS error ({which}) {stage}: {e['m']:.4g} m, "
                f"{e['percent_of_stroke']:.4g} % of stroke"
            )
    for stage, sigma in report["noise_m"].items():
        lines.append(
            f"noise ({report['noise_method']}) {stage}: {sigma:.4g} m; residual "
            f"{report['residual_to_noise'][stage]:.3g} times it, correlated over "
            f"{report['residual_correlation'][stage]:.3g} samples (the noise "
            f"{report['noise_correlation'][stage]:.3g})"
        )
    lines.append(f"verdict: {report['verdict']}: {report['reason']}")
    lines += report["notes"]
    lines.append(f"{report['evaluations']} simulations in {report['fit_time_s']:.2f} s")
    return "\n".join(lines)


def _number(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        text = repr(value)
        mantissa, _, exponent = text.partition("e")
        if "." not in mantissa:
            mantissa += ".0"
        return mantissa + ("e" + exponent if exponent else "")
    if isinstance(value, str):
        return value
    return str(value)


def parameter_file(params: ActuatorParams, header: Sequence[str]) -> str:
    """The ``model`` section of ``params`` as a parameter file in the form of
    ``config/actuator.yaml`` (``/**: ros__parameters: model:``), ``header`` as comments."""
    lines = [f"# {h}" for h in header]
    lines += ["/**:", "  ros__parameters:", "    model:"]
    for name, value in params.as_dict().items():
        spec = MODEL_SPECS[name]
        text = f"      {name}: {_number(value)}"
        comment = f"{spec.unit:<8}  {spec.description}" if spec.unit else spec.description
        lines.append(f"{text:<43} # {comment}")
    return "\n".join(lines) + "\n"


def check_stages(requested: Sequence[str]) -> tuple[str, ...]:
    """``requested`` as known stage names in chain order; a ConfigError for an unknown one."""
    unknown = [s for s in requested if s not in STAGES]
    if unknown or not requested:
        raise ConfigError("--stages", f"{','.join(requested)!r}: expected some of psa,apa,pha")
    return tuple(s for s in STAGES if s in requested)


def build_parser() -> argparse.ArgumentParser:
    """The ``pfh-fit`` argument parser."""
    parser = argparse.ArgumentParser(
        prog="pfh-fit",
        description="Fit the actuator model to a recorded bag (voltage and displacement) and "
        "write a parameter file that actuator_node and pfh-sim load. Defaults: "
        "config/fit.yaml; topics: config/analyze.yaml.",
    )
    parser.add_argument("bag", type=Path, help="a bag folder or a .mcap file")
    parser.add_argument("--model", choices=tuple(MODELS), help="hysteresis model (fit.yaml)")
    parser.add_argument("--creep", action="store_true", help="fit the creep (needs a hold)")
    parser.add_argument(
        "--friction", action="store_true", help="fit the output seal's Coulomb friction"
    )
    parser.add_argument(
        "--stages", metavar="LIST", help="measured stages to fit, e.g. pha or psa,apa,pha"
    )
    parser.add_argument("--voltage-topic", metavar="TOPIC", help="Float64 voltage topic")
    parser.add_argument(
        "--displacements-topic", metavar="TOPIC", help="JointState (or one stage's Float64)"
    )
    parser.add_argument(
        "--params",
        type=Path,
        action="append",
        default=[],
        metavar="FILE",
        help="base parameter file: what is not fitted, laid over actuator.yaml; give it again "
        "to lay another over that (as actuator_node's --params-file)",
    )
    parser.add_argument(
        "--holdout", type=Path, metavar="BAG2", help="a second recording to check the fit on"
    )
    parser.add_argument("--out", type=Path, metavar="FILE.yaml", help="write the parameters")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument(
        "--strict",
        action="store_true",
        help="exit 3 (and write no --out) unless the verdict is ok",
    )
    parser.add_argument(
        "--plot", type=Path, metavar="OUT.png", help="measured and predicted, and the residual"
    )
    return parser


@closed_stdout_ok
def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``pfh-fit``; bad input exits 2 with one line on stderr, a failed fit
    (and with ``--strict`` one not trusted) 3."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        settings = FitSettings.load()
        topics = AnalyzeSettings.load()
        displacements = args.displacements_topic or topics.displacements_topic
        voltages = [args.voltage_topic] if args.voltage_topic else topics.voltage_topics
        stages = check_stages(args.stages.split(",")) if args.stages else None
        base, _ = load_actuator_file(*args.params)
        samples = load_samples(args.bag, displacements, voltages, stages, settings)
        result = fit(
            samples,
            base,
            args.model or settings.model,
            settings,
            creep=args.creep,
            friction=args.friction,
        )
        if args.holdout:
            other = load_samples(args.holdout, displacements, voltages, stages, settings)
            result.rms["holdout"] = result.holdout(other, settings)
        report = result.report()
        if report["verdict"] == "failed":
            parser.exit(3, f"pfh-fit: {args.bag}: {report['reason']}\n")
        refused = args.strict and report["verdict"] != "ok"
        if args.out and not refused:
            worst = max(e["percent_of_stroke"] for e in report["rms"]["fit"].values())
            args.out.write_text(
                parameter_file(
                    result.params,
                    [
                        f"Fitted by pfh-fit to {args.bag} ({result.model}, stages "
                        f"{', '.join(samples.stages)}): RMS error {worst:.3g} % of stroke.",
                        "The model section of config/actuator.yaml: actuator_node "
                        "(--params-file) and pfh-sim --params read it.",
                    ],
                )
            )
        if args.plot:
            from pfh_ros.analysis.plots import plot_fit

            plot_fit(
                samples.index * samples.dt,
                samples.stages,
                samples.measured,
                result.prediction,
                args.plot,
                f"{args.bag.name}: {result.model}",
            )
    except (FitError, BagError, ConfigError, OSError) as exc:
        parser.exit(2, f"pfh-fit: error: {exc}\n")
    print(json.dumps(report, indent=2) if args.json else format_report(report))
    if refused:
        print(f"pfh-fit: --strict: {report['reason']}", file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":
    sys.exit(main())
