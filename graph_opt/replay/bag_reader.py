"""Reading rosbag2 recordings (MCAP or sqlite3) with rosbags, no ROS needed.

Reading yields the messages of the utility server's input topics in timestamp order, decoded
with the types embedded in the bag. Every failure is a
:class:`~graph_opt.core.base.errors.BagError` naming the bag and the problem; a bag that breaks
part-way (corrupt chunk, truncated file) is read up to the fault, and the error says how far (see
:class:`BagFault`). Writing is
:mod:`graph_opt.replay.bag_writer`.
"""

from __future__ import annotations

import contextlib
import sqlite3
import struct
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from graph_opt.core.base.errors import BagError
from graph_opt.replay.bag_checks import (
    check_compressed_sqlite3,
    check_definitions,
    check_metadata,
    compression_mode,
    count_differences,
    sqlite3_orphans,
    storage_differences,
    unlisted_storage,
)
from graph_opt.replay.limits import DEFAULT_READ_LIMITS, BagLimitError, ReadLimits
from graph_opt.replay.mcap_salvage import Salvage
from graph_opt.ros.engine import INPUTS, InputKind
from graph_opt.ros.message_definitions import complete_types

__all__ = [
    'BagContents',
    'BagFault',
    'BagMessage',
    'BagReader',
    'compression_mode',
    'normalized_topic',
    'parse_remap',
]


def normalized_topic(name: str) -> str:
    """A topic name without its leading slash (``/pose_graph/edges`` -> ``pose_graph/edges``)."""
    return name.lstrip('/')


def parse_remap(rules: list[str] | tuple[str, ...] | None) -> dict[str, str]:
    """``old:=new`` rules (as ``ros2 bag play --remap``) as ``{old: new}``, names normalized.

    Raises
    ------
    BagError
        A rule without ``:=`` or with an empty side.

    Examples
    --------
    >>> parse_remap(['/robot1/graph_vertices:=pose_graph/vertices'])
    {'robot1/graph_vertices': 'pose_graph/vertices'}
    """
    result: dict[str, str] = {}
    for rule in rules or ():
        old, sep, new = rule.partition(':=')
        if not sep or not normalized_topic(old) or not normalized_topic(new):
            raise BagError(f'topic remap {rule!r}: expected OLD:=NEW')
        result[normalized_topic(old)] = normalized_topic(new)
    return result


@dataclass(frozen=True)
class BagMessage:
    """One message of an input topic, decoded."""

    kind: InputKind
    #: The topic as recorded in the bag.
    bag_topic: str
    #: The server's topic it is fed to (after remapping, without a leading slash).
    topic: str
    msgtype: str
    timestamp_ns: int
    rawdata: bytes
    msg: Any


@dataclass
class BagContents:
    """What a bag holds: its input topics, and the other topics (ignored), with counts."""

    path: Path
    storage: str
    start_ns: int
    end_ns: int
    #: ``server topic -> (bag topic, msgtype, count)`` of the input topics found.
    inputs: dict[str, tuple[str, str, int]] = field(default_factory=dict)
    #: ``bag topic -> (msgtype, count)`` of every other topic.
    others: dict[str, tuple[str, int]] = field(default_factory=dict)
    #: What the reading noticed and worked around, one line each (QoS in ``metadata.yaml``
    #: that differs from the storage's, messages of undefined channels).
    notes: list[str] = field(default_factory=list)

    @property
    def input_message_count(self) -> int:
        """Messages on the input topics."""
        return sum(count for _, _, count in self.inputs.values())


class BagFault(BagError):
    """A bag broke part-way; :attr:`read` messages before the fault were yielded.

    Parameters
    ----------
    path
        The bag.
    read
        Input messages read before the fault.
    last_timestamp_ns
        Timestamp of the last message read, or ``None``.
    reason
        What went wrong.
    """

    def __init__(self, path: Path, read: int, last_timestamp_ns: int | None, reason: str) -> None:
        self.path = path
        self.read = read
        self.last_timestamp_ns = last_timestamp_ns
        self.reason = reason
        where = (
            'before the first message'
            if last_timestamp_ns is None
            else (f'after {read} input messages (last at {last_timestamp_ns} ns)')
        )
        super().__init__(f'{path}: corrupt or truncated, {where}: {reason}')


def _completed_note(path: Path, added: list[str]) -> str:
    shown = ', '.join(added[:5]) + (f' and {len(added) - 5} more' if len(added) > 5 else '')
    return f'{path}: the message definitions recorded lack {shown}; taken from ROS 2 Jazzy'


class _Salvaged(Exception):
    """The storage was damaged: read from what the salvage found, not with rosbags."""


def _first_line(exc: BaseException) -> str:
    """An exception's message as one line (YAML errors span several)."""
    text = str(exc).strip() or type(exc).__name__
    return ' '.join(part.strip() for part in text.splitlines() if part.strip())[:300]


def _reader_errors() -> tuple[type[BaseException], ...]:
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag2 import ReaderError
    from rosbags.serde import SerdeError
    from rosbags.typesys import TypesysError

    return (AnyReaderError, ReaderError, SerdeError, TypesysError)


_STORAGE_SUFFIXES = {'.mcap': 'mcap', '.db3': 'sqlite3'}


def _storage_suffix(path: Path) -> str:
    """``.mcap`` or ``.db3``, also of a file-compressed ``NAME.mcap.zstd``."""
    return path.with_suffix('').suffix if path.suffix == '.zstd' else path.suffix


def _storage_of(path: Path) -> str:
    if path.is_dir():
        files = sorted(
            _storage_suffix(p) for p in path.iterdir() if _storage_suffix(p) in _STORAGE_SUFFIXES
        )
        return _STORAGE_SUFFIXES[files[0]] if files else '?'
    return _STORAGE_SUFFIXES.get(_storage_suffix(path), '?')


class BagReader:
    """The input messages of a rosbag2 bag (directory, ``.mcap`` or ``.db3``).

    Parameters
    ----------
    path
        The bag.
    remap
        ``{bag topic: server topic}`` (normalized, see :func:`parse_remap`); other topics are
        matched to the server's inputs by name, ignoring a leading slash.
    inputs_only
        Read only the server's input topics, and require a graph and a candidate topic (the
        default, for replay). ``False`` reads every topic (for playback) and checks nothing.
    limits
        The bounds of decompression (:mod:`graph_opt.replay.limits`).

    Raises
    ------
    BagError
        On :meth:`open`: the bag does not exist or cannot be opened, a remapped topic is not in
        it, an input topic has another message type than the server's, the bag has no graph
        topic or no candidate topic, its ``metadata.yaml`` is refused
        (:mod:`graph_opt.ros.safe_yaml`), an embedded message definition contains itself;
        :class:`~graph_opt.replay.limits.BagLimitError`: it decompresses beyond ``limits``.
    """

    def __init__(
        self,
        path: Path | str,
        remap: Mapping[str, str] | None = None,
        inputs_only: bool = True,
        limits: ReadLimits = DEFAULT_READ_LIMITS,
    ) -> None:
        self.path = Path(path)
        self.limits = limits
        self.remap = dict(remap or {})
        self.inputs_only = inputs_only
        #: Connection id -> whether the recorder offered transient local (if it recorded QoS).
        self.latched: dict[int, bool] = {}
        self._reader: Any = None
        self._connections: dict[int, tuple[InputKind | None, str]] = {}
        self._salvage: Salvage | None = None
        #: The last salvage read, also of an intact storage (its summary may be damaged).
        self._checked: Salvage | None = None
        self._salvage_typestore: Any = None
        self.contents: BagContents | None = None

    def __enter__(self) -> BagReader:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> BagContents:
        """Open the bag and check its topics against the server's inputs.

        An MCAP bag that rosbags cannot open (a truncated file has no footer) is read from its
        start instead (:func:`~graph_opt.replay.mcap_salvage.salvage_mcap`); :meth:`messages`
        then yields what it holds and raises :class:`BagFault` at the cut.
        """
        from rosbags.highlevel import AnyReader

        from graph_opt.ros.message_definitions import jazzy_typestore

        if not self.path.exists():
            raise BagError(f'{self.path}: no such bag')
        # EOFError: a file-compressed (.mcap.zstd) storage cut short; UnicodeError: a
        # metadata.yaml that is not text
        errors: tuple[type[BaseException], ...] = (
            *_reader_errors(),
            OSError,
            EOFError,
            UnicodeError,
            MemoryError,  # a damaged length in a summary the salvage did not catch
            OverflowError,  # the same, beyond an index-sized integer
            struct.error,  # a summary record too short for its fields
            sqlite3.Error,
        )
        notes: list[str] = []
        check_metadata(self.path)
        if not (self.path.is_dir() or self.path.is_file()):
            raise BagError(f'{self.path}: not a bag directory or a storage file')
        if self.path.is_dir():
            notes.extend(unlisted_storage(self.path))
        notes.extend(sqlite3_orphans(self.path))
        if self.path.is_dir() and _storage_of(self.path) == 'sqlite3':
            check_compressed_sqlite3(self.path, compression_mode(self.path), self.limits)
        self._check_mcap()
        if self._checked is not None:
            check_definitions(self.path, self._checked.channels.values())
        try:
            if self._salvage is not None:
                raise _Salvaged
            reader = AnyReader([self.path], default_typestore=jazzy_typestore())
            reader.open()
        except _Salvaged:
            pass
        except RecursionError:
            raise BagError(
                f'{self.path}: a message definition contains itself or nests too deeply; refused'
            ) from None
        except KeyError as exc:  # rosbags: a recorded definition uses a type it does not define
            if self._checked is None or self._checked.stop_reason is not None:
                raise BagError(
                    f'{self.path}: cannot open the bag: the message definitions recorded lack '
                    f'{_first_line(exc)[:80]}'
                ) from None
            self._salvage = self._checked
            self._salvage_typestore = None
        except errors as exc:
            self._salvage_or_raise(f'cannot open the bag: {_first_line(exc)}')
        else:
            self._reader = reader
            added = complete_types(reader.typestore)
            if added:
                notes.append(_completed_note(self.path, added))
            topics = {
                name: (str(info.msgtype), info.msgcount, [c.id for c in info.connections])
                for name, info in reader.topics.items()
            }
            for connection in reader.connections:
                profiles = getattr(connection.ext, 'offered_qos_profiles', None) or []
                if profiles:
                    self.latched[connection.id] = any(
                        p.durability.name == 'TRANSIENT_LOCAL' for p in profiles
                    )
            start, end = (reader.start_time, reader.end_time) if reader.message_count else (0, 0)
            differences = storage_differences(reader)
            differences = differences or count_differences(self.path, topics, self._checked)
            if differences:
                self._read_storage_instead(reader, errors)
                notes.extend(differences)
        if self._salvage is not None:
            try:
                self._salvage_typestore, added = self._salvaged_typestore()
            except Exception:  # a definition that does not parse: said when a message is decoded
                self._salvage_typestore = None
            else:
                if added:
                    notes.append(_completed_note(self.path, added))
            topics = self._salvaged_topics()
            stamps = [t for _, t, _ in self._salvage.messages] or [0]
            start, end = min(stamps), max(stamps) + 1
        try:
            self.contents = self._match(topics, start, end)
        except BagError:
            self.close()
            raise
        self.contents.notes.extend(notes)
        if self._salvage is not None:
            channels = self._salvage.channels
            undefined = sum(1 for m in self._salvage.messages if m[0] not in channels)
            if undefined:
                self.contents.notes.append(
                    f'{self.path}: {undefined} messages of undefined channels not read'
                )
        return self.contents

    def _read_storage_instead(self, reader: Any, errors: tuple[type[BaseException], ...]) -> None:
        """Read the storage file record by record (:attr:`_salvage`) instead of with rosbags,
        whose rosbag2 reader drops the messages of a connection whose QoS or type in
        ``metadata.yaml`` differs from the storage's; connections are then matched by topic."""
        from graph_opt.replay.sqlite_salvage import salvage_sqlite3

        qos_by_topic = {
            c.topic: getattr(c.ext, 'offered_qos_profiles', None) or [] for c in reader.connections
        }
        if self._checked is None:
            database = self._sqlite3_file()
            if database is None:
                return
            try:
                self._checked = salvage_sqlite3(database)
            except errors as exc:
                raise BagError(f'{self.path}: cannot open the bag: {_first_line(exc)}') from None
        self.close()
        self._salvage = self._checked
        self._salvage_typestore = None
        self.latched = {
            channel.id: any(
                p.durability.name == 'TRANSIENT_LOCAL' for p in qos_by_topic.get(channel.topic, [])
            )
            for channel in self._salvage.channels.values()
            if qos_by_topic.get(channel.topic)
        }

    def _mcap_file(self) -> Path | None:
        if self.path.is_file():
            return self.path if _storage_suffix(self.path) == '.mcap' else None
        files = sorted(p for p in self.path.iterdir() if _storage_suffix(p) == '.mcap')
        return files[0] if len(files) == 1 else None

    def _check_mcap(self) -> None:
        """Read an MCAP storage record by record, checking its CRCs (rosbags checks none);
        if it is damaged or cut short, read the bag from what this finds
        (:attr:`_salvage`) so that the messages before the fault are replayed."""
        if self.path.is_dir() and not (self.path / 'metadata.yaml').is_file():
            return
        if self._mcap_file() is None:
            return
        try:
            self._salvage_or_raise('')
        except BagLimitError:
            raise
        except BagError:
            pass
        if self._salvage is None and self._checked is not None:
            if self._checked.summary_problem is not None:
                # The data section is whole; rosbags would read the damaged summary (and may
                # try to allocate what a changed length says): read the salvage instead.
                self._salvage = self._checked

    def _salvage_or_raise(self, reason: str) -> None:
        from graph_opt.replay.mcap_salvage import salvage_mcap, zstd_message
        from graph_opt.replay.sqlite_salvage import salvage_sqlite3

        mcap = self._mcap_file()
        if mcap is None:
            database = self._sqlite3_file()
            if database is None:
                raise BagError(f'{self.path}: {reason}')
            salvage = salvage_sqlite3(database)
        else:
            per_message = self.path.is_dir() and compression_mode(self.path) == 'message'
            try:
                salvage = salvage_mcap(mcap, zstd_message if per_message else None, self.limits)
            except (OSError, ValueError):
                raise BagError(f'{self.path}: {reason}') from None
        self._checked = salvage
        if salvage.stop_reason is None or not salvage.channels:
            raise BagError(f'{self.path}: {reason}')
        self._salvage = salvage
        self._salvage_typestore = None

    def _sqlite3_file(self) -> Path | None:
        if self.path.is_file():
            return self.path if self.path.suffix == '.db3' else None
        files = sorted(self.path.glob('*.db3'))
        return files[0] if len(files) == 1 else None

    def _salvaged_topics(self) -> dict[str, tuple[str, int, list[int]]]:
        assert self._salvage is not None
        counts: dict[int, int] = {}
        for channel_id, _, _ in self._salvage.messages:
            counts[channel_id] = counts.get(channel_id, 0) + 1
        topics: dict[str, tuple[str, int, list[int]]] = {}
        for channel in self._salvage.channels.values():
            msgtype, count, ids = topics.get(channel.topic, (channel.msgtype, 0, []))
            topics[channel.topic] = (
                msgtype,
                count + counts.get(channel.id, 0),
                [*ids, channel.id],
            )
        return topics

    def close(self) -> None:
        """Close the bag (idempotent)."""
        if self._reader is not None:
            with contextlib.suppress(Exception):
                self._reader.close()
            self._reader = None

    def _match(
        self, topics_by_name: dict[str, tuple[str, int, list[int]]], start: int, end: int
    ) -> BagContents:
        kinds = {spec.name: kind for kind, spec in INPUTS.items()}
        topics = {normalized_topic(name): (name, *info) for name, info in topics_by_name.items()}
        have = ', '.join(sorted(topics_by_name)) or 'no topics'
        for old in self.remap:
            if old not in topics:
                raise BagError(
                    f'{self.path}: remapped topic {old!r} is not in the bag (it has: {have})'
                )
        contents = BagContents(self.path, _storage_of(self.path), start, end)
        for name, (bag_topic, msgtype, count, connection_ids) in sorted(topics.items()):
            server_topic = self.remap.get(name, name)
            kind = kinds.get(server_topic)
            if kind is None or not self.inputs_only:
                if not self.inputs_only:
                    for connection_id in connection_ids:
                        self._connections[connection_id] = (kind, server_topic)
                if kind is None:
                    contents.others[bag_topic] = (msgtype, count)
                    continue
            want = INPUTS[kind].msgtype
            if msgtype != want and self.inputs_only:
                raise BagError(
                    f'{self.path}: topic {bag_topic}: unknown message type {msgtype!r} '
                    f'for {server_topic} (expected {want})'
                )
            if server_topic in contents.inputs:
                raise BagError(f'{self.path}: two bag topics feed {server_topic}')
            contents.inputs[server_topic] = (bag_topic, msgtype, count)
            for connection_id in connection_ids:
                self._connections[connection_id] = (kind, server_topic)
        found = {kinds[topic] for topic in contents.inputs}
        if not self.inputs_only:
            return contents
        for what, wanted in (
            ('graph', [k for k in InputKind if k.is_graph]),
            ('candidate', [k for k in InputKind if not k.is_graph]),
        ):
            if not found.intersection(wanted):
                names = ', '.join(INPUTS[k].name for k in wanted)
                raise BagError(
                    f'{self.path}: missing topic: no {what} topic ({names}) in the bag '
                    f'(it has: {have}; use --topic-remap OLD:=NEW)'
                )
        return contents

    def connection_types(self) -> list[tuple[int, str]]:
        """``(connection id, msgtype)`` of every connection read, by id."""
        if self._salvage is not None:
            channels = self._salvage.channels
            return [(i, channels[i].msgtype) for i in sorted(self._connections)]
        types = {c.id: c.msgtype for c in self._reader.connections}
        return [(i, types[i]) for i in sorted(self._connections)]

    def topic_of(self, connection_id: int) -> str:
        """The server topic (after remapping, no leading slash) a connection is read as."""
        return self._connections[connection_id][1]

    def raw_messages(self) -> Iterator[tuple[int, str, str, int, bytes]]:
        """``(connection id, bag topic, msgtype, timestamp ns, bytes)`` of the topics read.

        Raises
        ------
        BagFault
            As :meth:`messages`.
        """
        if self._salvage is not None:
            yield from self._salvaged_raw()
            return
        reader = self._reader
        if reader is None:
            raise BagError(f'{self.path}: the bag is not open')
        connections = [c for c in reader.connections if c.id in self._connections]
        read = 0
        last: int | None = None
        iterator = reader.messages(connections=connections)
        while True:
            try:
                connection, timestamp, rawdata = next(iterator)
            except StopIteration:
                return
            except Exception as exc:  # whatever a damaged file makes the reader raise
                raise BagFault(self.path, read, last, str(exc) or type(exc).__name__) from None
            yield connection.id, connection.topic, connection.msgtype, timestamp, rawdata
            read += 1
            last = timestamp

    def _salvaged_raw(self) -> Iterator[tuple[int, str, str, int, bytes]]:
        assert self._salvage is not None
        channels = self._salvage.channels
        read = 0
        last: int | None = None
        ordered = sorted(
            (m for m in self._salvage.messages if m[0] in self._connections), key=lambda m: m[1]
        )
        for channel_id, timestamp, rawdata in ordered:
            channel = channels[channel_id]
            yield channel_id, channel.topic, channel.msgtype, timestamp, rawdata
            read += 1
            last = timestamp
        if self._salvage.stop_reason is not None:  # else read in full (metadata differences)
            raise BagFault(self.path, read, last, self._salvage.stop_reason)

    def _salvaged_typestore(self) -> tuple[Any, list[str]]:
        """The types of the salvaged channels' definitions (the Jazzy types for a sqlite3 bag
        without them), completed from Jazzy; and the names so added."""
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        from graph_opt.ros.message_definitions import jazzy_typestore

        assert self._salvage is not None
        channels = self._salvage.channels.values()
        if all(c.msgdef for c in channels):
            typestore = get_typestore(Stores.EMPTY)
        else:  # a sqlite3 bag without message definitions: the Jazzy types
            typestore = jazzy_typestore()
        for channel in channels:
            if channel.msgdef:
                typestore.register(get_types_from_msg(channel.msgdef, channel.msgtype))
        return typestore, complete_types(typestore)

    def _deserialize(self, rawdata: bytes, msgtype: str) -> Any:
        if self._salvage is None:
            return self._reader.deserialize(rawdata, msgtype)
        if self._salvage_typestore is None:
            self._salvage_typestore, _ = self._salvaged_typestore()
        return self._salvage_typestore.deserialize_cdr(rawdata, msgtype)

    def messages(self) -> Iterator[BagMessage]:
        """The input messages, decoded, in timestamp order.

        Raises
        ------
        BagFault
            When reading or decoding fails part-way; the messages before were yielded.
        """
        read = 0
        last: int | None = None
        for connection_id, bag_topic, msgtype, timestamp, rawdata in self.raw_messages():
            kind, topic = self._connections[connection_id]
            if kind is None:
                continue
            try:
                msg = self._deserialize(rawdata, msgtype)
            except Exception as exc:  # a damaged message: the bytes do not decode
                raise BagFault(
                    self.path, read, last, f'{bag_topic}: message does not decode: {exc}'
                ) from None
            yield BagMessage(kind, bag_topic, topic, msgtype, timestamp, bytes(rawdata), msg)
            read += 1
            last = timestamp
