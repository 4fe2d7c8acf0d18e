"""Writing rosbag2 recordings (MCAP or sqlite3) with rosbags, no ROS needed.

:class:`BagRecorder` writes messages of the node's topics, with the offered QoS of each topic
(:func:`qos_profile`) in the bag's metadata so that a player republishes latched topics as
latched; :class:`Storage` chooses the storage plug-in. Reading is
:mod:`graph_opt.replay.bag_reader`.
"""

from __future__ import annotations

import enum
from pathlib import Path
from typing import Any

from graph_opt.core.base.errors import BagError


class Storage(enum.Enum):
    """rosbag2 storage formats."""

    MCAP = 'mcap'
    SQLITE3 = 'sqlite3'


def qos_profile(latched: bool) -> Any:
    """A rosbags QoS: reliable, keep last 1, transient local when ``latched`` else volatile."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    durability = QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE
    zero = QosTime(0, 0)
    return Qos(
        QosHistory.KEEP_LAST,
        1,
        QosReliability.RELIABLE,
        durability,
        zero,
        zero,
        QosLiveliness.AUTOMATIC,
        zero,
        False,
    )


class BagRecorder:
    """Write messages into a new rosbag2 bag (version 9) with their schemas embedded.

    Parameters
    ----------
    path
        The bag directory to create (must not exist).
    typestore
        rosbags typestore knowing every type written (default:
        :func:`~graph_opt.ros.message_definitions.jazzy_typestore`).
    storage
        :class:`Storage`, MCAP by default (the Jazzy default).
    compress
        zstd-compress the storage (MCAP chunks, which every MCAP reader supports).

    Raises
    ------
    BagError
        The path exists, or the bag cannot be written.
    """

    def __init__(
        self,
        path: Path | str,
        typestore: Any = None,
        storage: Storage = Storage.MCAP,
        compress: bool = False,
    ) -> None:
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

        from graph_opt.ros.message_definitions import jazzy_typestore

        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'{self.path}: exists already, not overwriting')
        self.typestore = typestore if typestore is not None else jazzy_typestore()
        plugin = StoragePlugin.MCAP if storage is Storage.MCAP else StoragePlugin.SQLITE3
        self._writer = Writer(self.path, version=9, storage_plugin=plugin)
        if compress:
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._connections: dict[str, Any] = {}

    def __enter__(self) -> BagRecorder:
        self._writer.open()
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self._writer.close()

    def add_topic(self, topic: str, msgtype: str, latched: bool = False) -> None:
        """Declare a topic (once) with its type and offered QoS."""
        if topic not in self._connections:
            self._connections[topic] = self._writer.add_connection(
                topic,
                msgtype,
                typestore=self.typestore,
                offered_qos_profiles=[qos_profile(latched)],
            )

    def write(self, topic: str, timestamp_ns: int, msg: Any) -> None:
        """Serialize a rosbags message (CDR) and write it on a declared topic."""
        connection = self._connections[topic]
        self._writer.write(
            connection, timestamp_ns, self.typestore.serialize_cdr(msg, connection.msgtype)
        )

    def write_raw(self, topic: str, timestamp_ns: int, rawdata: bytes) -> None:
        """Write already serialized bytes on a declared topic."""
        self._writer.write(self._connections[topic], timestamp_ns, rawdata)
