#!/usr/bin/env python3
"""Write the demo recordings of bags/ from the bundled datasets (deterministic).

Each bag is a rosbag2 (version 9, MCAP) recording of a SLAM run growing its pose graph, as a
SLAM node would publish it, with batches of candidate paths from the robot's latest vertex on
``candidate_paths`` (one LINE_STRIP marker per candidate). Stamps start at
:data:`START_NS` and are fixed, candidates come from seeded generators: running the script
twice gives the same messages, which ``test/replay/test_bags.py`` checks against the
committed bags.

Usage: ``.venv/bin/python scripts/make_bags.py [OUT_DIR]`` (default: ``bags/``; existing bags
of the same name are replaced).
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from graph_opt.core.graph.io import read_g2o
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.replay.bag_writer import BagRecorder
from graph_opt.ros import conversions
from graph_opt.ros.engine import INPUTS, InputKind
from graph_opt.ros.message_definitions import jazzy_typestore
from graph_opt.ros.parameters import GraphLayout

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / 'graph_opt' / 'data'
#: 2026-01-01T00:00:00Z, the first graph update of every bag.
START_NS = 1_767_225_600 * 10**9
#: Seconds between graph updates; candidates follow an update by half of it.
UPDATE_PERIOD_S = 1.0
#: The edges message follows the vertices message of the same update by this.
EDGES_DELAY_S = 0.05
FRAME_ID = 'map'


@dataclass(frozen=True)
class Recording:
    """One bag: a dataset, how much of it, how often the graph is published, its encoding."""

    name: str
    dataset: str
    vertices: int | None
    every: int
    kind: InputKind
    candidates_every: int = 2
    seed: int = 0
    description: str = ''
    #: For ``pose_graph/*``: the labelled tables, or ExplORB-SLAM's arrays (published with
    #: ROS's default QoS, volatile, as that node does).
    layout: GraphLayout = GraphLayout.LABELLED


RECORDINGS = (
    Recording(
        name='mitb_growth',
        dataset='MITb',
        vertices=None,
        every=50,
        kind=InputKind.VERTICES,
        seed=1,
        description='MITb (SE2) on pose_graph/vertices + pose_graph/edges',
    ),
    Recording(
        name='garage_growth',
        dataset='garage',
        vertices=None,
        every=250,
        kind=InputKind.VERTICES,
        candidates_every=1,
        seed=2,
        description='garage (SE3) on pose_graph/vertices + pose_graph/edges',
    ),
    Recording(
        name='mitb_slam_toolbox_markers',
        dataset='MITb',
        vertices=None,
        every=100,
        kind=InputKind.MARKER_GRAPH,
        seed=3,
        description='MITb as slam_toolbox graph_visualization markers',
    ),
    Recording(
        name='csail_rtabmap_map_graph',
        dataset='CSAIL',
        vertices=None,
        every=150,
        kind=InputKind.MAP_GRAPH,
        seed=4,
        description='CSAIL as rtabmap_msgs/MapGraph (3-DoF information in 6x6)',
    ),
    Recording(
        name='m3500_slam_toolbox_pose_graph',
        dataset='M3500',
        vertices=1000,
        every=100,
        kind=InputKind.SLAM_TOOLBOX_GRAPH,
        seed=5,
        description='M3500 (first 1000 vertices) as slam_toolbox/PoseGraph',
    ),
    Recording(
        name='smallgrid3d_explorb_slam',
        dataset='smallGrid3D',
        vertices=None,
        every=25,
        kind=InputKind.VERTICES,
        candidates_every=1,
        seed=6,
        description="smallGrid3D (SE3) in ExplORB-SLAM's vertex_list/edge_list layout",
        layout=GraphLayout.EXPLORB_SLAM,
    ),
)


def _stamp(ns: int, typestore: Any) -> Any:
    return typestore.types['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9)


def _header(ns: int, typestore: Any) -> Any:
    return typestore.types['std_msgs/msg/Header'](stamp=_stamp(ns, typestore), frame_id=FRAME_ID)


def _yaw_and_position(graph: PoseGraph) -> tuple[np.ndarray, np.ndarray]:
    """``(n,)`` yaw and ``(n, 3)`` positions of the vertices."""
    assert graph.poses is not None
    if graph.group is Group.SE2:
        return graph.poses[:, 2], np.column_stack([graph.poses[:, :2], np.zeros(graph.node_count)])
    qx, qy, qz, qw = graph.poses[:, 3:7].T
    yaw = np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    return yaw, graph.poses[:, :3]


def candidate_paths(graph: PoseGraph, rng: np.random.Generator) -> list[np.ndarray]:
    """Four candidates from the latest vertex: back along the trajectory, ahead, two walks.

    The first returns over the last vertices (it closes loops), the second goes 8 m straight
    along the robot's heading, the last two are random walks of 4 steps of about 2 m.
    """
    yaw, position = _yaw_and_position(graph)
    here = position[-1]
    back = position[-1:-9:-1]
    ahead = np.array([here, here + 8.0 * np.array([math.cos(yaw[-1]), math.sin(yaw[-1]), 0.0])])
    walks = []
    for _ in range(2):
        steps = np.column_stack([rng.normal(0.0, 2.0, (4, 2)), np.zeros(4)])
        walks.append(np.vstack([here, here + np.cumsum(steps, axis=0)]))
    return [back, ahead, *walks]


def _marker_graph(graph: PoseGraph, ns: int, typestore: Any) -> Any:
    """slam_toolbox's graph_visualization: DELETEALL, a SPHERE per vertex, one LINE_LIST."""
    types = conversions.rosbags_output_types(typestore)
    _, position = _yaw_and_position(graph)
    clear = types.marker()
    clear.action = conversions.DELETEALL
    markers = [clear]
    for vertex_id, xyz in zip(graph.ids, position, strict=True):
        sphere = types.marker()
        sphere.header = _header(ns, typestore)
        sphere.ns = conversions.SLAM_TOOLBOX_VERTEX_NS
        sphere.id = int(vertex_id)
        sphere.type = conversions.SPHERE
        sphere.pose.position.x, sphere.pose.position.y = float(xyz[0]), float(xyz[1])
        sphere.pose.orientation.w = 1.0
        sphere.scale.x = sphere.scale.y = sphere.scale.z = 0.1
        sphere.color.b = sphere.color.a = 1.0
        markers.append(sphere)
    edges = types.marker()
    edges.header = _header(ns, typestore)
    edges.ns = conversions.SLAM_TOOLBOX_EDGE_NS
    edges.type = conversions.LINE_LIST
    edges.pose.orientation.w = 1.0
    edges.scale.x = 0.05
    edges.color.r = edges.color.a = 1.0
    point = typestore.types['geometry_msgs/msg/Point']
    edges.points = [
        point(x=float(position[k, 0]), y=float(position[k, 1]), z=0.0)
        for k in graph.edges.reshape(-1)
    ]
    markers.append(edges)
    array = types.marker_array()
    array.markers = markers
    return array


def _pose(typestore: Any, xyz: np.ndarray, yaw: float) -> Any:
    t = typestore.types
    return t['geometry_msgs/msg/Pose'](
        position=t['geometry_msgs/msg/Point'](x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
        orientation=t['geometry_msgs/msg/Quaternion'](
            x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
        ),
    )


def _relative_se2(graph: PoseGraph) -> np.ndarray:
    """``(m, 3)`` the pose of each edge's ``to`` in the frame of its ``from``."""
    assert graph.poses is not None
    a, b = graph.poses[graph.edges[:, 0]], graph.poses[graph.edges[:, 1]]
    d = b[:, :2] - a[:, :2]
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    theta = np.arctan2(np.sin(b[:, 2] - a[:, 2]), np.cos(b[:, 2] - a[:, 2]))
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], theta])


def _map_graph(graph: PoseGraph, ns: int, typestore: Any) -> Any:
    """rtabmap_msgs/MapGraph in 3-DoF mode: x, y, yaw information inside a 6x6, one prior."""
    t = typestore.types
    yaw, position = _yaw_and_position(graph)
    relative = _relative_se2(graph)
    axes = np.array([0, 1, 5])
    links = []
    for j, (a, b) in enumerate(graph.ids[graph.edges]):
        information = np.diag([1e4, 1e4, 1e4, 1e4, 1e4, 1e4])
        information[axes[:, None], axes[None, :]] = graph.information[j]
        link_type = 0 if b - a == 1 else 1
        transform = t['geometry_msgs/msg/Transform'](
            translation=t['geometry_msgs/msg/Vector3'](
                x=float(relative[j, 0]), y=float(relative[j, 1]), z=0.0
            ),
            rotation=_pose(typestore, np.zeros(3), float(relative[j, 2])).orientation,
        )
        links.append(
            t['rtabmap_msgs/msg/Link'](
                from_id=int(a),
                to_id=int(b),
                type=link_type,
                transform=transform,
                information=information.reshape(-1),
            )
        )
    prior = t['rtabmap_msgs/msg/Link'](
        from_id=int(graph.ids[0]),
        to_id=int(graph.ids[0]),
        type=4,
        transform=links[0].transform,
        information=np.eye(6).reshape(-1) * 1e6,
    )
    identity = t['geometry_msgs/msg/Transform'](
        translation=t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
        rotation=t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0),
    )
    return t['rtabmap_msgs/msg/MapGraph'](
        header=_header(ns, typestore),
        map_to_odom=identity,
        poses_id=graph.ids.astype(np.int32),
        poses=[_pose(typestore, p, float(y)) for p, y in zip(position, yaw, strict=True)],
        links=[prior, *links],
    )


def _slam_toolbox_pose_graph(graph: PoseGraph, ns: int, typestore: Any) -> Any:
    """slam_toolbox/PoseGraph: nodes with poses, edges with 3x3 covariances (inverse FIM)."""
    t = typestore.types
    yaw, position = _yaw_and_position(graph)
    relative = _relative_se2(graph)
    covariance = np.linalg.inv(graph.information)
    nodes = [
        t['slam_toolbox/msg/GraphNode'](node_id=int(i), pose=_pose(typestore, p, float(y)))
        for i, p, y in zip(graph.ids, position, yaw, strict=True)
    ]
    edges = [
        t['slam_toolbox/msg/GraphEdge'](
            source_id=int(a),
            target_id=int(b),
            relative_pose=_pose(typestore, np.append(relative[j, :2], 0.0), relative[j, 2]),
            covariance=covariance[j].reshape(-1),
        )
        for j, (a, b) in enumerate(graph.ids[graph.edges])
    ]
    return t['slam_toolbox/msg/PoseGraph'](header=_header(ns, typestore), nodes=nodes, edges=edges)


def _candidates(graph: PoseGraph, ns: int, rng: np.random.Generator, typestore: Any) -> Any:
    types = conversions.rosbags_output_types(typestore)
    paths = candidate_paths(graph, rng)
    array = conversions.candidates_message(types, paths, list(range(len(paths))), FRAME_ID)
    for marker in array.markers:
        marker.header = _header(ns, typestore)
    return array


def graph_updates(recording: Recording) -> Iterator[tuple[int, PoseGraph]]:
    """``(update index, graph)`` as the SLAM run grows: every ``every`` vertices, and the end."""
    graph = read_g2o(DATA / f'{recording.dataset}.g2o')
    total = graph.node_count if recording.vertices is None else recording.vertices
    counts = list(range(recording.every, total, recording.every)) + [total]
    for index, count in enumerate(counts):
        yield index, graph.induced_by_first(count)


def write_recording(recording: Recording, path: Path) -> int:
    """Write one bag at ``path``; the number of messages written."""
    typestore = jazzy_typestore()
    rng = np.random.default_rng(recording.seed)
    candidates_topic = '/' + INPUTS[InputKind.CANDIDATE_MARKERS].name
    graph_builders: dict[InputKind, Callable[[PoseGraph, int, Any], Any]] = {
        InputKind.MARKER_GRAPH: _marker_graph,
        InputKind.MAP_GRAPH: _map_graph,
        InputKind.SLAM_TOOLBOX_GRAPH: _slam_toolbox_pose_graph,
    }
    count = 0
    with BagRecorder(path, typestore, compress=True) as bag:
        labelled = recording.layout is GraphLayout.LABELLED
        if recording.kind is InputKind.VERTICES:
            for kind in (InputKind.VERTICES, InputKind.EDGES):
                bag.add_topic('/' + INPUTS[kind].name, INPUTS[kind].msgtype, latched=labelled)
        else:
            spec = INPUTS[recording.kind]
            bag.add_topic('/' + spec.name, spec.msgtype)
        bag.add_topic(candidates_topic, INPUTS[InputKind.CANDIDATE_MARKERS].msgtype)
        types = conversions.rosbags_output_types(typestore)
        for index, graph in graph_updates(recording):
            ns = START_NS + int(round(index * UPDATE_PERIOD_S * 1e9))
            if recording.kind is InputKind.VERTICES:
                to_messages = (
                    conversions.graph_messages if labelled else conversions.explorb_graph_messages
                )
                vertices, edges = to_messages(types, graph)
                bag.write('/' + INPUTS[InputKind.VERTICES].name, ns, vertices)
                bag.write('/' + INPUTS[InputKind.EDGES].name, ns + int(EDGES_DELAY_S * 1e9), edges)
                count += 2
            else:
                message = graph_builders[recording.kind](graph, ns, typestore)
                bag.write('/' + INPUTS[recording.kind].name, ns, message)
                count += 1
            if index % recording.candidates_every == 0:
                at = ns + int(round(UPDATE_PERIOD_S * 0.5e9))
                bag.write(candidates_topic, at, _candidates(graph, at, rng, typestore))
                count += 1
    return count


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('out', nargs='?', type=Path, default=REPO / 'bags', help='directory')
    parser.add_argument('--only', nargs='*', default=None, help='names of bags to write')
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for recording in RECORDINGS:
        if args.only is not None and recording.name not in args.only:
            continue
        path = args.out / recording.name
        if path.exists():
            shutil.rmtree(path)
        count = write_recording(recording, path)
        size = sum(f.stat().st_size for f in path.iterdir())
        print(f'{path}: {count} messages, {size / 1e6:.2f} MB', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
