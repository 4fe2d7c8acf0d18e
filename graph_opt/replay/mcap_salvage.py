"""Read what a truncated MCAP file still holds, record by record from its start.

rosbags opens an MCAP file from its footer and summary, so a recording cut short (the recorder
killed, a partial copy) does not open at all. The data section before the cut is intact,
though: this module streams it with the ``mcap`` library's
:class:`~mcap.stream_reader.StreamReader` (chunks uncompressed, zstd or lz4, their CRCs checked)
and returns every schema, channel and message up to the first incomplete or unreadable record,
and why it stopped.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

#: The 8 bytes every MCAP file starts with.
MCAP_MAGIC = b'\x89MCAP0\r\n'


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


def zstd_prefix(data: bytes) -> bytes:
    """What a zstd stream decompresses to up to where it breaks off (all of it when intact).

    rosbag2's file compression (``compression_mode: file``) stores ``NAME.mcap.zstd``; a cut
    file still decompresses to the start of its MCAP data.
    """
    import zstandard

    decompressor = zstandard.ZstdDecompressor().decompressobj()
    out = bytearray()
    step = 1 << 16
    for start in range(0, len(data), step):
        try:
            out += decompressor.decompress(data[start : start + step])
        except zstandard.ZstdError:
            break
    return bytes(out)


def zstd_message(data: bytes) -> bytes:
    """One message of rosbag2's per-message compression (``compression_mode: message``)."""
    import zstandard

    return bytes(zstandard.ZstdDecompressor().decompressobj().decompress(data))


def salvage_mcap(
    path: Path, decompress_message: Callable[[bytes], bytes] | None = None
) -> Salvage:
    """Every schema, channel and message of an MCAP file up to where it breaks off.

    Parameters
    ----------
    path
        The ``.mcap`` file, or a ``.mcap.zstd`` one (rosbag2's file compression: read as far as
        it decompresses, :func:`zstd_prefix`).
    decompress_message
        Applied to each message's data (rosbag2's per-message compression, ``compression_mode:
        message`` in ``metadata.yaml``); ``None`` keeps the data as stored.

    Returns
    -------
    Salvage
        With ``stop_reason`` ``None`` when the data section ends with its data-end record;
        otherwise it says where and why reading stopped (a truncated record, a chunk whose CRC
        or compression is wrong, a message that does not decompress).

    Raises
    ------
    ValueError
        The file does not start like an MCAP file.
    OSError
        It cannot be read.

    Examples
    --------
    >>> import tempfile
    >>> from mcap.writer import Writer
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     path = Path(tmp) / 'cut.mcap'
    ...     with path.open('wb') as stream:
    ...         writer = Writer(stream, use_chunking=False)
    ...         writer.start('ros2', 'test')
    ...         schema = writer.register_schema('std_msgs/msg/String', 'ros2msg', b'string data')
    ...         channel = writer.register_channel('/chatter', 'cdr', schema)
    ...         for time, text in ((1, b'hi'), (2, b'x' * 4000)):
    ...             data = b'\\x00\\x01\\x00\\x00' + len(text).to_bytes(4, 'little') + text
    ...             writer.add_message(channel, log_time=time, data=data, publish_time=time)
    ...         writer.finish()
    ...     data = path.read_bytes()
    ...     _ = path.write_bytes(data[: len(data) // 2])  # the recorder killed mid-message
    ...     got = salvage_mcap(path)
    >>> [(c.topic, c.msgtype) for c in got.channels.values()], len(got.messages)
    ([('/chatter', 'std_msgs/msg/String')], 1)
    >>> got.stop_reason.startswith('truncated')
    True
    """
    from mcap.exceptions import EndOfFile
    from mcap.records import Channel, DataEnd, Message, Schema
    from mcap.stream_reader import StreamReader

    data = path.read_bytes()
    if path.suffix == '.zstd':
        data = zstd_prefix(data)
    if not data.startswith(MCAP_MAGIC):
        raise ValueError('not an MCAP file (bad magic)')
    stream = io.BytesIO(data)
    reader = StreamReader(stream, validate_crcs=True)
    salvage = Salvage()
    schemas: dict[int, tuple[str, str]] = {}
    #: End of the last top-level record read whole (a chunk counts as one record).
    complete = len(MCAP_MAGIC)
    records = reader.records
    while True:
        try:
            record = next(records)
        except StopIteration:
            salvage.stop_reason = 'the file ends without its data-end record (truncated)'
            return salvage
        except EndOfFile:
            if complete == len(data):
                salvage.stop_reason = 'the file ends without its data-end record (truncated)'
            else:
                salvage.stop_reason = (
                    f'truncated: the record at byte {complete} of {len(data)} is incomplete'
                )
            return salvage
        except Exception as exc:  # a damaged record: CRC, zstd or lz4 error, bad field
            salvage.stop_reason = f'unreadable record at byte {complete}: {exc}'
            return salvage
        complete = stream.tell()
        if isinstance(record, Schema):
            schemas[record.id] = (record.name, record.data.decode('utf-8', errors='replace'))
        elif isinstance(record, Channel):
            name, msgdef = schemas.get(record.schema_id, ('', ''))
            salvage.channels[record.id] = SalvagedChannel(record.id, record.topic, name, msgdef)
        elif isinstance(record, Message):
            payload = record.data
            if decompress_message is not None:
                try:
                    payload = decompress_message(payload)
                except Exception as exc:  # whatever the codec raises on damaged data
                    salvage.stop_reason = (
                        f'message at log time {record.log_time} ns does not decompress: {exc}'
                    )
                    return salvage
            salvage.messages.append((record.channel_id, record.log_time, payload))
        elif isinstance(record, DataEnd):
            return salvage
