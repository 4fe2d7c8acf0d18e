"""Damaged bags of every storage replay read: what was read before the fault is replayed.

Each test writes its own small damaged bag into ``tmp_path``: an MCAP with CRCs (as the mcap
library and rosbag2's MCAP plugin write them) with one changed byte in a chunk or outside the
chunks, an uncompressed one-chunk MCAP cut short, a sqlite3 bag cut short, a bag whose
``metadata.yaml`` is not YAML. The rule checked everywhere: the outputs replayed are the first
outputs of the intact bag, and the error is one line naming the place.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from bag_helpers import BAGS, copy_bag
from mcap.writer import CompressionType
from test_compressed_bags import mcap_copy

from graph_opt.commands.entry_points import main
from graph_opt.core.base.errors import BagError
from graph_opt.replay.bag_writer import Storage
from graph_opt.replay.mcap_salvage import salvage_mcap
from graph_opt.replay.replay import ReplayFault, ReplayResult, replay
from graph_opt.replay.sqlite_salvage import salvage_sqlite3

BAG = 'mitb_growth'


@pytest.fixture(scope='module')
def intact() -> ReplayResult:
    return replay(BAGS / BAG)


def assert_prefix(got: ReplayResult, want: ReplayResult, *, some: bool = True) -> None:
    """``got``'s outputs are the first of ``want``'s, utilities bit for bit."""
    assert len(got.outputs) < len(want.outputs)
    if some:
        assert got.outputs
    for a, b in zip(got.outputs, want.outputs, strict=False):
        assert a.timestamp_ns == b.timestamp_ns
        np.testing.assert_array_equal(a.scored.utilities, b.scored.utilities)


def one_line(capsys: pytest.CaptureFixture[str], bag: Path) -> str:
    assert main(['replay', str(bag), '--no-progress']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('graph_opt replay: error: '), err
    return err[0]


def chunk_offsets(mcap: Path) -> list[int]:
    """Byte offsets of the top-level chunk records."""
    data, at, found = mcap.read_bytes(), 8, []
    while at + 9 <= len(data):
        opcode, length = data[at], int.from_bytes(data[at + 1 : at + 9], 'little')
        if opcode == 0x06:
            found.append(at)
        if opcode == 0x0F:
            break
        at += 9 + length
    return found


def test_a_changed_byte_in_a_chunk_fails_its_crc_and_names_it(
    tmp_path: Path, intact: ReplayResult, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = mcap_copy(BAGS / BAG, tmp_path / BAG, CompressionType.NONE)
    mcap = bag / f'{BAG}.mcap'
    offsets = chunk_offsets(mcap)
    assert len(offsets) > 4
    third = offsets[3]
    data = bytearray(mcap.read_bytes())
    data[(third + offsets[4]) // 2] ^= 0x01  # one bit inside the fourth chunk's records
    mcap.write_bytes(bytes(data))
    salvaged = salvage_mcap(mcap)
    assert salvaged.stop_reason is not None
    assert f'chunk 4 at byte {third}: CRC mismatch' in salvaged.stop_reason
    with pytest.raises(ReplayFault, match='CRC mismatch') as caught:
        replay(bag)
    assert_prefix(caught.value.result, intact, some=False)
    assert 'chunk 4' in one_line(capsys, bag)


def test_a_changed_byte_outside_the_chunks_fails_the_data_section_crc(
    tmp_path: Path, intact: ReplayResult
) -> None:
    bag = mcap_copy(BAGS / BAG, tmp_path / BAG, CompressionType.NONE, data_crcs=True)
    mcap = bag / f'{BAG}.mcap'
    data = bytearray(mcap.read_bytes())
    library = data.index(b'graph_opt tests')  # the header record's library string
    data[library] ^= 0x20
    mcap.write_bytes(bytes(data))
    salvaged = salvage_mcap(mcap)
    assert salvaged.stop_reason is not None and 'data section CRC mismatch' in salvaged.stop_reason
    with pytest.raises(ReplayFault, match='data section CRC mismatch') as caught:
        replay(bag)
    # every message was read before the data-end record told the section was changed
    assert len(caught.value.result.outputs) == len(intact.outputs)


def test_an_intact_bag_with_crcs_replays_whole(tmp_path: Path, intact: ReplayResult) -> None:
    bag = mcap_copy(BAGS / BAG, tmp_path / BAG, CompressionType.NONE, data_crcs=True)
    assert salvage_mcap(bag / f'{BAG}.mcap').stop_reason is None
    got = replay(bag)
    assert len(got.outputs) == len(intact.outputs)


@pytest.mark.parametrize('fraction', [0.88, 0.5])
def test_an_uncompressed_one_chunk_mcap_cut_short_is_salvaged_record_by_record(
    tmp_path: Path, intact: ReplayResult, fraction: float
) -> None:
    bag = mcap_copy(BAGS / BAG, tmp_path / BAG, CompressionType.NONE, chunk_size=1 << 30)
    mcap = bag / f'{BAG}.mcap'
    assert len(chunk_offsets(mcap)) == 1
    os.truncate(mcap, int(mcap.stat().st_size * fraction))
    with pytest.raises(ReplayFault, match='chunk 1') as caught:
        replay(bag)
    assert_prefix(caught.value.result, intact)


def test_a_sqlite3_bag_cut_short_keeps_what_can_be_read(
    tmp_path: Path, intact: ReplayResult, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = copy_bag(BAGS / BAG, tmp_path / BAG, Storage.SQLITE3)
    (db3,) = bag.glob('*.db3')
    whole = salvage_sqlite3(db3)
    assert whole.stop_reason is None and len(whole.messages) > 20
    os.truncate(db3, int(db3.stat().st_size * 0.6))
    cut = salvage_sqlite3(db3)
    assert cut.stop_reason is not None
    assert 0 < len(cut.messages) < len(whole.messages)
    assert cut.messages == whole.messages[: len(cut.messages)]
    with pytest.raises(ReplayFault, match='unreadable') as caught:
        replay(bag)
    assert_prefix(caught.value.result, intact)
    assert 'kept the' in one_line(capsys, bag)


@pytest.mark.parametrize(
    ('content', 'reason'),
    [
        (b'\xff\xfe\x00garbage', 'not UTF-8'),
        (b'rosbag2_bagfile_information: [1, 2', 'not YAML'),
        (b'[' * 5000, 'not YAML'),
        (b'just: a mapping', 'no rosbag2_bagfile_information'),
    ],
    ids=['binary', 'unclosed', 'deep', 'other'],
)
def test_garbled_metadata_is_one_line_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes, reason: str
) -> None:
    bag = tmp_path / BAG
    shutil.copytree(BAGS / BAG, bag)
    (bag / 'metadata.yaml').write_bytes(content)
    with pytest.raises(BagError, match=reason):
        replay(bag)
    line = one_line(capsys, bag)
    assert 'metadata.yaml' in line and f'{BAG}.mcap' in line
