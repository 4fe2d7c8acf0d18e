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
* a message that does not decompress (rosbag2's per-message compression) stops the reading;
* decompression keeps to :class:`~graph_opt.replay.limits.ReadLimits` whatever the headers
  say: a chunk, message or file beyond them raises
  :class:`~graph_opt.replay.limits.BagLimitError` naming the file and the chunk or message;
  a file-compressed ``NAME.mcap.zstd`` is streamed into a mapped temporary file (never held
  whole in memory), and each of its records keeps to ``max_chunk_bytes``.
"""

from __future__ import annotations

import contextlib
import mmap
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from graph_opt.replay.limits import (
    DEFAULT_READ_LIMITS,
    STEP,
    BagLimitError,
    OverBound,
    ReadLimits,
    lz4_bounded,
    zstd_bounded,
)

#: The 8 bytes every MCAP file starts with.
MCAP_MAGIC = b'\x89MCAP0\r\n'

_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_CHUNK_INDEX, _DATA_END = 0x08, 0x0F

#: The bytes of a storage file as read: in memory, or mapped (a decompressed ``.mcap.zstd``).
Buffer = bytes | mmap.mmap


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
    #: Bytes decompressed while reading (chunks, messages, a compressed file).
    decompressed: int = 0
    #: Records read (those inside chunks too).
    records: int = 0


def zstd_file_prefix(path: Path, bound: int = DEFAULT_READ_LIMITS.max_total_bytes) -> Buffer:
    """What the zstd file ``path`` decompresses to, up to where it breaks off (all of it when
    intact), mapped from an unnamed temporary file rather than held in memory.

    rosbag2's file compression (``compression_mode: file``) stores ``NAME.mcap.zstd``; a cut
    file still decompresses to the start of its MCAP data, and frames after the first (a
    concatenated stream) are read as zstd reads them. The output is streamed to the
    temporary file and counted as it comes (at most 8 MiB per step), so a bomb is refused when
    its output passes ``bound`` with no more than a step in memory, and what is read is mapped
    (``mmap``): only the pages the reading touches are resident.

    Raises
    ------
    OverBound
        It decompresses to more than ``bound`` bytes.
    OSError
        The file cannot be read.
    BagLimitError
        The temporary file cannot be written or mapped (no room on disk or in the address
        space), naming ``path``.
    """
    import tempfile

    import zstandard

    decompressor = zstandard.ZstdDecompressor().decompressobj()
    step = 1 << 8  # zstd inflates at most ~32,768-fold: at most 8 MiB out per step
    written = 0
    with path.open('rb') as stored:
        try:
            with tempfile.TemporaryFile() as out:
                broken = False
                while not broken and (block := stored.read(STEP)):
                    for start in range(0, len(block), step):
                        pending = block[start : start + step]
                        while pending:
                            try:
                                piece = decompressor.decompress(pending)
                            except zstandard.ZstdError:
                                broken = True  # damaged or cut: what came before is the prefix
                                break
                            written += len(piece)
                            if written > bound:
                                raise OverBound(bound)
                            out.write(piece)
                            pending = b''
                            if decompressor.eof:  # the next frame (a stream may hold several)
                                pending = decompressor.unused_data
                                decompressor = zstandard.ZstdDecompressor().decompressobj()
                        if broken:
                            break
                if written == 0:
                    return b''
                out.flush()
                return mmap.mmap(out.fileno(), 0, access=mmap.ACCESS_READ)
        except OSError as exc:  # no room on disk or in the address space
            raise BagLimitError(
                f'{path}: decompressing it ({written} bytes so far) into a temporary file '
                f'failed: {exc.strerror or exc}; refused'
            ) from None


def zstd_message(data: bytes, bound: int = DEFAULT_READ_LIMITS.max_chunk_bytes) -> bytes:
    """One message of rosbag2's per-message compression (``compression_mode: message``).

    Raises
    ------
    OverBound
        It decompresses to more than ``bound`` bytes.
    """
    return zstd_bounded(data, bound)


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


class _OverLimit(Exception):
    """A chunk or message is beyond a :class:`ReadLimits` bound (``args[0]``: why)."""


def _chunk_records(
    body: _Fields, number: int, at: int, limits: ReadLimits = DEFAULT_READ_LIMITS
) -> tuple[bytes, bool, bool]:
    """The records of a chunk, whether they are whole (``False``: the chunk is cut short) and
    whether they were compressed.

    Raises
    ------
    _Damaged
        A CRC mismatch or an unknown or failing compression, naming the chunk.
    _OverLimit
        Its recorded or actual uncompressed size is beyond ``limits.max_chunk_bytes``.
    """
    where = f'chunk {number} at byte {at}'
    body.take(16)  # message start and end times
    size, crc = body.uint(8), body.uint(4)
    compression = body.text()
    length = body.uint(8)
    stored = body.data[body.offset : min(body.offset + length, body.end)]
    whole = len(stored) == length
    over = f'{where}: {compression or "uncompressed"} chunk of'
    if size > limits.max_chunk_bytes:
        raise _OverLimit(
            f'{over} {size} bytes uncompressed, more than max_chunk_bytes {limits.max_chunk_bytes}'
        )
    # Decompress at most the recorded size (and one byte more, to see a lie).
    bound = size + 1
    try:
        if compression == '':
            if len(stored) > size:  # more stored than recorded: not copied
                raise _Damaged(f'{where}: {length} bytes stored uncompressed, {size} recorded')
            records = bytes(stored)
        elif compression == 'zstd':
            import zstandard

            try:
                records = zstd_bounded(stored, bound)
            except zstandard.ZstdError as exc:
                if whole:
                    raise _Damaged(f'{where}: zstd data does not decompress: {exc}') from None
                records = b''
        elif compression == 'lz4':
            try:
                records = lz4_bounded(stored, bound)
            except RuntimeError as exc:
                if whole:
                    raise _Damaged(f'{where}: lz4 data does not decompress: {exc}') from None
                records = b''
        else:
            raise _Damaged(f'{where}: unknown compression {compression[:40]!r}')
    except OverBound:
        # rosbags would trust the frame's own size: refused, not read around
        raise _OverLimit(
            f'{where}: {compression} data decompresses to more than the {size} bytes its '
            'record names'
        ) from None
    if whole:
        if len(records) != size:
            raise _Damaged(f'{where}: {len(records)} bytes uncompressed, {size} recorded')
        if crc and zlib.crc32(records) != crc:
            raise _Damaged(
                f'{where}: CRC mismatch (recorded 0x{crc:08x}, '
                f'computed 0x{zlib.crc32(records):08x})'
            )
    return records, whole, compression != ''


def _summary_problem(data: Buffer, start: int, chunk_offsets: set[int]) -> str | None:
    """What is wrong with the records after the data section (from byte ``start``), else
    ``None``: each must fit in the file, the last be the footer followed by the magic, the
    footer's ``summary_start`` be ``start`` (or 0) and its ``summary_crc`` (when set) match, and
    every chunk index name a chunk of the data section (``chunk_offsets``): rosbags reads the
    chunks the summary names, which must be those checked."""
    at = start
    footer = len(data) - len(MCAP_MAGIC) - 29
    if footer < start or data[-len(MCAP_MAGIC) :] != MCAP_MAGIC or data[footer] != _FOOTER:
        return 'no footer and closing magic at the end of the file'
    while at < footer:
        if at + 9 > footer:
            return f'the summary record at byte {at} is cut short'
        length = int.from_bytes(data[at + 1 : at + 9], 'little')
        if data[at] == _CHUNK_INDEX and at + 9 + 24 <= footer:
            offset = int.from_bytes(data[at + 9 + 16 : at + 9 + 24], 'little')
            if offset not in chunk_offsets:
                return f'the chunk index at byte {at} names no chunk (byte {offset})'
        at += 9 + length
    if at != footer:
        return f'the summary records overrun the footer (byte {at}, footer at {footer})'
    summary_start = int.from_bytes(data[footer + 9 : footer + 17], 'little')
    crc = int.from_bytes(data[footer + 25 : footer + 29], 'little')
    if summary_start not in (0, start):
        return f'the footer names a summary at byte {summary_start}, not {start}'
    if summary_start and crc and zlib.crc32(data[summary_start : footer + 25]) != crc:
        return 'summary CRC mismatch'
    return None


def salvage_mcap(
    path: Path,
    decompress_message: Callable[[bytes, int], bytes] | None = None,
    limits: ReadLimits = DEFAULT_READ_LIMITS,
) -> Salvage:
    """Every schema, channel and message of an MCAP file up to where it breaks off.

    Parameters
    ----------
    path
        The ``.mcap`` file, or a ``.mcap.zstd`` one (rosbag2's file compression: read as far as
        it decompresses, :func:`zstd_file_prefix`).
    decompress_message
        Applied to each message's data and ``limits.max_chunk_bytes`` (rosbag2's per-message
        compression, ``compression_mode: message`` in ``metadata.yaml``, :func:`zstd_message`);
        ``None`` keeps the data as stored.
    limits
        The bounds of decompression.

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
    BagLimitError
        A chunk, message or the compressed file decompresses beyond ``limits`` (naming the file
        and the chunk's number and byte offset, or the message's log time).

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
    salvage = Salvage()
    data: Buffer
    if path.suffix == '.zstd':
        try:
            data = zstd_file_prefix(path, limits.max_total_bytes)
        except OverBound:
            raise BagLimitError(
                f'{path}: decompresses to more than max_total_bytes '
                f'{limits.max_total_bytes}; refused'
            ) from None
        salvage.decompressed = len(data)
    else:
        data = path.read_bytes()
    try:
        return _read_records(path, data, salvage, decompress_message, limits)
    finally:
        if isinstance(data, mmap.mmap):
            with contextlib.suppress(BufferError):  # a view still held: closed when collected
                data.close()


def _read_records(
    path: Path,
    data: Buffer,
    salvage: Salvage,
    decompress_message: Callable[[bytes, int], bytes] | None,
    limits: ReadLimits,
) -> Salvage:
    """The records of ``data`` (the file ``path`` as read) into ``salvage``
    (:func:`salvage_mcap`)."""
    # A decompressed file's records are decompressed bytes: each keeps to max_chunk_bytes.
    inflated = path.suffix == '.zstd'
    if data[: len(MCAP_MAGIC)] != MCAP_MAGIC:
        raise ValueError('not an MCAP file (bad magic)')
    schemas: dict[int, tuple[str, str]] = {}
    chunk_offsets: set[int] = set()

    def count(packed: bool, block: bytes, where: str) -> None:
        """Add a decompressed block (``packed``: it was compressed) to the bag's total; past
        ``max_total_bytes``: refused. Uncompressed records are not counted: they are the
        file's own bytes."""
        if not packed:
            return
        salvage.decompressed += len(block)
        if salvage.decompressed > limits.max_total_bytes:
            raise _OverLimit(
                f'{where}: the bag decompresses to more than max_total_bytes '
                f'{limits.max_total_bytes}'
            )

    def records(block: bytes | memoryview, offset: int, in_chunk: bool) -> int:
        """Read the records of ``block`` from ``offset``; the offset after the last whole one.

        Raises _Incomplete at a record cut short, _Damaged at a wrong one, StopIteration at
        the data-end record (its offset in ``.value``).
        """
        view = _Fields(block, offset)
        while view.offset < view.end:
            at = view.offset
            salvage.records += 1
            if salvage.records > limits.max_records:
                where = f'chunk {salvage.chunks}' if in_chunk else f'byte {at}'
                raise _OverLimit(
                    f'{where}: more than max_records {limits.max_records} records (the reading '
                    'holds them in memory)'
                )
            opcode, length = view.uint(1), view.uint(8)
            if inflated and not in_chunk and length > limits.max_chunk_bytes:
                raise _OverLimit(
                    f'the record at byte {at} of the decompressed file: {length} bytes, more '
                    f'than max_chunk_bytes {limits.max_chunk_bytes}'
                )
            if view.offset + length > view.end:
                if opcode == _CHUNK and not in_chunk:
                    body = _Fields(block, view.offset, view.end)
                    salvage.chunks += 1
                    try:
                        inner, _, packed = _chunk_records(body, salvage.chunks, at, limits)
                        count(packed, inner, f'chunk {salvage.chunks} at byte {at}')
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
                    payload = decompress_message(payload, limits.max_chunk_bytes)
                except OverBound:
                    raise _OverLimit(
                        f'the message at byte {at} (log time {log_time} ns) decompresses to '
                        f'more than max_chunk_bytes {limits.max_chunk_bytes}'
                    ) from None
                except Exception as exc:  # whatever the codec raises on damaged data
                    raise _Damaged(
                        f'message at log time {log_time} ns does not decompress: {exc}'
                    ) from None
                count(True, payload, f'the message at byte {at}')
            salvage.messages.append((channel_id, log_time, payload))
        elif opcode == _CHUNK and not in_chunk:
            salvage.chunks += 1
            chunk_offsets.add(at)
            kept = len(salvage.messages)
            try:
                inner, _, packed = _chunk_records(body, salvage.chunks, at, limits)
                count(packed, inner, f'chunk {salvage.chunks} at byte {at}')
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
            computed = zlib.crc32(block[:at])  # on the view: no copy of the data section
            if crc and computed != crc:
                raise _Damaged(
                    f'data section CRC mismatch (recorded 0x{crc:08x}, computed '
                    f'0x{computed:08x}): some record before byte {at} '
                    'was changed'
                )
            raise StopIteration(at)
        elif opcode == _FOOTER and not in_chunk:
            raise _Damaged(f'a footer at byte {at} before the data-end record')

    try:
        records(memoryview(data), len(MCAP_MAGIC), False)
    except _OverLimit as exc:
        raise BagLimitError(f'{path}: {exc.args[0]}; refused') from None
    except StopIteration as end:
        at = int(end.args[0])
        salvage.summary_problem = _summary_problem(
            data, at + 9 + int.from_bytes(data[at + 1 : at + 9], 'little'), chunk_offsets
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
