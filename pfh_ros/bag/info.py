"""A bag's summary as text, the report of ``pfh-bag info``: what ``ros2 bag info`` prints.

The layout follows rosbag2 jazzy's ``rosbag2_py/src/rosbag2_py/format_bag_metadata.cpp``
(``format_bag_meta_data``, which ``ros2bag/verb/info.py`` prints): a blank line first, labels
padded to 19 columns, times in local time as ``%b %e %Y %H:%M:%S.<ns>`` with the seconds since
the epoch, sizes in B/KiB/MiB/GiB/TiB with one decimal (none for bytes), service event topics
(``*/_service_event`` of a ``*/srv/*_Event`` type) left out of the topics and counted as
services. What it reads follows ``rosbag2_cpp/src/rosbag2_cpp/info.cpp`` (``read_metadata``):
a folder's ``metadata.yaml`` with the folder's size (its files, not its subfolders), or a bare
``.mcap`` file's summary and ``rosbag2`` record with the file's size.
"""

from __future__ import annotations

import time
from pathlib import Path

import yaml

from pfh_ros.bag.reader import BagReader

INDENT = " " * 19  # format_bag_metadata.cpp: "The longest info field (Topics with Type:)"
SERVICE_EVENT_TOPIC = "/_service_event"  # rcl's RCL_SERVICE_INTROSPECTION_TOPIC_POSTFIX


def is_service_event_topic(name: str, type_name: str) -> bool:
    """rosbag2_cpp's ``is_service_event_topic`` (``service_utils.cpp``)."""
    return (
        len(name) > len(SERVICE_EVENT_TOPIC)
        and name.endswith(SERVICE_EVENT_TOPIC)
        and len(type_name) > len("_Event")
        and "/srv/" in type_name
        and type_name.endswith("_Event")
    )


def _time_point(ns: int) -> str:
    """``format_time_point``: date and time in local time, then the seconds since the epoch."""
    seconds, fraction = divmod(ns, 1_000_000_000)
    local = time.localtime(seconds)
    return (
        f"{time.strftime('%b %e %Y', local)} {time.strftime('%H:%M:%S', local)}.{fraction:09d}"
        f" ({seconds}.{fraction:09d})"
    )


def _size(n: int) -> str:
    """``format_file_size``: the largest unit under 1024 of it, up to TiB."""
    size, index = float(n), 0
    while size >= 1024 and index < 4:
        size /= 1024
        index += 1
    unit = ("B", "KiB", "MiB", "GiB", "TiB")[index]
    return f"{size:.0f} {unit}" if index == 0 else f"{size:.1f} {unit}"


def _lines(items: list[str], indent: str) -> str:
    """Items one per line, every one after the first indented (an empty list: nothing)."""
    return f"\n{indent}".join(items)


def format_bag_info(path: str | Path, custom_data: bool = False) -> str:
    """What ``ros2 bag info`` prints for the bag at ``path`` (a folder or a ``.mcap`` file),
    without the newline ``print`` adds; ``custom_data`` adds the bag's custom data after it
    (``ros2 bag info`` does not show it).

    Raises :class:`~pfh_ros.bag.errors.BagError` for a bag that cannot be read.
    """
    path = Path(path)
    with BagReader(path) as reader:
        info = reader.info
        if path.is_dir():
            files = [f.path for f in info.files]
            size = sum(p.stat().st_size for p in path.iterdir() if p.is_file())
            distro = info.ros_distro
        else:
            files = [str(path)]
            size = path.stat().st_size
            record = reader.metadata_records.get("rosbag2", {}).get("serialized_metadata")
            try:
                distro = (yaml.safe_load(record) or {}).get("ros_distro", "") if record else ""
            except (yaml.YAMLError, AttributeError):
                distro = ""
    start, end = info.start_time, info.end_time
    topics = [t for t in info.topics.values() if not is_service_event_topic(t.name, t.type)]
    services = [t for t in info.topics.values() if is_service_event_topic(t.name, t.type)]
    seconds, fraction = divmod(end - start, 1_000_000_000)
    text = (
        "\n"
        f"Files:             {_lines(files, INDENT)}\n"
        f"Bag size:          {_size(size)}\n"
        "Storage id:        mcap\n"
        f"ROS Distro:        {distro or 'unknown'}\n"
        f"Duration:          {seconds}.{fraction:09d}s\n"
        f"Start:             {_time_point(start)}\n"
        f"End:               {_time_point(end)}\n"
        f"Messages:          {info.message_count - sum(t.message_count for t in services)}\n"
        "Topic information: "
        + _lines(
            [
                f"Topic: {t.name} | Type: {t.type} | Count: {t.message_count} | "
                f"Serialization Format: {t.serialization_format}"
                for t in topics
            ],
            INDENT,
        )
        + "\n"
        f"Service:           {len(services)}\n"
        "Service information: "
        + (
            _lines(
                [
                    f"Service: {t.name[: -len(SERVICE_EVENT_TOPIC)]} | "
                    f"Type: {t.type[: -len('_Event')]} | Event Count: {t.message_count} | "
                    f"Serialization Format: {t.serialization_format}"
                    for t in services
                ],
                INDENT + "  ",
            )
            + "\n"
            if services
            else ""
        )
    )
    if custom_data and info.custom_data:
        text += ("" if text.endswith("\n") else "\n") + "Custom data:"
        text += "".join(f"\n  {key}: {value}" for key, value in sorted(info.custom_data.items()))
    return text
