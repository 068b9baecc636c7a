"""A bag's summary as text, the report of ``pfh-bag info`` (as ``ros2 bag info`` prints it)."""

from __future__ import annotations

import datetime
from pathlib import Path

from pfh_ros.bag.reader import BagReader


def _stamp(ns: int) -> str:
    """An instant (ns since the epoch) as date and time in UTC and as seconds."""
    when = datetime.datetime.fromtimestamp(ns / 1e9, tz=datetime.timezone.utc)
    return (
        f"{when:%b %d %Y %H:%M:%S}.{ns % 1_000_000_000:09d} UTC ({ns // 1_000_000_000}."
        f"{ns % 1_000_000_000:09d})"
    )


def _size(n: float) -> str:
    """A size in bytes in the largest binary unit under 1024 of it, up to GiB."""
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{n} B"
        n /= 1024


def format_bag_info(path: str | Path) -> str:
    """What the bag at ``path`` (a folder or a ``.mcap`` file) holds, as ``ros2 bag info``
    prints it: files, size, duration, start and end, counts per topic and the custom data.

    Raises :class:`~pfh_ros.bag.errors.BagError` for a bag that cannot be read.
    """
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
        topics = [
            f"Topic: {t.name} | Type: {t.type} | Count: {t.message_count} | "
            f"Serialization Format: {t.serialization_format}"
            for t in info.topics.values()
        ]
        lines.append("Topic information: " + ("\n                   ".join(topics) or "none"))
        if info.custom_data:
            lines.append("Custom data:")
            lines.extend(f"  {key}: {value}" for key, value in sorted(info.custom_data.items()))
    return "\n".join(lines)
