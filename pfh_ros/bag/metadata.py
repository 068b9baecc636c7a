"""rosbag2 bag metadata (``metadata.yaml`` version 9) and QoS profile text, without ROS.

The field names and order follow rosbag2_storage's ``yaml.hpp`` (``convert<BagMetadata>``) and
``qos.cpp`` (``convert<Rosbag2QoS>``, version 9: policies as strings, durations as
``{sec, nsec}``). One helper builds the mapping, :func:`dump_metadata_yaml` writes
``metadata.yaml``, :func:`serialized_metadata` the text of the MCAP ``rosbag2`` record.

A topic's ``offered_qos_profiles`` has two forms, as in rosbag2 jazzy: in the MCAP channel
metadata it is text (``serialize_rclcpp_qos_vector``: the sequence of profiles dumped to YAML),
in ``metadata.yaml`` and the ``rosbag2`` record (version 9) it is the YAML sequence itself
(``convert<TopicMetadata>::encode``); a string there is what rosbag2 refuses with "Exception on
parsing info file". :class:`TopicInfo` keeps the text; :meth:`BagInfo.as_dict` writes the
sequence.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from pfh_ros.bag.errors import BagError
from pfh_ros.config import ConfigError, parse_yaml

VERSION = 9
STORAGE_IDENTIFIER = "mcap"
SERIALIZATION_FORMAT = "cdr"
ROS_DISTRO = "jazzy"
METADATA_FILE = "metadata.yaml"
TOP_KEY = "rosbag2_bagfile_information"

QOS_KEYS = (
    "history",
    "depth",
    "reliability",
    "durability",
    "deadline",
    "lifespan",
    "liveliness",
    "liveliness_lease_duration",
    "avoid_ros_namespace_conventions",
)


def qos_profiles_yaml(profiles: Iterable[Mapping[str, Any]]) -> str:
    """The ``offered_qos_profiles`` text of a topic: a YAML sequence of rosbag2 v9 profiles.

    Each profile is a mapping with the keys of :data:`QOS_KEYS`, policies as rmw strings
    (``keep_last``, ``reliable``, ...) and durations as ``{"sec": int, "nsec": int}``; a
    missing or unknown key is a :class:`~pfh_ros.bag.errors.BagError` naming it.
    """
    ordered = []
    for profile in profiles:
        missing = [k for k in QOS_KEYS if k not in profile]
        extra = [k for k in profile if k not in QOS_KEYS]
        if missing or extra:
            raise BagError(
                f"QoS profile: missing keys {missing}, unknown keys {extra}; "
                f"expected exactly {list(QOS_KEYS)}"
            )
        ordered.append({k: profile[k] for k in QOS_KEYS})
    return yaml.safe_dump(ordered, sort_keys=False, default_flow_style=False)


def qos_profiles(text: str) -> list[dict[str, Any]]:
    """The profiles of an ``offered_qos_profiles`` text as the YAML sequence version 9 writes
    (an empty text: no profiles); a :class:`~pfh_ros.bag.errors.BagError` if it is not one."""
    try:
        profiles = yaml.safe_load(text) if text else []
    except yaml.YAMLError as error:
        raise BagError(f"offered_qos_profiles is not YAML: {error}") from None
    if not isinstance(profiles, list) or not all(isinstance(p, dict) for p in profiles):
        raise BagError(f"offered_qos_profiles {text!r} is not a sequence of QoS profiles")
    return [dict(p) for p in profiles]


def _topic_qos_text(meta: Mapping[str, Any], version: int, path: str) -> str:
    """A topic's ``offered_qos_profiles`` read from ``metadata.yaml`` as text: a sequence from
    version 9 on and a string before, as rosbag2's ``convert<TopicMetadata>::decode`` takes
    them."""
    value = meta.get("offered_qos_profiles")
    if version < 9:
        return value or ""
    if not isinstance(value, list):
        raise BagError(
            f"{path}: topic {meta['name']}: offered_qos_profiles is a {type(value).__name__}, "
            "where a version 9 metadata.yaml has a sequence of QoS profiles (rosbag2 refuses "
            "it: 'Exception on parsing info file'); 'pfh-bag repair' rewrites it"
        )
    return qos_profiles_yaml(value) if value else ""


@dataclass
class TopicInfo:
    """One topic of a bag: rosbag2's ``TopicMetadata`` and its message count."""

    name: str
    type: str
    offered_qos_profiles: str = ""
    type_description_hash: str = ""
    serialization_format: str = SERIALIZATION_FORMAT
    message_count: int = 0


@dataclass
class FileInfo:
    """One ``.mcap`` file of a bag: its path relative to the bag folder and its messages."""

    path: str
    message_count: int = 0
    start_time: int = 0
    end_time: int = 0

    def add(self, log_time: int) -> None:
        """Count one message received at ``log_time`` (ns)."""
        if self.message_count == 0 or log_time < self.start_time:
            self.start_time = log_time
        if self.message_count == 0 or log_time > self.end_time:
            self.end_time = log_time
        self.message_count += 1


@dataclass
class BagInfo:
    """What ``metadata.yaml`` says about a bag."""

    topics: dict[str, TopicInfo] = field(default_factory=dict)
    files: list[FileInfo] = field(default_factory=list)
    custom_data: dict[str, str] = field(default_factory=dict)
    ros_distro: str = ROS_DISTRO

    @property
    def message_count(self) -> int:
        """Messages in all files."""
        return sum(f.message_count for f in self.files)

    @property
    def start_time(self) -> int:
        """The earliest log_time in the bag (ns), 0 for an empty bag."""
        times = [f.start_time for f in self.files if f.message_count]
        return min(times) if times else 0

    @property
    def end_time(self) -> int:
        """The latest log_time in the bag (ns), 0 for an empty bag."""
        times = [f.end_time for f in self.files if f.message_count]
        return max(times) if times else 0

    def as_dict(self) -> dict[str, Any]:
        """The mapping rosbag2 serialises, in ``convert<BagMetadata>::encode`` order."""
        return {
            "version": VERSION,
            "storage_identifier": STORAGE_IDENTIFIER,
            "duration": {"nanoseconds": self.end_time - self.start_time},
            "starting_time": {"nanoseconds_since_epoch": self.start_time},
            "message_count": self.message_count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.type,
                        "serialization_format": t.serialization_format,
                        "offered_qos_profiles": qos_profiles(t.offered_qos_profiles),
                        "type_description_hash": t.type_description_hash,
                    },
                    "message_count": t.message_count,
                }
                for t in self.topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [f.path for f in self.files],
            "files": [
                {
                    "path": f.path,
                    "starting_time": {"nanoseconds_since_epoch": f.start_time},
                    "duration": {"nanoseconds": f.end_time - f.start_time},
                    "message_count": f.message_count,
                }
                for f in self.files
            ],
            "custom_data": dict(self.custom_data) or None,
            "ros_distro": self.ros_distro,
        }


def record_custom_data(name: str, data: Mapping[str, Any]) -> dict[str, str]:
    """The ``custom_data`` entries that mirror the MCAP metadata record ``name``: one
    ``"<name>.<key>"`` per key, so that ``metadata.yaml`` holds what the records hold."""
    return {f"{name}.{key}": str(value) for key, value in data.items()}


def custom_data_from_records(records: Mapping[str, Mapping[str, str]]) -> dict[str, str]:
    """``custom_data`` rebuilt from a file's metadata records (``{name: {key: value}}``): the
    mirrored entries of every record, and the ``custom_data`` of its ``rosbag2`` record."""
    custom: dict[Any, Any] = {}
    rosbag2 = records.get("rosbag2", {}).get("serialized_metadata")
    if rosbag2:
        try:
            custom.update(yaml.safe_load(rosbag2).get("custom_data") or {})
        except (yaml.YAMLError, AttributeError):
            pass
    for name, data in records.items():
        if name != "rosbag2":
            custom.update(record_custom_data(name, data))
    return {str(k): str(v) for k, v in custom.items()}


def serialized_metadata(info: BagInfo) -> str:
    """The text rosbag2 stores under ``serialized_metadata`` in the MCAP ``rosbag2`` record."""
    return yaml.safe_dump(info.as_dict(), sort_keys=False, default_flow_style=False)


def dump_metadata_yaml(info: BagInfo, folder: str | Path) -> str:
    """Write ``<folder>/metadata.yaml`` atomically (a temporary file renamed into place);
    returns its path."""
    path = os.path.join(folder, METADATA_FILE)
    tmp = path + ".tmp"
    text = yaml.safe_dump({TOP_KEY: info.as_dict()}, sort_keys=False, default_flow_style=False)
    try:
        with open(tmp, "w") as stream:
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, path)
    except OSError as error:
        raise BagError(f"cannot write {path}: {error.strerror or error}") from None
    return path


def load_metadata_yaml(folder: str | Path) -> BagInfo:
    """Read ``<folder>/metadata.yaml`` into a :class:`BagInfo`; a
    :class:`~pfh_ros.bag.errors.BagError` if it is missing, not YAML, or lacks a field
    rosbag2 requires."""
    path = os.path.join(folder, METADATA_FILE)
    try:
        with open(path, "rb") as stream:
            data = parse_yaml(stream.read(), path)[TOP_KEY]
        version = data["version"]
        if not isinstance(version, int) or not 1 <= version <= VERSION:
            raise BagError(f"{path}: version {version!r} is not a rosbag2 version in 1..{VERSION}")
        if data["storage_identifier"] != STORAGE_IDENTIFIER:
            raise BagError(
                f"{path}: storage_identifier {data['storage_identifier']!r} is not "
                f"{STORAGE_IDENTIFIER!r}; only MCAP bags are read"
            )
        topics = {}
        for entry in data["topics_with_message_count"]:
            meta = entry["topic_metadata"]
            topics[meta["name"]] = TopicInfo(
                name=meta["name"],
                type=meta["type"],
                serialization_format=meta["serialization_format"],
                offered_qos_profiles=_topic_qos_text(meta, version, path),
                type_description_hash=meta.get("type_description_hash") or "",
                message_count=entry["message_count"],
            )
        files = [
            FileInfo(
                path=f["path"],
                message_count=f["message_count"],
                start_time=f["starting_time"]["nanoseconds_since_epoch"],
                end_time=f["starting_time"]["nanoseconds_since_epoch"]
                + f["duration"]["nanoseconds"],
            )
            for f in data.get("files") or []
        ]
        if not files:
            files = [FileInfo(path=p) for p in data["relative_file_paths"]]
        return BagInfo(
            topics=topics,
            files=files,
            custom_data={str(k): str(v) for k, v in (data.get("custom_data") or {}).items()},
            ros_distro=data.get("ros_distro") or "",
        )
    except FileNotFoundError:
        raise BagError(
            f"{path} is missing: the recorder was killed? run 'pfh-bag repair {folder}'"
        ) from None
    except OSError as error:
        raise BagError(f"cannot read {path}: {error.strerror or error}") from None
    except ConfigError as error:
        raise BagError(f"{error}; 'pfh-bag repair' rewrites it from the .mcap files") from None
    except (KeyError, TypeError) as error:
        raise BagError(
            f"{path} is not a valid rosbag2 metadata file ({type(error).__name__}: {error})"
        ) from None
