"""Offline replay of every committed bag, against the core run directly on the same data."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from bag_helpers import (
    BAG_NAMES,
    BAGS,
    PARAMS,
    REPO,
    assert_same_utilities,
    copy_bag,
    expected_scorings,
    recorded_messages,
)
from rosbags.highlevel import AnyReader

from graph_opt.commands.entry_points import main
from graph_opt.replay.bag_writer import Storage
from graph_opt.replay.replay import replay
from graph_opt.ros import conversions
from graph_opt.ros.settings import settings_from_yaml

#: Graphs decoded from quaternions or inverted covariances differ from the g2o's in the last bits.
RTOL = 1e-9

_NO_ROS_SCRIPT = """
import json, sys
from graph_opt.commands.entry_points import main
jobs = json.loads(sys.argv[1])
codes = [main(['replay', b, '--out', o, '--no-progress', *p]) for b, o, p in jobs]
assert 'rclpy' not in sys.modules, 'replay imported rclpy'
ros = [m for m in sys.modules if m.split('.')[0].endswith('_msgs')]
assert not ros, f'replay imported ROS messages: {ros}'
sys.exit(max(codes))
"""


@pytest.fixture(scope='module')
def csv_outputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Every bag replayed by the CLI to CSV, in one subprocess that never imports ROS."""
    out = tmp_path_factory.mktemp('replay_csv')
    jobs = {name: out / f'{name}.csv' for name in BAG_NAMES}
    done = subprocess.run(
        [
            sys.executable,
            '-c',
            _NO_ROS_SCRIPT,
            json.dumps([[str(BAGS / n), str(p), params_option(n)] for n, p in jobs.items()]),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )
    assert done.returncode == 0, done.stderr
    return jobs


def params_option(bag_name: str) -> list[str]:
    return ['--params', str(PARAMS[bag_name])] if bag_name in PARAMS else []


def read_csv(path: Path) -> list[tuple[int, list[int], np.ndarray]]:
    """``(timestamp, candidate ids, utilities)`` per scoring."""
    from graph_opt.replay.replay import CSV_COLUMNS

    scorings: dict[int, tuple[list[int], list[list[float]]]] = {}
    with path.open(newline='') as stream:
        reader = csv.DictReader(stream)
        assert reader.fieldnames is not None
        assert tuple(reader.fieldnames[: len(CSV_COLUMNS)]) == CSV_COLUMNS
        criteria = reader.fieldnames[len(CSV_COLUMNS) :]
        for row in reader:
            ids, values = scorings.setdefault(int(row['timestamp_ns']), ([], []))
            ids.append(int(row['candidate']))
            values.append([float(row[c]) for c in criteria])
    return [(t, ids, np.array(values)) for t, (ids, values) in scorings.items()]


@pytest.mark.parametrize('bag_name', BAG_NAMES)
def test_every_committed_bag_replays_to_the_core_utilities(
    bag_name: str, csv_outputs: dict[str, Path]
) -> None:
    default_settings = settings_from_yaml(PARAMS.get(bag_name))
    got = read_csv(csv_outputs[bag_name])
    want = expected_scorings(BAGS / bag_name, default_settings)
    assert len(want) >= 8
    assert [t for t, _, _ in got] == [w.timestamp_ns for w in want]
    for (_, ids, utilities), expected in zip(got, want, strict=True):
        assert ids == expected.ids
        assert_same_utilities(utilities, expected.utilities, RTOL)


def test_replay_result_matches_the_csv(csv_outputs: dict[str, Path]) -> None:
    result = replay(BAGS / 'mitb_growth')
    rows = read_csv(csv_outputs['mitb_growth'])
    assert len(result.outputs) == len(rows)
    for output, (timestamp, ids, utilities) in zip(result.outputs, rows, strict=True):
        assert output.timestamp_ns == timestamp
        assert output.scored.ids.tolist() == ids
        np.testing.assert_array_equal(output.scored.utilities, utilities)
    assert result.warnings == []


def test_sqlite3_storage_replays_like_mcap(tmp_path: Path) -> None:
    sqlite_bag = copy_bag(BAGS / 'mitb_growth', tmp_path / 'mitb_sqlite', Storage.SQLITE3)
    assert list(sqlite_bag.glob('*.db3'))
    mcap = replay(BAGS / 'mitb_growth')
    sqlite = replay(sqlite_bag)
    assert sqlite.contents.storage == 'sqlite3'
    assert len(sqlite.outputs) == len(mcap.outputs)
    for a, b in zip(sqlite.outputs, mcap.outputs, strict=True):
        assert a.timestamp_ns == b.timestamp_ns
        np.testing.assert_array_equal(a.scored.utilities, b.scored.utilities)


def test_a_single_mcap_file_and_parameters_file(tmp_path: Path) -> None:
    params = tmp_path / 'params.yaml'
    params.write_text(
        "/**:\n  ros__parameters:\n    criteria: ['D', 'T']\n    utility: absolute\n"
    )
    result = replay(BAGS / 'mitb_growth' / 'mitb_growth.mcap', params)
    settings = settings_from_yaml(params)
    assert [c.value for c in result.settings.criteria] == ['D', 'T']
    want = expected_scorings(BAGS / 'mitb_growth', settings)
    assert len(result.outputs) == len(want)
    for output, expected in zip(result.outputs, want, strict=True):
        assert output.scored.utilities.shape[1] == 2
        assert_same_utilities(output.scored.utilities, expected.utilities, RTOL)


def test_output_bag_has_the_node_topics_and_reads_back(tmp_path: Path) -> None:
    result = replay(BAGS / 'garage_growth', out=tmp_path / 'garage_out.mcap')
    bag = tmp_path / 'garage_out'
    assert (bag / 'metadata.yaml').exists() and (bag / 'garage_out.mcap').exists()
    with AnyReader([bag]) as reader:
        types = {name: info.msgtype for name, info in reader.topics.items()}
        assert types == {
            '/candidate_utilities': 'std_msgs/msg/Float64MultiArray',
            '/candidate_utilities/markers': 'visualization_msgs/msg/MarkerArray',
            '/best_path': 'nav_msgs/msg/Path',
        }
        utilities = [
            reader.deserialize(raw, c.msgtype)
            for c, _, raw in reader.messages()
            if c.topic == '/candidate_utilities'
        ]
    assert len(utilities) == len(result.outputs)
    for msg, output in zip(utilities, result.outputs, strict=True):
        table = conversions.utilities_from_multiarray(msg)
        assert table.ids.tolist() == output.scored.ids.tolist()
        assert table.stamp == output.scored.batch.stamp
        np.testing.assert_array_equal(table.utilities, output.scored.utilities)


def test_the_command_names_the_bag_directory_it_wrote(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--out OUT.mcap`` writes the bag directory ``OUT/``: the closing line names it."""
    out = tmp_path / 'garage_out.mcap'
    assert main(['replay', str(BAGS / 'garage_growth'), '--out', str(out), '--no-progress']) == 0
    last = capsys.readouterr().err.strip().splitlines()[-1]
    bag = tmp_path / 'garage_out'
    assert last.startswith('wrote ') and last.endswith(f' scorings to the bag {bag}/'), last
    assert (bag / 'garage_out.mcap').exists() and not out.exists()


@pytest.mark.parametrize('option', [['--rate', '2'], ['--wait-for-subscribers', '3']])
def test_playback_options_without_publish_are_refused(
    capsys: pytest.CaptureFixture[str], option: list[str]
) -> None:
    """``--rate`` or ``--wait-for-subscribers`` offline would do nothing: one line, exit 2."""
    assert main(['replay', str(BAGS / 'garage_growth'), *option, '--no-progress']) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [
        'graph_opt replay: error: --rate and --wait-for-subscribers apply to --publish only'
    ], err


def test_summary_table_and_plots(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = BAGS / 'mitb_slam_toolbox_markers'
    assert main(['replay', str(bag), '--plot', str(tmp_path), '--no-progress']) == 0
    lines = capsys.readouterr().out.splitlines()
    result = replay(bag)
    assert lines[0].startswith(f'{bag}: {result.messages_read} input messages')
    assert len(lines) == 2 + len(result.outputs)
    assert (tmp_path / 'mitb_slam_toolbox_markers_utility_D.png').stat().st_size > 10_000


def test_topic_remap(tmp_path: Path) -> None:
    renamed = tmp_path / 'renamed'
    messages = recorded_messages(BAGS / 'mitb_growth')
    from graph_opt.replay.bag_writer import BagRecorder

    with BagRecorder(renamed) as bag:
        for m in messages:
            topic = m.topic.replace('/pose_graph/', '/robot1/graph_')
            bag.add_topic(topic, m.msgtype)
            bag.write_raw(topic, m.timestamp_ns, m.rawdata)
    remap = {
        'robot1/graph_vertices': 'pose_graph/vertices',
        'robot1/graph_edges': 'pose_graph/edges',
    }
    got = replay(renamed, topic_remap=remap)
    want = replay(BAGS / 'mitb_growth')
    assert [o.timestamp_ns for o in got.outputs] == [o.timestamp_ns for o in want.outputs]
    assert (
        main(
            [
                'replay',
                str(renamed),
                '--no-progress',
                '--topic-remap',
                '/robot1/graph_vertices:=pose_graph/vertices',
                'robot1/graph_edges:=/pose_graph/edges',
            ]
        )
        == 0
    )
