"""Checks of a bag before it is read: its ``metadata.yaml``, its embedded message definitions,
and how the connections ``metadata.yaml`` describes differ from its storage's.

Each check refuses with one :class:`~graph_opt.core.base.errors.BagError` line naming the bag
(and the topic) or, for the differences, returns notes to report; none reads a message.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

from graph_opt.core.base.errors import BagError, ParseError
from graph_opt.replay.mcap_salvage import SalvagedChannel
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
            return
        problem = f'{metadata}: no rosbag2_bagfile_information'
    storage = sorted(p.name for p in path.iterdir() if p.suffix in ('.mcap', '.db3'))
    hint = f'; replay the storage file itself ({storage[0]})' if storage else ''
    raise BagError(f'{problem}{hint}')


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
