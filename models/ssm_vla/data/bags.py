"""Episode bags: rosbag2 (mcap storage, bag version 9) written and read without ROS.

One bag per episode. A bag directory holds what `ros2 bag record` would write, plus a sidecar:

    <bag>/metadata.yaml   rosbag2 metadata; custom_data[METADATA_KEY] holds the episode metadata as JSON
                          (written at the end: its absence means the recording was interrupted)
    <bag>/<bag>.mcap      the messages: raw CDR with their receive stamps, ROS 2 schemas, offered QoS
    <bag>/episode.json    sidecar: state ("recording", "complete", "failed"), the episode metadata, the message
                          counts per topic at the last flush (rewritten once per flush period)

Public API, used by the recorder node and the dataset pipeline:

    load_typestore(msg_dirs) -> Typestore       standard Jazzy types + the .msg files in msg_dirs
    EpisodeBagWriter(path, metadata, typestore, compression=, flush_period_s=)
        .add_topic(topic, msgtype, qos)  .write(topic, stamp_ns, cdr_bytes)  .flush()  .close(**outcome)
    open_episode(path) -> Episode
        .metadata    EpisodeMetadata
        .topics      {topic: TopicInfo(type, count)}
        .messages(topics=None)   yields (topic, stamp_ns, message) in file order, deserialised with the
                                 bag's own message definitions (rosbags; no ROS needed)
        .state       "complete" | "interrupted" (recorder killed, or a write failed) | "damaged" (finished bag,
                     broken file)
        .recovery    None, or a Recovery saying what was read back and what was lost
    check_episode(episode, required_topics) -> [BagError]    missing topics, image encodings and sizes,
                                                             stamps going backwards
    open_episodes(paths, required_topics) -> EpisodeSet      every good episode + one error per bad one
    repair_episode(path) -> Path                 a complete copy of an interrupted bag (original untouched)

Every failure is a BagError whose message names the bag, the topic where there is one, and the problem.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import struct
import time
from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Writer, WriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2.errors import ReaderError
from rosbags.rosbag2.metadata import parse_qos
from rosbags.serde import SerdeError
from rosbags.typesys import (
    Stores,
    TypesysError,
    get_types_from_idl,
    get_types_from_msg,
    get_typestore,
)
from rosbags.typesys.store import Typestore

from ssm_vla.data.episode_metadata import METADATA_KEY, EpisodeMetadata, MetadataError
from ssm_vla.images import IMAGE_ENCODINGS, image_problem
from ssm_vla.interface import CAMERA_ENCODINGS, CAMERA_NAMES, camera_topic

SIDECAR = "episode.json"
SIDECAR_SCHEMA = 1
COMPRESSIONS = ("none", "zstd")
INFINITE = QosTime(9223372036, 854775807)  # RMW_DURATION_INFINITE, as rosbag2 writes it
# What rosbags, mcap and the CDR decoder raise on a corrupt file or message: a flipped length asks for
# terabytes (MemoryError), a file cut after its magic fails inside rosbags (TypeError), a flipped sequence
# length runs off the buffer (struct.error). Beyond their own error classes they share no base.
_CORRUPT = (AnyReaderError, ReaderError, McapError, SerdeError, OSError, ValueError, KeyError, IndexError, TypeError,
            AttributeError, struct.error, MemoryError, OverflowError, EOFError)


class BagError(Exception):
    """A bag that cannot be written or read as asked: names the bag, the topic if any, and the problem."""

    def __init__(self, bag: str | Path, problem: str, topic: str | None = None):
        self.bag, self.topic, self.problem = str(bag), topic, problem
        super().__init__(f"{bag}: " + (f"topic {topic}: " if topic else "") + problem)


def make_qos(reliability: str = "reliable", durability: str = "volatile", history: str = "keep_last",
             depth: int = 10, deadline_ns: int | None = None, lifespan_ns: int | None = None,
             liveliness: str = "automatic", lease_duration_ns: int | None = None) -> Qos:
    """A rosbag2 offered-QoS profile from plain values (None durations are infinite)."""
    def duration(ns: int | None) -> QosTime:
        return INFINITE if ns is None or ns >= 9223372036854775807 else QosTime(ns // 10**9, ns % 10**9)

    return Qos(QosHistory[history.upper()], depth, QosReliability[reliability.upper()],
               QosDurability[durability.upper()], duration(deadline_ns), duration(lifespan_ns),
               QosLiveliness[liveliness.upper()], duration(lease_duration_ns), False)


def load_typestore(msg_dirs: Iterable[str | Path] = ()) -> Typestore:
    """Jazzy's standard types plus every .msg in msg_dirs (each `<package>/msg`, e.g. share/ssm_vla_msgs/msg)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict = {}
    for directory in map(Path, msg_dirs):
        files = sorted(directory.glob("*.msg"))
        if not files:
            raise BagError(directory, "no .msg files: expected a <package>/msg directory of message definitions")
        for path in files:
            try:
                types.update(get_types_from_msg(path.read_text(encoding="utf-8"),
                                                f"{directory.parent.name}/msg/{path.stem}"))
            except TypesysError as exc:
                raise BagError(path, f"cannot parse the message definition: {exc}") from None
    store.register(types)
    return store


def _flush_mcap(writer: Writer) -> None:
    """Close rosbags' pending mcap chunk and push it to the file.

    rosbags' McapWriter keeps messages in an in-memory chunk until the chunk holds 1 MiB and offers
    no flush: without this, a SIGKILL loses everything since the last full chunk, i.e. all of a slow
    topic. This is the one place that touches its private state (rosbags 0.11.9: storage.chunk,
    close_chunk, bio). Chunks are closed only when they hold messages: a chunk of schemas alone has
    no time range.
    """
    storage = writer.storage
    if storage is None:
        return
    if storage.chunk.msgs:
        storage.close_chunk()
    storage.bio.flush()


def _write_json_atomically(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True), encoding="utf-8")
    os.replace(tmp, path)  # a reader (or a crash) sees the old file or the new one, never half of one


class EpisodeBagWriter:
    """Writes one episode bag: raw CDR messages with their receive stamps, flushed once per flush period."""

    def __init__(self, path: str | Path, metadata: EpisodeMetadata, typestore: Typestore, *,
                 compression: str = "none", flush_period_s: float = 1.0) -> None:
        self.path = Path(path)
        if compression not in COMPRESSIONS:
            raise BagError(self.path, f"unknown compression {compression!r}; expected one of {', '.join(COMPRESSIONS)}")
        if flush_period_s <= 0:
            raise BagError(self.path, f"flush period must be positive, got {flush_period_s}")
        if self.path.exists():
            raise BagError(self.path, "exists already; an episode bag is never overwritten")
        self.metadata = metadata
        self.compression = compression
        self.flush_period_s = flush_period_s
        self._typestore = typestore
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        if compression == "zstd":  # mcap chunk compression: the bag stays readable chunk by chunk
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        try:
            self._writer.open()
        except (WriterError, OSError) as exc:
            raise BagError(self.path, f"cannot create the bag: {exc}") from None
        self.mcap_path = self.path / f"{self.path.name}.mcap"
        self._connections: dict[str, Any] = {}
        self.counts: Counter[str] = Counter()
        self.bytes: Counter[str] = Counter()
        self.last_stamp_ns: int | None = None
        self._flushed: dict[str, Any] = {}
        self._last_flush = time.monotonic()
        self.closed = False
        self.failure = ""  # why a write failed; the bag takes nothing more after one
        self._write_sidecar("recording")

    @property
    def topics(self) -> dict[str, str]:
        return {topic: connection.msgtype for topic, connection in self._connections.items()}

    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Qos] = ()) -> None:
        """Register a topic of type msgtype ("pkg/msg/Name"); qos: the profiles its publishers offer."""
        if topic in self._connections:
            raise BagError(self.path, "added twice", topic)
        if msgtype not in self._typestore.fielddefs:
            raise BagError(self.path, f"unknown message type {msgtype!r}: not a Jazzy standard type and not in "
                                      "the message directories given", topic)
        self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=self._typestore,
                                                               offered_qos_profiles=list(qos))
        self.counts[topic] = 0

    def write(self, topic: str, stamp_ns: int, data: bytes | memoryview) -> None:
        """Write one serialized (CDR) message received at stamp_ns."""
        connection = self._connections.get(topic)
        if connection is None:
            raise BagError(self.path, "not added to the bag before writing", topic)
        self._check_writable()
        try:
            self._writer.write(connection, stamp_ns, data)
        except OSError as exc:
            self._fail(exc)
        self.counts[topic] += 1
        self.bytes[topic] += len(data)
        self.last_stamp_ns = stamp_ns
        self.flush_if_due()

    def flush_if_due(self) -> None:
        if time.monotonic() - self._last_flush >= self.flush_period_s:
            self.flush()

    def flush(self) -> None:
        """Put everything written so far into the file and record the counts in the sidecar."""
        self._check_writable()
        try:
            _flush_mcap(self._writer)
            self._last_flush = time.monotonic()
            self._write_sidecar("recording")
        except OSError as exc:
            self._fail(exc)

    def _check_writable(self) -> None:
        if self.failure:
            raise BagError(self.path, f"not writable since an earlier write failed ({self.failure})")

    def _fail(self, exc: OSError) -> None:
        """A write failed (disk full, file-size limit, I/O error): the bag ends at what reached the file.

        Nothing more is written to it: the summary and metadata.yaml would claim a complete bag, and a
        retried write could land after a torn record. The sidecar says "failed" and why, where the disk
        still takes that small file; what the last good flush wrote stays readable (open_episode scans it).
        """
        self.failure = f"{exc.strerror or exc} writing {self.mcap_path.name}"
        storage = self._writer.storage
        # rosbags would write the summary on close(): drop the handle as it is (the unflushed rest of its
        # buffer has nowhere to go)
        with contextlib.suppress(OSError):
            if storage is not None:
                storage.bio.close()
        flushed = dict(self._flushed)
        # if even the small sidecar does not fit, the last flush's stays: the bag still reads as interrupted
        with contextlib.suppress(OSError):
            _write_json_atomically(self.path / SIDECAR, {**self._sidecar("failed"), "flushed": flushed,
                                                         "failure": self.failure})
        raise BagError(self.path, f"recording failed: {self.failure}; nothing more is written to this bag, what "
                                  f"the last flush wrote ({flushed.get('messages', 0)} messages) stays readable")

    def close(self, **outcome: Any) -> None:
        """Finish the bag: summary, metadata.yaml, sidecar state "complete".

        outcome: EpisodeMetadata fields to set now, e.g. success=True, failure_reason="", ended_ns=...
        """
        if self.closed:
            return
        self._check_writable()
        try:
            self.metadata = dataclasses.replace(self.metadata, **outcome)
        except (TypeError, MetadataError) as exc:
            raise BagError(self.path, f"bad episode outcome: {exc}") from None
        self._writer.set_custom_data(METADATA_KEY, self.metadata.to_json())
        try:
            self._writer.close()
        except OSError as exc:
            self._fail(exc)
        self.closed = True
        self._write_sidecar("complete")

    def _write_sidecar(self, state: str) -> None:
        self._flushed = {"topics": dict(self.counts), "messages": sum(self.counts.values()),
                         "last_stamp_ns": self.last_stamp_ns, "wall_time_ns": time.time_ns(),
                         "file_bytes": self.mcap_path.stat().st_size if self.mcap_path.exists() else 0}
        _write_json_atomically(self.path / SIDECAR, self._sidecar(state))

    def _sidecar(self, state: str) -> dict:
        return {"sidecar_schema": SIDECAR_SCHEMA, "state": state, "metadata": self.metadata.to_dict(),
                "storage": {"file": self.mcap_path.name, "compression": self.compression,
                            "flush_period_s": self.flush_period_s},
                "topics": self.topics, "flushed": self._flushed}


# ----------------------------------------------------------------------------------------------- reading

@dataclass(frozen=True)
class TopicInfo:
    type: str
    count: int


@dataclass(frozen=True)
class Recovery:
    """What a scan of an unfinished or broken mcap file read back, and what it could not."""

    reason: str  # why the bag needed a scan
    file_bytes: int
    valid_bytes: int  # the file is usable up to here
    ended_cleanly: bool  # the last record was complete (only the summary is missing)
    recovered: dict[str, int]  # messages per topic read back
    first_stamp_ns: int | None
    last_stamp_ns: int | None
    expected: dict[str, int] | None  # per topic: the last flush (interrupted) or metadata.yaml (damaged)
    expected_from: str  # "the recorder's last flush" or "metadata.yaml"
    flush_period_s: float | None

    @property
    def messages(self) -> int:
        return sum(self.recovered.values())

    @property
    def lost(self) -> dict[str, int]:
        """Messages per topic the expected counts list but the file no longer holds."""
        if not self.expected:
            return {}
        return {t: n - self.recovered.get(t, 0) for t, n in self.expected.items() if n > self.recovered.get(t, 0)}

    def describe(self, bag: str | Path) -> str:
        span = "" if self.first_stamp_ns is None else \
            f" up to t={(self.last_stamp_ns - self.first_stamp_ns) / 1e9:.1f} s after the first message"
        where = (f"the file ends after its last complete record, at byte {self.valid_bytes}" if self.ended_cleanly
                 else f"the file is cut off inside a record: usable up to byte {self.valid_bytes} of "
                      f"{self.file_bytes}")
        text = f"{bag}: {self.reason} ({where}); recovered {self.messages} messages{span}"
        if self.expected is not None:
            expected = sum(self.expected.values())
            lost = self.lost
            text += f"; {self.expected_from} listed {expected}"
            if lost:
                text += (f", {sum(lost.values())} of those are lost ("
                         + ", ".join(f"{t}: {n}" for t, n in sorted(lost.items())) + ")")
            else:
                text += ", all of them recovered"
        if self.expected_from == "the recorder's last flush":
            period = f"{self.flush_period_s:g} s" if self.flush_period_s else "one flush period"
            extra = self.messages - sum((self.expected or {}).values())
            text += (f"; {extra} written after that flush were recovered too" if extra > 0 else "")
            text += f"; whatever arrived after the last flush (at most {period} of messages) is lost"
        return text


class _StrictFile:
    """Read-only file whose short reads raise EndOfFile.

    mcap's ReadDataStream only raises when a read returns nothing, so a record cut off by a
    truncation would be parsed from a short buffer; with this it is never handed out. `position`
    is the offset just past the bytes read so far.
    """

    def __init__(self, handle) -> None:
        self._handle = handle
        self.position = 0

    def read(self, size: int = -1) -> bytes:
        data = self._handle.read(size)
        self.position += len(data)
        if size >= 0 and len(data) < size:
            raise EndOfFile()
        return data


@dataclass
class _Scan:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    counts: Counter = field(default_factory=Counter)
    first_ns: int | None = None
    last_ns: int | None = None
    valid_bytes: int = 0
    ended_cleanly: bool = True
    complete: bool = False  # a footer was read
    error: str = ""


def _scan_records(path: Path, scan: _Scan) -> Iterator[Message]:
    """Every message of every complete record of an mcap file, in file order; fills `scan` as it goes."""
    with path.open("rb") as handle:
        strict = _StrictFile(handle)
        reader = StreamReader(strict, emit_chunks=True, record_size_limit=None)
        try:
            for record in reader.records:
                inner = breakup_chunk(record) if isinstance(record, Chunk) else [record]
                end = strict.position
                for item in inner:
                    if isinstance(item, Schema):
                        scan.schemas[item.id] = item
                    elif isinstance(item, Channel):
                        scan.channels[item.id] = item
                    elif isinstance(item, Message):
                        yield item
                    elif isinstance(item, Footer):
                        scan.complete = True
                scan.valid_bytes = end
        except EndOfFile:  # cut off between records (clean) or inside one
            scan.ended_cleanly = strict.position == scan.valid_bytes
        except Exception as exc:  # noqa: BLE001 -- corrupt data: mcap, struct, zstd and lz4 errors share no base
            scan.ended_cleanly = False
            scan.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def _typestore_from_schemas(bag: Path, schemas: Iterable[Schema]) -> Typestore:
    types: dict = {}
    for schema in schemas:
        try:
            text = schema.data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise BagError(bag, f"the bag's definition of {schema.name!r} is not UTF-8 text: {exc}") from None
        try:
            if schema.encoding == "ros2msg":
                types.update(get_types_from_msg(text, schema.name))
            elif schema.encoding == "ros2idl":
                for part in text.split("=" * 80 + "\n"):
                    if part.startswith("IDL: "):
                        types.update(get_types_from_idl(part.split("\n", 1)[1]))
            else:
                raise BagError(bag, f"schema {schema.name!r} has encoding {schema.encoding!r}; expected ros2msg")
        except (TypesysError, *_CORRUPT) as exc:
            raise BagError(bag, f"cannot parse the bag's definition of {schema.name!r}: {exc}") from None
    store = get_typestore(Stores.EMPTY)
    try:
        store.register(types)
    except (TypesysError, *_CORRUPT) as exc:
        raise BagError(bag, f"the bag's message definitions do not fit together: {exc}") from None
    return store


class Episode:
    """One episode bag opened for reading. Build with open_episode()."""

    def __init__(self, path: Path, metadata: EpisodeMetadata, topics: dict[str, TopicInfo], state: str,
                 recovery: Recovery | None, mcap_path: Path) -> None:
        self.path, self.metadata, self.topics, self.state = path, metadata, topics, state
        self.recovery, self.mcap_path = recovery, mcap_path

    def __repr__(self) -> str:
        return f"Episode({str(self.path)!r}, state={self.state!r}, messages={sum(t.count for t in self.topics.values())})"

    def _wanted(self, topics: Iterable[str] | None) -> set[str]:
        if topics is None:
            return set(self.topics)
        wanted = set(topics)
        for topic in sorted(wanted - set(self.topics)):
            raise BagError(self.path, f"not in the bag (it has {', '.join(sorted(self.topics)) or 'no topics'})", topic)
        return wanted

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, Any]]:
        """(topic, receive stamp in ns, deserialised message) for every message on `topics` (all if None)."""
        wanted = self._wanted(topics)
        if self.recovery is None:
            yield from self._messages_complete(wanted)
        else:
            yield from self._messages_scanned(wanted)

    def _messages_complete(self, wanted: set[str]) -> Iterator[tuple[str, int, Any]]:
        try:
            with AnyReader([self.path]) as reader:
                connections = [c for c in reader.connections if c.topic in wanted]
                for connection, stamp, raw in reader.messages(connections=connections):
                    try:
                        message = reader.deserialize(raw, connection.msgtype)
                    except _CORRUPT as exc:
                        raise BagError(self.path, f"message at {stamp} ns does not decode as "
                                                  f"{connection.msgtype}: {exc}", connection.topic) from None
                    yield connection.topic, stamp, message
        except _CORRUPT as exc:
            raise BagError(self.path, f"cannot read {self.mcap_path.name}: {type(exc).__name__}: {exc}") from None

    def _messages_scanned(self, wanted: set[str]) -> Iterator[tuple[str, int, Any]]:
        scan = _Scan()
        store: Typestore | None = None
        for record in _scan_records(self.mcap_path, scan):
            channel = scan.channels.get(record.channel_id)
            if channel is None or channel.topic not in wanted:
                continue
            if store is None:  # every schema precedes the first message that uses it
                store = _typestore_from_schemas(self.path, scan.schemas.values())
            if channel.schema_id not in scan.schemas:
                raise BagError(self.path, f"channel {channel.id} names schema {channel.schema_id}, which "
                                          f"{self.mcap_path.name} does not hold", channel.topic)
            msgtype = scan.schemas[channel.schema_id].name
            if msgtype not in store.fielddefs:
                store = _typestore_from_schemas(self.path, scan.schemas.values())
            try:
                message = store.deserialize_cdr(record.data, msgtype)
            except _CORRUPT as exc:
                raise BagError(self.path, f"message at {record.log_time} ns does not decode as {msgtype}: {exc}",
                               channel.topic) from None
            yield channel.topic, record.log_time, message


def read_sidecar(path: str | Path) -> dict | None:
    """The sidecar of a bag directory as a dict (None when there is none); BagError when it is unreadable."""
    sidecar = Path(path) / SIDECAR
    if not sidecar.exists():
        return None
    try:
        data = json.loads(sidecar.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise BagError(path, f"{SIDECAR} is unreadable: {exc}") from None
    if not isinstance(data, dict) or data.get("sidecar_schema") != SIDECAR_SCHEMA:
        raise BagError(path, f"{SIDECAR}: unknown sidecar schema {data.get('sidecar_schema') if isinstance(data, dict) else data!r}")
    problem = _sidecar_problem(data)
    if problem:
        raise BagError(path, f"{SIDECAR}: {problem}")
    return data


def _sidecar_problem(data: dict) -> str | None:
    """What in a sidecar does not have the shape the writer gives it (None: all of it does). The reader of an
    interrupted bag trusts it for the storage file's name and the counts at the last flush."""
    storage, flushed = data.get("storage", {}), data.get("flushed", {})
    if not isinstance(storage, dict):
        return f"storage is a {type(storage).__name__}, expected an object"
    name = storage.get("file", "")
    if not isinstance(name, str) or Path(name).name != name or name in ("", ".", ".."):
        # A path would make the reader open a file outside the bag directory.
        return f"storage.file {name!r} is not the name of a file in the bag directory"
    period = storage.get("flush_period_s")
    if period is not None and not (isinstance(period, (int, float)) and not isinstance(period, bool) and period > 0):
        return f"storage.flush_period_s {period!r} is not a positive number"
    if not isinstance(flushed, dict):
        return f"flushed is a {type(flushed).__name__}, expected an object"
    topics = flushed.get("topics", {})
    if not isinstance(topics, dict) or not all(isinstance(t, str) and isinstance(n, int) and not isinstance(n, bool)
                                               and n >= 0 for t, n in topics.items()):
        return f"flushed.topics {str(topics)[:80]} is not a count per topic"
    return None


def _bag_info(path: Path) -> dict | None:
    meta_path = path / "metadata.yaml"
    if not meta_path.exists():
        return None
    try:
        info = yaml.safe_load(meta_path.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
    except (OSError, ValueError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise BagError(path, f"metadata.yaml is unreadable: {type(exc).__name__}: {exc}") from None
    if not isinstance(info, dict):
        raise BagError(path, f"metadata.yaml: rosbag2_bagfile_information is a {type(info).__name__}, expected a "
                             "mapping")
    for key, kind in (("custom_data", dict), ("relative_file_paths", list), ("topics_with_message_count", list)):
        if info.get(key) is not None and not isinstance(info[key], kind):
            raise BagError(path, f"metadata.yaml: {key} is a {type(info[key]).__name__}, expected a {kind.__name__}")
    return info


def _listed_counts(path: Path, info: dict) -> dict[str, int]:
    """Messages per topic as metadata.yaml lists them (what a damaged bag is measured against)."""
    try:
        return {str(t["topic_metadata"]["name"]): int(t["message_count"])
                for t in info.get("topics_with_message_count") or []}
    except (KeyError, TypeError, ValueError) as exc:
        raise BagError(path, f"metadata.yaml: topics_with_message_count is malformed ({type(exc).__name__}: "
                             f"{exc})") from None


def _metadata(path: Path, info: dict | None, sidecar: dict | None) -> EpisodeMetadata:
    custom = (info or {}).get("custom_data") or {}
    try:
        if METADATA_KEY in custom:
            if not isinstance(custom[METADATA_KEY], str):
                raise MetadataError(f"{path}: metadata.yaml custom_data[{METADATA_KEY!r}] is a "
                                    f"{type(custom[METADATA_KEY]).__name__}, expected JSON text")
            return EpisodeMetadata.from_json(custom[METADATA_KEY], where=f"{path}: metadata.yaml custom_data")
        if sidecar is not None:
            return EpisodeMetadata.from_dict(sidecar.get("metadata"), where=f"{path}: {SIDECAR}")
    except MetadataError as exc:
        raise BagError(path, f"bad episode metadata: {exc}") from None
    raise BagError(path, f"no episode metadata: neither metadata.yaml custom_data[{METADATA_KEY!r}] nor {SIDECAR}")


def _mcap_file(path: Path, info: dict | None, sidecar: dict | None) -> Path:
    if info is not None:
        if info.get("storage_identifier") != "mcap":
            raise BagError(path, f"storage {info.get('storage_identifier')!r} is not mcap")
        files = info.get("relative_file_paths") or []
        if len(files) != 1 or not isinstance(files[0], str):
            raise BagError(path, f"expected one storage file, metadata.yaml lists {files!r}"[:200])
        name = Path(files[0]).name
    elif sidecar is not None:
        name = sidecar.get("storage", {}).get("file", f"{path.name}.mcap")
    else:
        name = f"{path.name}.mcap"
    mcap_path = path / name
    if not mcap_path.exists():
        raise BagError(path, f"the storage file {name} is missing")
    if mcap_path.stat().st_size == 0:
        raise BagError(path, f"the storage file {name} is empty")
    return mcap_path


def open_episode(path: str | Path) -> Episode:
    """Open an episode bag: finished ones through rosbags, unfinished or broken ones by scanning the mcap file."""
    path = Path(path)
    if not path.is_dir():
        raise BagError(path, "not a bag directory" if path.exists() else "does not exist")
    info, sidecar = _bag_info(path), read_sidecar(path)
    metadata = _metadata(path, info, sidecar)
    mcap_path = _mcap_file(path, info, sidecar)
    if info is not None:
        try:
            with AnyReader([path]) as reader:
                topics = {name: TopicInfo(t.msgtype or "", t.msgcount) for name, t in reader.topics.items()}
            return Episode(path, metadata, topics, "complete", None, mcap_path)
        except _CORRUPT as exc:
            failure = (f"{mcap_path.name} is unreadable although metadata.yaml says the recording finished "
                       f"({type(exc).__name__}: {exc})")
        expected = _listed_counts(path, info)
        return _recover(path, metadata, mcap_path, "damaged", failure, expected, "metadata.yaml", None)
    flushed = (sidecar or {}).get("flushed") or {}
    if (sidecar or {}).get("state") == "failed":
        reason = f"recording failed: {sidecar.get('failure') or 'no reason recorded'} (no metadata.yaml)"
    else:
        reason = "recording was interrupted (no metadata.yaml" + ("" if sidecar else f", no {SIDECAR}") + ")"
    return _recover(path, metadata, mcap_path, "interrupted", reason,
                    flushed.get("topics") if sidecar else None, "the recorder's last flush",
                    (sidecar or {}).get("storage", {}).get("flush_period_s"))


def _recover(path: Path, metadata: EpisodeMetadata, mcap_path: Path, state: str, reason: str,
             expected: dict[str, int] | None, expected_from: str, flush_period_s: float | None) -> Episode:
    scan = _Scan()
    for record in _scan_records(mcap_path, scan):
        channel = scan.channels.get(record.channel_id)
        if channel is None:
            raise BagError(path, f"message on unknown channel {record.channel_id} in {mcap_path.name}")
        scan.counts[channel.topic] += 1
        scan.first_ns = record.log_time if scan.first_ns is None else min(scan.first_ns, record.log_time)
        scan.last_ns = record.log_time if scan.last_ns is None else max(scan.last_ns, record.log_time)
    if not scan.channels:
        raise BagError(path, f"{reason}: {mcap_path.name} holds no complete record with a topic in it"
                             + (f" ({scan.error})" if scan.error else ""))
    topics = {c.topic: TopicInfo(scan.schemas[c.schema_id].name if c.schema_id in scan.schemas else "",
                                 scan.counts.get(c.topic, 0)) for c in scan.channels.values()}
    if scan.error:
        reason += f"; reading stopped at a corrupt record: {scan.error}"
    recovery = Recovery(reason, mcap_path.stat().st_size, scan.valid_bytes, scan.ended_cleanly and not scan.error,
                        dict(scan.counts), scan.first_ns, scan.last_ns, expected, expected_from, flush_period_s)
    return Episode(path, metadata, topics, state, recovery, mcap_path)


def repair_episode(path: str | Path, destination: str | Path | None = None) -> Path:
    """Write a complete bag of everything recoverable from an interrupted or damaged one; never touch the original.

    The copy goes to `destination` (default `<bag>.repaired` beside it); its metadata's extra carries
    `repaired_from` and the recovery report.
    """
    episode = open_episode(path)
    if episode.recovery is None:
        raise BagError(episode.path, "is complete: nothing to repair")
    destination = Path(destination) if destination else episode.path.with_name(episode.path.name + ".repaired")
    sidecar = read_sidecar(episode.path) or {}
    metadata = dataclasses.replace(episode.metadata, extra={
        **episode.metadata.extra, "repaired_from": str(episode.path),
        "recovery": episode.recovery.describe(episode.path)})
    first = _Scan()  # pass 1: the schemas and channels, which the writer needs before any message
    for _ in _scan_records(episode.mcap_path, first):
        pass
    store = _typestore_from_schemas(episode.path, first.schemas.values())
    writer = EpisodeBagWriter(destination, metadata, store,
                              compression=sidecar.get("storage", {}).get("compression", "none"))
    for channel in sorted(first.channels.values(), key=lambda c: c.id):
        qos = parse_qos(channel.metadata.get("offered_qos_profiles", "")) if channel.metadata else []
        writer.add_topic(channel.topic, first.schemas[channel.schema_id].name, qos)
    second = _Scan()
    for record in _scan_records(episode.mcap_path, second):
        writer.write(second.channels[record.channel_id].topic, record.log_time, record.data)
    writer.close()
    return destination


# --------------------------------------------------------------------------------------------- checking

def _accepted_encodings(topic: str) -> tuple[str, ...]:
    """The stack's encoding on its camera topics; on any other image topic, any that ssm_vla.images can size."""
    for camera in CAMERA_NAMES:
        for stream in ("rgb", "depth"):
            if topic.lstrip("/") == camera_topic(camera, stream):
                return (CAMERA_ENCODINGS[stream],)
    return IMAGE_ENCODINGS


class _Findings:
    """Collects problems per (topic, kind): the first occurrence and how often it happened."""

    def __init__(self) -> None:
        self.first: dict[tuple[str, str], str] = {}
        self.count: Counter = Counter()

    def add(self, topic: str, kind: str, detail: str) -> None:
        self.count[(topic, kind)] += 1
        self.first.setdefault((topic, kind), detail)

    def errors(self, bag: Path) -> list[BagError]:
        return [BagError(bag, f"{kind}: {self.count[(topic, kind)]} message(s), first {self.first[(topic, kind)]}",
                         topic) for topic, kind in self.first]


def _stamp_ns(header: Any) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def check_episode(episode: Episode, required_topics: Iterable[str] = (),
                  topics: Iterable[str] | None = None) -> list[BagError]:
    """Every problem that makes the episode unusable for training (empty list: good).

    `topics`: the topics to check (default: all). A training pipeline checks what it reads; a topic
    with several publishers on different clocks (/diagnostics) has no meaningful stamp order.

    Checks: required topics present with messages; images (standalone camera topics and the cameras
    of Observation messages) with the stack's encodings, data matching their size, depth registered
    to colour, a size that stays the same through the episode and agrees with the calibration in
    the metadata; receive stamps and header stamps never going backwards on a topic.
    """
    errors = [BagError(episode.path, "missing: the bag has no messages on it" if topic in episode.topics
                       else "missing: not recorded", topic)
              for topic in required_topics if episode.topics.get(topic, TopicInfo("", 0)).count == 0]
    findings = _Findings()
    last_receive: dict[str, int] = {}
    last_header: dict[str, int] = {}
    sizes: dict[tuple[str, str], tuple[int, int]] = {}
    calibration = episode.metadata.cameras
    first_ns = None

    def size_check(topic: str, camera: str, image: Any, at: str) -> None:
        size = (image.width, image.height)
        known = sizes.setdefault((topic, camera), size)
        if size != known:
            findings.add(topic, f"image size changes ({camera})", f"{size[0]}x{size[1]} after {known[0]}x{known[1]} {at}")
        if camera in calibration and (calibration[camera].width, calibration[camera].height) != size:
            c = calibration[camera]
            findings.add(topic, f"image size differs from the calibration ({camera})",
                         f"{size[0]}x{size[1]} vs {c.width}x{c.height} in the metadata {at}")

    try:
        checked = None if topics is None else [t for t in topics if t in episode.topics]
        for topic, stamp, msg in episode.messages(checked):
            first_ns = stamp if first_ns is None else first_ns
            at = f"at t={(stamp - first_ns) / 1e9:.3f} s"
            if topic in last_receive and stamp < last_receive[topic]:
                findings.add(topic, "receive stamps go backwards", f"{stamp} ns after {last_receive[topic]} ns {at}")
            last_receive[topic] = stamp
            header = getattr(msg, "header", None)
            if header is not None and hasattr(header, "stamp") and (header.stamp.sec or header.stamp.nanosec):
                value = _stamp_ns(header)
                if topic in last_header and value < last_header[topic]:
                    findings.add(topic, "header stamps go backwards", f"{value} ns after {last_header[topic]} ns {at}")
                last_header[topic] = value
            kind = type(msg).__name__
            if kind == "sensor_msgs__msg__Image":
                problem = image_problem(msg, _accepted_encodings(topic))
                if problem:
                    findings.add(topic, "bad image", f"{problem} {at}")
                else:
                    size_check(topic, topic, msg, at)
            elif hasattr(msg, "cameras") and kind.endswith("__Observation"):
                for frame in msg.cameras:
                    for stream in ("rgb", "depth"):
                        problem = image_problem(getattr(frame, stream), (CAMERA_ENCODINGS[stream],))
                        if problem:
                            findings.add(topic, f"bad {stream} image ({frame.name})", f"{problem} {at}")
                    rgb, depth, info = frame.rgb, frame.depth, frame.info
                    if (depth.width, depth.height) != (rgb.width, rgb.height):
                        findings.add(topic, f"depth not registered to colour ({frame.name})",
                                     f"depth {depth.width}x{depth.height} vs rgb {rgb.width}x{rgb.height} {at}")
                    if (info.width, info.height) != (rgb.width, rgb.height):
                        findings.add(topic, f"camera info size differs from the image ({frame.name})",
                                     f"{info.width}x{info.height} vs {rgb.width}x{rgb.height} {at}")
                    size_check(topic, frame.name, rgb, at)
    except BagError as exc:
        errors.append(exc)
    return errors + findings.errors(episode.path)


@dataclass
class EpisodeSet:
    good: list[Episode]
    rejected: list[BagError]  # one entry per problem; a bag may appear more than once


def open_episodes(paths: Iterable[str | Path], required_topics: Iterable[str] = (), check: bool = True) -> EpisodeSet:
    """Open every bag; a bad one is reported (file, topic, problem) and skipped, never fatal to the others."""
    required = tuple(required_topics)
    result = EpisodeSet([], [])
    for path in paths:
        try:
            episode = open_episode(path)
        except BagError as exc:
            result.rejected.append(exc)
            continue
        problems = check_episode(episode, required) if check else []
        if problems:
            result.rejected.extend(problems)
        else:
            result.good.append(episode)
    return result
