"""Reading rosbag2 MCAP bags (a bag folder or a bare ``.mcap`` file) without ROS.

:class:`BagReader` yields :class:`BagMessage` (topic, type, CDR bytes, log_time, publish_time)
in log_time order, file after file, and decodes them to Python objects with ``mcap_ros2``'s
decoder (built from the schema text in the file). Everything that goes wrong is a
:class:`~pfh_ros.bag.errors.BagError` saying what and where.

Damage is refused, never read as other numbers: the summary section (schemas, channels,
chunk indexes) is checked against the footer's CRC when the file is opened, and every chunk
against its own CRC when it is read (``mcap``'s reader, ``validate_crcs``). A chunk that fails
either way, or does not decompress, ends the read with a BagError naming the chunk; ``pfh-bag
repair`` then keeps the intact chunks (see :mod:`pfh_ros.bag.repair`).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.stream_reader import breakup_chunk
from mcap_ros2.decoder import DecoderFactory
from zstandard import ZstdError

from pfh_ros.bag import metadata as md
from pfh_ros.bag.errors import BagError

#: What reading damaged bytes raises: the mcap reader's own errors, a CRC mismatch (a
#: ValueError), a short read, zstd's and lz4's (RuntimeError) decompression errors, a huge
#: length field, a seek before the start of a short file.
READ_ERRORS = (
    McapError,
    struct.error,
    EOFError,
    ValueError,
    KeyError,
    ZstdError,
    RuntimeError,
    MemoryError,
    OverflowError,
    OSError,
)
#: The footer record: opcode, length, summary_start, summary_offset_start, summary_crc; then
#: the 8 bytes of the closing magic.
_FOOTER = struct.Struct("<BQQQI")
_MAGIC_SIZE = 8


def one_line(error: BaseException) -> str:
    """``Type: text`` of an exception on one line."""
    return f"{type(error).__name__}: {' '.join(str(error).split())}".rstrip(": ")


def chunk_label(number: int, count: int, offset: int, start: int, end: int) -> str:
    """How a chunk is named in messages: its number, its byte offset and its log times."""
    return f"chunk {number} of {count} (byte {offset}, log time {start} to {end} ns)"


def summary_crc_error(stream: IO[bytes], size: int) -> str | None:
    """Why the summary section of an MCAP file of ``size`` bytes does not match the CRC in its
    footer, or None when it matches (or the writer stored no CRC)."""
    if size < _FOOTER.size + _MAGIC_SIZE:
        return "the file is too short for a footer"
    stream.seek(size - _FOOTER.size - _MAGIC_SIZE)
    footer = stream.read(_FOOTER.size)
    _, _, start, _, crc = _FOOTER.unpack(footer)
    if crc == 0 or start == 0:
        return None
    if not 0 < start <= size - _FOOTER.size - _MAGIC_SIZE:
        return f"the footer points the summary at byte {start}, outside the file"
    stream.seek(start)
    summary = stream.read(size - _FOOTER.size - _MAGIC_SIZE - start)
    actual = zlib.crc32(footer[:-4], zlib.crc32(summary))
    if actual != crc:
        return f"summary CRC mismatch (footer says {crc:#010x}, the bytes give {actual:#010x})"
    return None


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: its raw CDR bytes and timestamps (ns)."""

    topic: str
    type: str
    data: bytes
    log_time: int
    publish_time: int
    sequence: int


def _truncated(path: str | Path, error: Exception) -> BagError:
    """The error for a file that ends or breaks where it should not."""
    return BagError(
        f"{path} is truncated or damaged ({one_line(error)}); if a "
        "recorder was killed, run 'pfh-bag repair' on the bag"
    )


class _McapFile:
    """One complete MCAP file: its summary, schemas, channels and metadata records."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.decoders = DecoderFactory()
        try:
            self._stream = open(self.path, "rb")
        except OSError as error:
            raise BagError(f"cannot read {self.path}: {error.strerror or error}") from None
        try:
            self._reader = make_reader(self._stream, validate_crcs=True)
            header = self._reader.get_header()
            self.summary = self._reader.get_summary()
            damage = self.summary and summary_crc_error(self._stream, self.path.stat().st_size)
        except READ_ERRORS as error:
            self.close()
            raise _truncated(self.path, error) from None
        if damage:
            self.close()
            raise BagError(
                f"{self.path}: the summary section is damaged ({damage}): refused rather than "
                "read wrong; 'pfh-bag repair' rebuilds it from the chunks"
            )
        if self.summary is None:
            self.close()
            raise BagError(
                f"{self.path} has no summary section: the writer was killed? run "
                "'pfh-bag repair' on the bag"
            )
        if header.profile != "ros2":
            self.close()
            raise BagError(f"{self.path}: MCAP profile {header.profile!r}, not 'ros2'")

    def close(self) -> None:
        """Close the file."""
        self._stream.close()

    def metadata_records(self) -> dict[str, dict[str, str]]:
        """The MCAP metadata records by name."""
        try:
            return {m.name: dict(m.metadata) for m in self._reader.iter_metadata()}
        except READ_ERRORS as error:
            raise _truncated(self.path, error) from None

    def topics(self) -> dict[str, md.TopicInfo]:
        """``{topic: TopicInfo}`` from the channels, schemas and statistics of the summary."""
        counts = self.summary.statistics.channel_message_counts if self.summary.statistics else {}
        topics = {}
        for channel in self.summary.channels.values():
            schema = self.summary.schemas.get(channel.schema_id)
            topics[channel.topic] = md.TopicInfo(
                name=channel.topic,
                type=schema.name if schema else "",
                serialization_format=channel.message_encoding,
                offered_qos_profiles=channel.metadata.get("offered_qos_profiles", ""),
                type_description_hash=channel.metadata.get("topic_type_hash", ""),
                message_count=counts.get(channel.id, 0),
            )
        return topics

    def messages(self, topics: list[str] | None) -> Iterator[tuple[Any, Any, Any]]:
        """``(schema, channel, message)`` of the MCAP records on ``topics`` (all for None)."""
        try:
            yield from self._reader.iter_messages(topics=topics)
        except READ_ERRORS as error:
            raise self._damage(error) from None

    def _damage(self, error: Exception) -> BagError:
        """The BagError for a read that failed with ``error``: naming the first chunk that
        does not decompress or fails its CRC, found by checking each in turn."""
        indexes = sorted(self.summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
        for number, index in enumerate(indexes, 1):
            try:
                self._stream.seek(index.chunk_start_offset + 1 + 8)
                breakup_chunk(Chunk.read(ReadDataStream(self._stream)), validate_crc=True)
            except READ_ERRORS as chunk_error:
                label = chunk_label(
                    number,
                    len(indexes),
                    index.chunk_start_offset,
                    index.message_start_time,
                    index.message_end_time,
                )
                return BagError(
                    f"{self.path}: {label} is damaged ({one_line(chunk_error)}): refused rather "
                    "than read wrong; 'pfh-bag repair' keeps the intact chunks"
                )
        return _truncated(self.path, error)


class BagReader:
    """A bag folder (with ``metadata.yaml``) or a bare ``.mcap`` file at ``path``, opened for
    reading; a :class:`~pfh_ros.bag.errors.BagError` if it does not exist, is not a rosbag2
    MCAP bag, or is truncated.

    Attributes: :attr:`files` (paths), :attr:`info` (a
    :class:`~pfh_ros.bag.metadata.BagInfo`: metadata.yaml for a folder, the summaries for a file),
    :attr:`metadata_records` (MCAP metadata records by name, from the first file).
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if self.path.is_dir():
            self.info = md.load_metadata_yaml(self.path)
            self.files = [self.path / f.path for f in self.info.files]
        elif self.path.is_file():
            self.files = [self.path]
            self.info: md.BagInfo | None = None
        else:
            raise BagError(f"{self.path}: no such bag folder or .mcap file")
        self._mcaps = [_McapFile(f) for f in self.files] if self.files else []
        if not self._mcaps:
            raise BagError(f"{self.path}: the bag lists no .mcap file")
        if self.info is None:
            summary = self._mcaps[0].summary
            stats = summary.statistics
            info_file = md.FileInfo(path=self.path.name)
            if stats and stats.message_count:
                info_file = md.FileInfo(
                    path=self.path.name,
                    message_count=stats.message_count,
                    start_time=stats.message_start_time,
                    end_time=stats.message_end_time,
                )
            self.info = md.BagInfo(topics=self._mcaps[0].topics(), files=[info_file])
        self.metadata_records = self._mcaps[0].metadata_records()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the files."""
        for mcap in self._mcaps:
            mcap.close()

    @property
    def topics(self) -> dict[str, md.TopicInfo]:
        """``{topic: TopicInfo}`` of the bag."""
        return self.info.topics

    def require(self, topic: str, type_name: str) -> md.TopicInfo:
        """The bag's ``topic``, checked to hold messages of ``type_name``; a
        :class:`~pfh_ros.bag.errors.BagError` naming the topic, the type found and the topics
        present if not."""
        info = self.topics.get(topic)
        if info is None:
            raise BagError(
                f"{self.path}: no topic {topic!r} (the bag has "
                f"{', '.join(sorted(self.topics)) or 'no topics'})"
            )
        types = sorted(
            {
                schema.name if (schema := mcap.summary.schemas.get(c.schema_id)) else ""
                for mcap in self._mcaps
                for c in mcap.summary.channels.values()
                if c.topic == topic
            }
        )
        if len(types) > 1:
            raise BagError(
                f"{self.path}: topic {topic!r} is recorded with {len(types)} types "
                f"({', '.join(types)}); one type per topic is needed"
            )
        if info.type != type_name:
            raise BagError(f"{self.path}: topic {topic!r} holds {info.type}, not {type_name}")
        return info

    def _records(
        self, topics: Iterable[str] | None
    ) -> Iterator[tuple[_McapFile, Any, Any, Any, BagMessage]]:
        """Each MCAP record on ``topics`` (all for None) with its file, as a
        :class:`BagMessage` too; a topic not in the bag is an error."""
        if topics is not None:
            topics = list(topics)
            for topic in topics:
                if topic not in self.topics:
                    raise BagError(
                        f"{self.path}: no topic {topic!r} (the bag has "
                        f"{', '.join(sorted(self.topics)) or 'no topics'})"
                    )
        for mcap in self._mcaps:
            for schema, channel, message in mcap.messages(topics):
                yield (
                    mcap,
                    schema,
                    channel,
                    message,
                    BagMessage(
                        topic=channel.topic,
                        type=schema.name if schema else "",
                        data=message.data,
                        log_time=message.log_time,
                        publish_time=message.publish_time,
                        sequence=message.sequence,
                    ),
                )

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """The :class:`BagMessage` on ``topics`` (topic names, each in the bag; all by
        default) in log_time order within each file, file after file."""
        for *_, bag_message in self._records(topics):
            yield bag_message

    def decoded(self, topics: Iterable[str] | None = None) -> Iterator[tuple[BagMessage, Any]]:
        """``(BagMessage, decoded)`` as :meth:`messages` orders them; ``decoded`` has the
        message's fields as attributes. A message that does not decode with its schema is a
        :class:`~pfh_ros.bag.errors.BagError`."""
        for mcap, schema, channel, message, bag_message in self._records(topics):
            if schema is None or channel.message_encoding != "cdr":
                raise BagError(
                    f"{mcap.path}: topic {channel.topic!r} has no ROS 2 schema (cannot decode)"
                )
            try:
                decoder = mcap.decoders.decoder_for(channel.message_encoding, schema)
            except Exception as error:  # the schema parser may raise any type
                raise BagError(
                    f"{mcap.path}: the schema of {schema.name!r} does not parse "
                    f"({type(error).__name__}: {error})"
                ) from None
            if decoder is None:
                raise BagError(
                    f"{mcap.path}: schema {schema.name!r} has encoding "
                    f"{schema.encoding!r}, which cannot be decoded"
                )
            try:
                value = decoder(message.data)
            except Exception as error:  # the generated decoder may raise any type
                raise BagError(
                    f"{mcap.path}: a {schema.name} message on {channel.topic!r} at "
                    f"log_time {message.log_time} does not decode "
                    f"({type(error).__name__}: {error})"
                ) from None
            yield bag_message, value
