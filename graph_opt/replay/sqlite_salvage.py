"""Read what a damaged or truncated rosbag2 sqlite3 storage (``.db3``) still holds.

A ``.db3`` cut short (the recorder killed, a partial copy) does not open with rosbags: sqlite
reports "database disk image is malformed" as soon as a query touches a missing page. The pages
before the cut are intact, though. This module reads the ``topics`` table, then the
``messages`` table row by row in ``id`` order (the order rosbag2 inserted them in) until the
first row sqlite cannot read, and returns them as a
:class:`~graph_opt.replay.mcap_salvage.Salvage`, as :func:`~graph_opt.replay.mcap_salvage.
salvage_mcap` does for MCAP, so that replay treats both alike.
"""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

from graph_opt.replay.mcap_salvage import Salvage, SalvagedChannel


def _definitions(db: sqlite3.Connection) -> dict[str, str]:
    """``{type name: ros2msg definition}`` of the ``message_definitions`` table (Jazzy's
    storage schema), empty when the table is missing or unreadable."""
    try:
        rows = db.execute(
            'SELECT topic_type, encoding, encoded_message_definition FROM message_definitions'
        ).fetchall()
    except sqlite3.Error:
        return {}
    return {str(name): str(text) for name, encoding, text in rows if encoding == 'ros2msg'}


def salvage_sqlite3(path: Path) -> Salvage:
    """Every topic and message of a ``.db3`` storage up to the first row that cannot be read.

    Returns
    -------
    Salvage
        ``stop_reason`` is ``None`` when every row was read, else it says after how many
        messages and why reading stopped. Channels are the ``topics`` rows (their message
        definitions from ``message_definitions`` when it is readable).

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     db = sqlite3.connect(Path(tmp) / 'b.db3')
    ...     _ = db.execute('CREATE TABLE topics (id INTEGER PRIMARY KEY, name TEXT, type TEXT)')
    ...     _ = db.execute('CREATE TABLE messages (id INTEGER PRIMARY KEY, topic_id INTEGER, '
    ...                    'timestamp INTEGER, data BLOB)')
    ...     _ = db.execute("INSERT INTO topics VALUES (1, '/chatter', 'std_msgs/msg/String')")
    ...     _ = db.execute("INSERT INTO messages VALUES (1, 1, 5, x'00010000')")
    ...     db.commit(); db.close()
    ...     got = salvage_sqlite3(Path(tmp) / 'b.db3')
    >>> [c.topic for c in got.channels.values()], got.messages, got.stop_reason
    (['/chatter'], [(1, 5, b'\\x00\\x01\\x00\\x00')], None)
    """
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        return _salvage(_padded(path, Path(tmp)))


def _padded(path: Path, tmp: Path) -> Path:
    """``path``, or a copy of it that sqlite reads up to the cut, when it is shorter than the
    database size its header records.

    sqlite trusts a header's page count when it is valid, and a file shorter than that reads
    as "database disk image is malformed" on the first query. The copy, cut to whole pages,
    has that count marked invalid (its "version-valid-for" number no longer equals the change
    counter), so sqlite takes the page count from the file's size: the pages before the cut
    read as before, and a row that reaches a page past the cut is an error, not zeros. Nothing
    is padded: memory and disk stay within the file's size.
    """
    size = path.stat().st_size
    with path.open('rb') as stream:
        header = stream.read(100)
    if len(header) < 100 or not header.startswith(b'SQLite format 3\x00'):
        return path
    page_size = int.from_bytes(header[16:18], 'big')
    page_size = 65536 if page_size == 1 else page_size
    if page_size < 512 or page_size & (page_size - 1):
        return path
    recorded = page_size * int.from_bytes(header[28:32], 'big')
    if size >= recorded:
        return path
    copy = tmp / path.name
    shutil.copyfile(path, copy)
    counter = int.from_bytes(header[24:28], 'big')
    with copy.open('r+b') as stream:
        stream.truncate(size - size % page_size)
        stream.seek(92)
        stream.write(((counter + 1) % (1 << 32)).to_bytes(4, 'big'))
    return copy


def _salvage(path: Path) -> Salvage:
    salvage = Salvage()
    try:
        db = sqlite3.connect(f'file:{path}?mode=ro', uri=True)
    except sqlite3.Error as exc:
        salvage.stop_reason = f'cannot open: {exc}'
        return salvage
    try:
        try:
            topics = db.execute('SELECT id, name, type FROM topics').fetchall()
        except sqlite3.Error as exc:
            salvage.stop_reason = f'the topics table is unreadable: {exc}'
            return salvage
        definitions = _definitions(db)
        for topic_id, name, msgtype in topics:
            salvage.channels[int(topic_id)] = SalvagedChannel(
                int(topic_id), str(name), str(msgtype), definitions.get(str(msgtype), '')
            )
        last_id = 0
        while True:
            try:
                # Row by row from the last id read: a broken page stops one query, not all.
                row = db.execute(
                    'SELECT id, topic_id, timestamp, data FROM messages WHERE id > ? '
                    'ORDER BY id LIMIT 1',
                    (last_id,),
                ).fetchone()
            except sqlite3.Error as exc:
                salvage.stop_reason = (
                    f'truncated or damaged: message rows after {len(salvage.messages)} are '
                    f'unreadable ({exc})'
                )
                return salvage
            if row is None:
                return salvage
            last_id = int(row[0])
            salvage.messages.append((int(row[1]), int(row[2]), bytes(row[3])))
    finally:
        db.close()
