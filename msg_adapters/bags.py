"""Bags: read any ROS 1 bag / rosbag2 (sqlite3 or mcap) with rosbags; write rosbag2 mcap atomically.

Reading uses `AnyReader(paths, default_typestore=get_typestore())`, so bags that store no
message definitions (older rosbag2 sqlite3) decode with the kept event types. The writer
writes under a temporary name next to the target and renames it when closed without
error; it refuses an existing target unless `overwrite=True`.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader

from emotive_core.errors import EmotiveError
from msg_adapters.typestore import EVENT_MSG_TYPES, event_kind, get_typestore

__all__ = [
    "BagError",
    "BagMessage",
    "McapWriter",
    "TopicInfo",
    "find_event_topic",
    "iter_messages",
    "list_topics",
    "open_bag",
    "write_mcap",
]


class BagError(EmotiveError):
    """A bag that cannot be opened, a topic that is not in it, or an ambiguous event topic."""


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag: name, message type (`pkg/msg/Name`) and message count."""

    name: str
    msgtype: str
    count: int

    @property
    def is_event_topic(self) -> bool:
        """True when the type is one of the supported event messages."""
        return event_kind(self.msgtype) is not None


@dataclass(frozen=True)
class BagMessage:
    """A deserialised message with its bag receive time (int ns) and topic."""

    topic: str
    timestamp_ns: int
    msg: Any


_MAGIC = {b"\x89MCAP": "mcap", b"SQLite format 3\x00": "sqlite3"}
_SUFFIX = {".mcap": "mcap", ".db3": "sqlite3"}


def storage_of(folder: Path) -> str | None:
    """'mcap' / 'sqlite3' from the storage files of a rosbag2 folder (suffix, else magic bytes)."""
    files = sorted(f for f in folder.iterdir() if f.is_file() and f.name != "metadata.yaml")
    for f in files:
        if f.suffix in _SUFFIX:
            return _SUFFIX[f.suffix]
    for f in files:
        with open(f, "rb") as fh:
            head = fh.read(16)
        for magic, name in _MAGIC.items():
            if head.startswith(magic):
                return name
    return None


def _own_definitions(reader: Any) -> None:
    """Swap the ros2idl schemas of known types for the package's own `.msg` definitions
    (rosbags cannot parse the IDL `ros2 bag record` writes: "// generated from rosidl_adapter")."""
    from rosbags.interfaces import MessageDefinition, MessageDefinitionFormat

    store = get_typestore()
    fixed = []
    for c in reader.connections:
        if c.msgdef.format == MessageDefinitionFormat.IDL and c.msgtype in store.types:
            text = store.generate_msgdef(c.msgtype, ros_version=2)[0]
            c = c._replace(msgdef=MessageDefinition(MessageDefinitionFormat.MSG, text), digest="")
        fixed.append(c)
    reader.connections = fixed


def _harden(reader: AnyReader, path: Path) -> None:
    """Per-reader fixes before opening: storage of an empty `storage_identifier`, own definitions."""
    for sub in reader.readers:
        # rosbag2: Reader wraps a DirectoryReader / file reader; Any: its internals are patched below
        target: Any = getattr(sub, "storage", sub)
        plugins = getattr(type(target), "STORAGE_PLUGINS", None)
        if path.is_dir() and plugins is not None and "mcap" in plugins:
            storage = storage_of(path)
            if storage is not None:
                target.STORAGE_PLUGINS = {**plugins, "": plugins[storage]}
        opener = target.open

        def open_and_fix(target: Any = target, opener: Any = opener) -> None:
            opener()
            _own_definitions(target)

        target.open = open_and_fix


@contextmanager
def open_bag(path: str | os.PathLike[str]) -> Iterator[AnyReader]:
    """Open a ROS 1 `.bag` file or a rosbag2 folder (sqlite3 / mcap) for reading.

    Known message types are read with the package's own definitions when the bag stores
    ros2idl schemas, and a `metadata.yaml` with an empty `storage_identifier` gets its storage
    from the files' suffix or magic bytes.
    """
    p = Path(path)
    if not p.exists():
        raise BagError(f"bag {p}: no such file or folder")
    try:
        reader = AnyReader([p], default_typestore=get_typestore())
        _harden(reader, p)
        reader.open()
    except EmotiveError:
        raise
    except Exception as err:  # rosbags raises its own error classes for unreadable bags
        raise BagError(f"bag {p}: cannot be opened ({type(err).__name__}: {err})") from None
    try:
        yield reader
    finally:
        reader.close()


def _topics(reader: AnyReader) -> list[TopicInfo]:
    counts: dict[tuple[str, str], int] = {}
    for c in reader.connections:
        key = (c.topic, c.msgtype)
        counts[key] = counts.get(key, 0) + int(c.msgcount)
    return [TopicInfo(name, msgtype, n) for (name, msgtype), n in sorted(counts.items())]


def list_topics(path: str | os.PathLike[str]) -> list[TopicInfo]:
    """Topics of a bag with their types and message counts, sorted by name."""
    with open_bag(path) as reader:
        return _topics(reader)


def find_event_topic(topics: list[TopicInfo], topic: str | None = None) -> TopicInfo:
    """The event topic: `topic` if given (must exist and carry a supported event type), else
    the only topic whose type is a supported event message (error listing the candidates)."""
    if topic is not None:
        for t in topics:
            if t.name == topic:
                if not t.is_event_topic:
                    raise BagError(
                        f"topic {topic} has type {t.msgtype}, not an event message "
                        f"(supported: {', '.join(sorted(k for k in EVENT_MSG_TYPES if '/msg/' in k))})"
                    )
                return t
        raise BagError(
            f"topic {topic} is not in the bag (topics: {', '.join(t.name for t in topics) or 'none'})"
        )
    candidates = [t for t in topics if t.is_event_topic]
    if len(candidates) == 1:
        return candidates[0]
    if not candidates:
        raise BagError(
            "no event topic in the bag (topics: "
            + (", ".join(f"{t.name} [{t.msgtype}]" for t in topics) or "none")
            + "); supported types: "
            + ", ".join(sorted(k for k in EVENT_MSG_TYPES if "/msg/" in k))
        )
    raise BagError(
        "several event topics, pick one with --topic: "
        + ", ".join(f"{t.name} [{t.msgtype}]" for t in candidates)
    )


def iter_messages(reader: AnyReader, topic: str) -> Iterator[BagMessage]:
    """Deserialised messages of one topic of an open bag, in bag time order."""
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        raise BagError(f"topic {topic} is not in the bag")
    for conn, timestamp, raw in read_raw(reader, conns):
        yield BagMessage(topic, int(timestamp), deserialize_message(reader, raw, conn))


def read_raw(reader: AnyReader, conns: list[Any]) -> Iterator[tuple[Any, int, bytes]]:
    """`reader.messages(connections=conns)`, with storage failures (an mcap chunk CRC mismatch,
    a corrupt sqlite page) as BagError naming the message index."""
    it = reader.messages(connections=conns)
    k = 0
    while True:
        try:
            item = next(it)
        except StopIteration:
            return
        except EmotiveError:
            raise
        except Exception as err:  # rosbags ReaderError ("Chunk checksum mismatch."), sqlite3 errors
            raise BagError(
                f"bag storage is corrupt after {k} messages ({type(err).__name__}: {err})"
            ) from None
        k += 1
        yield item


def deserialize_message(reader: AnyReader, raw: bytes, conn: Any) -> Any:
    """Deserialise one raw message; BagError when it does not fit its type (rosbags also fails
    when bytes are left over)."""
    try:
        return reader.deserialize(raw, conn.msgtype)
    except Exception as err:  # rosbags' own error classes
        raise BagError(
            f"topic {conn.topic}: a {conn.msgtype} message cannot be deserialised: {err}"
        ) from None


class McapWriter:
    """A rosbag2 mcap writer (rosbags) bound to the project typestore; see `write_mcap`."""

    def __init__(self, writer: Any) -> None:
        self._writer = writer
        self._conns: dict[str, Any] = {}
        self._store = get_typestore()

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Declare `topic` with type `pkg/msg/Name` (must be known to the typestore)."""
        if topic in self._conns:
            raise BagError(f"topic {topic} is already declared")
        if msgtype not in self._store.types:
            raise BagError(f"message type {msgtype} is not in the typestore")
        self._conns[topic] = self._writer.add_connection(topic, msgtype, typestore=self._store)

    def write(self, topic: str, timestamp_ns: int, msg: Any) -> None:
        """Serialise a rosbags message (CDR) and write it at `timestamp_ns`."""
        conn = self._conns.get(topic)
        if conn is None:
            raise BagError(f"topic {topic} was not declared with add_topic")
        self._writer.write(conn, int(timestamp_ns), self._store.serialize_cdr(msg, conn.msgtype))

    def write_raw(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        """Write already serialised CDR bytes."""
        conn = self._conns.get(topic)
        if conn is None:
            raise BagError(f"topic {topic} was not declared with add_topic")
        self._writer.write(conn, int(timestamp_ns), data)


@contextmanager
def write_mcap(path: str | os.PathLike[str], *, overwrite: bool = False) -> Iterator[McapWriter]:
    """Write a rosbag2 mcap bag folder at `path`, atomically.

    The bag is written to a temporary folder next to `path` and renamed on success; on an
    exception it is removed and `path` is untouched. An existing `path` is refused
    (BagError) unless `overwrite=True`.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    from emotive_core.io_utils import partial_dir, replace_path

    final = Path(path)
    if final.exists() and not overwrite:
        raise BagError(f"{final} exists; refusing to overwrite it (pass overwrite=True / --force)")
    with partial_dir(final) as tmp_dir:
        tmp = tmp_dir / final.name  # rosbags names the storage file after the folder
        writer = Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        try:
            yield McapWriter(writer)
        finally:
            writer.close()
        replace_path(tmp, final)
