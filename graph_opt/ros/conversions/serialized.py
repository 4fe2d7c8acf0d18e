"""Checks on a message's serialized (CDR) bytes, made before the message is decoded.

Decoding is what a hostile message costs: a ``nav_msgs/Path`` of 100,000 poses takes seconds of
the executor's time to become Python objects, only for its size to be refused afterwards. The
node subscribes raw and refuses here, from the byte count and, for a Path, from the length of
its ``poses`` sequence (read from the CDR header in a few microseconds), what would exceed a
limit; only what passes is decoded. The layout is XCDR1 as rmw writes it: a 4-byte
encapsulation header (``00 01``: little endian, ``00 00``: big endian), then the fields, each
aligned to its size relative to the end of the encapsulation header.
"""

from __future__ import annotations

from graph_opt.core.base.errors import LimitError, MessageError
from graph_opt.ros.conversions.validation import Limits, check_limit


def _uint32(data: bytes, offset: int, little: bool) -> int:
    if offset + 4 > len(data):
        raise ValueError('too short')
    return int.from_bytes(data[offset : offset + 4], 'little' if little else 'big')


def path_pose_count(data: bytes) -> int | None:
    """The length of a serialized ``nav_msgs/Path``'s ``poses``, or ``None`` when the bytes
    are too short or not CDR (the decoder then says what is wrong).

    Layout: ``header.stamp`` (two 4-byte integers), ``header.frame_id`` (4-byte length
    including the terminating NUL, the characters), padding to 4, the 4-byte pose count.

    Examples
    --------
    >>> frame = b'map\\x00'
    >>> cdr = b'\\x00\\x01\\x00\\x00' + bytes(8) + (4).to_bytes(4, 'little') + frame
    >>> path_pose_count(cdr + (100000).to_bytes(4, 'little'))
    100000
    >>> path_pose_count(b'\\x00\\x01') is None
    True
    """
    if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
        return None
    little = data[1] == 1
    try:
        length = _uint32(data, 4 + 8, little)
        offset = 8 + 4 + length  # relative to the end of the encapsulation header
        offset += -offset % 4
        return _uint32(data, 4 + offset, little)
    except ValueError:
        return None


def check_serialized(
    data: bytes, topic: str, max_bytes: int, limits: Limits, is_path: bool
) -> None:
    """Refuse ``data`` before decoding when it is larger than ``max_bytes`` or (a Path) holds
    more poses than ``limits.max_points_per_candidate``.

    Raises
    ------
    LimitError
        Naming the topic and ``serialized`` (the byte count) or ``poses`` (the count).
    MessageError
        A Path whose pose count cannot be read.
    """
    if len(data) > max_bytes:
        raise LimitError(
            topic, 'serialized', f'{len(data)} bytes exceed max_message_bytes {max_bytes}'
        )
    if is_path:
        count = path_pose_count(data)
        if count is None:
            raise MessageError(topic, 'poses', 'not a serialized nav_msgs/Path (CDR)')
        check_limit(count, limits.max_points_per_candidate, topic, 'poses', 'points')
