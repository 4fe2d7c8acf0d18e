"""Helpers of the bag tests: the committed bags, copying a bag, and the core's own answer.

:func:`expected_scorings` recomputes what the utility server must output for a bag without
its engine or converters: graphs come from the g2o dataset the bag was made from (a prefix of
it, as the SLAM run grew), candidates from the recorded markers' points, and scoring from
:meth:`graph_opt.ros.settings.ServerSettings.score` (the core's
:func:`~graph_opt.core.scoring.candidates.score_candidates` with the server's settings) directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader

from graph_opt.core.graph.io import read_g2o
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.replay.bag_writer import BagRecorder, Storage
from graph_opt.ros.message_definitions import jazzy_typestore
from graph_opt.ros.settings import ServerSettings

REPO = Path(__file__).resolve().parents[2]
BAGS = REPO / 'bags'
DATA = REPO / 'graph_opt' / 'data'
BAG_NAMES = sorted(p.name for p in BAGS.iterdir() if (p / 'metadata.yaml').exists())
#: The dataset each committed bag was made from, and how its graph messages encode it.
SOURCES = {
    'mitb_growth': ('MITb', 'tables'),
    'garage_growth': ('garage', 'tables'),
    'mitb_slam_toolbox_markers': ('MITb', 'markers'),
    'csail_rtabmap_map_graph': ('CSAIL', 'tables'),
    'm3500_slam_toolbox_pose_graph': ('M3500', 'tables'),
    'smallgrid3d_explorb_slam': ('smallGrid3D', 'explorb_slam'),
}
#: The server parameters a bag is replayed with (default: none, the server's defaults).
PARAMS = {'smallgrid3d_explorb_slam': REPO / 'config' / 'explorb_slam.yaml'}


@dataclass(frozen=True)
class RecordedMessage:
    topic: str
    msgtype: str
    timestamp_ns: int
    rawdata: bytes


def recorded_messages(bag: Path) -> list[RecordedMessage]:
    """Every message of a bag, in order, read with rosbags' AnyReader."""
    with AnyReader([bag]) as reader:
        return [
            RecordedMessage(c.topic, c.msgtype, t, bytes(raw)) for c, t, raw in reader.messages()
        ]


def copy_bag(source: Path, target: Path, storage: Storage = Storage.MCAP) -> Path:
    """Copy every message of ``source`` (bytes unchanged) into a new bag of ``storage``."""
    with AnyReader([source]) as reader, BagRecorder(target, jazzy_typestore(), storage) as bag:
        for connection in reader.connections:
            bag.add_topic(connection.topic, connection.msgtype, latched=True)
        for connection, timestamp, raw in reader.messages():
            bag.write_raw(connection.topic, timestamp, bytes(raw))
    return target


def _vertex_count(msg: Any, msgtype: str) -> int:
    if msgtype == 'std_msgs/msg/Float64MultiArray':
        dim = msg.layout.dim[0]
        return int(dim.size) if len(msg.layout.dim) == 2 else int(dim.size) // int(dim.stride)
    if msgtype == 'visualization_msgs/msg/MarkerArray':
        return sum(1 for m in msg.markers if m.ns == 'slam_toolbox')
    if msgtype == 'rtabmap_msgs/msg/MapGraph':
        return len(msg.poses_id)
    return len(msg.nodes)


def _marker_graph(graph: PoseGraph, settings: ServerSettings) -> PoseGraph:
    """slam_toolbox markers carry no uncertainty: constant FIMs by edge kind."""
    assert graph.poses is not None
    ids = graph.ids[graph.edges]
    odometry = np.abs(ids[:, 0] - ids[:, 1]) == 1
    information = np.where(
        odometry[:, None, None],
        settings.marker_odometry_information,
        settings.marker_loop_closure_information,
    )
    return PoseGraph.from_arrays(Group.SE2, graph.ids, graph.poses, ids, information)


@dataclass(frozen=True)
class ExpectedScoring:
    timestamp_ns: int
    ids: list[int]
    utilities: np.ndarray


def expected_scorings(bag: Path, settings: ServerSettings) -> list[ExpectedScoring]:
    """The scorings the server must publish for one of the committed bags, from the core.

    A graph update is complete when its last message arrives (the edges of a vertices/edges
    pair); a new graph re-scores the latest candidates and new candidates are scored on the
    latest graph.
    """
    dataset, encoding = SOURCES[bag.name]
    full = read_g2o(DATA / f'{dataset}.g2o')
    graph: PoseGraph | None = None
    paths: list[np.ndarray] | None = None
    ids: list[int] = []
    vertex_count = 0
    out: list[ExpectedScoring] = []
    with AnyReader([bag]) as reader:
        for connection, timestamp, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            if connection.topic == '/candidate_paths':
                ids = [int(m.id) for m in msg.markers]
                paths = [np.array([(p.x, p.y, p.z) for p in m.points]) for m in msg.markers]
            elif connection.topic == '/pose_graph/vertices':
                vertex_count = _vertex_count(msg, connection.msgtype)
                continue
            else:
                if connection.topic != '/pose_graph/edges':
                    vertex_count = _vertex_count(msg, connection.msgtype)
                graph = full.induced_by_first(vertex_count)
                if encoding == 'markers':
                    graph = _marker_graph(graph, settings)
            if graph is None or paths is None:
                continue
            utilities = settings.score(graph, paths)
            out.append(ExpectedScoring(timestamp, ids, utilities))
    return out


def assert_same_utilities(got: np.ndarray, want: np.ndarray, rtol: float) -> None:
    assert got.shape == want.shape
    assert np.array_equal(np.isnan(got), np.isnan(want))
    scale = max(1.0, float(np.nanmax(np.abs(want)))) if want.size else 1.0
    np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol * scale * math.sqrt(want.size))
