"""Converters on rosbags' Jazzy message classes (no rclpy), and outputs on the ROS classes."""

from __future__ import annotations

import array
import math
import subprocess
import sys
import time
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from graph_opt.core.base.errors import FrameMismatchError, LimitError, MessageError
from graph_opt.core.base.kiefer import Criterion
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.core.information.fim import CONSTANT_INFORMATION_SE2
from graph_opt.ros import conversions as cv
from graph_opt.ros.conversions import Limits, RtabmapProjection
from graph_opt.ros.message_definitions import jazzy_typestore

DATA = cv.__file__.rsplit('/ros/', 1)[0] + '/data/'

# The optional packages' types (rtabmap_msgs, slam_toolbox), registered from graph_opt's copy.
TS = jazzy_typestore()
T = TS.types
PAPER = np.array(CONSTANT_INFORMATION_SE2)


# ----------------------------------------------------------------------------- rosbags builders


def roundtrip(msg: Any) -> Any:
    """The message as a bag would return it: CDR-serialized and decoded again."""
    return TS.deserialize_cdr(TS.serialize_cdr(msg, msg.__msgtype__), msg.__msgtype__)


def header(frame_id: str = 'map') -> Any:
    return T['std_msgs/msg/Header'](
        stamp=T['builtin_interfaces/msg/Time'](sec=12, nanosec=34), frame_id=frame_id
    )


def point(x: float, y: float, z: float = 0.0) -> Any:
    return T['geometry_msgs/msg/Point'](x=float(x), y=float(y), z=float(z))


def pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, yaw: float = 0.0) -> Any:
    return T['geometry_msgs/msg/Pose'](
        position=point(x, y, z),
        orientation=T['geometry_msgs/msg/Quaternion'](
            x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
        ),
    )


def marker(
    ns: str, marker_id: int, marker_type: int, points: Any = (), action: int = 0, at: Any = None
) -> Any:
    built = cv.default_message(TS, 'visualization_msgs/msg/Marker')
    built.header = header()
    built.ns, built.id, built.type, built.action = ns, marker_id, marker_type, action
    built.pose = at if at is not None else pose()
    built.scale = T['geometry_msgs/msg/Vector3'](x=0.1, y=0.0, z=0.0)
    built.color = T['std_msgs/msg/ColorRGBA'](r=0.0, g=0.0, b=1.0, a=1.0)
    built.points = [point(*p) for p in points]
    return built


def marker_array(markers: list[Any]) -> Any:
    return T['visualization_msgs/msg/MarkerArray'](markers=markers)


def multiarray(
    row_label: str,
    column_label: str,
    table: np.ndarray,
    offset: int = 0,
    sizes: tuple[int, int] | None = None,
    strides: tuple[int, int] | None = None,
) -> Any:
    rows, cols = table.shape
    sizes = sizes or (rows, cols)
    strides = strides or (rows * cols, cols)
    dim = T['std_msgs/msg/MultiArrayDimension']
    layout = T['std_msgs/msg/MultiArrayLayout'](
        dim=[
            dim(label=row_label, size=sizes[0], stride=strides[0]),
            dim(label=column_label, size=sizes[1], stride=strides[1]),
        ],
        data_offset=offset,
    )
    data = np.concatenate([np.full(offset, -7.0), table.reshape(-1)])
    return T['std_msgs/msg/Float64MultiArray'](layout=layout, data=data)


def graph_tables(graph: PoseGraph) -> tuple[np.ndarray, np.ndarray]:
    assert graph.poses is not None
    vertices = np.column_stack([graph.ids, graph.poses]).astype(float)
    edges = np.column_stack(
        [graph.ids[graph.edges], graph.information.reshape(graph.edge_count, -1)]
    ).astype(float)
    return vertices, edges


def vertex_label(group: Group) -> str:
    return ','.join(cv.VERTEX_COLUMNS[group])


def edge_label(group: Group) -> str:
    return ','.join(cv.edge_columns(group))


def small_graph() -> PoseGraph:
    return PoseGraph.from_arrays(
        Group.SE2,
        [4, 5, 6],
        [[0, 0, 0], [1, 0, 0.1], [2, 0, 0.2]],
        [[4, 5], [5, 6], [4, 6]],
        [np.diag([10.0, 10.0, 100.0])] * 3,
    )


def assert_same_graph(got: PoseGraph, want: PoseGraph) -> None:
    assert got.group is want.group
    np.testing.assert_array_equal(got.ids, want.ids)
    assert want.poses is not None and got.poses is not None
    np.testing.assert_allclose(got.poses, want.poses)
    np.testing.assert_array_equal(got.edges, want.edges)
    np.testing.assert_allclose(got.information, want.information)


# ----------------------------------------------------------------------------- pose_graph/*


@pytest.mark.parametrize('name', ['MITb.g2o', 'smallGrid3D.g2o'])
def test_vertices_and_edges_convert_a_g2o_graph_exactly(name: str) -> None:
    want = read_g2o(DATA + name)
    vertices, edges = graph_tables(want)
    v = cv.vertices_from_multiarray(
        roundtrip(multiarray('vertices', vertex_label(want.group), vertices))
    )
    e = cv.edges_from_multiarray(roundtrip(multiarray('edges', edge_label(want.group), edges)))
    assert cv.pairing_problem(v, e) is None
    assert_same_graph(cv.graph_from_tables(v, e), want)


def test_columns_may_carry_spaces_and_data_offset_is_skipped() -> None:
    want = small_graph()
    vertices, edges = graph_tables(want)
    label = vertex_label(Group.SE2).replace(',', ', ')
    v = cv.vertices_from_multiarray(multiarray('vertices', label, vertices, offset=3))
    e = cv.edges_from_multiarray(multiarray('edges', edge_label(Group.SE2), edges, offset=1))
    assert_same_graph(cv.graph_from_tables(v, e), want)


def test_rclpy_style_array_data_converts_without_copies() -> None:
    vertices, _ = graph_tables(small_graph())
    msg = multiarray('vertices', vertex_label(Group.SE2), vertices)
    received = SimpleNamespace(layout=msg.layout, data=array.array('d', vertices.reshape(-1)))
    table = cv.vertices_from_multiarray(received)
    assert np.shares_memory(table.poses, np.frombuffer(received.data))


def test_a_10000_vertex_graph_converts_in_milliseconds() -> None:
    graph = read_g2o(DATA + 'city10000.g2o')
    vertices, edges = graph_tables(graph)
    v_msg = multiarray('vertices', vertex_label(Group.SE2), vertices)
    e_msg = multiarray('edges', edge_label(Group.SE2), edges)
    best = math.inf
    for _ in range(3):
        start = time.perf_counter()
        v = cv.vertices_from_multiarray(v_msg)
        e = cv.edges_from_multiarray(e_msg)
        got = cv.require_connected(cv.graph_from_tables(v, e), 'pose_graph/edges')
        best = min(best, time.perf_counter() - start)
    assert got.node_count == 10000 and got.edge_count == graph.edge_count
    print(f'city10000 ({got.node_count} vertices, {got.edge_count} edges): {1e3 * best:.1f} ms')
    assert best < 0.25


def _vertices_table() -> np.ndarray:
    return graph_tables(small_graph())[0]


VERTEX_ERRORS = [
    ('layout.dim', lambda t: _dims(multiarray('vertices', 'id,x,y,theta', t), 1)),
    ('layout.dim[0].label', lambda t: multiarray('nodes', 'id,x,y,theta', t)),
    ('layout.dim[1].label', lambda t: multiarray('vertices', 'id,x,y,yaw', t)),
    ('layout.dim[1].size', lambda t: multiarray('vertices', 'id,x,y,theta', t, sizes=(3, 5))),
    ('layout.dim[1].stride', lambda t: multiarray('vertices', 'id,x,y,theta', t, strides=(12, 5))),
    ('layout.dim[0].stride', lambda t: multiarray('vertices', 'id,x,y,theta', t, strides=(11, 4))),
    ('data', lambda t: multiarray('vertices', 'id,x,y,theta', t, sizes=(4, 4), strides=(16, 4))),
    ('data', lambda t: multiarray('vertices', 'id,x,y,theta', _set(t, 1, 2, math.nan))),
    ('data', lambda t: multiarray('vertices', 'id,x,y,theta', _set(t, 2, 0, 5.5))),
    ('data', lambda t: multiarray('vertices', 'id,x,y,theta', _set(t, 2, 0, 4.0))),
]


def _set(table: np.ndarray, row: int, col: int, value: float) -> np.ndarray:
    table = table.copy()
    table[row, col] = value
    return table


def _dims(msg: Any, count: int) -> Any:
    msg.layout.dim = msg.layout.dim[:count]
    return msg


@pytest.mark.parametrize(('field', 'make'), VERTEX_ERRORS)
def test_bad_vertices_messages_name_topic_and_field(field: str, make: Any) -> None:
    with pytest.raises(MessageError) as caught:
        cv.vertices_from_multiarray(make(_vertices_table()), '/robot1/pose_graph/vertices')
    assert caught.value.topic == '/robot1/pose_graph/vertices'
    assert caught.value.field == field
    assert str(caught.value).startswith(f'/robot1/pose_graph/vertices: {field}: ')


def test_se3_vertices_need_nonzero_quaternions() -> None:
    table = np.array([[0, 0, 0, 0, 0, 0, 0, 1], [1, 1, 0, 0, 0, 0, 0, 0.0]])
    with pytest.raises(MessageError, match='row 1: quaternion is zero'):
        cv.vertices_from_multiarray(multiarray('vertices', vertex_label(Group.SE3), table))


def test_bad_edges_messages_name_topic_and_field() -> None:
    _, edges = graph_tables(small_graph())
    label = edge_label(Group.SE2)
    with pytest.raises(MessageError, match='layout.dim\\[1\\].label: expected .from,to,i00'):
        cv.edges_from_multiarray(multiarray('edges', label.replace('i22', 'i33'), edges))
    with pytest.raises(MessageError, match='row 1: edge joins vertex 5 to itself'):
        cv.edges_from_multiarray(multiarray('edges', label, _set(edges, 1, 1, 5.0)))
    table = cv.vertices_from_multiarray(multiarray('vertices', 'id,x,y,theta', _vertices_table()))
    not_psd = cv.edges_from_multiarray(multiarray('edges', label, _set(edges, 0, 2, -1.0)))
    with pytest.raises(MessageError) as caught:
        cv.graph_from_tables(table, not_psd)
    assert caught.value.topic == 'pose_graph/edges'
    assert 'edge 0 (4 -> 5): information is not positive semi-definite' in caught.value.reason


@pytest.mark.parametrize(('row', 'column', 'value'), [(2, 1, 1e300), (1, 0, 2.5), (2, 0, 2.0**63)])
def test_a_bad_edge_id_names_its_row(row: int, column: int, value: float) -> None:
    _, edges = graph_tables(small_graph())
    bad = multiarray('edges', edge_label(Group.SE2), _set(edges, row, column, value))
    with pytest.raises(MessageError, match=rf'data: row {row}: vertex id .* is not an integer'):
        cv.edges_from_multiarray(bad)


def test_limits_raise_limit_errors_before_reading_data() -> None:
    vertices, edges = graph_tables(small_graph())
    with pytest.raises(LimitError, match='3 vertices exceed the limit of 2'):
        cv.vertices_from_multiarray(
            multiarray('vertices', 'id,x,y,theta', vertices), limits=Limits(max_nodes=2)
        )
    with pytest.raises(LimitError, match='layout.dim\\[0\\].size'):
        cv.edges_from_multiarray(
            multiarray('edges', edge_label(Group.SE2), edges), limits=Limits(max_edges=1)
        )


def test_pairing_problems() -> None:
    vertices, edges = graph_tables(small_graph())
    v = cv.vertices_from_multiarray(multiarray('vertices', 'id,x,y,theta', vertices))
    e = cv.edges_from_multiarray(multiarray('edges', edge_label(Group.SE2), edges))
    ahead = cv.edges_from_multiarray(
        multiarray('edges', edge_label(Group.SE2), _set(edges, 2, 1, 7.0))
    )
    behind = cv.edges_from_multiarray(multiarray('edges', edge_label(Group.SE2), edges[:1]))
    assert cv.pairing_problem(v, e) is None
    assert cv.pairing_problem(v, ahead) == 'edge row 2 refers to vertex 7, not listed'
    assert cv.pairing_problem(v, behind) == 'vertex 6 has no edge'
    se3 = cv.EdgeTable(Group.SE3, e.edge_ids, np.zeros((3, 6, 6)))
    assert cv.pairing_problem(v, se3) == 'vertices are SE2 but edges are SE3'
    with pytest.raises(MessageError, match='vertex 6 has no edge'):
        cv.graph_from_tables(v, behind)


def test_disconnected_graphs_are_refused() -> None:
    graph = PoseGraph.from_arrays(
        Group.SE2, [0, 1, 2, 3], np.zeros((4, 3)), [[0, 1], [2, 3]], [np.eye(3)] * 2
    )
    with pytest.raises(MessageError, match='disconnected'):
        cv.require_connected(graph, 'pose_graph/edges')


# ----------------------------------------------------------------------------- slam_toolbox


def slam_toolbox_markers(xy: np.ndarray, pairs: list[tuple[int, int]], ids: list[int]) -> Any:
    markers = [marker('', 0, cv.DELETEALL, action=cv.DELETEALL)]
    markers += [
        marker('slam_toolbox', i, cv.SPHERE, at=pose(x, y))
        for i, (x, y) in zip(ids, xy, strict=True)
    ]
    points = [tuple(xy[k]) for pair in pairs for k in pair]
    markers.append(marker('slam_toolbox_edges', 0, cv.LINE_LIST, points[:4]))
    markers.append(marker('slam_toolbox_edges', 1, cv.LINE_LIST, points[4:]))
    return marker_array(markers)


def test_slam_toolbox_markers_give_constant_information_by_edge_kind() -> None:
    xy = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    loop_info = np.diag([1.0, 2.0, 3.0])
    msg = roundtrip(slam_toolbox_markers(xy, [(0, 1), (1, 2), (2, 3), (3, 0)], [1, 2, 3, 4]))
    graph = cv.graph_from_markers(msg, PAPER, loop_info)
    assert graph.ids.tolist() == [1, 2, 3, 4]
    assert graph.ids[graph.edges].tolist() == [[1, 2], [2, 3], [3, 4], [4, 1]]
    np.testing.assert_allclose(graph.information[:3], [PAPER] * 3)
    np.testing.assert_allclose(graph.information[3], loop_info)
    assert graph.poses is not None
    np.testing.assert_allclose(graph.poses, np.column_stack([xy, np.zeros(4)]))


def test_bad_slam_toolbox_markers() -> None:
    xy = np.array([[0, 0], [1, 0], [2, 0]], dtype=float)
    good = slam_toolbox_markers(xy, [(0, 1), (1, 2)], [1, 2, 3])
    wrong_ns = marker_array([*good.markers, marker('other', 0, cv.SPHERE)])
    with pytest.raises(MessageError, match='markers\\[6\\]: unexpected marker'):
        cv.graph_from_markers(wrong_ns, PAPER, PAPER)
    odd = marker_array([*good.markers, marker('slam_toolbox_edges', 2, cv.LINE_LIST, [(0, 0)])])
    with pytest.raises(MessageError, match='markers\\[6\\].points: odd number of points'):
        cv.graph_from_markers(odd, PAPER, PAPER)
    stray = marker_array(
        [*good.markers, marker('slam_toolbox_edges', 2, cv.LINE_LIST, [(0, 0), (5, 5)])]
    )
    with pytest.raises(
        MessageError,
        match='markers\\[6\\].points\\[1\\]: edge point \\(5, 5\\) is not within 0.001 m',
    ):
        cv.graph_from_markers(stray, PAPER, PAPER)
    duplicate = marker_array([*good.markers, marker('slam_toolbox', 3, cv.SPHERE)])
    with pytest.raises(MessageError, match='vertex id 3 appears more than once'):
        cv.graph_from_markers(duplicate, PAPER, PAPER)
    with pytest.raises(LimitError):
        cv.graph_from_markers(good, PAPER, PAPER, limits=Limits(max_nodes=2))


def test_slam_toolbox_markers_in_another_frame_are_refused() -> None:
    xy = np.array([[0, 0], [1, 0], [2, 0]], dtype=float)
    good = slam_toolbox_markers(xy, [(0, 1), (1, 2)], [1, 2, 3])
    assert cv.graph_from_markers(good, PAPER, PAPER, map_frame='map').node_count == 3
    good.markers[2].header.frame_id = 'odom'
    with pytest.raises(FrameMismatchError, match="markers\\[2\\].header.frame_id: frame 'odom'"):
        cv.graph_from_markers(good, PAPER, PAPER, map_frame='map')


# ----------------------------------------------------------------------------- labels


def test_labels_are_case_insensitive() -> None:
    graph = small_graph()
    vertices, edges = graph_tables(graph)
    upper_v = multiarray('VERTICES', 'ID, X, Y, THETA', vertices)
    upper_e = multiarray('Edges', edge_label(Group.SE2).upper(), edges)
    got = cv.graph_from_tables(
        cv.vertices_from_multiarray(roundtrip(upper_v)), cv.edges_from_multiarray(upper_e)
    )
    assert_same_graph(got, graph)


# ----------------------------------------------------------------------------- ExplORB-SLAM


def strided(rows: np.ndarray, stride: int | None = None, dims: int = 1) -> Any:
    """ExplORB-SLAM's layout: one dimension, size = every value, stride = the row length."""
    dim = T['std_msgs/msg/MultiArrayDimension']
    layout = T['std_msgs/msg/MultiArrayLayout'](
        dim=[dim(label='', size=rows.size, stride=stride or rows.shape[1])] * dims, data_offset=0
    )
    return T['std_msgs/msg/Float64MultiArray'](layout=layout, data=rows.reshape(-1))


def test_explorb_slam_layout_reads_the_graph_it_was_made_from() -> None:
    graph = read_g2o(DATA + 'tinyGrid3D.g2o')
    vertex_rows, edge_rows = cv.explorb_tables(graph)
    assert vertex_rows.shape == (graph.node_count, 8) and edge_rows.shape[1] == 38
    assert edge_rows.shape[0] == 2 * graph.edge_count  # every pair from both keyframes
    vertices = cv.vertices_from_explorb(roundtrip(strided(vertex_rows)))
    edges = cv.edges_from_explorb(roundtrip(strided(edge_rows)))
    assert edges.repaired == 0
    got = cv.graph_from_tables(vertices, edges)
    assert got.ids.tolist() == graph.ids.tolist()
    assert got.poses is not None and graph.poses is not None
    np.testing.assert_allclose(got.poses, graph.poses, atol=1e-12)
    order = np.lexsort(np.sort(graph.edges, axis=1).T[::-1])
    assert got.edges.tolist() == np.sort(graph.edges, axis=1)[order].tolist()
    np.testing.assert_allclose(got.information, graph.information[order], rtol=1e-12, atol=1e-9)


def test_explorb_slam_vertices_are_the_inverse_of_t_cw() -> None:
    # A keyframe at world (1, 2, 3), turned 90 degrees about z: T_cw = T_wc^-1.
    q_wc = np.array([0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)])
    t_cw = -np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1.0]]) @ [1.0, 2.0, 3.0]
    row = np.array([[7, q_wc[3], -q_wc[0], -q_wc[1], -q_wc[2], *t_cw]])
    table = cv.vertices_from_explorb(strided(row))
    assert table.ids.tolist() == [7]
    np.testing.assert_allclose(table.poses[0], [1, 2, 3, *q_wc], atol=1e-12)


def test_explorb_slam_edges_negate_symmetrize_and_project_the_hessian_block() -> None:
    phi = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])  # x, y, z, rx, ry, rz
    expmap = np.diag([4.0, 5.0, 6.0, 1.0, 2.0, 3.0])  # the same over rx, ry, rz, x, y, z
    skew = np.zeros((6, 6))
    skew[0, 1], skew[1, 0] = 0.5, -0.5  # the antisymmetric part is dropped
    indefinite = -np.diag([1.0, 1.0, 1.0, 1.0, 1.0, -2.0])  # negation has eigenvalue -2
    rows = np.array(
        [
            [3, 5, *(-expmap + skew).reshape(-1)],
            [5, 3, *(-expmap - skew).reshape(-1)],
            [5, 8, *indefinite.reshape(-1)],
        ]
    )
    edges = cv.edges_from_explorb(strided(rows))
    assert edges.edge_ids.tolist() == [[3, 5], [5, 8]]
    np.testing.assert_allclose(edges.information[0], phi, atol=1e-12)
    # expmap index 5 (translation z) is graph_opt index 2
    np.testing.assert_allclose(edges.information[1], np.diag([1, 1, 0, 1, 1, 1.0]), atol=1e-12)
    assert edges.repaired == 1


def test_bad_explorb_slam_messages_name_the_field() -> None:
    rows = np.zeros((2, 8))
    rows[:, 1] = 1.0
    with pytest.raises(MessageError, match='layout.dim: expected 1 dimension'):
        cv.vertices_from_explorb(strided(rows, dims=2))
    with pytest.raises(MessageError, match='layout.dim\\[0\\].stride: expected 8, got 7'):
        cv.vertices_from_explorb(strided(rows.reshape(-1)[:14].reshape(2, 7)))
    with pytest.raises(MessageError, match='vertex id 0 appears more than once'):
        cv.vertices_from_explorb(strided(rows))
    with pytest.raises(LimitError):
        cv.edges_from_explorb(strided(np.zeros((3, 38))), limits=Limits(max_edges=2))


# ----------------------------------------------------------------------------- rtabmap


def transform() -> Any:
    return T['geometry_msgs/msg/Transform'](
        translation=T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
        rotation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0),
    )


def link(a: int, b: int, information: np.ndarray) -> Any:
    return T['rtabmap_msgs/msg/Link'](
        from_id=a, to_id=b, type=0, transform=transform(), information=information.reshape(-1)
    )


def map_graph(links: list[Any]) -> Any:
    return T['rtabmap_msgs/msg/MapGraph'](
        header=header(),
        map_to_odom=transform(),
        poses_id=np.array([1, 2, 3], dtype=np.int32),
        poses=[pose(0, 0, 0.5, 0.0), pose(1, 0, 0.5, 0.3), pose(2, 0, 0.5, 0.6)],
        links=links,
    )


SIX = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])


def test_rtabmap_map_graph_se3_and_se2() -> None:
    msg = roundtrip(map_graph([link(1, 2, SIX), link(2, 3, SIX), link(3, 3, SIX)]))
    se3 = cv.graph_from_map_graph(msg, RtabmapProjection.SE3)
    assert se3.group is Group.SE3 and se3.edge_count == 2
    np.testing.assert_allclose(se3.information[0], SIX)
    assert se3.poses is not None
    np.testing.assert_allclose(se3.poses[1, :3], [1, 0, 0.5])
    se2 = cv.graph_from_map_graph(msg, RtabmapProjection.SE2)
    assert se2.group is Group.SE2
    np.testing.assert_allclose(se2.information[0], np.diag([1.0, 2.0, 6.0]))
    assert se2.poses is not None
    np.testing.assert_allclose(se2.poses, [[0, 0, 0], [1, 0, 0.3], [2, 0, 0.6]])


def test_bad_rtabmap_map_graphs() -> None:
    with pytest.raises(MessageError, match='links\\[1\\]: id 9 not in poses_id'):
        cv.graph_from_map_graph(map_graph([link(1, 2, SIX), link(2, 9, SIX)]))
    with pytest.raises(MessageError, match='links\\[0\\].information'):
        cv.graph_from_map_graph(map_graph([link(1, 2, -SIX), link(2, 3, SIX)]))
    with pytest.raises(LimitError):
        cv.graph_from_map_graph(map_graph([link(1, 2, SIX)]), limits=Limits(max_nodes=2))


# ----------------------------------------------------------------------------- slam_toolbox graph


def slam_toolbox_pose_graph(covariances: list[np.ndarray], target: int = 2) -> Any:
    nodes = [
        T['slam_toolbox/msg/GraphNode'](node_id=i, pose=pose(i, 0.0, yaw=0.1 * i))
        for i in range(3)
    ]
    pairs = [(0, 1), (1, target)]
    edges = [
        T['slam_toolbox/msg/GraphEdge'](
            source_id=a, target_id=b, relative_pose=pose(1.0), covariance=c.reshape(-1)
        )
        for (a, b), c in zip(pairs, covariances, strict=True)
    ]
    return T['slam_toolbox/msg/PoseGraph'](header=header(), nodes=nodes, edges=edges)


def test_slam_toolbox_pose_graph_inverts_covariances() -> None:
    covariance = np.array([[0.1, 0.02, 0.0], [0.02, 0.2, 0.0], [0.0, 0.0, 0.01]])
    msg = roundtrip(slam_toolbox_pose_graph([covariance, covariance]))
    graph = cv.graph_from_slam_toolbox_pose_graph(msg)
    np.testing.assert_allclose(graph.information[0], np.linalg.inv(covariance))
    assert graph.poses is not None
    np.testing.assert_allclose(graph.poses[2], [2.0, 0.0, 0.2])


def test_bad_slam_toolbox_pose_graphs() -> None:
    good = np.eye(3) * 0.1
    with pytest.raises(MessageError, match='edges\\[1\\].covariance: not positive definite'):
        cv.graph_from_slam_toolbox_pose_graph(
            slam_toolbox_pose_graph([good, np.diag([0.1, 0.1, 0.0])])
        )
    with pytest.raises(MessageError, match='unknown vertex 7'):
        cv.graph_from_slam_toolbox_pose_graph(slam_toolbox_pose_graph([good, good], target=7))


# ----------------------------------------------------------------------------- candidates


def test_candidate_markers_keep_order_ids_and_apply_the_marker_pose() -> None:
    msg = marker_array(
        [
            marker('', 0, 0, action=cv.DELETEALL),
            marker('c', 7, cv.LINE_STRIP, [(0, 0), (1, 0)]),
            marker('c', 3, cv.LINE_STRIP, [(0, 0), (1, 0)], at=pose(5, 5, yaw=math.pi / 2)),
            marker('c', 9, cv.LINE_STRIP, [(0, 0), (1, 0)], action=cv.DELETE),
        ]
    )
    batch = cv.candidates_from_markers(roundtrip(msg))
    assert batch.ids.tolist() == [7, 3]
    assert (batch.frame_id, batch.stamp_sec, batch.stamp_nanosec) == ('map', 12, 34)
    np.testing.assert_allclose(batch.paths[1], [[5, 5, 0], [5, 6, 0]], atol=1e-12)


@pytest.mark.parametrize(
    ('markers', 'field', 'reason'),
    [
        ([marker('c', 1, cv.LINE_LIST, [(0, 0), (1, 0)])], 'markers[0].type', 'LINE_STRIP'),
        ([marker('c', 1, cv.LINE_STRIP, [(0, 0)])], 'markers[0].points', 'at least two'),
        ([marker('c', 1, cv.LINE_STRIP, [(1, 1), (1, 1)])], 'markers[0].points', 'zero length'),
        ([marker('c', 1, cv.LINE_STRIP, [(0, 0), (math.nan, 0)])], 'markers[0].points', 'finite'),
        (
            [marker('c', 1, cv.LINE_STRIP, [(0, 0), (1, 0)])] * 2,
            'markers[1].id',
            'candidate id 1 repeats',
        ),
        ([], 'markers', 'no LINE_STRIP candidates'),
    ],
)
def test_bad_candidate_markers(markers: list[Any], field: str, reason: str) -> None:
    with pytest.raises(MessageError) as caught:
        cv.candidates_from_markers(marker_array(markers), 'candidate_paths')
    assert caught.value.field == field
    assert reason in caught.value.reason


def test_candidate_limits() -> None:
    strip = marker('c', 1, cv.LINE_STRIP, [(0, 0), (1, 0), (2, 0)])
    with pytest.raises(LimitError, match='3 points exceed the limit of 2'):
        cv.candidates_from_markers(
            marker_array([strip]), limits=Limits(max_points_per_candidate=2)
        )
    two = marker_array([strip, marker('c', 2, cv.LINE_STRIP, [(0, 0), (1, 0)])])
    with pytest.raises(LimitError, match='2 candidates exceed the limit of 1'):
        cv.candidates_from_markers(two, limits=Limits(max_candidates=1))


def nav_path(points: list[tuple[float, float]]) -> Any:
    stamped = T['geometry_msgs/msg/PoseStamped']
    return T['nav_msgs/msg/Path'](
        header=header('odom'),
        poses=[stamped(header=header('odom'), pose=pose(*p)) for p in points],
    )


def test_candidates_in_another_frame_are_refused() -> None:
    path = nav_path([(0, 0), (1, 0)])
    path.header.frame_id = 'odom'
    with pytest.raises(FrameMismatchError, match="header.frame_id: frame 'odom' is not the map"):
        cv.candidate_from_path(path, map_frame='map')
    path.header.frame_id = ''
    assert cv.candidate_from_path(path, map_frame='map').frame_id == 'map'
    assert cv.candidate_from_path(path).frame_id == ''


def test_candidate_path() -> None:
    batch = cv.candidate_from_path(roundtrip(nav_path([(0, 0), (1, 1), (2, 1)])))
    assert batch.ids.tolist() == [0] and batch.frame_id == 'odom'
    np.testing.assert_allclose(batch.paths[0][:, :2], [[0, 0], [1, 1], [2, 1]])
    with pytest.raises(MessageError, match='candidate_path: poses: a candidate needs at least'):
        cv.candidate_from_path(nav_path([(0, 0)]))


# ----------------------------------------------------------------------------- outputs


@pytest.fixture(scope='module')
def types() -> cv.OutputTypes:
    pytest.importorskip('std_msgs.msg')
    return cv.ros_output_types()


def test_utilities_message_reads_back(types: cv.OutputTypes) -> None:
    values = np.array([[1.5, math.nan], [-2.0, 3.0]])
    graph = cv.GraphIdentity(stamp=1700000000.25, vertices=808, latest_id=807)
    msg = cv.utilities_message(
        types,
        np.array([4, 9]),
        (Criterion.D, Criterion.T),
        values,
        stamp=12.000000034,
        graph=graph,
        rescore=True,
    )
    assert [d.label for d in msg.layout.dim] == [
        'candidates',
        'id,stamp,graph_stamp,graph_vertices,graph_latest_id,rescore,D,T',
    ]
    assert [(d.size, d.stride) for d in msg.layout.dim] == [(2, 16), (8, 8)]
    table = cv.utilities_from_multiarray(msg)
    assert table.ids.tolist() == [4, 9] and table.criteria == (Criterion.D, Criterion.T)
    assert table.stamps.tolist() == [12.000000034, 12.000000034] and table.stamp == 12.000000034
    assert (table.graph_stamp, table.graph_vertices, table.graph_latest_id) == (
        1700000000.25,
        808,
        807,
    )
    assert table.rescore
    np.testing.assert_array_equal(table.utilities, values)
    # Without a graph (an answer built by hand): the graph columns are NaN, rescore 0.
    bare = cv.utilities_from_multiarray(
        cv.utilities_message(types, np.array([1]), (Criterion.D,), np.array([[0.5]]))
    )
    assert math.isnan(bare.graph_stamp) and math.isnan(bare.graph_latest_id) and not bare.rescore


def test_a_table_recorded_before_the_graph_columns_reads_them_as_nan(
    types: cv.OutputTypes,
) -> None:
    msg = types.float64_multi_array()
    msg.layout.dim = [types.multi_array_dimension(), types.multi_array_dimension()]
    msg.layout.dim[0].label, msg.layout.dim[0].size, msg.layout.dim[0].stride = 'candidates', 1, 3
    msg.layout.dim[1].label, msg.layout.dim[1].size, msg.layout.dim[1].stride = 'id,stamp,D', 3, 3
    msg.data = [3.0, 7.25, 0.5]
    table = cv.utilities_from_multiarray(msg)
    assert table.criteria == (Criterion.D,) and table.utilities.tolist() == [[0.5]]
    assert math.isnan(table.graph_stamp) and math.isnan(table.graph_vertices)
    assert not table.rescore


def test_utilities_columns_are_found_by_label_in_any_order_and_case(
    types: cv.OutputTypes,
) -> None:
    msg = types.float64_multi_array()
    msg.layout.dim = [types.multi_array_dimension(), types.multi_array_dimension()]
    msg.layout.dim[0].label, msg.layout.dim[0].size, msg.layout.dim[0].stride = 'CANDIDATES', 1, 3
    msg.layout.dim[1].label, msg.layout.dim[1].size, msg.layout.dim[1].stride = (
        'D, Stamp, ID',
        3,
        3,
    )
    msg.data = [0.5, 7.25, 3.0]
    table = cv.utilities_from_multiarray(msg)
    assert table.ids.tolist() == [3] and table.stamp == 7.25 and table.criteria == (Criterion.D,)
    assert table.utilities.tolist() == [[0.5]]


def test_graph_messages_read_back(types: cv.OutputTypes) -> None:
    want = read_g2o(DATA + 'tinyGrid3D.g2o')
    vertices, edges = cv.graph_messages(types, want)
    got = cv.graph_from_tables(
        cv.vertices_from_multiarray(vertices), cv.edges_from_multiarray(edges)
    )
    assert_same_graph(got, want)


def test_markers_and_best_path(types: cv.OutputTypes) -> None:
    batch = cv.candidates_from_markers(
        marker_array(
            [
                marker('c', 1, cv.LINE_STRIP, [(0, 0), (1, 0)]),
                marker('c', 2, cv.LINE_STRIP, [(0, 0), (0, 1), (0, 2)]),
            ]
        )
    )
    values = np.array([[1.0], [2.0]])
    array_msg = cv.utility_markers(types, batch, values, Criterion.D, best=1)
    first, lines, labels = array_msg.markers[0], array_msg.markers[1::2], array_msg.markers[2::2]
    assert first.action == cv.DELETEALL
    assert [m.id for m in lines] == [1, 2] and [m.ns for m in lines] == ['candidates'] * 2
    assert (lines[0].color.r, lines[0].color.g) == (1.0, 0.0)
    assert (lines[1].color.r, lines[1].color.g) == (0.0, 1.0)
    assert lines[1].scale.x > lines[0].scale.x
    assert [m.text for m in labels] == ['1: D 1', '2: D 2']
    assert all(m.type == cv.TEXT_VIEW_FACING for m in labels)
    path = cv.best_path_message(types, batch, 1)
    assert path.header.frame_id == 'map' and len(path.poses) == 3
    assert path.poses[0].pose.orientation.z == pytest.approx(math.sin(math.pi / 4))


def test_conversions_import_no_rclpy() -> None:
    code = (
        'import sys, graph_opt.ros.conversions, graph_opt.ros.settings; '
        'graph_opt.ros.conversions.ros_output_types(); '
        'sys.exit("rclpy" in sys.modules)'
    )
    assert subprocess.run([sys.executable, '-c', code], check=False).returncode == 0


def test_docstring_examples_of_the_ros_modules() -> None:
    import doctest

    from graph_opt.ros import engine, message_definitions, playback, settings

    for module in (cv, settings, engine, message_definitions, playback):
        assert doctest.testmod(module).failed == 0, module.__name__
