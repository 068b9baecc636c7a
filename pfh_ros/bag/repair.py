"""Completing a bag left by a killed writer, and salvaging a damaged one.

A killed writer leaves ``.mcap`` files without summary and footer (whatever was in the open
chunk is lost) and no ``metadata.yaml``; a disk or a copy can damage any byte. :func:`repair`
walks each file record by record and checks every one it needs: the framing (a record's length
field must match what it holds), every chunk against its CRC (after decompressing it), and the
summary against the footer's CRC. A file that passes every check is left as it is. Otherwise
it keeps every intact chunk, also those after a damaged region (the walk resynchronises on the
next chunk that passes its CRC, and on the chunk offsets of an intact summary), and writes a
complete file with the same schemas, channels, messages and metadata records (new indexes,
summary, and a ``rosbag2`` record); the damaged original stays next to it as
``<file>.damaged``. The report says what was dropped: each damaged chunk with its message
count and log times where the file still tells them, each unreadable region, and the log-time
gap it leaves between the kept messages. ``metadata.yaml`` is written from all files
(``custom_data`` rebuilt from their metadata records) when a file was rewritten or it is
missing or unreadable.
"""

from __future__ import annotations

import mmap
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    Schema,
)
from mcap.stream_reader import breakup_chunk
from mcap.summary import Summary
from mcap.writer import CompressionType, Writer

from pfh_ros.bag import metadata as md
from pfh_ros.bag.errors import BagError
from pfh_ros.bag.reader import READ_ERRORS, BagReader, one_line, summary_crc_error
from pfh_ros.bag.records import Bytes, Damage, chunk_at, next_chunk, record_at
from pfh_ros.bag.writer import RESERVE_NAME

_COMPRESSIONS = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "": CompressionType.NONE,
}
_MAGIC = b"\x89MCAP0\r\n"


@dataclass
class Dropped:
    """One thing a repair could not keep: a damaged chunk, or a region of the file it could
    not read (``chunk`` is then None). ``messages`` and the log times (ns) are those the file
    still tells (the chunk index of an intact summary, else the chunk's own header and its
    message indexes), None where it does not; ``gap`` is the log-time interval between the
    kept messages before and after it (a None end: the file's start or end), itself None when
    no message was lost there (a rebuilt summary)."""

    offset: int
    reason: str
    chunk: int | None = None
    end: int | None = None
    messages: int | None = None
    start_time: int | None = None
    end_time: int | None = None
    gap: tuple[int | None, int | None] | None = None

    def describe(self, chunks: int) -> str:
        """One line for the report."""
        if self.chunk is not None:
            what = f"chunk {self.chunk} of {chunks} (byte {self.offset})"
        else:
            what = f"bytes {self.offset} to {self.end}"
        count = "" if self.messages is None else f", {self.messages} messages"
        times = (
            ""
            if self.start_time is None
            else f", log time {self.start_time} to {self.end_time} ns"
        )
        gap = ""
        if self.gap is not None:
            before, after = (
                "the start" if self.gap[0] is None else f"log time {self.gap[0]}",
                "the end" if self.gap[1] is None else f"log time {self.gap[1]}",
            )
            gap = f"; no message kept between {before} and {after}"
        return f"dropped {what}: {self.reason}{count}{times}{gap}"


@dataclass
class FileRepair:
    """What :func:`repair` found and did in one ``.mcap`` file."""

    path: Path
    kept_messages: int = 0
    kept_chunks: int = 0
    chunks: int = 0
    expected_messages: int | None = None
    dropped: list[Dropped] = field(default_factory=list)


@dataclass
class RepairReport:
    """What :func:`repair` did: the files rewritten (with what each kept and dropped), the
    bag's message count after it, and whether ``metadata.yaml`` was written."""

    repaired: list[Path] = field(default_factory=list)
    kept_messages: dict[str, int] = field(default_factory=dict)
    files: dict[str, FileRepair] = field(default_factory=dict)
    message_count: int = 0
    metadata_written: bool = False


@dataclass
class _Salvage:
    """The records of a damaged file that a repair keeps."""

    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    compression: str = "zstd"
    chunk_size: int = 0
    footer: bool = False


def _intact_summary(path: Path) -> Summary | None:
    """The summary of ``path`` if it is there and matches its CRC, else None."""
    try:
        with open(path, "rb") as stream:
            summary = make_reader(stream).get_summary()
            if summary is None or summary_crc_error(stream, path.stat().st_size):
                return None
            return summary
    except READ_ERRORS:
        return None


def _scan(path: Path, data: Bytes) -> tuple[_Salvage, FileRepair]:
    """Walk ``data`` (the bytes of ``path``) and keep everything intact; see the module
    docstring."""
    found, result = _Salvage(), FileRepair(path)
    summary = _intact_summary(path)
    indexes = {}
    if summary is not None:
        indexes = {c.chunk_start_offset: c for c in summary.chunk_indexes}
        if summary.statistics is not None:
            result.expected_messages = summary.statistics.message_count
    numbers = {offset: n for n, offset in enumerate(sorted(indexes), 1)}
    seen, pending, dropped = set(), None, []

    def keep(records: list[Any], chunk: bool = True) -> None:
        """Keep the schemas, channels and messages of ``records`` (a chunk's unless not)."""
        result.kept_chunks += chunk
        for item in records:
            if isinstance(item, Schema):
                found.schemas.setdefault(item.id, item)
            elif isinstance(item, Channel):
                found.channels.setdefault(item.id, item)
            elif isinstance(item, Message) and item.channel_id in found.channels:
                found.messages.append(item)

    def drop(
        offset: int, reason: str, chunk: Chunk | None = None, end: int | None = None
    ) -> Dropped:
        """Note what is dropped at ``offset`` and why, with what the file still tells."""
        entry = Dropped(offset=offset, reason=reason, end=end)
        if chunk is not None:
            entry.chunk = numbers.get(offset, len(seen))
            entry.start_time, entry.end_time = chunk.message_start_time, chunk.message_end_time
            entry.messages = 0
        index = indexes.get(offset)
        if index is not None:
            entry.chunk = numbers[offset]
            entry.start_time, entry.end_time = index.message_start_time, index.message_end_time
        dropped.append((len(found.messages), entry))
        return entry

    if data[: len(_MAGIC)] != _MAGIC:
        drop(0, "the MCAP magic at the start is damaged", end=len(_MAGIC))
    pos = len(_MAGIC)
    while pos < len(data) and not found.footer:
        try:
            record, end = record_at(data, pos)
        except Damage as damage:
            salvaged = pos in indexes and chunk_at(data, pos)
            if salvaged:  # an intact chunk under a damaged record head
                seen.add(pos)
                keep(salvaged[1])
                pos = salvaged[2]
                continue
            resume = next_chunk(data, pos + 1, indexes.keys() - seen)
            pending = None
            drop(pos, str(damage), end=resume if resume is not None else len(data))
            if resume is None:
                break
            pos = resume
            continue
        if isinstance(record, Chunk):
            seen.add(pos)
            found.compression = record.compression
            found.chunk_size = max(found.chunk_size, record.uncompressed_size)
            try:
                records = breakup_chunk(record, validate_crc=True)
            except READ_ERRORS as error:
                pending = drop(pos, one_line(error), chunk=record)
            else:
                pending = None
                keep(records)
        elif isinstance(record, MessageIndex):
            if pending is not None and pending.messages is not None:
                pending.messages += len(record.records)
        else:
            pending = None
            if isinstance(record, Header):
                found.header = record
            elif isinstance(record, (Schema, Channel)):
                keep([record], chunk=False)
            elif isinstance(record, Metadata) and record.name != "rosbag2":
                found.metadata.append(record)
            elif isinstance(record, Attachment):
                found.attachments.append(record)
            elif isinstance(record, Footer):
                found.footer = True
        pos = end
    for offset in sorted(indexes.keys() - seen):  # chunks the walk could not reach
        salvaged = chunk_at(data, offset)
        if salvaged:
            keep(salvaged[1])
        else:
            drop(offset, "the chunk the summary lists there does not read", chunk=None)
    result.chunks = len(indexes) or len(seen)
    result.kept_messages = len(found.messages)
    times = [m.log_time for m in found.messages]
    for kept_before, entry in dropped:
        before, after = times[:kept_before], times[kept_before:]
        entry.gap = (max(before) if before else None, min(after) if after else None)
        result.dropped.append(entry)
    return found, result


def _check_footer(found: _Salvage, result: FileRepair, size: int) -> None:
    """A walk that ended without a footer lost the file's end: say so, unless a dropped
    region already covers it."""
    if found.footer or any(d.end == size for d in result.dropped):
        return
    last = max((m.log_time for m in found.messages), default=None)
    result.dropped.append(
        Dropped(offset=size, end=size, reason="no footer: the writer stopped", gap=(last, None))
    )


def _rewrite(path: Path, salvage: _Salvage, info_for_record: md.BagInfo | None) -> None:
    """Write ``salvage`` as a complete MCAP file at ``path`` (a stale one is replaced)."""
    with open(path, "wb") as stream:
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


def _salvage_info(salvage: _Salvage, relative: str) -> md.BagInfo:
    """The metadata of a salvaged file, named ``relative`` in its bag."""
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


def _examine(path: Path) -> tuple[_Salvage, FileRepair]:
    """Walk the file at ``path``; see :func:`_scan`."""
    try:
        with open(path, "rb") as stream:
            size = os.fstat(stream.fileno()).st_size
            if size == 0:
                raise BagError(f"{path} is empty: nothing reached the disk to repair")
            with mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ) as data:
                found, result = _scan(path, data)
    except OSError as error:
        raise BagError(f"cannot read {path}: {error.strerror or error}") from None
    _check_footer(found, result, size)
    if found.footer and _intact_summary(path) is None:
        result.dropped.append(
            Dropped(offset=size, end=size, reason="the summary section is damaged (rebuilt)")
        )
    return found, result


def _repair_file(path: Path, relative: str) -> FileRepair | None:
    """Rewrite ``path`` if it is damaged or incomplete; None if it is whole."""
    found, result = _examine(path)
    if not result.dropped:
        return None
    if found.header is None:
        raise BagError(f"{path} holds no MCAP header: nothing reached the disk to repair")
    info = _salvage_info(found, relative)
    fixed = path.with_name(path.name + ".repairing")
    damaged = path.with_name(path.name + ".damaged")
    if damaged.exists():
        raise BagError(f"{damaged} exists: a repair was interrupted? move it away and retry")
    try:
        _rewrite(fixed, found, info)
        os.replace(path, damaged)
        os.replace(fixed, path)
    except OSError as error:
        fixed.unlink(missing_ok=True)
        raise BagError(f"cannot repair {path}: {error.strerror or error}") from None
    return result


def _bag_files(folder: Path) -> list[Path]:
    """The ``<bag>_<N>.mcap`` files of a bag folder in the order of N."""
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


def _note(report: RepairReport, result: FileRepair | None) -> None:
    if result is not None:
        report.repaired.append(result.path)
        report.files[result.path.name] = result
        report.kept_messages[result.path.name] = result.kept_messages


def _metadata_readable(folder: Path) -> bool:
    try:
        md.load_metadata_yaml(folder)
    except BagError:
        return False
    return True


def repair(path: str | Path) -> RepairReport:
    """Complete or salvage the bag folder or bare ``.mcap`` file at ``path`` (see the module
    docstring) and report what was done; a :class:`~pfh_ros.bag.errors.BagError` if ``path``
    is not a bag, or a file cannot be read or written."""
    path = Path(path)
    report = RepairReport()
    if path.is_file():
        _note(report, _repair_file(path, path.name))
        with BagReader(path) as reader:
            report.message_count = reader.info.message_count
        return report
    if not path.is_dir():
        raise BagError(f"{path}: no such bag folder or .mcap file")
    # a killed writer's reserve: its space is what the repair may need on a full disk
    (path / RESERVE_NAME).unlink(missing_ok=True)
    files = _bag_files(path)
    for file in files:
        _note(report, _repair_file(file, file.name))
    if report.repaired or not _metadata_readable(path):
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


__all__ = ["Dropped", "FileRepair", "RepairReport", "repair"]
