"""Completing a bag left by a killed writer.

A killed writer leaves ``.mcap`` files without summary and footer (whatever was in the open
chunk is lost) and no ``metadata.yaml``. :func:`repair` reads each incomplete file linearly up
to the last record that reached the disk whole (chunks are checked against their CRC), writes a
complete file with the same schemas, channels, messages and metadata records (new indexes,
summary, and a ``rosbag2`` record), keeps the damaged original next to it as
``<file>.damaged``, and writes ``metadata.yaml`` from all files (``custom_data`` rebuilt from
their metadata records). Complete files are left as they are.
"""

import os
import re
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer
from zstandard import ZstdError

from pfh_ros.bag import metadata as md
from pfh_ros.bag.errors import BagError
from pfh_ros.bag.reader import BagReader

_COMPRESSIONS = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "": CompressionType.NONE,
}
# Decompressing a damaged chunk raises zstandard.ZstdError or lz4's RuntimeError.
_DAMAGE = (McapError, struct.error, EOFError, ValueError, zlib.error, ZstdError, RuntimeError)


@dataclass
class RepairReport:
    """What :func:`repair` did: the files rewritten, the messages they kept, the bag's total."""

    repaired: list = field(default_factory=list)
    kept_messages: dict = field(default_factory=dict)
    message_count: int = 0
    metadata_written: bool = False


def _is_complete(path):
    try:
        with open(path, "rb") as stream:
            return make_reader(stream).get_summary() is not None
    except _DAMAGE:
        return False


@dataclass
class _Salvage:
    header: Header = None
    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    messages: list = field(default_factory=list)
    metadata: list = field(default_factory=list)
    attachments: list = field(default_factory=list)
    compression: str = "zstd"
    chunk_size: int = 0


def _salvage(path):
    """Everything of ``path`` up to the first record that did not reach the disk whole."""
    found = _Salvage()
    with open(path, "rb") as stream:
        reader = StreamReader(stream, emit_chunks=True)
        records = reader.records
        while True:
            try:
                record = next(records)
                inner = [record]
                if isinstance(record, Chunk):
                    inner = breakup_chunk(record, validate_crc=True)
                    found.compression = record.compression
                    found.chunk_size = max(found.chunk_size, record.uncompressed_size)
            except StopIteration:
                break
            except _DAMAGE:
                break
            for item in inner:
                if isinstance(item, Header):
                    found.header = item
                elif isinstance(item, Schema):
                    found.schemas[item.id] = item
                elif isinstance(item, Channel):
                    found.channels[item.id] = item
                elif isinstance(item, Message) and item.channel_id in found.channels:
                    found.messages.append(item)
                elif isinstance(item, Metadata) and item.name != "rosbag2":
                    found.metadata.append(item)
                elif isinstance(item, Attachment):
                    found.attachments.append(item)
    if found.header is None:
        raise BagError(f"{path} holds no MCAP header: nothing reached the disk to repair")
    return found


def _rewrite(path, salvage, info_for_record):
    """Write ``salvage`` as a complete MCAP file at ``path`` (which must not exist)."""
    with open(path, "xb") as stream:
        writer = Writer(
            stream,
            chunk_size=max(salvage.chunk_size, 1024),
            compression=_COMPRESSIONS.get(salvage.compression, CompressionType.ZSTD),
        )
        writer.start(salvage.header.profile, salvage.header.library)
        schema_ids = {}
        for old_id, schema in salvage.schemas.items():
            schema_ids[old_id] = writer.register_schema(schema.name, schema.encoding, schema.data)
        channel_ids = {}
        for old_id, channel in salvage.channels.items():
            channel_ids[old_id] = writer.register_channel(
                channel.topic,
                channel.message_encoding,
                schema_ids.get(channel.schema_id, 0),
                dict(channel.metadata),
            )
        for record in salvage.metadata:
            writer.add_metadata(record.name, dict(record.metadata))
        for attachment in salvage.attachments:
            writer.add_attachment(
                attachment.create_time,
                attachment.log_time,
                attachment.name,
                attachment.media_type,
                attachment.data,
            )
        for message in salvage.messages:
            writer.add_message(
                channel_ids[message.channel_id],
                message.log_time,
                message.data,
                message.publish_time,
                message.sequence,
            )
        if info_for_record is not None:
            writer.add_metadata(
                "rosbag2", {"serialized_metadata": md.serialized_metadata(info_for_record)}
            )
        writer.finish()
        stream.flush()
        os.fsync(stream.fileno())


def _salvage_info(salvage, relative):
    info = md.BagInfo()
    file_info = md.FileInfo(path=relative)
    for channel in salvage.channels.values():
        schema = salvage.schemas.get(channel.schema_id)
        info.topics[channel.topic] = md.TopicInfo(
            name=channel.topic,
            type=schema.name if schema else "",
            serialization_format=channel.message_encoding,
            offered_qos_profiles=channel.metadata.get("offered_qos_profiles", ""),
            type_description_hash=channel.metadata.get("topic_type_hash", ""),
        )
    by_id = {cid: c.topic for cid, c in salvage.channels.items()}
    for message in salvage.messages:
        file_info.add(message.log_time)
        info.topics[by_id[message.channel_id]].message_count += 1
    info.files.append(file_info)
    info.custom_data = md.custom_data_from_records({r.name: r.metadata for r in salvage.metadata})
    return info


def _repair_file(path, relative):
    salvage = _salvage(path)
    info = _salvage_info(salvage, relative)
    fixed = path.with_name(path.name + ".repairing")
    damaged = path.with_name(path.name + ".damaged")
    if damaged.exists():
        raise BagError(f"{damaged} exists: a repair was interrupted? move it away and retry")
    try:
        _rewrite(fixed, salvage, info)
        os.replace(path, damaged)
        os.replace(fixed, path)
    except FileExistsError:
        raise BagError(f"{fixed} exists: a repair was interrupted? remove it and retry") from None
    except OSError as error:
        raise BagError(f"cannot repair {path}: {error.strerror or error}") from None
    return len(salvage.messages)


def _bag_files(folder):
    pattern = re.compile(rf"^{re.escape(folder.name)}_(\d+)\.mcap$")
    numbered = []
    for entry in folder.iterdir():
        match = pattern.match(entry.name)
        if match:
            numbered.append((int(match.group(1)), entry))
    if not numbered:
        raise BagError(
            f"{folder} holds no {folder.name}_<N>.mcap file: not a bag of this "
            "recorder or of rosbag2"
        )
    return [entry for _, entry in sorted(numbered)]


def repair(path):
    """Complete the bag folder or bare ``.mcap`` file at ``path``; see the module docstring.

    :returns: a :class:`RepairReport`.
    :raises BagError: if ``path`` is not a bag, or a file cannot be read or written.
    """
    path = Path(path)
    report = RepairReport()
    if path.is_file():
        if not _is_complete(path):
            report.kept_messages[path.name] = _repair_file(path, path.name)
            report.repaired.append(path)
        with BagReader(path) as reader:
            report.message_count = reader.info.message_count
        return report
    if not path.is_dir():
        raise BagError(f"{path}: no such bag folder or .mcap file")
    files = _bag_files(path)
    for file in files:
        if not _is_complete(file):
            report.kept_messages[file.name] = _repair_file(file, file.name)
            report.repaired.append(file)
    if report.repaired or not (path / md.METADATA_FILE).is_file():
        info = md.BagInfo()
        for file in files:
            with BagReader(file) as reader:
                for name, topic in reader.topics.items():
                    known = info.topics.setdefault(
                        name,
                        md.TopicInfo(
                            name=name,
                            type=topic.type,
                            offered_qos_profiles=topic.offered_qos_profiles,
                            type_description_hash=topic.type_description_hash,
                            serialization_format=topic.serialization_format,
                        ),
                    )
                    known.message_count += topic.message_count
                file_info = reader.info.files[0]
                file_info.path = file.name
                info.files.append(file_info)
                info.custom_data.update(md.custom_data_from_records(reader.metadata_records))
        md.dump_metadata_yaml(info, path)
        report.metadata_written = True
    with BagReader(path) as reader:
        report.message_count = reader.info.message_count
    return report
