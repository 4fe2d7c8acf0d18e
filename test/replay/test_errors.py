"""Bags that cannot be replayed: BagError with one clear line, CLI exit code 2."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import command_line
import numpy as np
import pytest
from bag_helpers import BAGS, recorded_messages

from graph_opt.core.base.errors import BagError
from graph_opt.replay.bag_writer import BagRecorder
from graph_opt.replay.replay import ReplayFault, replay
from graph_opt.ros.message_definitions import jazzy_typestore

#: Two MCAP chunks (a chunk closes at 1 MiB uncompressed): a cut keeps the first.
MULTI_CHUNK = 'm3500_slam_toolbox_pose_graph'


def one_error_line(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    return command_line.one_error_line(capsys, argv, 'graph_opt replay: error: ')


def copy_of(name: str, tmp_path: Path) -> Path:
    target = tmp_path / name
    shutil.copytree(BAGS / name, target)
    return target


def test_missing_candidate_topic(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / 'graph_only'
    with BagRecorder(bag) as writer:
        for m in recorded_messages(BAGS / 'mitb_growth'):
            if m.topic.startswith('/pose_graph/'):
                writer.add_topic(m.topic, m.msgtype)
                writer.write_raw(m.topic, m.timestamp_ns, m.rawdata)
    with pytest.raises(BagError, match='missing topic: no candidate topic'):
        replay(bag)
    line = one_error_line(capsys, ['replay', str(bag), '--no-progress'])
    assert '/pose_graph/edges' in line and '--topic-remap' in line


def test_remap_of_a_topic_not_in_the_bag(capsys: pytest.CaptureFixture[str]) -> None:
    line = one_error_line(
        capsys,
        ['replay', str(BAGS / 'mitb_growth'), '--topic-remap', '/nope:=candidate_paths'],
    )
    assert "remapped topic 'nope' is not in the bag" in line


def test_unknown_message_type(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / 'strings'
    typestore = jazzy_typestore()
    text = typestore.types['std_msgs/msg/String']
    with BagRecorder(bag, typestore) as writer:
        for m in recorded_messages(BAGS / 'mitb_growth'):
            if m.topic.startswith('/pose_graph/'):
                writer.add_topic(m.topic, m.msgtype)
                writer.write_raw(m.topic, m.timestamp_ns, m.rawdata)
        writer.add_topic('/candidate_paths', 'std_msgs/msg/String')
        writer.write('/candidate_paths', 1, text(data='not markers'))
    line = one_error_line(capsys, ['replay', str(bag), '--no-progress'])
    assert "unknown message type 'std_msgs/msg/String' for candidate_paths" in line


def test_truncated_bag_keeps_what_was_read(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    full = replay(BAGS / MULTI_CHUNK)
    bag = copy_of(MULTI_CHUNK, tmp_path)
    mcap = bag / f'{MULTI_CHUNK}.mcap'
    os.truncate(mcap, int(mcap.stat().st_size * 0.7))
    with pytest.raises(ReplayFault) as caught:
        replay(bag, out=tmp_path / 'partial.csv')
    partial = caught.value.result
    assert 0 < len(partial.outputs) < len(full.outputs)
    for got, want in zip(partial.outputs, full.outputs, strict=False):
        assert got.timestamp_ns == want.timestamp_ns
        np.testing.assert_array_equal(got.scored.utilities, want.scored.utilities)
    rows = (tmp_path / 'partial.csv').read_text().splitlines()
    assert len(rows) == 1 + sum(len(o.scored.ids) for o in partial.outputs)
    message = str(caught.value)
    assert 'truncated' in message and f'kept the {len(partial.outputs)} outputs' in message
    line = one_error_line(capsys, ['replay', str(bag), '--no-progress'])
    assert f'after {partial.messages_read} input messages' in line


def test_corrupt_chunk(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = copy_of(MULTI_CHUNK, tmp_path)
    mcap = bag / f'{MULTI_CHUNK}.mcap'
    data = bytearray(mcap.read_bytes())
    middle = len(data) // 3
    data[middle : middle + 64] = bytes(64)
    mcap.write_bytes(bytes(data))
    with pytest.raises(BagError, match='corrupt or truncated'):
        replay(bag)
    one_error_line(capsys, ['replay', str(bag), '--no-progress'])


@pytest.mark.parametrize(
    ('setup', 'match'),
    [
        (lambda p: p, 'no such bag'),
        (lambda p: (p.mkdir(), p)[1], 'cannot open the bag'),
        (lambda p: (p.write_bytes(b'not a bag'), p)[1], 'cannot open the bag'),
    ],
    ids=['missing', 'empty-directory', 'not-a-bag'],
)
def test_not_a_bag(tmp_path: Path, setup: object, match: str) -> None:
    path = setup(tmp_path / 'x.mcap')  # type: ignore[operator]
    with pytest.raises(BagError, match=match):
        replay(path)


def test_bad_output_and_parameters(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = str(BAGS / 'mitb_growth')
    assert 'unknown output format' in one_error_line(
        capsys, ['replay', bag, '--out', str(tmp_path / 'x.txt')]
    )
    params = tmp_path / 'p.yaml'
    params.write_text('/**:\n  ros__parameters:\n    criteria: [X]\n')
    assert "criteria: unknown criterion 'X'" in one_error_line(
        capsys, ['replay', bag, '--params', str(params)]
    )
    params.write_text('/**:\n  ros__parameters:\n    no_such_parameter: 1\n')
    assert 'unknown parameters: no_such_parameter' in one_error_line(
        capsys, ['replay', bag, '--params', str(params)]
    )


def test_the_replay_executable_exits_2(tmp_path: Path) -> None:
    done = subprocess.run(
        [str(Path(sys.executable).parent / 'replay'), str(tmp_path / 'none')],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2
    assert done.stderr.strip() == f'graph_opt replay: error: {tmp_path / "none"}: no such bag'
