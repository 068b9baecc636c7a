"""``pfh-bag``: look at, repair and replay rosbag2 MCAP bags.

``pfh-bag info BAG`` prints what the bag holds (like ``ros2 bag info``); ``pfh-bag repair BAG``
completes a bag left by a killed recorder. A bag that cannot be read exits with status 2 and a
one-line message.
"""
import argparse
import datetime
import sys

from .errors import BagError
from .reader import BagReader
from .repair import repair


def _stamp(ns):
    when = datetime.datetime.fromtimestamp(ns / 1e9, tz=datetime.timezone.utc)
    return f"{when:%b %d %Y %H:%M:%S}.{ns % 1_000_000_000:09d} UTC ({ns // 1_000_000_000}." \
           f"{ns % 1_000_000_000:09d})"


def _size(n):
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{n} B"
        n /= 1024


def info_text(path):
    """The ``pfh-bag info`` report of the bag at ``path``."""
    with BagReader(path) as reader:
        info = reader.info
        lines = [
            f"Files:             {', '.join(f.name for f in reader.files)}",
            f"Bag size:          {_size(sum(f.stat().st_size for f in reader.files))}",
            "Storage id:        mcap",
            f"ROS Distro:        {info.ros_distro or 'unknown'}",
            f"Duration:          {(info.end_time - info.start_time) / 1e9:.9f}s",
            f"Start:             {_stamp(info.start_time)}",
            f"End:               {_stamp(info.end_time)}",
            f"Messages:          {info.message_count}",
        ]
        topics = [f"Topic: {t.name} | Type: {t.type} | Count: {t.message_count} | "
                  f"Serialization Format: {t.serialization_format}" for t in info.topics.values()]
        lines.append("Topic information: " + ("\n                   ".join(topics) or "none"))
        if info.custom_data:
            lines.append("Custom data:")
            lines.extend(f"  {key}: {value}" for key, value in sorted(info.custom_data.items()))
    return "\n".join(lines)


def _info(args):
    print(info_text(args.bag))


def _repair(args):
    report = repair(args.bag)
    if not report.repaired and not report.metadata_written:
        print(f"{args.bag}: complete, nothing to repair ({report.message_count} messages)")
        return
    for path in report.repaired:
        print(f"repaired {path}: kept {report.kept_messages[path.name]} messages "
              f"(the damaged original is {path.name}.damaged)")
    if report.metadata_written:
        print(f"wrote {args.bag}/metadata.yaml")
    print(f"{args.bag}: {report.message_count} messages")


def parser():
    """The ``pfh-bag`` argument parser."""
    top = argparse.ArgumentParser(prog="pfh-bag", description=__doc__.split("\n\n")[0])
    commands = top.add_subparsers(dest="command", required=True)
    info = commands.add_parser("info", help="print what a bag holds")
    info.add_argument("bag", help="a bag folder or a .mcap file")
    info.set_defaults(run=_info)
    fix = commands.add_parser("repair", help="complete a bag left by a killed recorder")
    fix.add_argument("bag", help="a bag folder or a .mcap file")
    fix.set_defaults(run=_repair)
    return top


def main(argv=None):
    """Entry point of ``pfh-bag``; returns the exit status."""
    args = parser().parse_args(argv)
    try:
        args.run(args)
    except BagError as error:
        print(f"pfh-bag: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
