"""A bag whose bytes come from rclpy's serializer replays like one written by rosbags."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from graph_opt.core.graph.io import read_g2o
from graph_opt.replay.bag_writer import BagRecorder, Storage
from graph_opt.replay.replay import replay
from graph_opt.ros import conversions
from graph_opt.ros.settings import settings_from_yaml

pytest.importorskip('rclpy')

pytestmark = pytest.mark.ros
DATA = Path(conversions.__file__).parents[2] / 'data'


@pytest.mark.parametrize('storage', list(Storage), ids=[s.value for s in Storage])
def test_rclpy_serialized_messages_replay_to_the_core(tmp_path: Path, storage: Storage) -> None:
    from rclpy.serialization import serialize_message

    types = conversions.ros_output_types()
    full = read_g2o(DATA / 'MITb.g2o')
    settings = settings_from_yaml(None)
    bag = tmp_path / 'from_rclpy'
    expected = []
    with BagRecorder(bag, storage=storage) as writer:
        writer.add_topic('/pose_graph/vertices', 'std_msgs/msg/Float64MultiArray', latched=True)
        writer.add_topic('/pose_graph/edges', 'std_msgs/msg/Float64MultiArray', latched=True)
        writer.add_topic('/candidate_paths', 'visualization_msgs/msg/MarkerArray')
        for step, count in enumerate((100, 300, 808)):
            graph = full.induced_by_first(count)
            assert graph.poses is not None
            vertices, edges = conversions.graph_messages(types, graph)
            here = graph.poses[-1, :2]
            paths = [np.array([here, here + [5.0, 0.0]]), graph.poses[-1:-7:-1, :2]]
            markers = conversions.candidates_message(types, paths, [7, 8])
            t = (step + 1) * 10**9
            writer.write_raw('/pose_graph/vertices', t, serialize_message(vertices))
            writer.write_raw('/pose_graph/edges', t + 1000, serialize_message(edges))
            writer.write_raw('/candidate_paths', t + 2000, serialize_message(markers))
            utilities = settings.score(graph, paths)
            expected.append(utilities)
    result = replay(bag)
    # After the first update: the graph arrives before its candidates (one scoring); later
    # updates re-score the old candidates on the new graph first.
    assert len(result.outputs) == 5
    for output, want in zip(result.outputs[::2], expected, strict=True):
        assert output.scored.ids.tolist() == [7, 8]
        np.testing.assert_allclose(output.scored.utilities, want, rtol=1e-12)
