"""Read what a damaged or truncated MCAP file still holds, record by record from its start.

rosbags opens an MCAP file from its footer and summary, so a recording cut short (the recorder
killed, a partial copy) does not open at all, and it never checks CRCs, so a changed byte
inside a chunk gives other messages without a word. This module reads the data section
itself, record by record (the MCAP format is simple: an opcode, a length, the fields), and
returns every schema, channel and message up to the first incomplete or damaged record, and
why it stopped:

* every chunk's ``uncompressed_crc`` and the data section's ``data_section_crc`` (in the
  data-end record) are checked when they are set (not zero); a mismatch stops the reading at
  that chunk, whose messages are not used, and the reason names the chunk (its number and byte
  offset);
* a truncated chunk is read record by record: an uncompressed one up to the cut, a zstd or lz4
  one as far as its compressed bytes decompress;
* a message that does not decompress (rosbag2's per-message compression) stops the reading.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

#: The 8 bytes every MCAP file starts with.
MCAP_MAGIC = b'\x89MCAP0\r\n'

_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_DATA_END = 0x0F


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
    #: Why reading stopped, ``None`` if the data section ended properly with its CRCs right.
    stop_reason: str | None = None
    #: Chunks read whole (with their CRC checked when set) and the one cut short, if any.
    chunks: int = 0
    #: What is wrong after the data section (summary records, footer, closing magic), which
    #: rosbags reads to open the file; ``None`` when it is sound.
    summary_problem: str | None = None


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


class _Incomplete(Exception):
    """A record or field runs past the end of the bytes read."""


class _Damaged(Exception):
    """A record is complete but wrong (CRC, compression, field)."""


class _Fields:
    """Little-endian MCAP fields read from ``data`` at ``offset``."""

    def __init__(self, data: bytes | memoryview, offset: int = 0, end: int | None = None) -> None:
        self.data = data
        self.offset = offset
        self.end = len(data) if end is None else end

    def take(self, size: int) -> bytes:
        if self.offset + size > self.end:
            raise _Incomplete
        out = bytes(self.data[self.offset : self.offset + size])
        self.offset += size
        return out

    def uint(self, size: int) -> int:
        return int.from_bytes(self.take(size), 'little')

    def text(self) -> str:
        try:
            return self.take(self.uint(4)).decode('utf-8')
        except UnicodeDecodeError:
            raise _Damaged('a string is not UTF-8') from None


def _schema(body: _Fields) -> tuple[int, str, str]:
    schema_id, name, _encoding = body.uint(2), body.text(), body.text()
    definition = body.take(body.uint(4)).decode('utf-8', errors='replace')
    return schema_id, name, definition


def _channel(body: _Fields) -> tuple[int, int, str]:
    channel_id, schema_id, topic = body.uint(2), body.uint(2), body.text()
    return channel_id, schema_id, topic


def _chunk_records(body: _Fields, number: int, at: int) -> tuple[bytes, bool]:
    """The records of a chunk and whether they are whole (``False``: the chunk is cut short).

    Raises
    ------
    _Damaged
        A CRC mismatch or an unknown or failing compression, naming the chunk.
    """
    where = f'chunk {number} at byte {at}'
    body.take(16)  # message start and end times
    size, crc = body.uint(8), body.uint(4)
    compression = body.text()
    length = body.uint(8)
    stored = bytes(body.data[body.offset : min(body.offset + length, body.end)])
    whole = len(stored) == length
    if compression == '':
        records = stored
    elif compression == 'zstd':
        import zstandard

        try:
            if whole:
                records = zstandard.ZstdDecompressor().decompress(stored, max_output_size=size)
            else:
                records = zstandard.ZstdDecompressor().decompressobj().decompress(stored)
        except zstandard.ZstdError as exc:
            if whole:
                raise _Damaged(f'{where}: zstd data does not decompress: {exc}') from None
            records = b''
    elif compression == 'lz4':
        import lz4.frame

        try:
            records = lz4.frame.LZ4FrameDecompressor().decompress(stored)
        except RuntimeError as exc:
            if whole:
                raise _Damaged(f'{where}: lz4 data does not decompress: {exc}') from None
            records = b''
    else:
        raise _Damaged(f'{where}: unknown compression {compression!r}')
    if whole:
        if len(records) != size:
            raise _Damaged(f'{where}: {len(records)} bytes uncompressed, {size} recorded')
        if crc and zlib.crc32(records) != crc:
            raise _Damaged(
                f'{where}: CRC mismatch (recorded 0x{crc:08x}, '
                f'computed 0x{zlib.crc32(records):08x})'
            )
    return records, whole


def _summary_problem(data: bytes, start: int) -> str | None:
    """What is wrong with the records after the data section (from byte ``start``), else
    ``None``: each must fit in the file, the last be the footer followed by the magic, and the
    footer's ``summary_crc`` (when set) match."""
    at = start
    footer = len(data) - len(MCAP_MAGIC) - 29
    if footer < start or not data.endswith(MCAP_MAGIC) or data[footer] != _FOOTER:
        return 'no footer and closing magic at the end of the file'
    while at < footer:
        if at + 9 > footer:
            return f'the summary record at byte {at} is cut short'
        at += 9 + int.from_bytes(data[at + 1 : at + 9], 'little')
    if at != footer:
        return f'the summary records overrun the footer (byte {at}, footer at {footer})'
    summary_start = int.from_bytes(data[footer + 9 : footer + 17], 'little')
    crc = int.from_bytes(data[footer + 25 : footer + 29], 'little')
    if summary_start and crc:
        if not start <= summary_start <= footer:
            return f'the footer names a summary at byte {summary_start}, outside the file'
        if zlib.crc32(data[summary_start : footer + 25]) != crc:
            return 'summary CRC mismatch'
    return None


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
        With ``stop_reason`` ``None`` when the data section ends with its data-end record and
        every CRC that is set is right; otherwise it says where and why reading stopped (a
        truncated record, a chunk whose CRC or compression is wrong, naming the chunk, a
        data-section CRC mismatch, a message that does not decompress). The messages of a
        damaged chunk are not kept; those of a chunk cut short are, up to the cut.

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
    data = path.read_bytes()
    if path.suffix == '.zstd':
        data = zstd_prefix(data)
    if not data.startswith(MCAP_MAGIC):
        raise ValueError('not an MCAP file (bad magic)')
    salvage = Salvage()
    schemas: dict[int, tuple[str, str]] = {}

    def records(block: bytes | memoryview, offset: int, in_chunk: bool) -> int:
        """Read the records of ``block`` from ``offset``; the offset after the last whole one.

        Raises _Incomplete at a record cut short, _Damaged at a wrong one, StopIteration at
        the data-end record (its offset in ``.value``).
        """
        view = _Fields(block, offset)
        while view.offset < view.end:
            at = view.offset
            opcode, length = view.uint(1), view.uint(8)
            if view.offset + length > view.end:
                if opcode == _CHUNK and not in_chunk:
                    body = _Fields(block, view.offset, view.end)
                    salvage.chunks += 1
                    try:
                        inner, _ = _chunk_records(body, salvage.chunks, at)
                    except _Incomplete:
                        raise _Incomplete(at) from None
                    try:
                        records(inner, 0, True)
                    except _Incomplete:
                        pass
                raise _Incomplete(at)
            body = _Fields(block, view.offset, view.offset + length)
            view.offset += length
            try:
                record(opcode, body, at, in_chunk, block)
            except _Incomplete:
                raise _Damaged(f'the record at byte {at}: a field runs past its end') from None
        return view.offset

    def record(
        opcode: int, body: _Fields, at: int, in_chunk: bool, block: bytes | memoryview
    ) -> None:
        """Take in one whole record (of ``block``, at byte ``at``)."""
        if opcode == _SCHEMA:
            schema_id, name, definition = _schema(body)
            schemas[schema_id] = (name, definition)
        elif opcode == _CHANNEL:
            channel_id, schema_id, topic = _channel(body)
            name, definition = schemas.get(schema_id, ('', ''))
            salvage.channels[channel_id] = SalvagedChannel(channel_id, topic, name, definition)
        elif opcode == _MESSAGE:
            channel_id, _sequence, log_time = body.uint(2), body.uint(4), body.uint(8)
            body.take(8)
            payload = body.take(body.end - body.offset)
            if decompress_message is not None:
                try:
                    payload = decompress_message(payload)
                except Exception as exc:  # whatever the codec raises on damaged data
                    raise _Damaged(
                        f'message at log time {log_time} ns does not decompress: {exc}'
                    ) from None
            salvage.messages.append((channel_id, log_time, payload))
        elif opcode == _CHUNK and not in_chunk:
            salvage.chunks += 1
            kept = len(salvage.messages)
            try:
                inner, _ = _chunk_records(body, salvage.chunks, at)
                records(inner, 0, True)
            except _Damaged:
                del salvage.messages[kept:]
                raise
            except _Incomplete:
                del salvage.messages[kept:]
                raise _Damaged(
                    f'chunk {salvage.chunks} at byte {at}: a record inside is incomplete'
                ) from None
        elif opcode == _DATA_END and not in_chunk:
            crc = body.uint(4)
            if crc and zlib.crc32(bytes(block[:at])) != crc:
                raise _Damaged(
                    f'data section CRC mismatch (recorded 0x{crc:08x}, computed '
                    f'0x{zlib.crc32(bytes(block[:at])):08x}): some record before byte {at} '
                    'was changed'
                )
            raise StopIteration(at)
        elif opcode == _FOOTER and not in_chunk:
            raise _Damaged(f'a footer at byte {at} before the data-end record')

    try:
        records(memoryview(data), len(MCAP_MAGIC), False)
    except StopIteration as end:
        at = int(end.args[0])
        salvage.summary_problem = _summary_problem(
            data, at + 9 + int.from_bytes(data[at + 1 : at + 9], 'little')
        )
        return salvage
    except _Incomplete as cut:
        at = cut.args[0] if cut.args else len(data)
        what = 'record'
        if data[at : at + 1] == bytes([_CHUNK]):
            what = f'chunk {salvage.chunks} (its records before the cut were read)'
        salvage.stop_reason = (
            f'truncated: the {what} at byte {at} runs past the end of the file ({len(data)} bytes)'
        )
        return salvage
    except _Damaged as exc:
        salvage.stop_reason = f'unreadable: {exc}'
        return salvage
    salvage.stop_reason = 'the file ends without its data-end record (truncated)'
    return salvage
