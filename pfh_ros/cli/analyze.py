"""``pfh-analyze``: the paper's Table 3, Fig. 2 and (for an amplitude sweep) Fig. 3 from a bag.

The analysis is :mod:`pfh_ros.analysis.recording`; this module parses the command line, prints
the summary (``--json``: the same object as ``pfh-sim --json``) and writes the plots.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from pfh_ros.analysis.recording import AnalyzeSettings, analyze, format_sweep
from pfh_ros.analysis.summary import format_table3
from pfh_ros.analysis.tracking import format_tracking
from pfh_ros.bag import BagError
from pfh_ros.cli.output import closed_stdout_ok
from pfh_ros.config import ConfigError


def build_parser() -> argparse.ArgumentParser:
    """The ``pfh-analyze`` argument parser."""
    parser = argparse.ArgumentParser(
        prog="pfh-analyze",
        description="Table 3 (and Fig. 2, Fig. 3 for an amplitude sweep) of the paper from a "
        "recorded bag. Topics default to config/analyze.yaml.",
    )
    parser.add_argument("bag", type=Path, help="a bag folder or a .mcap file")
    parser.add_argument(
        "--json", action="store_true", help="print one JSON object (as pfh-sim --json)"
    )
    parser.add_argument(
        "--plot",
        type=Path,
        metavar="OUT.png",
        help="write Fig. 2 there (and Fig. 3 beside it as OUT_fig3.png for a sweep, the "
        "reference, actual and error as OUT_tracking.png for a servo recording)",
    )
    parser.add_argument("--displacements-topic", metavar="TOPIC", help="JointState topic")
    parser.add_argument("--voltage-topic", metavar="TOPIC", help="Float64 voltage topic")
    return parser


@closed_stdout_ok
def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``pfh-analyze``; bad input exits 2 with one line on stderr."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        options = {
            "displacements_topic": args.displacements_topic,
            "voltage_topics": [args.voltage_topic] if args.voltage_topic else None,
        }
        settings = AnalyzeSettings.load(overrides=options)
        summary, recording = analyze(args.bag, settings)
        if args.plot:
            from pfh_ros.analysis.plots import plot_fig2, plot_fig3

            plot_fig2(
                recording.time,
                recording.voltage,
                recording.positions,
                args.plot,
                f"{args.bag.name}: {recording.source}",
            )
            if recording.tracked is not None:
                from pfh_ros.analysis.plots import plot_tracking

                t = recording.tracked
                plot_tracking(
                    t.time,
                    t.reference,
                    t.position,
                    args.plot.with_name(f"{args.plot.stem}_tracking{args.plot.suffix}"),
                    f"{args.bag.name}: servo on {t.joint}",
                )
            if "sweep" in summary:
                plot_fig3(
                    summary["sweep"],
                    args.plot.with_name(f"{args.plot.stem}_fig3{args.plot.suffix}"),
                    args.bag.name,
                )
    except (BagError, ConfigError, OSError) as exc:
        parser.exit(2, f"pfh-analyze: error: {exc}\n")
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_table3(summary))
        if "sweep" in summary:
            print(format_sweep(summary["sweep"]))
        if "tracking" in summary:
            print(format_tracking(summary["tracking"], f"servo on {summary['tracking']['joint']}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
