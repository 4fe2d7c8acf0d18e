"""Decompression bombs in a file-compressed bag (``NAME.mcap.zstd``) under a memory limit.

rosbag2's file compression stores the whole MCAP file as one zstd stream. Each bomb is built
here, replayed by ``main`` in a child process whose address space is limited
(``resource.setrlimit(RLIMIT_AS)``, so holding the bound's 1 GiB would fail with MemoryError),
and must be refused in one line naming the file and the bound, its resident peak well under
the bound: the stream is decompressed to a mapped temporary file, counted as it comes.
"""

from __future__ import annotations

import io
import json
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import zstandard
from bag_helpers import BAGS

from graph_opt.replay.bag_reader import BagReader
from graph_opt.replay.limits import BagLimitError, ReadLimits
from graph_opt.replay.mcap_salvage import MCAP_MAGIC, salvage_mcap
from graph_opt.replay.replay import replay

BAG = 'mitb_growth'
MiB = 1 << 20
#: The child's address-space limit: a plain replay of the bundled bag peaks at about 460 MB of
#: address space; the old whole-file decompression held 1.1 GB of output.
ADDRESS_SPACE = 800 * MiB
#: The resident peak the refusal must stay under.
RESIDENT_BOUND = 300 * MiB

CHILD = """
import json, resource, sys
resource.setrlimit(resource.RLIMIT_AS, ({limit}, {limit}))
from graph_opt.commands.entry_points import main
code = main(['replay', sys.argv[1]])
status = dict(line.split(':', 1) for line in open('/proc/self/status') if ':' in line)
print(json.dumps({{'code': code, 'peak_kb': int(status['VmHWM'].split()[0])}}))
"""


def file_compressed_bag(target: Path, content: bytes | None, zeros: int = 0) -> Path:
    """A bag directory whose storage is ``file.mcap.zstd``: ``content`` then ``zeros`` zero
    bytes in one zstd stream, with the bundled bag's ``metadata.yaml`` naming it."""
    target.mkdir()
    metadata = (BAGS / BAG / 'metadata.yaml').read_text()
    (target / 'metadata.yaml').write_text(
        metadata.replace(f'{BAG}.mcap', 'file.mcap.zstd').replace(
            "compression_mode: ''", 'compression_mode: file'
        )
    )
    out = io.BytesIO()
    with zstandard.ZstdCompressor().stream_writer(out, closefd=False) as writer:
        writer.write(MCAP_MAGIC if content is None else content)
        for start in range(0, zeros, 64 * MiB):
            writer.write(bytes(min(64 * MiB, zeros - start)))
    (target / 'file.mcap.zstd').write_bytes(out.getvalue())
    return target


def record(opcode: int, body: bytes) -> bytes:
    return bytes([opcode]) + struct.pack('<Q', len(body)) + body


def text(value: str) -> bytes:
    return struct.pack('<I', len(value)) + value.encode()


def replay_limited(bag: Path, limit: int = ADDRESS_SPACE) -> tuple[dict[str, int], list[str]]:
    """``replay BAG`` in a child under ``limit`` of address space: its exit code, resident peak
    (kB) and stderr lines."""
    child = subprocess.run(
        [sys.executable, '-c', CHILD.format(limit=limit), str(bag)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert child.returncode == 0, child.stderr[-2000:]
    return json.loads(child.stdout.strip().splitlines()[-1]), child.stderr.strip().splitlines()


def test_a_bomb_over_the_bound_is_refused_without_holding_it(tmp_path: Path) -> None:
    # 1.25 GiB of zeros after the magic, 41 KB of zstd; the default bound is 1 GiB
    bag = file_compressed_bag(tmp_path / 'bomb', None, zeros=1280 * MiB)
    assert (bag / 'file.mcap.zstd').stat().st_size < 100_000
    got, err = replay_limited(bag)
    assert got['code'] == 2
    assert len(err) == 1, err
    assert f'{bag}/file.mcap.zstd: decompresses to more than max_total_bytes 1073741824' in err[0]
    assert got['peak_kb'] * 1024 < RESIDENT_BOUND


def test_a_bomb_inside_the_bound_is_read_from_the_mapping(tmp_path: Path) -> None:
    # 100 MiB of zeros after the magic: within max_total_bytes, read as 9-byte empty records
    # (opcode 0) from the mapped file until max_records, never all resident
    bag = file_compressed_bag(tmp_path / 'inside', None, zeros=100 * MiB)
    got, err = replay_limited(bag)
    assert got['code'] == 2
    assert len(err) == 1, err
    assert 'file.mcap.zstd: byte 18000008: more than max_records 2000000' in err[0]
    assert got['peak_kb'] * 1024 < RESIDENT_BOUND


def test_a_mapping_the_address_space_refuses_is_one_line(tmp_path: Path) -> None:
    # within max_total_bytes, but its mapping does not fit in what the limit leaves
    bag = file_compressed_bag(tmp_path / 'unmapped', None, zeros=600 * MiB)
    got, err = replay_limited(bag, ADDRESS_SPACE)
    assert got['code'] == 2
    assert len(err) == 1, err
    assert 'file.mcap.zstd: decompressing it (629145608 bytes so far) into a temporary' in err[0]
    assert 'Cannot allocate memory; refused' in err[0]


def test_a_record_of_the_decompressed_file_keeps_to_max_chunk_bytes(tmp_path: Path) -> None:
    header = record(0x01, text('ros2') + text('bomb'))
    message = record(0x05, struct.pack('<HIQQ', 1, 0, 1, 1) + bytes(2 * MiB))
    bag = file_compressed_bag(tmp_path / 'record', MCAP_MAGIC + header + message)
    limits = ReadLimits(max_chunk_bytes=MiB, max_total_bytes=4 * MiB)
    at = len(MCAP_MAGIC) + len(header)
    want = (
        f'file.mcap.zstd: the record at byte {at} of the decompressed file: {2 * MiB + 22} '
        f'bytes, more than max_chunk_bytes {MiB}; refused'
    )
    with pytest.raises(BagLimitError, match=want):
        BagReader(bag, limits=limits).open()
    # the same record inside the bound is read (and the file, cut there, stops after it)
    got = salvage_mcap(bag / 'file.mcap.zstd', limits=ReadLimits(4 * MiB, 8 * MiB))
    assert len(got.messages) == 1 and len(got.messages[0][2]) == 2 * MiB


def test_an_uncompressed_chunk_storing_more_than_it_records_is_not_copied(
    tmp_path: Path,
) -> None:
    stored = bytes(8 * MiB)
    chunk = struct.pack('<QQQI', 0, 0, 10, 0) + text('') + struct.pack('<Q', len(stored))
    path = tmp_path / 'long.mcap'
    path.write_bytes(MCAP_MAGIC + record(0x06, chunk + stored) + MCAP_MAGIC)
    got = salvage_mcap(path)
    assert got.stop_reason == (
        f'unreadable: chunk 1 at byte 8: {8 * MiB} bytes stored uncompressed, 10 recorded'
    )


def test_a_file_compressed_in_two_frames_replays_whole(tmp_path: Path) -> None:
    (mcap,) = (BAGS / BAG).glob('*.mcap')
    data = mcap.read_bytes()
    half = len(data) // 2
    compressor = zstandard.ZstdCompressor()
    bag = file_compressed_bag(tmp_path / 'frames', b'')
    (bag / 'file.mcap.zstd').write_bytes(
        compressor.compress(data[:half]) + compressor.compress(data[half:])
    )
    metadata = bag / 'metadata.yaml'
    metadata.write_text(
        metadata.read_text().replace("compression_format: ''", 'compression_format: zstd')
    )
    assert len(salvage_mcap(bag / 'file.mcap.zstd').messages) == len(salvage_mcap(mcap).messages)
    got, want = replay(bag), replay(BAGS / BAG)
    assert got.messages_read == want.messages_read > 0
    assert got.status_counts == want.status_counts
    assert len(got.outputs) == len(want.outputs) > 0
    for a, b in zip(got.outputs, want.outputs, strict=True):
        assert a.scored.ids.tolist() == b.scored.ids.tolist()
        np.testing.assert_allclose(a.scored.utilities, b.scored.utilities, rtol=1e-12)
