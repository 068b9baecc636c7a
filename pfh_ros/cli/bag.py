"""``pfh-bag``: look at, repair and replay rosbag2 MCAP bags.

``pfh-bag info BAG`` prints what ``ros2 bag info`` prints for the bag; ``pfh-bag repair BAG``
completes a bag left by a killed recorder; ``pfh-bag play BAG`` runs replay_node on it (the only
subcommand that needs ROS: rclpy is imported for it alone). A bag that cannot be read exits with
status 2 and a one-line message.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Sequence

from pfh_ros.bag.errors import BagError
from pfh_ros.bag.info import format_bag_info
from pfh_ros.bag.reader import BagReader
from pfh_ros.bag.repair import repair
from pfh_ros.cli.output import closed_stdout_ok

CLOCK_HZ = 40.0  # the frequency of `pfh-bag play --clock` without a value (as `ros2 bag play`)


def _info(args: argparse.Namespace) -> int:
    """``pfh-bag info``: print what the bag holds."""
    print(format_bag_info(args.bag, custom_data=args.custom_data))
    return 0


def _repair(args: argparse.Namespace) -> int:
    """``pfh-bag repair``: complete the bag and print what was done."""
    report = repair(args.bag)
    if not report.repaired and not report.metadata_written:
        print(
            f"{args.bag}: complete, nothing to repair ({report.message_count} messages; "
            "every chunk and the summary pass their CRC)"
        )
        return 0
    for path in report.repaired:
        result = report.files[path.name]
        of = "" if result.expected_messages is None else f" of {result.expected_messages}"
        print(
            f"repaired {path}: kept {result.kept_messages}{of} messages in "
            f"{result.kept_chunks} chunks (the damaged original is {path.name}.damaged)"
        )
        for dropped in result.dropped:
            print(f"  {dropped.describe(result.chunks)}")
    if report.metadata_written:
        print(f"wrote {args.bag}/metadata.yaml")
    print(f"{args.bag}: {report.message_count} messages")
    return 0


def play_arguments(args: argparse.Namespace) -> list[str]:
    """The ``--ros-args`` of replay_node for the options of ``pfh-bag play``; options left out
    keep replay_node's defaults (``config/replay.yaml``)."""
    values = {
        "bag": str(args.bag),
        "rate": args.rate,
        "loop": args.loop or None,
        "start_offset": args.start_offset,
        "start_paused": args.start_paused or None,
        "wait_for_subscribers": args.wait_for_subscribers,
        "clock_frequency": args.clock,
        "topics_regex": "|".join(re.escape(t) for t in args.topics) if args.topics else None,
    }
    ros_args = ["--ros-args"]
    for name, value in values.items():
        if value is not None:
            ros_args += ["-p", f"{name}:={json.dumps(value)}"]
    for rule in args.remap:
        ros_args += ["-r", rule]
    return ros_args


def _play(args: argparse.Namespace) -> int:
    """``pfh-bag play``: replay_node on the bag (checked readable first); its exit status."""
    from pfh_ros.nodes.replay_node import main as replay_main

    BagReader(args.bag).close()
    return replay_main(["pfh-bag", *play_arguments(args)])


def parser() -> argparse.ArgumentParser:
    """The ``pfh-bag`` argument parser."""
    top = argparse.ArgumentParser(prog="pfh-bag", description=__doc__.split("\n\n")[0])
    commands = top.add_subparsers(dest="command", required=True)
    info = commands.add_parser("info", help="print what a bag holds")
    info.add_argument("bag", help="a bag folder or a .mcap file")
    info.add_argument(
        "--custom-data",
        action="store_true",
        help="also print the bag's custom data (ros2 bag info does not)",
    )
    info.set_defaults(run=_info)
    fix = commands.add_parser("repair", help="complete a bag left by a killed recorder")
    fix.add_argument("bag", help="a bag folder or a .mcap file")
    fix.set_defaults(run=_repair)
    play = commands.add_parser("play", help="republish a bag with its recorded timing (ROS)")
    play.add_argument("bag", help="a bag folder or a .mcap file")
    play.add_argument("--rate", type=float, help="speed factor")
    play.add_argument("--loop", action="store_true", help="start again at the end")
    play.add_argument(
        "--start-offset",
        type=float,
        metavar="S",
        help="start S seconds after the bag's first message",
    )
    play.add_argument("--topics", nargs="+", metavar="TOPIC", help="play only these topics")
    play.add_argument(
        "--remap",
        action="append",
        default=[],
        metavar="FROM:=TO",
        help="publish topic FROM as TO (repeatable)",
    )
    play.add_argument(
        "--clock",
        type=float,
        nargs="?",
        const=CLOCK_HZ,
        metavar="HZ",
        help=f"publish /clock in bag time, at HZ ({CLOCK_HZ:g} Hz if not given)",
    )
    play.add_argument(
        "--wait-for-subscribers",
        type=int,
        metavar="N",
        help="wait until every topic has N subscribers before playing",
    )
    play.add_argument(
        "--start-paused", action="store_true", help="wait for the ~/resume service before playing"
    )
    play.set_defaults(run=_play)
    return top


@closed_stdout_ok
def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``pfh-bag``: ``argv`` the arguments after the program's name (default:
    :data:`sys.argv`'s); returns the exit status."""
    args = parser().parse_args(argv)
    try:
        return args.run(args)
    except BagError as error:
        print(f"pfh-bag: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
