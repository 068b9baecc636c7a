"""How rosbag2 (jazzy) decodes a bag's metadata, ported for the tests from its own source, so
that a bag the project writes is held against what ``ros2 bag info`` and ``ros2 bag play`` do
with it, not against a lenient reader (rosbags takes a string where rosbag2 wants a sequence).

Followed, at ros2/rosbag2 branch ``jazzy`` (commit 64717ee8):

- ``rosbag2_storage/src/rosbag2_storage/metadata_io.cpp`` lines 40-56: ``read_metadata`` loads
  ``metadata.yaml`` and converts ``rosbag2_bagfile_information`` to a BagMetadata; any YAML
  exception becomes "Exception on parsing info file".
- ``rosbag2_storage/include/rosbag2_storage/yaml.hpp``: ``convert<BagMetadata>::decode`` (lines
  277-307), ``convert<TopicInformation>`` (158-164), ``convert<TopicMetadata>::decode`` (125-143:
  a sequence of QoS from version 9, a string for 4-8), ``convert<FileInformation>`` (207-216),
  the durations and time points (228-251), ``custom_data`` (61-67).
- ``rosbag2_storage/src/rosbag2_storage/qos.cpp``: ``convert<rclcpp::QoS>::decode`` (167-213),
  ``convert<rmw_time_t>::decode`` (137-149), ``convert<std::vector<rclcpp::QoS>>::decode``
  (260-275), ``to_rclcpp_qos_vector`` (447-452), the policies (57-127) through rmw's
  ``rmw_qos_*_policy_from_str`` (``rmw/src/qos_string_conversions.c``).
- ``rosbag2_storage_mcap/src/mcap_storage.cpp`` lines 414-503 (``read_metadata``): the
  ``rosbag2`` metadata record's ``serialized_metadata`` decoded as a BagMetadata, then every
  channel's ``offered_qos_profiles`` text through ``to_rclcpp_qos_vector`` with that version.

yaml-cpp (0.8.0, the one jazzy builds with) decides what a value may be: ``node.as<T>()`` on a
missing key throws InvalidNode (``node/impl.h`` 153-157); ``as<std::string>`` takes any scalar
and gives "null" for a null (137-149); integers are read with a stream, unsigned ones refuse a
leading '-' (``node/convert.h`` 168-214); booleans are y/yes/true/on and n/no/false/off in lower,
UPPER or Capitalized case (``src/convert.cpp`` 40-80); a vector needs a sequence (302-319).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.reader import make_reader


class Rosbag2Error(Exception):
    """What rosbag2 would throw (a yaml-cpp conversion error, wrapped as rosbag2 wraps it)."""


NULLS = {"~", "null", "Null", "NULL", ""}
INTEGER = re.compile(r"[-+]?(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)")
BOOLEANS = {"y": True, "yes": True, "true": True, "on": True}
BOOLEANS.update({"n": False, "no": False, "false": False, "off": False})
# rmw/src/qos_string_conversions.c (jazzy): the strings rmw_qos_*_policy_from_str knows; any
# other gives the policy's UNKNOWN, which no publisher can be created with.
POLICIES = {
    "history": {"system_default", "keep_last", "keep_all"},
    "reliability": {"system_default", "reliable", "best_effort", "best_available"},
    "durability": {"system_default", "transient_local", "volatile", "best_available"},
    "liveliness": {"system_default", "automatic", "manual_by_topic", "best_available"},
}
# rmw/include/rmw/types.h, enum order: SYSTEM_DEFAULT, KEEP_LAST, KEEP_ALL, UNKNOWN (0..3).
HISTORY_INTS = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
INT_POLICIES = {
    "reliability": {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown"},
    "durability": {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown"},
    "liveliness": {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown"},
}


class Node:
    """A yaml-cpp ``YAML::Node`` over a PyYAML composed node (None: a missing key)."""

    def __init__(self, node: yaml.Node | None, where: str):
        self.node = node
        self.where = where

    def __getitem__(self, key: str) -> Node:
        if isinstance(self.node, yaml.MappingNode):
            for k, v in self.node.value:
                if isinstance(k, yaml.ScalarNode) and k.value == key:
                    return Node(v, f"{self.where}.{key}")
        return Node(None, f"{self.where}.{key}")

    def __bool__(self) -> bool:
        return self.node is not None

    def is_null(self) -> bool:
        return (
            isinstance(self.node, yaml.ScalarNode)
            and self.node.style is None
            and self.node.value in NULLS
        )

    def is_scalar(self) -> bool:
        return isinstance(self.node, yaml.ScalarNode) and not self.is_null()

    def is_sequence(self) -> bool:
        return isinstance(self.node, yaml.SequenceNode)

    def fail(self, what: str) -> Rosbag2Error:
        if self.node is None:
            return Rosbag2Error(
                f"invalid node; this may result from using a map iterator as a "
                f"sequence iterator, or vice-versa: {self.where} is missing"
            )
        return Rosbag2Error(f"bad conversion: {self.where} is not {what}")

    def as_str(self) -> str:
        if self.node is None:
            raise self.fail("a string")
        if self.is_null():
            return "null"
        if not self.is_scalar():
            raise self.fail("a string")
        return self.node.value

    def as_int(self, bits: int = 32, unsigned: bool = False) -> int:
        if not self.is_scalar() or not INTEGER.fullmatch(self.node.value.strip()):
            raise self.fail(f"an {'unsigned ' if unsigned else ''}integer")
        text = self.node.value.strip()
        if unsigned and text.startswith("-"):
            raise self.fail("an unsigned integer")
        value = int(text, 0) if not re.fullmatch(r"[-+]?0[0-7]+", text) else int(text, 8)
        low, high = (0, 2**bits - 1) if unsigned else (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
        if not low <= value <= high:
            raise self.fail(f"an integer of {bits} bits")
        return value

    def as_bool(self) -> bool:
        text = self.node.value if self.is_scalar() else None
        flexible = text is not None and (
            text.islower() or text.isupper() or (text[:1].isupper() and text[1:].islower())
        )
        if not flexible or text.lower() not in BOOLEANS:
            raise self.fail("a boolean")
        return BOOLEANS[text.lower()]

    def items(self) -> list[tuple[Node, Node]]:
        """What iterating the node gives: the pairs of a map, nothing for anything else."""
        if not isinstance(self.node, yaml.MappingNode):
            return []
        return [(Node(k, self.where), Node(v, self.where)) for k, v in self.node.value]

    def sequence(self) -> list[Node]:
        if not self.is_sequence():
            raise self.fail("a sequence")
        return [Node(v, f"{self.where}[{i}]") for i, v in enumerate(self.node.value)]


@dataclass
class Topic:
    name: str
    type: str
    serialization_format: str
    offered_qos_profiles: list[dict[str, Any]]
    type_description_hash: str
    message_count: int = 0


@dataclass
class Metadata:
    """rosbag2_storage's BagMetadata (bag_metadata.hpp), as far as the tests need it."""

    version: int = 0
    storage_identifier: str = ""
    duration: int = 0
    starting_time: int = 0
    message_count: int = 0
    topics: list[Topic] = field(default_factory=list)
    relative_file_paths: list[str] = field(default_factory=list)
    files: list[dict[str, Any]] = field(default_factory=list)
    custom_data: dict[str, str] = field(default_factory=dict)
    ros_distro: str = ""
    bag_size: int = 0


def decode_time(node: Node) -> dict[str, int]:
    """convert<rmw_time_t>::decode (qos.cpp 137-149); Foxy's infinities read as infinite."""
    sec, nsec = node["sec"].as_int(64, True), node["nsec"].as_int(64, True)
    if (sec, nsec) in {
        divmod(0x7FFFFFFFFFFFFFFF, 10**9),
        (0x7FFFFFFF, 0xFFFFFFFF),
        (0x7FFFFFFF, 0x7FFFFFFF),
    }:
        sec, nsec = 9223372036, 854775807  # RMW_DURATION_INFINITE
    return {"sec": sec, "nsec": nsec}


def decode_qos(node: Node) -> dict[str, Any]:
    """convert<rclcpp::QoS>::decode (qos.cpp 167-213), version auto-detected from history."""
    history_node = node["history"]
    try:
        history = HISTORY_INTS[history_node.as_int()]
        version = 8
    except (Rosbag2Error, KeyError):
        history = history_node.as_str()
        history = history if history in POLICIES["history"] else "unknown"
        version = 9
    profile: dict[str, Any] = {"history": history}
    for policy in ("reliability", "durability", "liveliness"):
        if version <= 8:
            profile[policy] = INT_POLICIES[policy].get(node[policy].as_int(), "unknown")
        else:
            text = node[policy].as_str()
            profile[policy] = text if text in POLICIES[policy] else "unknown"
    if history == "keep_last":
        profile["depth"] = node["depth"].as_int()
    for duration in ("deadline", "lifespan", "liveliness_lease_duration"):
        profile[duration] = decode_time(node[duration])
    profile["avoid_ros_namespace_conventions"] = node["avoid_ros_namespace_conventions"].as_bool()
    return profile


def decode_qos_vector(node: Node) -> list[dict[str, Any]]:
    """convert<std::vector<rclcpp::QoS>>::decode (qos.cpp 260-275) via decode_for_version
    (qos.hpp 101-115): not a sequence is a TypedBadConversion."""
    return [decode_qos(item) for item in node.sequence()]


def to_rclcpp_qos_vector(text: str, where: str) -> list[dict[str, Any]]:
    """qos.cpp 447-452: the channel metadata's text, empty for none."""
    if not text:
        return []
    return decode_qos_vector(Node(yaml.compose(text), where))


def decode_topic(node: Node, version: int) -> Topic:
    """convert<TopicInformation> (yaml.hpp 158-164) and convert<TopicMetadata> (125-143)."""
    meta = node["topic_metadata"]
    topic = Topic(
        name=meta["name"].as_str(),
        type=meta["type"].as_str(),
        serialization_format=meta["serialization_format"].as_str(),
        offered_qos_profiles=[],
        type_description_hash="",
    )
    if version >= 9:
        topic.offered_qos_profiles = decode_qos_vector(meta["offered_qos_profiles"])
    elif version >= 4:
        topic.offered_qos_profiles = to_rclcpp_qos_vector(
            meta["offered_qos_profiles"].as_str(), meta.where
        )
    if version >= 7:
        topic.type_description_hash = meta["type_description_hash"].as_str()
    topic.message_count = node["message_count"].as_int(64, True)
    return topic


def decode_bag_metadata(node: Node) -> Metadata:
    """convert<BagMetadata>::decode (yaml.hpp 277-307)."""
    m = Metadata()
    m.version = node["version"].as_int()
    m.storage_identifier = node["storage_identifier"].as_str()
    m.duration = node["duration"]["nanoseconds"].as_int(64, True)
    m.starting_time = node["starting_time"]["nanoseconds_since_epoch"].as_int(64, True)
    m.message_count = node["message_count"].as_int(64, True)
    m.topics = [decode_topic(t, m.version) for t in node["topics_with_message_count"].sequence()]
    m.relative_file_paths = [p.as_str() for p in node["relative_file_paths"].sequence()]
    if m.version >= 3:
        node["compression_format"].as_str()
        node["compression_mode"].as_str()
    if m.version >= 5:
        m.files = [
            {
                "path": f["path"].as_str(),
                "starting_time": f["starting_time"]["nanoseconds_since_epoch"].as_int(64, True),
                "duration": f["duration"]["nanoseconds"].as_int(64, True),
                "message_count": f["message_count"].as_int(64, True),
            }
            for f in node["files"].sequence()
        ]
    if m.version >= 6:
        custom = node["custom_data"]
        if not custom:
            raise custom.fail("a map")
        m.custom_data = {k.as_str(): v.as_str() for k, v in custom.items()}
    if m.version >= 8:
        m.ros_distro = node["ros_distro"].as_str()
    return m


def read_metadata_yaml(folder: str | Path) -> Metadata:
    """MetadataIo::read_metadata (metadata_io.cpp 40-56), bag_size the size of the files in
    the folder (rcutils_calculate_directory_size, depth 1)."""
    folder = Path(folder)
    try:
        top = Node(yaml.compose((folder / "metadata.yaml").read_text()), "metadata.yaml")
        metadata = decode_bag_metadata(top["rosbag2_bagfile_information"])
    except (Rosbag2Error, yaml.YAMLError) as error:
        raise Rosbag2Error(f"Exception on parsing info file: {error}") from None
    metadata.bag_size = sum(p.stat().st_size for p in folder.iterdir() if p.is_file())
    return metadata


def read_mcap_metadata(path: str | Path) -> Metadata:
    """MCAPStorage::read_metadata (mcap_storage.cpp 414-503) of one ``.mcap`` file."""
    path = Path(path)
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        records = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
    metadata = Metadata(version=8)
    for record in records:
        text = record.metadata.get("serialized_metadata", "")
        if text:
            metadata = decode_bag_metadata(Node(yaml.compose(text), "serialized_metadata"))
        else:
            metadata.version = 8
    stats = summary.statistics
    metadata.storage_identifier = "mcap"
    metadata.bag_size = path.stat().st_size
    metadata.relative_file_paths = [str(path)]
    metadata.message_count = stats.message_count
    metadata.duration = stats.message_end_time - stats.message_start_time
    metadata.starting_time = stats.message_start_time
    metadata.topics = []
    for channel_id, channel in summary.channels.items():
        schema = summary.schemas.get(channel.schema_id)
        if schema is None:
            raise Rosbag2Error(f"Could not find schema for topic {channel.topic}")
        metadata.topics.append(
            Topic(
                name=channel.topic,
                type=schema.name,
                serialization_format=channel.message_encoding,
                offered_qos_profiles=to_rclcpp_qos_vector(
                    channel.metadata.get("offered_qos_profiles", ""), channel.topic
                )
                if "offered_qos_profiles" in channel.metadata
                else [],
                type_description_hash=channel.metadata.get("topic_type_hash", ""),
                message_count=stats.channel_message_counts.get(channel_id, 0),
            )
        )
    return metadata


def check_bag(path: str | Path) -> Metadata:
    """Everything rosbag2 decodes of the bag at ``path`` (a folder: its metadata.yaml and each
    file's, a file: its own); a :class:`Rosbag2Error` where it would throw, or where a profile
    holds a policy rmw does not know. Returns what ``ros2 bag info`` reads (Info::read_metadata,
    rosbag2_cpp/src/rosbag2_cpp/info.cpp 36-59: metadata.yaml when there is one)."""
    path = Path(path)
    if path.is_dir():
        top = read_metadata_yaml(path)
        files = [path / p for p in top.relative_file_paths]
    else:
        top, files = None, [path]
    per_file = [read_mcap_metadata(f) for f in files]
    for metadata in ([top] if top else []) + per_file:
        for topic in metadata.topics:
            for profile in topic.offered_qos_profiles:
                # History may be unknown (rmw does not tell a remote endpoint's; rosbag2
                # records "unknown" too, qos.cpp 50-51): play replaces it with its default
                # (adapt_offer_to_recorded_offers, qos.cpp 419-421). The others it keeps.
                unknown = [k for k in POLICIES if k != "history" and profile[k] == "unknown"]
                if unknown:
                    raise Rosbag2Error(f"{topic.name}: unknown QoS policies {unknown}")
    return top or per_file[0]
