"""Checks of a bag before it is read: its ``metadata.yaml``, its embedded message definitions,
and how the connections ``metadata.yaml`` describes differ from its storage's.

Each check refuses with one :class:`~graph_opt.core.base.errors.BagError` line naming the bag
(and the topic) or, for the differences, returns notes to report; none reads a message.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from graph_opt.core.base.errors import BagError, ParseError
from graph_opt.core.base.text import quoted
from graph_opt.replay.limits import (
    DEFAULT_READ_LIMITS,
    STEP,
    BagLimitError,
    OverBound,
    ReadLimits,
    zstd_bounded,
)
from graph_opt.replay.mcap_salvage import Salvage, SalvagedChannel
from graph_opt.ros.safe_yaml import load_yaml


def check_metadata(path: Path) -> None:
    """One line naming ``metadata.yaml`` of the bag directory ``path`` when it is not UTF-8
    YAML within :mod:`graph_opt.ros.safe_yaml`'s bounds (no aliases, no repeated keys) or has
    no ``rosbag2_bagfile_information`` (rosbags' error spans several lines or is a
    traceback); nothing for a storage file or a directory without it."""
    metadata = path / 'metadata.yaml'
    if not metadata.is_file():
        return
    try:
        document = load_yaml(metadata)
    except ParseError as exc:
        problem = str(exc)
    else:
        if isinstance(document, dict) and 'rosbag2_bagfile_information' in document:
            listed = _listed_files(document)
            twice = sorted({name for name in listed if listed.count(name) > 1})
            if twice:
                raise BagError(
                    f'{metadata}: relative_file_paths lists {quoted(twice[0], 80)} '
                    f'{listed.count(twice[0])} times (its messages would be replayed as many)'
                )
            return
        problem = f'{metadata}: no rosbag2_bagfile_information'
    storage = sorted(p.name for p in path.iterdir() if p.suffix in ('.mcap', '.db3'))
    hint = f'; replay the storage file itself ({storage[0]})' if storage else ''
    raise BagError(f'{problem}{hint}')


def _listed_files(document: dict[str, Any]) -> list[str]:
    """The storage files ``metadata.yaml`` lists (``relative_file_paths``), as strings."""
    info = document.get('rosbag2_bagfile_information')
    paths = info.get('relative_file_paths') if isinstance(info, dict) else None
    return [str(p) for p in paths] if isinstance(paths, list) else []


def unlisted_storage(path: Path) -> list[str]:
    """Notes naming each storage file (``.mcap``, ``.db3``, compressed or not) in the bag
    directory ``path`` that its ``metadata.yaml`` does not list: rosbag2 reads only the
    listed ones, so these messages are not replayed, and the note says so."""
    metadata = path / 'metadata.yaml'
    if not metadata.is_file():
        return []
    document = load_yaml(metadata)
    if not isinstance(document, dict):
        return []
    listed = {Path(name).name for name in _listed_files(document)}
    storage = sorted(
        p.name
        for p in path.iterdir()
        if p.is_file() and any(p.name.endswith(s) for s in _STORAGE_SUFFIXES)
    )
    return [
        f'{path / name}: a storage file metadata.yaml does not list: not replayed'
        for name in storage
        if name not in listed
    ]


_STORAGE_SUFFIXES = ('.mcap', '.db3', '.mcap.zstd', '.db3.zstd', '.mcap.lz4', '.db3.lz4')


def sqlite3_orphans(path: Path) -> list[str]:
    """Notes naming each sqlite3 storage of the bag ``path`` (a ``.db3`` or a directory) with
    message rows whose ``topic_id`` names no row of ``topics``: rosbag2 (and rosbags) skip
    them, so the note counts them. A storage that cannot be queried gives no note (reading it
    says what is wrong)."""
    files = [path] if path.is_file() else sorted(path.glob('*.db3')) if path.is_dir() else []
    notes = []
    for storage in files:
        if storage.suffix != '.db3':
            continue
        try:
            db = sqlite3.connect(f'file:{storage}?mode=ro', uri=True)
            try:
                (orphans,) = db.execute(
                    'SELECT COUNT(*) FROM messages WHERE topic_id NOT IN (SELECT id FROM topics)'
                ).fetchone()
            finally:
                db.close()
        except sqlite3.Error:
            continue
        if orphans:
            notes.append(f'{storage}: {orphans} messages of undefined topics (topic_id) not read')
    return notes


def check_definitions(path: Path, channels: Iterable[SalvagedChannel]) -> None:
    """Refuse a bag whose embedded message definitions contain themselves (or nest beyond
    :data:`~graph_opt.ros.message_definitions.MAX_DEFINITION_DEPTH`): rosbags would recurse
    without end building their types.

    Raises
    ------
    BagError
        Naming the bag, the topic and the type.
    """
    from graph_opt.ros.message_definitions import definition_problem

    seen: set[tuple[str, str]] = set()
    for channel in channels:
        if not channel.msgdef or (channel.msgtype, channel.msgdef) in seen:
            continue
        seen.add((channel.msgtype, channel.msgdef))
        problem = definition_problem(channel.msgdef, channel.msgtype)
        if problem is not None:
            raise BagError(
                f'{path}: topic {channel.topic}: the definition of {channel.msgtype} '
                f'recorded in the bag: {problem}; refused'
            )


def compression_mode(path: Path) -> str | None:
    """rosbag2's ``compression_mode`` of a bag directory (``file`` or ``message``), or ``None``.

    Read from ``metadata.yaml``; a single storage file, a bag without metadata or with mode
    ``none`` gives ``None``.
    """
    metadata = path / 'metadata.yaml'
    if not metadata.is_file():
        return None
    try:
        info = load_yaml(metadata)['rosbag2_bagfile_information']
        mode = str(info.get('compression_mode') or '').lower()
    except (ParseError, KeyError, TypeError, AttributeError):
        return None
    return mode if mode in ('file', 'message') else None


def _qos_text(profiles: list[Any]) -> str:
    """QoS profiles as ``depth 1, transient_local, reliable, keep_last`` (``none`` if empty)."""
    if not profiles:
        return 'none recorded'
    return '; '.join(
        f'depth {p.depth}, {p.durability.name.lower()}, {p.reliability.name.lower()}, '
        f'{p.history.name.lower()}'
        for p in profiles
    )


def storage_differences(reader: Any) -> list[str]:
    """How the connections of a rosbag2 directory's ``metadata.yaml`` differ from those of its
    storage files (rosbags matches them by topic, type, serialization and QoS, and reads no
    message of a storage connection without its equal in the metadata), one line each;
    empty when every storage connection has its equal (or the bag is a single file)."""
    notes: list[str] = []
    for bag in getattr(reader, 'readers', []):
        directory = getattr(bag, 'storage', None)  # rosbags' DirectoryReader of a bag directory
        described = list(getattr(directory, 'connections', []))
        for storage in getattr(directory, 'storages', None) or []:
            for x in storage.connections:
                if any(
                    y.topic == x.topic and y.msgtype == x.msgtype and y.ext == x.ext
                    for y in described
                ):
                    continue
                same_topic = [y for y in described if y.topic == x.topic]
                if not same_topic:
                    notes.append(f'{bag.path}: topic {x.topic} is not in metadata.yaml; read')
                    continue
                y = same_topic[0]
                if y.msgtype != x.msgtype:
                    what = f'type {y.msgtype} in metadata.yaml, {x.msgtype} in the storage'
                elif y.ext.serialization_format != x.ext.serialization_format:
                    what = (
                        f'serialization {y.ext.serialization_format} in metadata.yaml, '
                        f'{x.ext.serialization_format} in the storage'
                    )
                else:
                    what = (
                        f'QoS in metadata.yaml ({_qos_text(y.ext.offered_qos_profiles)}) '
                        f"differs from the storage's ({_qos_text(x.ext.offered_qos_profiles)})"
                    )
                notes.append(f'{bag.path}: topic {x.topic}: {what}; read by topic')
    return notes


def check_compressed_sqlite3(
    path: Path, mode: str | None, limits: ReadLimits = DEFAULT_READ_LIMITS
) -> None:
    """Refuse a compressed sqlite3 bag (rosbag2's ``compression_mode`` ``file`` or ``message``)
    that decompresses beyond ``limits`` before rosbags inflates it (a file to a temporary copy,
    each message in memory, trusting what the zstd frames say).

    The storage is decompressed once, streamed and counted, the output dropped. (An MCAP bag
    is checked while it is read: :func:`~graph_opt.replay.mcap_salvage.salvage_mcap`.)

    Raises
    ------
    BagLimitError
        Naming the file, and the message (row id) of per-message compression.
    """
    import sqlite3

    import zstandard

    if mode == 'file':
        for storage in sorted(path.glob('*.db3.zstd')):
            with storage.open('rb') as raw:
                reader = zstandard.ZstdDecompressor().stream_reader(raw, read_across_frames=True)
                total = 0
                try:
                    while piece := reader.read(STEP):
                        total += len(piece)
                        if total > limits.max_total_bytes:
                            raise BagLimitError(
                                f'{storage}: decompresses to more than max_total_bytes '
                                f'{limits.max_total_bytes}; refused'
                            )
                except zstandard.ZstdError:
                    return  # damaged: rosbags' error (or the salvage) says so
    if mode != 'message':
        return
    total = 0
    for storage in sorted(path.glob('*.db3')):
        try:
            db = sqlite3.connect(f'file:{storage}?mode=ro', uri=True)
        except sqlite3.Error:
            return
        try:
            last_id = 0
            while True:
                row = db.execute(
                    'SELECT id, data FROM messages WHERE id > ? ORDER BY id LIMIT 1', (last_id,)
                ).fetchone()
                if row is None:
                    break
                last_id = int(row[0])
                try:
                    total += len(zstd_bounded(bytes(row[1]), limits.max_chunk_bytes))
                except OverBound:
                    raise BagLimitError(
                        f'{storage}: message row {last_id} decompresses to more than '
                        f'max_chunk_bytes {limits.max_chunk_bytes}; refused'
                    ) from None
                except zstandard.ZstdError:
                    continue  # damaged: the reading reports it
                if total > limits.max_total_bytes:
                    raise BagLimitError(
                        f'{storage}: message row {last_id}: the bag decompresses to more than '
                        f'max_total_bytes {limits.max_total_bytes}; refused'
                    )
        except sqlite3.Error:
            pass  # damaged: the reading reports it
        finally:
            db.close()


def count_differences(
    path: Path, topics: dict[str, tuple[str, int, list[int]]], checked: Salvage | None
) -> list[str]:
    """Topics whose message count rosbags reports (``topics``: from ``metadata.yaml`` in a bag
    directory) is not the count the MCAP storage holds (``checked``: the whole storage read
    record by record), one line each; empty without a clean ``checked``."""
    if checked is None or checked.stop_reason is not None:
        return []
    by_channel: dict[int, int] = {}
    for channel_id, _, _ in checked.messages:
        by_channel[channel_id] = by_channel.get(channel_id, 0) + 1
    held: dict[str, int] = {}
    for channel in checked.channels.values():
        held[channel.topic] = held.get(channel.topic, 0) + by_channel.get(channel.id, 0)
    return [
        f"{path}: topic {name}: {said} messages in the bag's index, {held.get(name, 0)} "
        'in the storage; read from the storage'
        for name, (_, said, _) in sorted(topics.items())
        if said != held.get(name, 0)
    ]
