"""Property-based fuzzing of the message converters: a valid result or a MessageError.

Messages are rosbags' Jazzy classes (no rclpy; checked in a subprocess below), built from
valid ones and mutated: Float64MultiArray layouts with wrong dimensions, labels, sizes,
strides, offsets and data lengths, values NaN, inf, 1e308, non-integer or duplicate ids,
unknown vertices, self-loops, non-symmetric or indefinite information; slam_toolbox marker
graphs, candidate MarkerArrays and nav_msgs/Path with wrong namespaces, types and actions,
empty, one-point and NaN paths, zero quaternions and random limits; rtabmap MapGraph and
slam_toolbox PoseGraph likewise. Every input converts (and the result's invariants hold) or
raises :class:`MessageError` (or :class:`LimitError`, only when a limit is set) whose topic is
the one given and whose field is a field of the message. Counts: ``out/fuzz_counts.json``.
"""

from __future__ import annotations

import math
import subprocess
import sys
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from fuzz_support import (  # noqa: F401 (report_counts: autouse fixture)
    FUZZ,
    FUZZ_SLOW,
    TIMEOUT,
    assert_valid_graph,
    count,
    report_counts,
)
from hypothesis import given
from hypothesis import strategies as st

from graph_opt.core.base.errors import LimitError, MessageError
from graph_opt.core.graph.pose_graph import Group
from graph_opt.core.information.fim import CONSTANT_INFORMATION_SE2
from graph_opt.ros import conversions as cv
from graph_opt.ros.conversions import Limits, RtabmapProjection
from graph_opt.ros.message_definitions import jazzy_typestore

TS = jazzy_typestore()
T = TS.types
PAPER = np.array(CONSTANT_INFORMATION_SE2)
UINT32 = 2**32 - 1
INT32 = (-(2**31), 2**31 - 1)
#: How many mutations an input gets (half of them none).
MUTATION_COUNT = st.sampled_from([0, 0, 0, 0, 1, 1, 2, 3])
#: Values injected into float data.
SPECIAL = (math.nan, math.inf, -math.inf, 1e308, -1e308, -0.0, 5e-324, 0.5, 2.0**53 + 2, 1e20)


def test_no_rclpy_needed() -> None:
    """This module's imports (converters, typestore, helpers) load no rclpy."""
    code = (
        'import sys; sys.path.insert(0, sys.argv[1]); import fuzz_support, '
        'graph_opt.ros.conversions, graph_opt.ros.message_definitions as m; '
        'm.jazzy_typestore(); assert "rclpy" not in sys.modules, "rclpy imported"'
    )
    here = __file__.rsplit('/', 1)[0]
    subprocess.run([sys.executable, '-c', code, here], check=True, timeout=120)


# --- checking outcomes -------------------------------------------------------------------


def attempt(
    target: str, topic: str, fields: set[str], limits: Limits, convert: Callable[[], Any]
) -> Any:
    """Run ``convert``: its result, or ``None`` after checking the MessageError it raised."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', RuntimeWarning)
            result = convert()
    except MessageError as err:
        assert type(err) in (MessageError, LimitError)
        assert err.topic == topic and err.reason
        assert str(err) == f'{topic}: {err.field}: {err.reason}'
        root = err.field.split('.')[0].split('[')[0]
        assert root in fields, f'{err.field!r} is not a field of the message ({fields})'
        if type(err) is LimitError:
            assert limits != cv.NO_LIMITS
        count(target, type(err).__name__)
        return None
    count(target, 'ok')
    return result


#: Limits as the node's parameters allow them (each at least 1).
_limits = st.builds(
    Limits,
    max_nodes=st.one_of(st.none(), st.integers(1, 12)),
    max_edges=st.one_of(st.none(), st.integers(1, 12)),
    max_candidates=st.one_of(st.none(), st.integers(1, 6)),
    max_points_per_candidate=st.one_of(st.none(), st.integers(1, 12)),
)
_maybe_limits = st.one_of(st.just(cv.NO_LIMITS), _limits)


# --- rosbags builders (as test/ros/test_conversions.py) ----------------------------------


def header(frame_id: str = 'map') -> Any:
    return T['std_msgs/msg/Header'](
        stamp=T['builtin_interfaces/msg/Time'](sec=12, nanosec=34), frame_id=frame_id
    )


def point(x: float, y: float, z: float = 0.0) -> Any:
    return T['geometry_msgs/msg/Point'](x=float(x), y=float(y), z=float(z))


def quaternion(q: Any) -> Any:
    return T['geometry_msgs/msg/Quaternion'](
        x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])
    )


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    with np.errstate(invalid='ignore'):  # NaN for an infinite yaw
        return (0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2)))


def pose(xyz: Any = (0.0, 0.0, 0.0), q: Any = (0.0, 0.0, 0.0, 1.0)) -> Any:
    return T['geometry_msgs/msg/Pose'](position=point(*xyz), orientation=quaternion(q))


def marker(
    ns: str,
    marker_id: int,
    marker_type: int,
    points: Any = (),
    action: int = 0,
    at: Any = None,
    frame_id: str = 'map',
) -> Any:
    built = cv.default_message(TS, 'visualization_msgs/msg/Marker')
    built.header = header(frame_id)
    built.ns, built.id, built.type, built.action = ns, marker_id, marker_type, action
    built.pose = at if at is not None else pose()
    built.scale = T['geometry_msgs/msg/Vector3'](x=0.1, y=0.0, z=0.0)
    built.color = T['std_msgs/msg/ColorRGBA'](r=0.0, g=0.0, b=1.0, a=1.0)
    built.points = [point(*p) for p in points]
    return built


def multiarray(dims: list[tuple[str, int, int]], offset: int, data: np.ndarray) -> Any:
    dim = T['std_msgs/msg/MultiArrayDimension']
    layout = T['std_msgs/msg/MultiArrayLayout'](
        dim=[dim(label=label, size=size, stride=stride) for label, size, stride in dims],
        data_offset=offset,
    )
    return T['std_msgs/msg/Float64MultiArray'](
        layout=layout, data=np.asarray(data, dtype=np.float64)
    )


# --- Float64MultiArray tables ------------------------------------------------------------

_small_graph = st.tuples(
    st.sampled_from(Group), st.integers(0, 7), st.integers(0, 2**32 - 1), st.integers(0, 4)
)


def graph_tables(group: Group, n: int, seed: int, extra: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertex and edge tables of a random connected graph (ids with gaps, not from 0)."""
    rng = np.random.default_rng(seed)
    dof = group.dof
    ids = np.sort(rng.choice(1000, n, replace=False)) - 20
    if group is Group.SE2:
        poses = np.column_stack([rng.uniform(-9, 9, (n, 2)), rng.uniform(-3, 3, n)])
    else:
        q = rng.standard_normal((n, 4))
        poses = np.column_stack(
            [rng.uniform(-9, 9, (n, 3)), q / np.linalg.norm(q, axis=1)[:, None]]
        )
    pairs = [(int(rng.integers(0, k)), k) for k in range(1, n)]
    if n > 1:
        pairs += [tuple(int(v) for v in rng.choice(n, 2, replace=False)) for _ in range(extra)]
    rows = []
    for i, k in pairs:
        g = rng.standard_normal((dof, dof))
        rows.append([ids[i], ids[k], *(g @ g.T + np.eye(dof)).reshape(-1)])
    vertices = np.column_stack([ids, poses]).astype(float).reshape(n, 1 + group.pose_width)
    edges = np.array(rows, dtype=float).reshape(len(rows), 2 + dof * dof)
    return vertices, edges


@st.composite
def mutated_values(draw: st.DrawFn, table: np.ndarray, kind: str) -> np.ndarray:
    """The table with a few cells changed: special floats, ids, bad information."""
    table = table.copy()
    rows, cols = table.shape
    for _ in range(draw(MUTATION_COUNT)):
        if rows == 0:
            break
        r, c = draw(st.integers(0, rows - 1)), draw(st.integers(0, cols - 1))
        what = draw(st.sampled_from(['special', 'copy_id', 'id', 'info', 'zero_quat']))
        if what == 'special':
            table[r, c] = draw(st.sampled_from(SPECIAL))
        elif what == 'copy_id' and rows > 1:
            table[r, 0 if kind == 'vertices' else c % 2] = table[(r + 1) % rows, 0]
        elif what == 'id':
            table[r, c % 2] = draw(
                st.one_of(
                    st.integers(-(2**60), 2**60).map(float), st.sampled_from([0.5, -1.0, 2.0**53])
                )
            )
        elif what == 'info' and kind == 'edges':
            dof = int(round(math.sqrt(cols - 2)))
            m = table[r, 2:].reshape(dof, dof)
            choice = draw(st.sampled_from(['asym', 'negative', 'zero', 'singular', 'scale']))
            if choice == 'asym':
                m[0, dof - 1] += draw(st.sampled_from([1e-12, 1.0, 1e300]))
            elif choice == 'negative':
                m[...] = -m
            elif choice == 'zero':
                m[...] = 0.0
            elif choice == 'singular':
                v = np.arange(1.0, dof + 1)
                m[...] = np.outer(v, v)
            else:
                m *= draw(st.sampled_from([1e-300, 1e-12, 1e12, 1e150, 1e300]))
        elif what == 'zero_quat' and kind == 'vertices' and cols == 8:
            table[r, 4:8] = 0.0
    return table


@st.composite
def table_message(
    draw: st.DrawFn, row_label: str, column_label: str, table: np.ndarray, kind: str
) -> Any:
    """A Float64MultiArray of ``table``, its layout and data mutated (or not)."""
    table = draw(mutated_values(table, kind))
    rows, cols = table.shape
    dims = [[row_label, rows, rows * cols], [column_label, cols, cols]]
    offset = draw(st.sampled_from([0, 0, 0, 1, 3]))
    data = np.concatenate([np.full(offset, -7.0), table.reshape(-1)])
    for _ in range(draw(MUTATION_COUNT)):
        what = draw(
            st.sampled_from(
                [
                    'row_label',
                    'col_label',
                    'drop_col_name',
                    'size',
                    'stride',
                    'offset',
                    'data_len',
                    'huge',
                ]
            )
        )
        d = draw(st.integers(0, 1))
        if what == 'row_label':
            dims[0][0] = draw(st.sampled_from(['', 'vertices', 'edges', 'candidates', 'rows']))
        elif what == 'col_label':
            dims[1][0] = draw(
                st.one_of(
                    st.sampled_from(
                        [
                            'id,x,y,theta',
                            'id,x,y,z,qx,qy,qz,qw',
                            ','.join(cv.edge_columns(Group.SE2)),
                            ','.join(cv.edge_columns(Group.SE3)),
                            'id , x , y , theta',
                            '',
                            'id,D,E',
                        ]
                    ),
                    st.text(max_size=12),
                )
            )
        elif what == 'drop_col_name':
            names = dims[1][0].split(',')
            names.pop(draw(st.integers(0, len(names) - 1)))
            dims[1][0] = ','.join(names)
        elif what == 'size':
            dims[d][1] = draw(st.one_of(st.integers(0, UINT32), st.just(dims[d][1] + 1)))
        elif what == 'stride':
            dims[d][2] = draw(st.one_of(st.integers(0, UINT32), st.just(max(dims[d][2] - 1, 0))))
        elif what == 'offset':
            offset = draw(st.integers(0, 5))
        elif what == 'data_len':
            data = (
                data[: draw(st.integers(0, data.size))]
                if draw(st.booleans())
                else np.append(data, 1.0)
            )
        elif what == 'huge':
            dims[0][1], dims[0][2] = UINT32, UINT32
    if draw(st.integers(0, 9)) == 0:  # wrong number of dimensions
        if draw(st.booleans()):
            dims.pop(draw(st.integers(0, 1)))
        else:
            dims.append(['extra', 1, 1])
    msg = multiarray([tuple(x) for x in dims], offset, data)
    return msg


@st.composite
def graph_table_messages(draw: st.DrawFn) -> tuple[Any, Any, Limits]:
    group, n, seed, extra = draw(_small_graph)
    vertices, edges = graph_tables(group, n, seed, extra)
    if draw(st.integers(0, 9)) == 0 and edges.shape[0]:  # an unknown vertex
        edges[0, 1] = vertices[:, 0].max() + 1
    if draw(st.integers(0, 9)) == 0 and edges.shape[0]:  # a self-loop
        edges[-1, 1] = edges[-1, 0]
    vmsg = draw(
        table_message('vertices', ','.join(cv.VERTEX_COLUMNS[group]), vertices, 'vertices')
    )
    emsg = draw(table_message('edges', ','.join(cv.edge_columns(group)), edges, 'edges'))
    return vmsg, emsg, draw(_maybe_limits)


TABLE_FIELDS = {'layout', 'data'}


def check_tables(vmsg: Any, emsg: Any, limits: Limits, target: str) -> None:
    vertices = attempt(
        f'{target}_vertices',
        'pose_graph/vertices',
        TABLE_FIELDS,
        limits,
        lambda: cv.vertices_from_multiarray(vmsg, 'pose_graph/vertices', limits),
    )
    edges = attempt(
        f'{target}_edges',
        'pose_graph/edges',
        TABLE_FIELDS,
        limits,
        lambda: cv.edges_from_multiarray(emsg, 'pose_graph/edges', limits),
    )
    if vertices is not None:
        n = vertices.ids.shape[0]
        assert vertices.poses.shape == (n, vertices.group.pose_width)
        assert np.isfinite(vertices.poses).all()
        assert np.unique(vertices.ids).size == n
        assert limits.max_nodes is None or n <= limits.max_nodes
    if edges is not None:
        m = edges.edge_ids.shape[0]
        assert edges.information.shape == (m, edges.group.dof, edges.group.dof)
        assert np.isfinite(edges.information).all()
        assert (edges.edge_ids[:, 0] != edges.edge_ids[:, 1]).all()
        assert limits.max_edges is None or m <= limits.max_edges
    if vertices is not None and edges is not None:
        graph = attempt(
            f'{target}_graph',
            'pose_graph/edges',
            TABLE_FIELDS,
            limits,
            lambda: cv.graph_from_tables(vertices, edges, 'pose_graph/edges'),
        )
        if graph is not None:
            assert_valid_graph(graph)
            assert graph.poses is not None


@pytest.mark.timeout(TIMEOUT)
@FUZZ
@given(messages=graph_table_messages())
def test_pose_graph_multiarrays_convert_or_raise_message_error(
    messages: tuple[Any, Any, Limits],
) -> None:
    check_tables(*messages, 'multiarray')


@pytest.mark.timeout(TIMEOUT)
@FUZZ
@given(
    rows=st.integers(0, 5),
    columns=st.lists(st.sampled_from(['D', 'E', 'A', 'T', 'Etilde', 'x', 'stamp']), max_size=4),
    seed=st.integers(0, 2**32 - 1),
    data=st.data(),
)
def test_utilities_multiarray(rows: int, columns: list[str], seed: int, data: Any) -> None:
    rng = np.random.default_rng(seed)
    table = np.column_stack([np.arange(rows), rng.standard_normal((rows, len(columns)))])
    table = table.reshape(rows, 1 + len(columns))
    msg = data.draw(table_message('candidates', ','.join(['id', *columns]), table, 'vertices'))
    result = attempt(
        'utilities_multiarray',
        'candidate_utilities',
        TABLE_FIELDS,
        cv.NO_LIMITS,
        lambda: cv.utilities_from_multiarray(msg),
    )
    if result is not None:
        assert result.utilities.shape == (result.ids.shape[0], len(result.criteria))
        assert result.stamps.shape == result.ids.shape
        assert not np.isinf(result.utilities).any()


# --- slam_toolbox MarkerArray graphs -----------------------------------------------------

_coordinate = st.one_of(st.floats(-50, 50, allow_nan=False), st.sampled_from(SPECIAL))


@st.composite
def slam_toolbox_markers(draw: st.DrawFn) -> Any:
    n = draw(st.integers(0, 8))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    ids = [int(v) for v in rng.choice(200, n, replace=False)]
    xy = rng.uniform(-20, 20, (n, 2))
    yaw = rng.uniform(-3, 3, n)
    markers = [
        marker(cv.SLAM_TOOLBOX_VERTEX_NS, vid, cv.SPHERE, at=pose((*p, 0.0), yaw_quaternion(a)))
        for vid, p, a in zip(ids, xy, yaw, strict=True)
    ]
    points = []
    for k in range(1, n):
        j = int(rng.integers(0, k))
        points += [(*xy[j], 0.0), (*xy[k], 0.0)]
    for _ in range(draw(st.integers(0, 3)) if n > 1 else 0):
        a, b = rng.choice(n, 2, replace=False)
        points += [(*xy[a], 0.0), (*xy[b], 0.0)]
    edges = [marker(cv.SLAM_TOOLBOX_EDGE_NS, 0, cv.LINE_LIST, points)]
    for _ in range(draw(MUTATION_COUNT)):
        what = draw(
            st.sampled_from(
                [
                    'dup_id',
                    'nan_pose',
                    'zero_quat',
                    'odd',
                    'off_vertex',
                    'point',
                    'ns',
                    'type',
                    'action',
                    'delete',
                    'same_place',
                    'empty_lines',
                ]
            )
        )
        if what == 'dup_id' and n > 1:
            markers[1].id = markers[0].id
        elif what == 'nan_pose' and n:
            markers[draw(st.integers(0, n - 1))].pose.position.x = draw(st.sampled_from(SPECIAL))
        elif what == 'zero_quat' and n:
            markers[draw(st.integers(0, n - 1))].pose.orientation = quaternion((0, 0, 0, 0))
        elif what == 'odd':
            edges[0].points = [*edges[0].points, point(0, 0)]
        elif what == 'off_vertex' and edges[0].points:
            edges[0].points[0] = point(1e3, 1e3)
        elif what == 'point' and edges[0].points:
            edges[0].points[-1] = point(draw(_coordinate), draw(_coordinate))
        elif what == 'ns':
            markers.append(
                marker(draw(st.sampled_from(['', 'other', 'candidates'])), 1, cv.SPHERE)
            )
        elif what == 'type' and n:
            markers[0].type = draw(st.sampled_from([cv.LINE_STRIP, cv.TEXT_VIEW_FACING, 7]))
        elif what == 'action' and n:
            markers[0].action = draw(st.sampled_from([1, 2, 3, 4, -1]))
        elif what == 'delete':
            markers.insert(0, marker('', 0, 0, action=cv.DELETEALL))
        elif what == 'same_place' and n > 1:
            markers[1].pose.position.x = markers[0].pose.position.x
            markers[1].pose.position.y = markers[0].pose.position.y
        elif what == 'empty_lines':
            edges.append(marker(cv.SLAM_TOOLBOX_EDGE_NS, 1, cv.LINE_LIST))
    return T['visualization_msgs/msg/MarkerArray'](markers=markers + edges)


@pytest.mark.timeout(TIMEOUT)
@FUZZ
@given(msg=slam_toolbox_markers(), limits=_maybe_limits)
def test_slam_toolbox_markers_convert_or_raise_message_error(msg: Any, limits: Limits) -> None:
    topic = 'slam_toolbox/graph_visualization'
    graph = attempt(
        'slam_toolbox_markers',
        topic,
        {'markers'},
        limits,
        lambda: cv.graph_from_markers(msg, PAPER, PAPER, topic, limits=limits),
    )
    if graph is not None:
        assert_valid_graph(graph)
        assert graph.group is Group.SE2 and graph.poses is not None
        assert limits.max_nodes is None or graph.node_count <= limits.max_nodes


# --- candidates: MarkerArray and Path ----------------------------------------------------


@st.composite
def candidate_points(draw: st.DrawFn) -> list[tuple[float, float, float]]:
    k = draw(st.sampled_from([0, 1, 2, 2, 3, 5, 5, 8, draw(st.integers(0, 30))]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    pts = np.cumsum(rng.uniform(-1, 1, (k, 3)), axis=0)
    if draw(st.integers(0, 9)) == 0:
        pts[:] = 0.0  # zero length
    out = [tuple(float(v) for v in p) for p in pts]
    if out and draw(st.integers(0, 9)) == 0:
        out[draw(st.integers(0, len(out) - 1))] = (draw(_coordinate), draw(_coordinate), 0.0)
    return out


@st.composite
def candidate_markers(draw: st.DrawFn) -> Any:
    markers = []
    for c in range(draw(st.integers(0, 8))):
        m = marker('candidates', c, cv.LINE_STRIP, draw(candidate_points()))
        for _ in range(draw(st.sampled_from([0, 0, 0, 0, 0, 1, 2]))):
            what = draw(
                st.sampled_from(['type', 'action', 'dup', 'frame', 'pose', 'quat', 'delete'])
            )
            if what == 'type':
                m.type = draw(st.sampled_from([cv.LINE_LIST, cv.SPHERE, 0, 99]))
            elif what == 'action':
                m.action = draw(st.sampled_from([1, 2, 3, 5]))
            elif what == 'dup' and markers:
                m.id = markers[0].id
            elif what == 'frame':
                m.header.frame_id = draw(st.sampled_from(['odom', '', 'map']))
            elif what == 'pose':
                m.pose = pose(
                    (draw(_coordinate), draw(_coordinate), 0.0),
                    yaw_quaternion(draw(st.floats(-4, 4))),
                )
            elif what == 'quat':
                m.pose.orientation = quaternion(
                    draw(
                        st.sampled_from(
                            [
                                (0, 0, 0, 0),
                                (0, 0, 0, math.nan),
                                (1e308, 1e308, 0, 0),
                                (0, 0, 1, 1),
                            ]
                        )
                    )
                )
            elif what == 'delete':
                m.action = cv.DELETE
        markers.append(m)
    return T['visualization_msgs/msg/MarkerArray'](markers=markers)


def check_batch(batch: cv.CandidateBatch, limits: Limits) -> None:
    assert batch.candidates
    assert np.unique(batch.ids).size == len(batch.candidates)
    assert limits.max_candidates is None or len(batch.candidates) <= limits.max_candidates
    for candidate in batch.candidates:
        k = candidate.points.shape[0]
        assert candidate.points.shape == (k, 3) and k >= 2
        assert np.isfinite(candidate.points).all()
        assert limits.max_points_per_candidate is None or k <= limits.max_points_per_candidate


@pytest.mark.timeout(TIMEOUT)
@FUZZ
@given(msg=candidate_markers(), limits=_maybe_limits)
def test_candidate_markers_convert_or_raise_message_error(msg: Any, limits: Limits) -> None:
    batch = attempt(
        'candidate_markers',
        'candidate_paths',
        {'markers'},
        limits,
        lambda: cv.candidates_from_markers(msg, 'candidate_paths', limits),
    )
    if batch is not None:
        check_batch(batch, limits)


@pytest.mark.timeout(TIMEOUT)
@FUZZ
@given(points=candidate_points(), limits=_maybe_limits)
def test_candidate_path_converts_or_raises_message_error(
    points: list[tuple[float, float, float]], limits: Limits
) -> None:
    stamped = T['geometry_msgs/msg/PoseStamped']
    msg = T['nav_msgs/msg/Path'](
        header=header(), poses=[stamped(header=header(), pose=pose(p)) for p in points]
    )
    batch = attempt(
        'candidate_path',
        'candidate_path',
        {'poses', 'header'},
        limits,
        lambda: cv.candidate_from_path(msg, 'candidate_path', limits, candidate_id=3),
    )
    if batch is not None:
        check_batch(batch, limits)


# --- rtabmap MapGraph and slam_toolbox PoseGraph -----------------------------------------


def int32(value: float) -> int:
    """An id as an int32 field holds it (values it cannot hold become 0)."""
    return int(value) if np.isfinite(value) and INT32[0] <= value <= INT32[1] else 0


@st.composite
def map_graphs(draw: st.DrawFn) -> Any:
    group, n, seed, extra = draw(_small_graph)
    vertices, edges = graph_tables(Group.SE3, n, seed, extra)
    ids = vertices[:, 0].astype(np.int32)
    poses = [pose(v[1:4], v[4:8]) for v in vertices]
    transform = T['geometry_msgs/msg/Transform'](
        translation=T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
        rotation=quaternion((0, 0, 0, 1)),
    )
    links = [
        T['rtabmap_msgs/msg/Link'](
            from_id=int32(e[0]),
            to_id=int32(e[1]),
            type=0,
            transform=transform,
            information=np.array(e[2:], dtype=np.float64),
        )
        for e in draw(mutated_values(edges, 'edges'))
    ]
    for _ in range(draw(MUTATION_COUNT)):
        what = draw(st.sampled_from(['prior', 'unknown', 'drop_pose', 'dup_id', 'nan', 'quat']))
        if what == 'prior' and n:
            links.append(
                T['rtabmap_msgs/msg/Link'](
                    from_id=int(ids[0]),
                    to_id=int(ids[0]),
                    type=1,
                    transform=transform,
                    information=np.full(36, draw(st.sampled_from(SPECIAL))),
                )
            )
        elif what == 'unknown' and links:
            links[0].to_id = draw(st.integers(*INT32))
        elif what == 'drop_pose' and poses:
            poses.pop()
        elif what == 'dup_id' and n > 1:
            ids[1] = ids[0]
        elif what == 'nan' and poses:
            poses[0].position.z = draw(st.sampled_from(SPECIAL))
        elif what == 'quat' and poses:
            poses[-1].orientation = quaternion((0, 0, 0, 0))
    return T['rtabmap_msgs/msg/MapGraph'](
        header=header(), map_to_odom=transform, poses_id=ids, poses=poses, links=links
    )


@pytest.mark.timeout(TIMEOUT)
@FUZZ
@given(msg=map_graphs(), projection=st.sampled_from(RtabmapProjection), limits=_maybe_limits)
def test_rtabmap_map_graph_converts_or_raises_message_error(
    msg: Any, projection: RtabmapProjection, limits: Limits
) -> None:
    graph = attempt(
        'rtabmap_map_graph',
        'rtabmap/mapGraph',
        {'poses_id', 'poses', 'links'},
        limits,
        lambda: cv.graph_from_map_graph(msg, projection, 'rtabmap/mapGraph', limits),
    )
    if graph is not None:
        assert_valid_graph(graph)


@st.composite
def slam_toolbox_pose_graphs(draw: st.DrawFn) -> Any:
    _, n, seed, extra = draw(_small_graph)
    vertices, edges = graph_tables(Group.SE2, n, seed, extra)
    edges = draw(mutated_values(edges, 'edges'))
    nodes = [
        T['slam_toolbox/msg/GraphNode'](
            node_id=int(v[0]), pose=pose((v[1], v[2], 0.0), yaw_quaternion(v[3]))
        )
        for v in draw(mutated_values(vertices, 'vertices'))
        if np.isfinite(v[0]) and INT32[0] <= v[0] <= INT32[1]
    ]
    graph_edges = [
        T['slam_toolbox/msg/GraphEdge'](
            source_id=int32(e[0]),
            target_id=int32(e[1]),
            relative_pose=pose(),
            covariance=np.array(e[2:], dtype=np.float64),
        )
        for e in edges
    ]
    return T['slam_toolbox/msg/PoseGraph'](header=header(), nodes=nodes, edges=graph_edges)


@pytest.mark.timeout(TIMEOUT)
@FUZZ
@given(msg=slam_toolbox_pose_graphs(), limits=_maybe_limits)
def test_slam_toolbox_pose_graph_converts_or_raises_message_error(
    msg: Any, limits: Limits
) -> None:
    graph = attempt(
        'slam_toolbox_pose_graph',
        'slam_toolbox/pose_graph',
        {'nodes', 'edges'},
        limits,
        lambda: cv.graph_from_slam_toolbox_pose_graph(msg, limits=limits),
    )
    if graph is not None:
        assert_valid_graph(graph)


# --- long variant (opt in with -m slow) --------------------------------------------------


@pytest.mark.slow
@pytest.mark.timeout(3600)
@FUZZ_SLOW
@given(
    tables=graph_table_messages(),
    markers=slam_toolbox_markers(),
    candidates=candidate_markers(),
    limits=_maybe_limits,
)
def test_long_message_fuzz(
    tables: tuple[Any, Any, Limits], markers: Any, candidates: Any, limits: Limits
) -> None:
    check_tables(*tables, 'long_multiarray')
    attempt(
        'long_slam_toolbox_markers',
        'slam_toolbox/graph_visualization',
        {'markers'},
        limits,
        lambda: cv.graph_from_markers(
            markers, PAPER, PAPER, 'slam_toolbox/graph_visualization', limits=limits
        ),
    )
    batch = attempt(
        'long_candidate_markers',
        'candidate_paths',
        {'markers'},
        limits,
        lambda: cv.candidates_from_markers(candidates, 'candidate_paths', limits),
    )
    if batch is not None:
        check_batch(batch, limits)
