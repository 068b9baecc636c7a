"""Writing rosbag2 bags in MCAP from raw CDR bytes.

A bag is a folder ``<name>/`` holding ``metadata.yaml`` (rosbag2 version 9) and the files
``<name>_0.mcap``, ``<name>_1.mcap``, ... (a new file when the split size or duration is
reached). Each file is what rosbag2's MCAP storage plugin writes: profile ``ros2``, one schema per
type (encoding ``ros2msg``, the full definition text), one channel per topic (message encoding
``cdr``, metadata ``offered_qos_profiles`` and ``topic_type_hash``), messages with the given
log_time and publish_time, chunked and indexed, and an MCAP metadata record ``rosbag2`` holding
the bag's metadata. Metadata records given to the writer go into every file and, mirrored as
``"<record>.<key>"`` entries, into ``custom_data``; ``custom_data`` goes into ``metadata.yaml``
and the ``rosbag2`` record.

Crash safety: a background thread closes the open chunk and flushes (and, with ``fsync``, syncs)
the file every half ``flush_period``, so that a SIGKILL or power cut loses at most the last
``flush_period`` of messages; ``pfh-bag repair`` then completes the bag.

A full disk: the writer holds, beside the bag, a file of the space that finishing needs
(:data:`RESERVE_NAME`: a chunk, its indexes, the summary and ``metadata.yaml``), allocated
before it is needed and grown as the bag's metadata grows. What the disk refuses is kept in
memory, in order (:mod:`pfh_ros.bag.spill`), the message that met the full disk is the last one
taken (the next :meth:`BagWriter.write` raises), and :meth:`BagWriter.close` releases the
reserve, writes what was kept and finishes the bag: a clean stop, summary and metadata.yaml
included. :attr:`BagWriter.message_count` counts only what reached the file.
"""

from __future__ import annotations

import errno
import os
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from pfh_ros.bag import metadata as md
from pfh_ros.bag.errors import BagError
from pfh_ros.bag.msgdef import message_definition, type_hash
from pfh_ros.bag.spill import FULL_DISK, SpillStream

PROFILE = "ros2"
MESSAGE_ENCODING = "cdr"
MIN_SPLIT_SIZE = 1024  # bytes: rosbag2 MCAP storage's get_minimum_split_file_size()
#: The file in the bag folder that holds the space finishing the bag needs (removed at close).
RESERVE_NAME = ".finish_reserve"
#: Space reserved besides a chunk and the metadata: the records around them (bytes).
RESERVE_MARGIN = 64 * 1024
#: Space the summary takes per chunk (its chunk index) and per topic (bytes, generous).
RESERVE_PER_CHUNK = 256
RESERVE_PER_TOPIC = 1024
#: The errors of a disk without space for the write.
COMPRESSIONS = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


@dataclass(frozen=True)
class WriterOptions:
    """How a bag is written. The defaults live in ``config/recorder.yaml``.

    ``compression`` is the chunk compression, one of ``zstd``, ``lz4``, ``none``;
    ``chunk_size`` the bytes of messages after which a chunk is closed (> 0); ``flush_period``
    the seconds of messages at most lost when the writer is killed (> 0); ``max_file_size`` the
    bytes after which a new file is started (0 for no split, else at least 1024);
    ``max_file_duration`` the seconds of log_time after which a new file is started (0 for no
    split); ``fsync`` also syncs the file to the disk at each flush (survives a power cut).
    """

    compression: str
    chunk_size: int
    flush_period: float
    max_file_size: int = 0
    max_file_duration: float = 0.0
    fsync: bool = True

    def __post_init__(self) -> None:
        if self.compression not in COMPRESSIONS:
            raise BagError(f"compression {self.compression!r}: allowed {sorted(COMPRESSIONS)}")
        if not isinstance(self.chunk_size, int) or self.chunk_size <= 0:
            raise BagError(f"chunk_size {self.chunk_size!r}: must be an integer > 0 (bytes)")
        if not self.flush_period > 0:
            raise BagError(f"flush_period {self.flush_period!r}: must be > 0 (s)")
        if not isinstance(self.max_file_size, int) or not (
            self.max_file_size == 0 or self.max_file_size >= MIN_SPLIT_SIZE
        ):
            raise BagError(
                f"max_file_size {self.max_file_size!r}: must be 0 (no split) or an "
                f"integer >= {MIN_SPLIT_SIZE} (bytes)"
            )
        if not self.max_file_duration >= 0:
            raise BagError(
                f"max_file_duration {self.max_file_duration!r}: must be >= 0 (s, 0 for no split)"
            )


@dataclass
class _Topic:
    """A topic of the bag: its metadata, schema and channel in the open file."""

    info: md.TopicInfo
    encoding: str
    definition: str
    channel_id: int = 0


def _os_error(action: str, path: str | Path, error: OSError) -> BagError:
    """The error for an ``action`` on ``path`` that the operating system refused."""
    return BagError(f"cannot {action} {path}: {error.strerror or error}")


class BagWriter:
    """Writes one rosbag2 MCAP bag; use as a context manager or call :meth:`close`.

    ``path`` is the bag folder to create (its name is the bag's name; it must not exist: a
    :class:`~pfh_ros.bag.errors.BagError` if it does or cannot be created), ``options`` a
    :class:`WriterOptions`, ``custom_data`` ``str -> str`` pairs for ``metadata.yaml``'s
    ``custom_data`` (the :attr:`custom_data` dict may be changed until :meth:`close`) and
    ``library`` the MCAP header's library string.

    All methods are thread safe.
    """

    def __init__(
        self,
        path: str | Path,
        options: WriterOptions,
        custom_data: Mapping[str, str] | None = None,
        library: str = "pfh_ros",
    ):
        self.path = Path(path)
        self.options = options
        self.custom_data = dict(custom_data or {})
        self._library = library
        self._topics: dict[str, _Topic] = {}
        self._metadata_records: list[tuple[str, dict[str, str]]] = []
        self._files: list[md.FileInfo] = []
        self._lock = threading.Lock()
        self._stream: SpillStream | None = None
        self._mcap: Writer | None = None
        self._schema_ids: dict[str, int] = {}
        self._unflushed = False
        self._error: BagError | None = None
        self._closed = False
        self._full: BagError | None = None
        self._reserve = self.path / RESERVE_NAME
        self._reserved = 0
        self._chunks = 0
        self._bytes = 0
        self._committed = 0
        self._position = 0
        if os.path.lexists(self.path):
            raise BagError(
                f"bag {self.path} already exists: choose another name (bags are never overwritten)"
            )
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.path.mkdir()
        except OSError as error:
            raise _os_error("create the bag folder", self.path, error) from None
        with self._lock:
            self._grow_reserve()
            if self._full is not None:
                self._release_reserve()
                self.path.rmdir()
                raise self._full
            self._open_file()
        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, name="bag-flush", daemon=True)
        self._flusher.start()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def name(self) -> str:
        """The bag's name (its folder's name)."""
        return self.path.name

    @property
    def files(self) -> list[Path]:
        """Paths of the ``.mcap`` files written so far."""
        return [self.path / f.path for f in self._files]

    @property
    def message_count(self) -> int:
        """Messages that reached the file so far (or will at :meth:`close`, from the space it
        reserved; not those still in memory if that failed)."""
        if self._error is not None:
            return self._committed
        return sum(f.message_count for f in self._files)

    @property
    def info(self) -> md.BagInfo:
        """A :class:`~pfh_ros.bag.metadata.BagInfo` of what has been written so far."""
        return md.BagInfo(
            topics={n: t.info for n, t in self._topics.items()},
            files=list(self._files),
            custom_data=dict(self.custom_data),
        )

    def add_topic(
        self,
        name: str,
        type_name: str,
        offered_qos_profiles: str = "",
        type_description_hash: str | None = None,
    ) -> None:
        """Declare a topic before its first message.

        ``offered_qos_profiles`` is the publishers' QoS as
        :func:`~pfh_ros.bag.metadata.qos_profiles_yaml` text, ``type_description_hash`` the
        ``RIHS01_...`` hash (by default the installed type's). A topic that exists with
        another type, or a type not installed, is a :class:`~pfh_ros.bag.errors.BagError`.
        """
        with self._lock:
            if name in self._topics:
                if self._topics[name].info.type != type_name:
                    raise BagError(
                        f"topic {name!r} is already in the bag with type "
                        f"{self._topics[name].info.type}, not {type_name}"
                    )
                return
            encoding, definition = message_definition(type_name)
            digest = (
                type_description_hash
                if type_description_hash is not None
                else type_hash(type_name)
            )
            topic = _Topic(
                md.TopicInfo(
                    name=name,
                    type=type_name,
                    offered_qos_profiles=offered_qos_profiles,
                    type_description_hash=digest,
                ),
                encoding,
                definition,
            )
            self._topics[name] = topic
            self._guard(self._register, topic)

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """Add an MCAP metadata record (``str -> str``) to this file and every later one, and
        its entries to :attr:`custom_data` as ``"<name>.<key>"``."""
        if name == "rosbag2":
            raise BagError("the metadata record name 'rosbag2' is rosbag2's own")
        record = (name, {str(k): str(v) for k, v in data.items()})
        with self._lock:
            self._metadata_records.append(record)
            self.custom_data.update(md.record_custom_data(*record))
            self._check_open()
            self._guard(self._mcap.add_metadata, *record)
            self._unflushed = True

    def write(
        self, topic: str, data: bytes, log_time: int, publish_time: int, sequence: int = 0
    ) -> None:
        """Write one message: its serialized CDR bytes, log_time and publish_time in ns.

        A :class:`~pfh_ros.bag.errors.BagError` for an unknown topic, or when the disk refuses
        the write (the writer then refuses everything; :meth:`close` keeps what reached the
        disk).
        """
        with self._lock:
            entry = self._topics.get(topic)
            if entry is None:
                raise BagError(f"topic {topic!r} was not added to bag {self.path}")
            self._check_open()
            if self._full is not None:
                raise self._full
            current = self._files[-1]
            opts = self.options
            if current.message_count and (
                (opts.max_file_size and self._stream.tell() >= opts.max_file_size)
                or (
                    opts.max_file_duration
                    and log_time - current.start_time >= opts.max_file_duration * 1e9
                )
            ):
                self._guard(self._split)
                current = self._files[-1]
            self._guard(
                self._mcap.add_message, entry.channel_id, log_time, data, publish_time, sequence
            )
            current.add(log_time)
            self._bytes += len(data)
            entry.info.message_count += 1
            self._unflushed = True
            self._check_space()

    def flush(self) -> None:
        """Close the open chunk and push the file to the OS (and the disk, with ``fsync``):
        the sync outside the lock, on a duplicate descriptor, so that writes go on meanwhile."""
        with self._lock:
            if not self._unflushed or self._error or self._closed or self._full:
                return
            self._guard(self._flush_file, False)
            self._check_space()
            self._grow_reserve()
            if not self.options.fsync or self._stream.full is not None:
                return
            path, descriptor = self.files[-1], os.dup(self._stream.fileno())
        try:
            os.fsync(descriptor)
        except OSError as error:
            with self._lock:
                self._error = self._error or _os_error("write", path, error)
            raise self._error from None
        finally:
            os.close(descriptor)

    def close(self) -> None:
        """Finish the last file (summary, indexes, ``rosbag2`` record) and write
        ``metadata.yaml``. Idempotent.

        A :class:`~pfh_ros.bag.errors.BagError` if the disk refused a write; what reached the
        disk stays in the folder for ``pfh-bag repair``.
        """
        self._stop.set()
        self._flusher.join()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._release_reserve()
            if self._error is None:
                try:
                    self._stream.drain()
                    self._finish_file()
                    md.dump_metadata_yaml(self.info, self.path)
                except OSError as error:
                    self._error = _os_error("write", self.files[-1], error)
                except BagError as error:
                    self._error = error
            if self._stream is not None:
                try:
                    self._stream.close()
                except OSError:
                    pass
                self._stream = None
            if self._error is not None:
                raise self._error

    # Everything below runs with the lock held.

    def _check_space(self) -> None:
        """After a write: if the MCAP writer wrote its chunk (the file grew; it then holds
        every message so far), they are committed; if the disk refused it (kept in memory),
        the writer takes nothing more (:attr:`_full`)."""
        stream = self._stream
        if stream.full is None:
            if stream.position != self._position:
                self._position = stream.position
                self._committed = sum(f.message_count for f in self._files)
        elif self._full is None:
            self._full = BagError(
                f"disk full: cannot write {self.files[-1]} ({stream.full.strerror}); the bag is "
                "finished with what it holds, from the space reserved for that"
            )

    def _reserve_size(self) -> int:
        """The space finishing the open file needs: a chunk and its indexes, the summary and
        the rosbag2 record, metadata.yaml (twice the metadata's text: the record and the
        file)."""
        metadata = len(md.serialized_metadata(self.info))
        definitions = sum(len(t.definition) for t in self._topics.values())
        return (
            self.options.chunk_size
            + self.options.chunk_size // 16
            + RESERVE_MARGIN
            + 2 * metadata
            + definitions
            + RESERVE_PER_TOPIC * len(self._topics)
            + RESERVE_PER_CHUNK * (self._chunks + self._bytes // self.options.chunk_size)
        )

    def _grow_reserve(self) -> None:
        """Make the reserve as large as finishing needs now; if the disk has not that much,
        the writer takes nothing more (the bag can still be finished)."""
        needed = self._reserve_size()
        if needed <= self._reserved or self._full is not None:
            return
        try:
            with open(self._reserve, "ab") as reserve:
                os.posix_fallocate(reserve.fileno(), 0, needed)
        except OSError as error:
            if error.errno == errno.EFBIG:  # a limit per file (RLIMIT_FSIZE), not the disk's
                self._reserved = needed
                return
            if error.errno not in FULL_DISK:
                raise _os_error("reserve space in", self.path, error) from None
            self._full = BagError(
                f"disk full: no room to keep {needed} bytes for finishing {self.path}; "
                "the bag is finished with what it holds"
            )
            return
        self._reserved = needed

    def _release_reserve(self) -> None:
        try:
            os.unlink(self._reserve)
        except FileNotFoundError:
            pass
        self._reserved = 0

    def _check_open(self) -> None:
        """Refuse to go on once closed or after a write error."""
        if self._closed:
            raise BagError(f"bag {self.path} is closed")
        if self._error is not None:
            raise self._error

    def _guard(self, function: Callable[..., Any], *args: Any) -> Any:
        """``function(*args)``, an OSError kept as the writer's error and raised as one."""
        try:
            return function(*args)
        except OSError as error:
            self._error = _os_error("write", self.files[-1] if self._files else self.path, error)
            raise self._error from None

    def _open_file(self) -> None:
        """Start the next ``.mcap`` file with every topic and metadata record."""
        relative = f"{self.name}_{len(self._files)}.mcap"
        try:
            self._stream = SpillStream(open(self.path / relative, "xb", buffering=0))
        except OSError as error:
            raise _os_error("create", self.path / relative, error) from None
        self._files.append(md.FileInfo(path=relative))
        self._schema_ids = {}
        self._mcap = Writer(
            self._stream,
            chunk_size=self.options.chunk_size,
            compression=COMPRESSIONS[self.options.compression],
        )
        self._guard(self._mcap.start, PROFILE, self._library)
        for topic in self._topics.values():
            self._guard(self._register, topic)
        for record in self._metadata_records:
            self._guard(self._mcap.add_metadata, *record)
        self._guard(self._flush_file)

    def _register(self, topic: _Topic) -> None:
        """The schema (once per type) and channel of ``topic`` in the open file."""
        schema_id = self._schema_ids.get(topic.info.type)
        if schema_id is None:
            schema_id = self._mcap.register_schema(
                topic.info.type, topic.encoding, topic.definition.encode()
            )
            self._schema_ids[topic.info.type] = schema_id
        topic.channel_id = self._mcap.register_channel(
            topic.info.name,
            MESSAGE_ENCODING,
            schema_id,
            {
                "offered_qos_profiles": topic.info.offered_qos_profiles,
                "topic_type_hash": topic.info.type_description_hash,
            },
        )

    def _flush_file(self, sync: bool = True) -> None:
        """Close the open chunk and push it to the OS (and, ``sync`` with ``fsync``, to the
        disk)."""
        self._mcap.flush()
        self._chunks += 1
        if sync and self.options.fsync and self._stream.full is None:
            os.fsync(self._stream.fileno())
        self._unflushed = False

    def _finish_file(self) -> None:
        """Complete the open file: the ``rosbag2`` record, summary and indexes."""
        self._mcap.add_metadata(
            "rosbag2", {"serialized_metadata": md.serialized_metadata(self.info)}
        )
        self._mcap.finish()
        self._stream.drain()
        if self.options.fsync:
            os.fsync(self._stream.fileno())
        self._stream.close()
        self._stream = None

    def _split(self) -> None:
        """Finish the open file and start the next."""
        self._finish_file()
        self._open_file()

    def _flush_loop(self) -> None:
        """The background flush every half ``flush_period`` until :meth:`close`."""
        while not self._stop.wait(self.options.flush_period / 2):
            try:
                self.flush()
            except BagError:
                return
