"""The committed bags: small, complete, and what scripts/make_bags.py writes.

Regenerated bags are compared message by message: every non-float field exactly, every
float to 1e-12 (relative): the script's trigonometry and pose chaining round differently in
the last bit on other processors (numpy's SIMD kernels are chosen per CPU), so a byte-equal
check would fail on a machine other than the one that wrote the committed bags.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bag_helpers import BAG_NAMES, BAGS, REPO, recorded_messages
from rosbags.highlevel import AnyReader

from graph_opt.ros.message_definitions import jazzy_typestore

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
        if a.rawdata == b.rawdata:
            continue
        where = f'{bag_name}: {a.topic} at {a.timestamp_ns}'
        fresh_msg = TYPESTORE.deserialize_cdr(a.rawdata, a.msgtype)
        committed_msg = TYPESTORE.deserialize_cdr(b.rawdata, b.msgtype)
        assert_same_message(fresh_msg, committed_msg, where)


TYPESTORE = jazzy_typestore()


def assert_same_message(a: Any, b: Any, where: str) -> None:
    """Equal field by field: floats to 1e-12 relative, everything else exactly."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        assert a.shape == b.shape and a.dtype == b.dtype, where
        if a.dtype.kind == 'f':
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12, err_msg=where)
        else:
            assert np.array_equal(a, b), where
    elif isinstance(a, float):
        assert isinstance(b, float) and abs(a - b) <= 1e-12 * max(1.0, abs(b)), where
    elif isinstance(a, list | tuple):
        assert type(a) is type(b) and len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same_message(x, y, f'{where}[{k}]')
    elif hasattr(a, '__dataclass_fields__'):
        assert type(a).__name__ == type(b).__name__, where
        for name in a.__dataclass_fields__:
            assert_same_message(getattr(a, name), getattr(b, name), f'{where}.{name}')
    else:
        assert a == b, where


def test_message_comparison_tells_a_real_change() -> None:
    """The tolerant comparison still fails on a changed value and on a changed integer."""
    header = TYPESTORE.types['std_msgs/msg/Header']
    stamp = TYPESTORE.types['builtin_interfaces/msg/Time']
    point = TYPESTORE.types['geometry_msgs/msg/Point']
    assert_same_message(point(x=1.0, y=2.0, z=0.0), point(x=1.0 + 1e-15, y=2.0, z=0.0), 'p')
    with pytest.raises(AssertionError):
        assert_same_message(point(x=1.0, y=2.0, z=0.0), point(x=1.0 + 1e-9, y=2.0, z=0.0), 'p')
    with pytest.raises(AssertionError):
        assert_same_message(
            header(stamp=stamp(sec=1, nanosec=0), frame_id='map'),
            header(stamp=stamp(sec=2, nanosec=0), frame_id='map'),
            'h',
        )


def test_docstring_examples_of_the_replay_modules() -> None:
    import doctest

    from graph_opt.replay import bag_reader, bag_writer, mcap_salvage, replay

    for module in (bag_reader, bag_writer, mcap_salvage, replay):
        assert doctest.testmod(module).failed == 0, module.__name__
