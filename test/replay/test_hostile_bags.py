"""Bags and parameter files made to hurt: each is replayed whole or refused in one line.

* ``metadata.yaml`` whose QoS differs from the MCAP channels' (or sqlite3 topics'), and an MCAP
  written by the mcap library (no QoS metadata) with a rosbag2 ``metadata.yaml``: every message
  is replayed, as from the bag unedited, and the difference is noted;
* decompression bombs (a zstd or lz4 chunk, a cut chunk, a file- or message-compressed bag,
  MCAP and sqlite3) whose headers lie or tell the truth: refused naming the file and chunk;
* a cut sqlite3 storage whose header claims more pages: salvaged without padding in memory;
* YAML alias bombs and repeated keys in ``--params`` and in ``metadata.yaml``: refused, quoted
  short;
* an embedded message definition that contains itself: refused naming the topic.
"""

from __future__ import annotations

import io
import re
import shutil
import sqlite3
import struct
import tracemalloc
from pathlib import Path

import lz4.frame
import numpy as np
import pytest
import zstandard
from bag_helpers import BAGS, copy_bag, recorded_messages
from command_line import one_error_line
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from graph_opt.core.base.errors import BagError, ParseError
from graph_opt.replay.bag_reader import BagReader
from graph_opt.replay.bag_writer import Storage
from graph_opt.replay.limits import BagLimitError, OverBound, ReadLimits, lz4_bounded
from graph_opt.replay.mcap_salvage import MCAP_MAGIC, salvage_mcap
from graph_opt.replay.replay import ReplayResult, replay
from graph_opt.replay.sqlite_salvage import salvage_sqlite3
from graph_opt.ros.safe_yaml import loads_yaml
from graph_opt.ros.settings import settings_from_yaml
from graph_opt.ros.startup import check_params_file

BAG = 'mitb_growth'
MiB = 1 << 20
#: Small bounds, so that the bombs of the tests are small and fast.
SMALL = ReadLimits(max_chunk_bytes=1 * MiB, max_total_bytes=4 * MiB)


@pytest.fixture(scope='module')
def plain() -> ReplayResult:
    return replay(BAGS / BAG)


def assert_same_replay(got: ReplayResult, want: ReplayResult) -> None:
    assert got.messages_read == want.messages_read
    assert got.status_counts == want.status_counts
    assert len(got.outputs) == len(want.outputs) > 0
    for a, b in zip(got.outputs, want.outputs, strict=True):
        assert a.timestamp_ns == b.timestamp_ns
        assert a.scored.ids.tolist() == b.scored.ids.tolist()
        np.testing.assert_allclose(a.scored.utilities, b.scored.utilities, rtol=1e-12)


# ----------------------------------------------------------------------- QoS differences


def edited(tmp_path: Path, old: str, new: str) -> Path:
    bag = tmp_path / 'edited'
    shutil.copytree(BAGS / BAG, bag)
    metadata = bag / 'metadata.yaml'
    text = metadata.read_text()
    assert old in text
    metadata.write_text(text.replace(old, new, 1))
    return bag


@pytest.mark.parametrize(
    ('old', 'new', 'difference'),
    [
        ('depth: 1', 'depth: 10', 'QoS in metadata.yaml (depth 10,'),
        ('durability: volatile', 'durability: transient_local', "storage's (depth 1, volatile"),
        ('message_count: 17', 'message_count: 12', "12 messages in the bag's index, 17 in the"),
    ],
)
def test_metadata_edited_drops_nothing_and_is_noted(
    tmp_path: Path, plain: ReplayResult, old: str, new: str, difference: str
) -> None:
    got = replay(edited(tmp_path, old, new))
    assert_same_replay(got, plain)
    (note,) = got.contents.notes
    assert difference in note, note


@pytest.mark.parametrize('definitions', ['whole', 'top level only'])
def test_an_mcap_library_file_without_qos_metadata_replays_whole(
    tmp_path: Path, plain: ReplayResult, definitions: str
) -> None:
    bag = tmp_path / 'mcap_lib'
    bag.mkdir()
    shutil.copy(BAGS / BAG / 'metadata.yaml', bag / 'metadata.yaml')
    source_path, out_path = BAGS / BAG / f'{BAG}.mcap', bag / f'{BAG}.mcap'
    with source_path.open('rb') as source, out_path.open('wb') as out:
        reader = make_reader(source)
        summary = reader.get_summary()
        assert summary is not None
        writer = Writer(out)
        writer.start('ros2', 'mcap library')
        schemas = {}
        for i, schema in summary.schemas.items():
            data = schema.data
            if definitions != 'whole':  # without the types it uses (rosbags then fails)
                data = data.split(b'=' * 80)[0].strip()
            schemas[i] = writer.register_schema(schema.name, schema.encoding, data)
        channels = {  # no metadata: no offered_qos_profiles
            i: writer.register_channel(c.topic, c.message_encoding, schemas[c.schema_id])
            for i, c in summary.channels.items()
        }
        for _, channel, message in reader.iter_messages():
            writer.add_message(channels[channel.id], message.log_time, message.data, 0)
        writer.finish()
    for path in (bag, bag / f'{BAG}.mcap'):
        got = replay(path)
        assert_same_replay(got, plain)
        qos = [note for note in got.contents.notes if 'none recorded' in note]
        assert len(qos) == (3 if path == bag and definitions == 'whole' else 0)
        taken = [note for note in got.contents.notes if 'taken from ROS 2 Jazzy' in note]
        assert len(taken) == (definitions != 'whole')


def test_qos_edited_in_a_sqlite3_bag_drops_nothing(tmp_path: Path, plain: ReplayResult) -> None:
    bag = copy_bag(BAGS / BAG, tmp_path / 'db', Storage.SQLITE3)
    metadata = bag / 'metadata.yaml'
    metadata.write_text(metadata.read_text().replace('depth: 1', 'depth: 7', 1))
    got = replay(bag)
    assert_same_replay(got, plain)
    assert any('depth 7' in note for note in got.contents.notes)


# ------------------------------------------------------------------ decompression bombs


def zeros_zstd(size: int) -> bytes:
    """zstd of ``size`` zero bytes, the frame carrying its content size."""
    out = io.BytesIO()
    with zstandard.ZstdCompressor().stream_writer(out, size=size, closefd=False) as writer:
        for start in range(0, size, 8 * MiB):
            writer.write(bytes(min(8 * MiB, size - start)))
    return out.getvalue()


def record(opcode: int, body: bytes) -> bytes:
    return bytes([opcode]) + struct.pack('<Q', len(body)) + body


def text(value: str) -> bytes:
    return struct.pack('<I', len(value)) + value.encode()


def one_chunk_mcap(path: Path, stored: bytes, recorded: int, compression: str) -> Path:
    """An MCAP file of one chunk holding ``stored`` (``recorded``: its uncompressed size)."""
    chunk = struct.pack('<QQQI', 0, 0, recorded, 0) + text(compression)
    chunk += struct.pack('<Q', len(stored)) + stored
    path.write_bytes(
        MCAP_MAGIC
        + record(0x01, text('ros2') + text('bomb'))
        + record(0x06, chunk)
        + record(0x0F, struct.pack('<I', 0))
        + record(0x02, struct.pack('<QQI', 0, 0, 0))
        + MCAP_MAGIC
    )
    return path


def test_bounded_decompression_does_not_trust_headers() -> None:
    frame = lz4.frame.compress(bytes(8 * MiB))
    with pytest.raises(OverBound):
        lz4_bounded(frame, MiB)
    assert lz4_bounded(frame, 8 * MiB) == bytes(8 * MiB)
    cut = lz4.frame.compress(bytes(range(256)) * 4096)
    assert 0 < len(lz4_bounded(cut[: len(cut) // 2], MiB)) < 4096 * 256


@pytest.mark.parametrize(
    ('compression', 'recorded', 'cut', 'match'),
    [
        ('zstd', 8 * MiB, False, r'chunk 1 at byte \d+: zstd chunk of 8388608 bytes .*'),
        (
            'zstd',
            1000,
            False,
            r'chunk 1 at byte \d+: zstd data decompresses to more than the 1000',
        ),
        ('zstd', 8 * MiB, True, r'chunk 1 at byte \d+: zstd chunk of 8388608 bytes'),
        ('lz4', 1000, False, r'chunk 1 at byte \d+: lz4 data decompresses to more than the 1000'),
        ('lz4', 8 * MiB, False, r'chunk 1 at byte \d+: lz4 chunk of 8388608 bytes'),
    ],
)
def test_a_chunk_bomb_is_refused_naming_the_file_and_chunk(
    tmp_path: Path, compression: str, recorded: int, cut: bool, match: str
) -> None:
    stored = zeros_zstd(8 * MiB) if compression == 'zstd' else lz4.frame.compress(bytes(8 * MiB))
    path = one_chunk_mcap(tmp_path / 'bomb.mcap', stored, recorded, compression)
    if cut:
        path.write_bytes(path.read_bytes()[: 60 + len(stored) // 2])
    with pytest.raises(BagLimitError, match=f'^{re.escape(str(path))}: {match}'):
        salvage_mcap(path, limits=SMALL)
    with pytest.raises(BagLimitError, match=re.escape(str(path))):
        BagReader(path, limits=SMALL).open()


def test_chunks_each_within_bounds_but_too_many_in_all_are_refused(tmp_path: Path) -> None:
    path = tmp_path / 'many.mcap'
    with path.open('wb') as stream:
        writer = Writer(stream, chunk_size=MiB, compression=CompressionType.ZSTD)
        writer.start('ros2', 'many')
        schema = writer.register_schema('std_msgs/msg/String', 'ros2msg', b'string data')
        channel = writer.register_channel('/chatter', 'cdr', schema)
        for time in range(10):
            writer.add_message(channel, time, bytes(MiB // 2), time)
        writer.finish()
    limits = ReadLimits(max_chunk_bytes=2 * MiB, max_total_bytes=4 * MiB)
    with pytest.raises(
        BagLimitError, match=r'chunk \d+ at byte \d+: the bag decompresses to more'
    ):
        salvage_mcap(path, limits=limits)
    assert len(salvage_mcap(path, limits=ReadLimits(2 * MiB, 6 * MiB)).messages) == 10


def test_file_and_message_compressed_bombs_are_refused(tmp_path: Path) -> None:
    metadata = (BAGS / BAG / 'metadata.yaml').read_text()
    file_bag = tmp_path / 'file'
    file_bag.mkdir()
    (file_bag / 'file.mcap.zstd').write_bytes(
        zstandard.ZstdCompressor().compress(MCAP_MAGIC + bytes(8 * MiB))
    )
    (file_bag / 'metadata.yaml').write_text(
        metadata.replace(f'{BAG}.mcap', 'file.mcap.zstd').replace(
            "compression_mode: ''", 'compression_mode: file'
        )
    )
    with pytest.raises(BagLimitError, match='file.mcap.zstd: decompresses to more than'):
        BagReader(file_bag, limits=SMALL).open()

    message_bag = tmp_path / 'message'
    message_bag.mkdir()
    with (message_bag / 'message.mcap').open('wb') as stream:
        writer = Writer(stream)
        writer.start('ros2', 'bomb')
        schema = writer.register_schema('std_msgs/msg/String', 'ros2msg', b'string data')
        channel = writer.register_channel('/pose_graph/vertices', 'cdr', schema)
        writer.add_message(channel, 1, zeros_zstd(8 * MiB), 1)
        writer.finish()
    (message_bag / 'metadata.yaml').write_text(
        metadata.replace(f'{BAG}.mcap', 'message.mcap').replace(
            "compression_mode: ''", 'compression_mode: message'
        )
    )
    with pytest.raises(BagLimitError, match=r'message.mcap: the message at byte \d+ \(log time 1'):
        BagReader(message_bag, limits=SMALL).open()


def test_compressed_sqlite3_bombs_are_refused_and_honest_ones_replay(
    tmp_path: Path, plain: ReplayResult
) -> None:
    bag = copy_bag(BAGS / BAG, tmp_path / 'db', Storage.SQLITE3)
    metadata = bag / 'metadata.yaml'
    metadata.write_text(
        metadata.read_text()
        .replace("compression_mode: ''", 'compression_mode: message')
        .replace("compression_format: ''", 'compression_format: zstd')
    )
    db = sqlite3.connect(bag / 'db.db3')
    rows = db.execute('SELECT id, data FROM messages').fetchall()
    for row_id, data in rows:
        packed = zstandard.ZstdCompressor().compress(data)
        db.execute('UPDATE messages SET data = ? WHERE id = ?', (packed, row_id))
    db.commit()
    assert_same_replay(replay(bag), plain)
    db.execute('UPDATE messages SET data = ? WHERE id = ?', (zeros_zstd(8 * MiB), rows[3][0]))
    db.commit()
    db.close()
    with pytest.raises(BagLimitError, match=rf'db.db3: message row {rows[3][0]} decompresses'):
        BagReader(bag, limits=SMALL).open()


def test_a_bomb_over_the_default_bound_is_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    stored = zeros_zstd(300 * MiB)  # honest header: refused before decompressing
    path = one_chunk_mcap(tmp_path / 'bomb.mcap', stored, 300 * MiB, 'zstd')
    line = one_error_line(capsys, ['replay', str(path)])
    assert f'{path}: chunk 1 at byte ' in line and 'max_chunk_bytes 268435456' in line


# ---------------------------------------------------------------------------- sqlite3


def test_sqlite3_salvage_does_not_pad_in_memory(tmp_path: Path) -> None:
    path = tmp_path / 'big.db3'
    db = sqlite3.connect(path)
    db.execute('CREATE TABLE topics (id INTEGER PRIMARY KEY, name TEXT, type TEXT)')
    db.execute(
        'CREATE TABLE messages (id INTEGER PRIMARY KEY, topic_id INTEGER, timestamp INTEGER, '
        'data BLOB)'
    )
    db.execute("INSERT INTO topics VALUES (1, '/chatter', 'std_msgs/msg/String')")
    for i in range(40):
        db.execute('INSERT INTO messages VALUES (?, 1, ?, ?)', (i + 1, i, bytes([i]) * 50_000))
    db.commit()
    db.close()
    data = bytearray(path.read_bytes()[: path.stat().st_size // 2])
    page_size = int.from_bytes(data[16:18], 'big')
    data[28:32] = (60 * len(data) // page_size).to_bytes(4, 'big')  # claims 60x the file
    path.write_bytes(data)
    tracemalloc.start()
    try:
        salvage = salvage_sqlite3(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert 10 <= len(salvage.messages) < 40
    assert [m[2] for m in salvage.messages] == [
        bytes([i]) * 50_000 for i in range(len(salvage.messages))
    ]
    assert peak < 4 * len(data), peak  # was 60x the file


# ------------------------------------------------------------------------------- YAML


def alias_bomb(levels: int = 9) -> str:
    lines = ['a0: &a0 [' + ', '.join(['"lol"'] * 9) + ']']
    lines += [f'a{i}: &a{i} [' + ', '.join([f'*a{i - 1}'] * 9) + ']' for i in range(1, levels)]
    return '\n'.join(lines) + '\n'


def test_yaml_aliases_and_repeated_keys_are_refused_naming_the_line() -> None:
    with pytest.raises(ParseError, match=r'^p.yaml:2: YAML alias \*a0 refused'):
        loads_yaml(alias_bomb(), 'p.yaml')
    with pytest.raises(ParseError, match=r"^p.yaml:3: duplicate key 'b' \(first at line 2\)"):
        loads_yaml('a:\n  b: 1\n  b: 2\n', 'p.yaml')
    assert loads_yaml('a: {b: 1, c: [1, 2]}\nd: 1e-3\n', 'p.yaml') == {
        'a': {'b': 1, 'c': [1, 2]},
        'd': 0.001,
    }


@pytest.mark.parametrize('command', ['replay', 'score'])
def test_params_alias_bomb_and_duplicate_key_are_one_short_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str
) -> None:
    bomb = tmp_path / 'bomb.yaml'
    bomb.write_text(alias_bomb() + '/**:\n  ros__parameters:\n    criteria: *a8\n')
    twice = tmp_path / 'twice.yaml'
    twice.write_text('/**:\n  ros__parameters:\n    node_spacing: 1.0\n    node_spacing: 2.0\n')
    graph = tmp_path / 'g.g2o'
    graph.write_text('VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n')
    candidates = tmp_path / 'c.csv'
    candidates.write_text('0,0,0\n0,1,1\n')
    for params, want in ((bomb, f'{bomb}:2: YAML alias'), (twice, f'{twice}:4: duplicate key')):
        if command == 'replay':
            argv = ['replay', str(BAGS / BAG), '--params', str(params)]
        else:
            argv = ['score', str(graph), '--candidates', str(candidates), '--params', str(params)]
        line = one_error_line(capsys, argv)
        assert want in line and len(line) < 250 and 'lol' not in line
    with pytest.raises(ParseError, match='YAML alias'):
        check_params_file(str(bomb))
    with pytest.raises(ParseError, match='duplicate key'):
        settings_from_yaml(twice)


def test_metadata_alias_bomb_and_duplicate_key_are_refused(tmp_path: Path) -> None:
    text = (BAGS / BAG / 'metadata.yaml').read_text()
    bag = tmp_path / 'bomb'
    shutil.copytree(BAGS / BAG, bag)
    bomb = alias_bomb().replace('\na', '\nx_a').replace('a0:', 'x_a0:', 1)
    (bag / 'metadata.yaml').write_text(
        bomb + text.replace('custom_data: null', 'custom_data: *a8')
    )
    with pytest.raises(BagError, match=r'metadata.yaml:2: YAML alias \*a0 refused'):
        replay(bag)
    twice = re.sub(r'(?m)^  message_count: 43$', '  message_count: 43\n  message_count: 44', text)
    (bag / 'metadata.yaml').write_text(twice)
    with pytest.raises(BagError, match=r"metadata.yaml:\d+: duplicate key 'message_count'"):
        replay(bag)


# ----------------------------------------------------------- recursive message definitions


@pytest.mark.parametrize('directory', [False, True])
def test_a_recursive_embedded_definition_is_refused_naming_the_topic(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], directory: bool
) -> None:
    rule = '\n' + '=' * 80 + '\nMSG: '
    definition = (
        'std_msgs/MultiArrayLayout layout\nfloat64[] data'
        + rule
        + 'std_msgs/MultiArrayLayout\npkg/Dim dim'
        + rule
        + 'pkg/Dim\nstd_msgs/MultiArrayLayout layout'
    )
    messages = recorded_messages(BAGS / BAG)
    folder = tmp_path / 'rec'
    folder.mkdir()
    path = folder / 'rec.mcap'
    with path.open('wb') as stream:
        writer = Writer(stream)
        writer.start('ros2', 'recursive')
        bad = writer.register_schema(
            'std_msgs/msg/Float64MultiArray', 'ros2msg', definition.encode()
        )
        markers = writer.register_schema(
            'visualization_msgs/msg/MarkerArray', 'ros2msg', b'visualization_msgs/Marker[] m'
        )
        channels = {
            topic: writer.register_channel(topic, 'cdr', markers if 'candidate' in topic else bad)
            for topic in sorted({m.topic for m in messages})
        }
        for m in messages:
            writer.add_message(channels[m.topic], m.timestamp_ns, m.rawdata, m.timestamp_ns)
        writer.finish()
    if directory:
        (folder / 'metadata.yaml').write_text(
            (BAGS / BAG / 'metadata.yaml').read_text().replace(f'{BAG}.mcap', 'rec.mcap')
        )
    bag = folder if directory else path
    line = one_error_line(capsys, ['replay', str(bag)])
    assert line.endswith(
        'contains itself (std_msgs/msg/MultiArrayLayout -> pkg/msg/Dim -> '
        'std_msgs/msg/MultiArrayLayout); refused'
    )
    assert f'{bag}: topic /pose_graph/' in line


def test_a_chunk_index_naming_no_chunk_is_not_followed(
    tmp_path: Path, plain: ReplayResult
) -> None:
    bag = tmp_path / 'index'
    shutil.copytree(BAGS / BAG, bag)
    mcap = bag / f'{BAG}.mcap'
    data = bytearray(mcap.read_bytes())
    footer = len(data) - len(MCAP_MAGIC) - 29
    summary_start = int.from_bytes(data[footer + 9 : footer + 17], 'little')
    at = summary_start
    while data[at] != 0x08:  # the first chunk index record
        at += 9 + int.from_bytes(data[at + 1 : at + 9], 'little')
    offset = int.from_bytes(data[at + 25 : at + 33], 'little')
    data[at + 25 : at + 33] = (offset + 100).to_bytes(8, 'little')  # into the chunk's data
    data[footer + 25 : footer + 29] = bytes(4)  # no summary CRC to give it away
    mcap.write_bytes(data)
    problem = salvage_mcap(mcap).summary_problem
    assert problem == f'the chunk index at byte {at} names no chunk (byte {offset + 100})'
    assert_same_replay(replay(bag), plain)


def test_a_chunk_of_millions_of_tiny_records_is_refused(tmp_path: Path) -> None:
    inner = (bytes([0x80]) + bytes(8)) * 100_000  # unknown opcode, empty: 9 bytes each
    stored = zstandard.ZstdCompressor().compress(inner)
    path = one_chunk_mcap(tmp_path / 'tiny.mcap', stored, len(inner), 'zstd')
    with pytest.raises(BagLimitError, match='chunk 1: more than max_records 50000 records'):
        salvage_mcap(path, limits=ReadLimits(max_records=50_000))
    assert salvage_mcap(path, limits=ReadLimits(max_records=200_000)).stop_reason is None


def test_a_changed_byte_in_the_summary_is_read_around_or_one_line(tmp_path: Path) -> None:
    source = copy_bag(BAGS / BAG, tmp_path / 'source')
    (mcap,) = source.glob('*.mcap')
    data = mcap.read_bytes()
    bag = tmp_path / 'damaged'
    outcomes = {'read': 0, 'refused': 0}
    for at in range(len(data) - 210, len(data) - len(MCAP_MAGIC) - 29, 5):  # summary records
        shutil.rmtree(bag, ignore_errors=True)
        shutil.copytree(source, bag)
        damaged = bytearray(data)
        damaged[at] ^= 0xFF
        (bag / mcap.name).write_bytes(damaged)
        try:
            with BagReader(bag) as reader:
                assert sum(1 for _ in reader.messages()) == 43
            outcomes['read'] += 1
        except BagError as exc:  # anything else fails the test
            assert '\n' not in str(exc)
            outcomes['refused'] += 1
    assert outcomes['read'] > 0


# ------------------------------------------------------------ storage files metadata lists


def test_a_storage_file_listed_twice_is_refused(tmp_path: Path) -> None:
    bag = edited(tmp_path, '  - mitb_growth.mcap', '  - mitb_growth.mcap\n  - mitb_growth.mcap')
    with pytest.raises(BagError, match=r"metadata\.yaml: relative_file_paths lists "
                                        r"'mitb_growth\.mcap' 2 times"):  # fmt: skip
        BagReader(bag).open()


def test_a_storage_file_metadata_does_not_list_is_noted(
    tmp_path: Path, plain: ReplayResult
) -> None:
    bag = tmp_path / 'extra'
    shutil.copytree(BAGS / BAG, bag)
    shutil.copy(bag / 'mitb_growth.mcap', bag / 'second.mcap')
    got = replay(bag)
    assert_same_replay(got, plain)
    assert got.contents.notes == [
        f'{bag / "second.mcap"}: a storage file metadata.yaml does not list: not replayed'
    ]
    assert plain.contents.notes == []


def test_sqlite3_rows_of_undefined_topics_are_counted_in_a_note(
    tmp_path: Path, plain: ReplayResult
) -> None:
    bag = copy_bag(BAGS / BAG, tmp_path / 'db', Storage.SQLITE3)
    storage = next(bag.glob('*.db3'))
    db = sqlite3.connect(storage)
    db.execute('UPDATE messages SET topic_id = 99 WHERE id % 5 = 0')
    orphans = db.execute('SELECT COUNT(*) FROM messages WHERE topic_id = 99').fetchone()[0]
    db.commit()
    db.close()
    got = replay(bag)
    assert orphans > 0 and got.messages_read == plain.messages_read - orphans
    assert got.contents.notes == [
        f'{storage}: {orphans} messages of undefined topics (topic_id) not read'
    ]


@pytest.mark.parametrize('path', ['/dev/null', '/dev/zero'])
def test_a_device_is_not_a_bag(capsys: pytest.CaptureFixture[str], path: str) -> None:
    line = one_error_line(capsys, ['replay', path])
    assert line == f'graph_opt replay: error: {path}: not a bag directory or a storage file'


@pytest.mark.parametrize(
    'argv',
    [['replay', '{long}'], ['replay', str(BAGS / BAG), '--out', '{long}.csv'],
     ['experiment', str(BAGS.parent / 'graph_opt' / 'data' / 'MITb.g2o'), '--plot', '{long}']],
    ids=['bag', 'out', 'plot'],
)  # fmt: skip
def test_a_file_name_too_long_is_one_line_of_400_characters(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str]
) -> None:
    long = str(tmp_path / ('b' * 1000))
    line = one_error_line(capsys, [a.replace('{long}', long) for a in argv])
    assert len(line) == 400 and line.startswith(f'graph_opt {argv[0]}: error: ')
    assert ' ... ' in line and line.endswith(': File name too long')
