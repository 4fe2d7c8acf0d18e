"""The committed bags: small, complete, and exactly what scripts/make_bags.py writes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from bag_helpers import BAG_NAMES, BAGS, REPO, recorded_messages
from rosbags.highlevel import AnyReader

MAX_BYTES = 5 * 1024 * 1024


@pytest.fixture(scope='module')
def regenerated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp('bags')
    done = subprocess.run(
        [sys.executable, str(REPO / 'scripts' / 'make_bags.py'), str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    return out


def test_the_six_recordings_are_committed() -> None:
    assert BAG_NAMES == [
        'csail_rtabmap_map_graph',
        'garage_growth',
        'm3500_slam_toolbox_pose_graph',
        'mitb_growth',
        'mitb_slam_toolbox_markers',
        'smallgrid3d_explorb_slam',
    ]
    assert (BAGS / 'README.md').exists()


@pytest.mark.parametrize('bag_name', BAG_NAMES)
def test_bag_is_small_mcap_with_metadata(bag_name: str) -> None:
    bag = BAGS / bag_name
    assert {p.name for p in bag.iterdir()} == {f'{bag_name}.mcap', 'metadata.yaml'}
    assert sum(p.stat().st_size for p in bag.iterdir()) < MAX_BYTES
    assert 'storage_identifier: mcap' in (bag / 'metadata.yaml').read_text()


def test_custom_types_carry_their_schema() -> None:
    for name, msgtype in [
        ('csail_rtabmap_map_graph', 'rtabmap_msgs/msg/MapGraph'),
        ('m3500_slam_toolbox_pose_graph', 'slam_toolbox/msg/PoseGraph'),
    ]:
        with AnyReader([BAGS / name]) as reader:
            (connection,) = [c for c in reader.connections if c.msgtype == msgtype]
            assert 'float64' in connection.msgdef.data
            assert msgtype in reader.typestore.types


@pytest.mark.parametrize('bag_name', BAG_NAMES)
def test_regenerated_bag_equals_the_committed_one(bag_name: str, regenerated: Path) -> None:
    committed = recorded_messages(BAGS / bag_name)
    fresh = recorded_messages(regenerated / bag_name)
    assert len(fresh) == len(committed) > 10
    for a, b in zip(fresh, committed, strict=True):
        assert (a.topic, a.msgtype, a.timestamp_ns) == (b.topic, b.msgtype, b.timestamp_ns)
        assert a.rawdata == b.rawdata, f'{bag_name}: {a.topic} at {a.timestamp_ns} differs'


def test_docstring_examples_of_the_replay_modules() -> None:
    import doctest

    from graph_opt.replay import bag_io, mcap_salvage, replay

    for module in (bag_io, mcap_salvage, replay):
        assert doctest.testmod(module).failed == 0, module.__name__
