"""The bounds of reading a bag, and decompression that keeps to them whatever the headers say.

A compressed MCAP chunk (or a rosbag2 file- or message-compressed bag) names its uncompressed
size twice, in the chunk record and (zstd) in the frame header, and either may lie: 327 KB of
zstd inflate to 10 GiB. Decompression here is streamed, in steps of :data:`STEP` bytes of output,
and stops as soon as the output passes its bound (:class:`OverBound`), before the memory is
taken; a bag beyond a bound is refused with one line naming the file and the chunk (its number
and byte offset) or the message (:class:`BagLimitError`).

The bounds (:class:`ReadLimits`):

* ``max_chunk_bytes`` (256 MiB): one chunk, one message or one record after decompression
  (rosbag2 writes chunks of 768 KiB, the mcap library of 1 MiB; a message larger than a chunk
  has one of its own);
* ``max_total_bytes`` (1 GiB): everything decompressed while reading one bag (the reading holds
  a bag's messages in memory);
* ``max_records`` (2,000,000): MCAP records read in one bag, those inside chunks too (a few KB of
  zstd inflate to millions of 9-byte records, each a Python object and a few microseconds).
"""

from __future__ import annotations

import io
from dataclasses import dataclass

from graph_opt.core.base.errors import BagError

#: Output read per step of a streamed decompression [bytes].
STEP = 1 << 20


@dataclass(frozen=True)
class ReadLimits:
    """Largest sizes reading a bag decompresses (see the module's docstring).

    Attributes
    ----------
    max_chunk_bytes
        One MCAP chunk, or one message of rosbag2's per-message compression, uncompressed.
    max_total_bytes
        Everything decompressed while reading one bag (chunks, messages, a compressed file).
    max_records
        MCAP records read in one bag (inside chunks too).
    """

    max_chunk_bytes: int = 256 * 1024 * 1024
    max_total_bytes: int = 1024 * 1024 * 1024
    max_records: int = 2_000_000


#: The defaults.
DEFAULT_READ_LIMITS = ReadLimits()


class BagLimitError(BagError):
    """A bag is beyond a bound of :class:`ReadLimits`: refused, nothing of it replayed."""


class OverBound(Exception):
    """A decompression produced more than its bound (``args[0]``) and was stopped."""


def zstd_bounded(data: bytes | memoryview, bound: int) -> bytes:
    """What zstd ``data`` decompresses to, at most ``bound`` bytes (all frames, in order).

    A stream cut short gives what its complete blocks hold; the frame's own content size is not
    trusted (output is read in steps and counted).

    Raises
    ------
    OverBound
        The output passes ``bound``.
    zstandard.ZstdError
        The data is not zstd.

    Examples
    --------
    >>> import zstandard
    >>> bomb = zstandard.ZstdCompressor().compress(bytes(50_000_000))
    >>> len(bomb) < 2000
    True
    >>> zstd_bounded(bomb, 1_000_000)
    Traceback (most recent call last):
    ...
    graph_opt.replay.limits.OverBound: 1000000
    >>> len(zstd_bounded(bomb, 50_000_000))
    50000000
    """
    import zstandard

    reader = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data), read_across_frames=True)
    out = bytearray()
    while True:
        piece = reader.read(min(STEP, bound + 1 - len(out)))
        if not piece:
            return bytes(out)
        out += piece
        if len(out) > bound:
            raise OverBound(bound)


def lz4_bounded(data: bytes | memoryview, bound: int) -> bytes:
    """What an lz4 frame decompresses to, at most ``bound`` bytes (a cut frame: its prefix).

    Raises
    ------
    OverBound
        The output passes ``bound``.
    RuntimeError
        The data is not an lz4 frame.
    """
    import lz4.frame

    decompressor = lz4.frame.LZ4FrameDecompressor()
    out = bytearray(decompressor.decompress(bytes(data), max_length=min(STEP, bound + 1)))
    while len(out) <= bound and not decompressor.eof and not decompressor.needs_input:
        out += decompressor.decompress(b'', max_length=min(STEP, bound + 1 - len(out)))
    if len(out) > bound:
        raise OverBound(bound)
    return bytes(out)
