"""Read what a truncated MCAP file still holds, record by record from its start.

rosbags opens an MCAP file from its footer and summary, so a recording cut short (the recorder
killed, a partial copy) does not open at all. The data section before the cut is intact,
though: this module walks it (MCAP records are ``opcode u8, length u64, content``; chunks hold
schema, channel and message records, compressed with zstd or not) and returns every schema,
channel and message up to the first incomplete or unreadable record, and why it stopped.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

_MAGIC = b'\x89MCAP0\r\n'
_SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _DATA_END, _FOOTER = 0x03, 0x04, 0x05, 0x06, 0x0F, 0x02


class _Incomplete(Exception):
    """A record runs past the end of the data."""


class _Cursor:
    def __init__(self, data: bytes | memoryview) -> None:
        self.data = memoryview(data)
        self.at = 0

    def take(self, size: int) -> memoryview:
        if self.at + size > len(self.data):
            raise _Incomplete(f'{size} bytes wanted at offset {self.at}, {len(self.data)} in all')
        view = self.data[self.at : self.at + size]
        self.at += size
        return view

    def u16(self) -> int:
        return int(struct.unpack('<H', self.take(2))[0])

    def u32(self) -> int:
        return int(struct.unpack('<I', self.take(4))[0])

    def u64(self) -> int:
        return int(struct.unpack('<Q', self.take(8))[0])

    def text(self) -> str:
        return bytes(self.take(self.u32())).decode('utf-8')

    @property
    def done(self) -> bool:
        return self.at >= len(self.data)


@dataclass(frozen=True)
class SalvagedChannel:
    """An MCAP channel: its id, topic and the name and definition of its schema."""

    id: int
    topic: str
    msgtype: str
    msgdef: str


@dataclass
class Salvage:
    """What :func:`salvage_mcap` recovered."""

    channels: dict[int, SalvagedChannel] = field(default_factory=dict)
    #: ``(channel id, log time ns, serialized data)`` in file order.
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    #: Why reading stopped, ``None`` if the data section ended properly.
    stop_reason: str | None = None


def _records(
    cursor: _Cursor, salvage: Salvage, schemas: dict[int, tuple[str, str]], top: bool
) -> None:
    while not cursor.done:
        opcode = cursor.take(1)[0]
        body = _Cursor(cursor.take(cursor.u64()))
        if opcode == _SCHEMA:
            schema_id = body.u16()
            name, _encoding = body.text(), body.text()
            schemas[schema_id] = (name, bytes(body.take(body.u32())).decode('utf-8'))
        elif opcode == _CHANNEL:
            channel_id, schema_id = body.u16(), body.u16()
            topic = body.text()
            name, msgdef = schemas.get(schema_id, ('', ''))
            salvage.channels[channel_id] = SalvagedChannel(channel_id, topic, name, msgdef)
        elif opcode == _MESSAGE:
            channel_id = body.u16()
            body.u32()
            log_time = body.u64()
            body.u64()
            salvage.messages.append((channel_id, log_time, bytes(body.data[body.at :])))
        elif opcode == _CHUNK and top:
            body.take(8 + 8)
            size = body.u64()
            body.u32()
            compression = body.text()
            payload = body.take(body.u64())
            if compression == 'zstd':
                from backports import zstd

                records = zstd.decompress(bytes(payload))
            elif compression == '':
                records = bytes(payload)
            else:
                raise ValueError(f'chunk compression {compression!r} is not supported')
            if len(records) != size:
                raise ValueError('chunk does not decompress to its recorded size')
            _records(_Cursor(records), salvage, schemas, top=False)
        elif opcode in (_DATA_END, _FOOTER) and top:
            return


def salvage_mcap(path: Path) -> Salvage:
    """Every schema, channel and message of an MCAP file up to where it breaks off.

    Raises
    ------
    ValueError
        The file does not start like an MCAP file.
    OSError
        It cannot be read.
    """
    data = path.read_bytes()
    if not data.startswith(_MAGIC):
        raise ValueError('not an MCAP file (bad magic)')
    salvage = Salvage()
    cursor = _Cursor(memoryview(data)[len(_MAGIC) :])
    try:
        _records(cursor, salvage, {}, top=True)
        if cursor.done:
            salvage.stop_reason = 'the file ends without its data-end record (truncated)'
    except _Incomplete:
        salvage.stop_reason = (
            f'truncated: the record at byte {len(_MAGIC) + cursor.at} of {len(data)} is incomplete'
        )
    except Exception as exc:  # a damaged record: keep what came before it
        salvage.stop_reason = f'unreadable record near byte {len(_MAGIC) + cursor.at}: {exc}'
    return salvage
