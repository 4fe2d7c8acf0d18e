"""Compressed bags as recorders write them replay to the same utilities as the plain bag.

MCAP chunks compressed with zstd or lz4 (``ros2 bag record --storage mcap`` with a compression
profile), written with the ``mcap`` library's Writer; rosbag2's file and message compression
(``metadata.yaml`` ``compression_mode: file|message``, ``compression_format: zstd``), written
with rosbags' Writer; and each of them cut short, salvaged up to the cut.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from bag_helpers import BAGS, assert_same_utilities, expected_scorings, recorded_messages
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer

from graph_opt.replay.bag_reader import compression_mode
from graph_opt.replay.bag_writer import qos_profile
from graph_opt.replay.mcap_salvage import salvage_mcap, zstd_message
from graph_opt.replay.replay import ReplayFault, ReplayResult, replay
from graph_opt.ros.message_definitions import jazzy_typestore
from graph_opt.ros.settings import settings_from_yaml

BAG = 'mitb_growth'
RTOL = 1e-9
#: Small chunks so that a cut file keeps several whole ones.
CHUNK_BYTES = 8 * 1024


def mcap_copy(
    source: Path,
    target: Path,
    compression: CompressionType,
    chunk_size: int = CHUNK_BYTES,
    data_crcs: bool = False,
) -> Path:
    """``source`` (a bag directory) rewritten record for record with chunks of ``compression``.

    Header profile, schemas, channels with their metadata (offered QoS) and every message
    (times, sequence, bytes) are kept; ``metadata.yaml`` is copied unchanged, as its
    ``relative_file_paths`` still name the file.
    """
    target.mkdir()
    shutil.copy(source / 'metadata.yaml', target / 'metadata.yaml')
    (mcap_in,) = source.glob('*.mcap')
    with mcap_in.open('rb') as stream_in, (target / mcap_in.name).open('wb') as stream_out:
        reader = make_reader(stream_in)
        writer = Writer(
            stream_out,
            chunk_size=chunk_size,
            compression=compression,
            enable_data_crcs=data_crcs,
        )
        writer.start(reader.get_header().profile, 'graph_opt tests')
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert schema is not None
            if schema.id not in schema_ids:
                schema_ids[schema.id] = writer.register_schema(
                    schema.name, schema.encoding, schema.data
                )
            if channel.id not in channel_ids:
                channel_ids[channel.id] = writer.register_channel(
                    channel.topic,
                    channel.message_encoding,
                    schema_ids[schema.id],
                    dict(channel.metadata),
                )
            writer.add_message(
                channel_ids[channel.id],
                log_time=message.log_time,
                data=message.data,
                publish_time=message.publish_time,
                sequence=message.sequence,
            )
        writer.finish()
    return target


def rosbag2_copy(source: Path, target: Path, mode: CompressionMode) -> Path:
    """``source`` rewritten by rosbags' Writer with rosbag2 compression ``mode`` (zstd)."""
    writer = Rosbag2Writer(target, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(mode, CompressionFormat.ZSTD)
    typestore = jazzy_typestore()
    connections = {}
    with writer:
        for m in recorded_messages(source):
            if m.topic not in connections:
                connections[m.topic] = writer.add_connection(
                    m.topic,
                    m.msgtype,
                    typestore=typestore,
                    offered_qos_profiles=[qos_profile(True)],
                )
            writer.write(connections[m.topic], m.timestamp_ns, m.rawdata)
    return target


def chunk_compressions(mcap: Path) -> set[str]:
    with mcap.open('rb') as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    return {c.compression for c in summary.chunk_indexes}


@pytest.fixture(scope='module')
def plain() -> ReplayResult:
    """The committed bag replayed, checked against the core run directly on its data."""
    result = replay(BAGS / BAG)
    want = expected_scorings(BAGS / BAG, settings_from_yaml(None))
    assert len(result.outputs) == len(want) >= 8
    for output, expected in zip(result.outputs, want, strict=True):
        assert output.scored.ids.tolist() == expected.ids
        assert_same_utilities(output.scored.utilities, expected.utilities, RTOL)
    return result


def assert_same_replay(got: ReplayResult, want: ReplayResult) -> None:
    assert len(got.outputs) == len(want.outputs)
    for a, b in zip(got.outputs, want.outputs, strict=True):
        assert a.timestamp_ns == b.timestamp_ns
        assert a.scored.ids.tolist() == b.scored.ids.tolist()
        np.testing.assert_array_equal(a.scored.utilities, b.scored.utilities)
    assert got.warnings == want.warnings


def assert_prefix_of(got: ReplayResult, want: ReplayResult) -> None:
    assert 0 < len(got.outputs) < len(want.outputs)
    for a, b in zip(got.outputs, want.outputs, strict=False):
        assert a.timestamp_ns == b.timestamp_ns
        np.testing.assert_array_equal(a.scored.utilities, b.scored.utilities)


@pytest.mark.parametrize(
    ('compression', 'name'),
    [(CompressionType.NONE, ''), (CompressionType.ZSTD, 'zstd'), (CompressionType.LZ4, 'lz4')],
    ids=['none', 'zstd', 'lz4'],
)
def test_mcap_chunk_compression_replays_like_the_plain_bag(
    tmp_path: Path, plain: ReplayResult, compression: CompressionType, name: str
) -> None:
    bag = mcap_copy(BAGS / BAG, tmp_path / BAG, compression)
    assert chunk_compressions(bag / f'{BAG}.mcap') == {name}
    got = replay(bag)
    assert got.contents.storage == 'mcap'
    assert_same_replay(got, plain)
    assert_same_replay(replay(bag / f'{BAG}.mcap'), plain)


@pytest.mark.parametrize('compression', [CompressionType.ZSTD, CompressionType.LZ4], ids=str)
def test_cut_compressed_chunks_are_salvaged_up_to_the_cut(
    tmp_path: Path, plain: ReplayResult, compression: CompressionType
) -> None:
    bag = mcap_copy(BAGS / BAG, tmp_path / BAG, compression)
    mcap = bag / f'{BAG}.mcap'
    whole = salvage_mcap(mcap)
    assert whole.stop_reason is None
    assert len(whole.messages) == len(recorded_messages(BAGS / BAG))
    os.truncate(mcap, int(mcap.stat().st_size * 0.6))
    cut = salvage_mcap(mcap)
    assert cut.stop_reason is not None and cut.stop_reason.startswith('truncated')
    assert 0 < len(cut.messages) < len(whole.messages)
    assert cut.messages == whole.messages[: len(cut.messages)]
    with pytest.raises(ReplayFault, match='truncated') as caught:
        replay(bag)
    assert_prefix_of(caught.value.result, plain)


def test_a_damaged_compressed_chunk_stops_the_salvage_there(tmp_path: Path) -> None:
    bag = mcap_copy(BAGS / BAG, tmp_path / BAG, CompressionType.LZ4)
    mcap = bag / f'{BAG}.mcap'
    whole = salvage_mcap(mcap)
    data = bytearray(mcap.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 32] = bytes(32)
    mcap.write_bytes(bytes(data[: int(len(data) * 0.8)]))
    cut = salvage_mcap(mcap)
    assert cut.stop_reason is not None and cut.stop_reason.startswith('unreadable: chunk ')
    assert 0 < len(cut.messages) < len(whole.messages)
    assert cut.messages == whole.messages[: len(cut.messages)]


@pytest.mark.parametrize('mode', [CompressionMode.FILE, CompressionMode.MESSAGE], ids=str)
def test_rosbag2_compression_replays_like_the_plain_bag(
    tmp_path: Path, plain: ReplayResult, mode: CompressionMode
) -> None:
    bag = rosbag2_copy(BAGS / BAG, tmp_path / BAG, mode)
    assert compression_mode(bag) == mode.name.lower()
    stored = [p.name for p in bag.iterdir() if p.name != 'metadata.yaml']
    assert stored == [f'{BAG}.mcap.zstd' if mode is CompressionMode.FILE else f'{BAG}.mcap']
    got = replay(bag)
    assert got.contents.storage == 'mcap'
    assert_same_replay(got, plain)


#: rosbags closes an MCAP chunk at 1 MiB uncompressed (salvage reads whole chunks): a bag that
#: makes several in both modes, so that a cut keeps some.
MANY_CHUNKS = 'garage_growth'


@pytest.mark.parametrize('mode', [CompressionMode.FILE, CompressionMode.MESSAGE], ids=str)
def test_cut_rosbag2_compressed_bags_are_salvaged_up_to_the_cut(
    tmp_path: Path, mode: CompressionMode
) -> None:
    name = MANY_CHUNKS
    bag = rosbag2_copy(BAGS / name, tmp_path / name, mode)
    (stored,) = (p for p in bag.iterdir() if p.name != 'metadata.yaml')
    os.truncate(stored, int(stored.stat().st_size * 0.9))
    with pytest.raises(ReplayFault, match='truncated') as caught:
        replay(bag)
    assert_prefix_of(caught.value.result, replay(BAGS / name))
    # the salvaged bytes are the recorded ones, decompressed
    salvaged = salvage_mcap(stored, zstd_message if mode is CompressionMode.MESSAGE else None)
    recorded = recorded_messages(BAGS / name)
    assert 0 < len(salvaged.messages) < len(recorded)
    topics = {c.id: c.topic for c in salvaged.channels.values()}
    got = sorted((t, topics[c], raw) for c, t, raw in salvaged.messages)
    want = sorted((m.timestamp_ns, m.topic, m.rawdata) for m in recorded)
    assert got == want[: len(got)]
