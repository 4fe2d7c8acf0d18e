"""Reading g2o files: good input, every kind of bad input, merging, chaining, datasets."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from graphs import DATA, dataset, matrix_pose, pose_matrix, random_transform

from graph_opt.core.base.errors import (
    BagError,
    FrameError,
    GraphError,
    GraphOptError,
    LimitError,
    MessageError,
    ParseError,
)
from graph_opt.core.base.kiefer import Criterion
from graph_opt.core.graph.io import parse_g2o, parse_g2o_file, read_g2o, read_g2o_file
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.core.information.fim import Frame, edge_information, fim_matrix

SE2_INFO = '10 0 0 10 0 100'
SE3_INFO = ' '.join('100' if r == c else '0' for r in range(6) for c in range(r, 6))

GOOD_SE2 = """# a comment, then a blank line

VERTEX_SE2 7 1.0 2.0 0.5
VERTEX_SE2 3 0.0 0.0 0.0
VERTEX_SE2 5 1.0 0.0 -0.25
EDGE_SE2 3 5 1.0 0.0 -0.25 10 1 2 20 3 300
EDGE_SE2 5 7 0.0 2.0 0.75 10 0 0 10 0 100
"""


def _write(tmp_path: Path, text: str | bytes, name: str = 'graph.g2o') -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding='utf-8')
    return path


# --- the exception tree ------------------------------------------------------------------


def test_exception_tree() -> None:
    assert issubclass(ParseError, GraphOptError)
    assert issubclass(GraphError, GraphOptError)
    assert issubclass(FrameError, GraphError)
    assert issubclass(MessageError, GraphOptError)
    assert issubclass(LimitError, MessageError)
    assert issubclass(BagError, GraphOptError)
    err = ParseError('a.g2o', 12, 'bad')
    assert (str(err), err.source, err.line, err.reason) == ('a.g2o:12: bad', 'a.g2o', 12, 'bad')
    assert str(ParseError('a.g2o', None, 'empty')) == 'a.g2o: empty'
    assert str(MessageError('/graph', 'layout.dim[1].label', 'missing')) == (
        '/graph: layout.dim[1].label: missing'
    )


# --- good files --------------------------------------------------------------------------


def test_parse_se2_sorts_vertices_and_keeps_information(tmp_path: Path) -> None:
    graph = read_g2o(_write(tmp_path, GOOD_SE2))
    assert graph.group is Group.SE2 and graph.dof == 3
    assert graph.ids.tolist() == [3, 5, 7]
    assert graph.anchor_id == 3
    assert graph.poses is not None
    np.testing.assert_array_equal(graph.poses, [[0, 0, 0], [1, 0, -0.25], [1, 2, 0.5]])
    assert graph.edges.tolist() == [[0, 1], [1, 2]]
    np.testing.assert_array_equal(graph.information[0], [[10, 1, 2], [1, 20, 3], [2, 3, 300]])
    np.testing.assert_array_equal(graph.information[1], np.diag([10.0, 10.0, 100.0]))


def test_parse_se3_reads_the_21_upper_triangular_entries() -> None:
    rng = np.random.default_rng(3)
    g = rng.standard_normal((6, 6))
    info = g @ g.T + 6 * np.eye(6)
    upper = ' '.join(repr(float(info[r, c])) for r in range(6) for c in range(r, 6))
    text = (
        'VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\n'
        'VERTEX_SE3:QUAT 1 1 2 3 0 0 0.7071067811865476 0.7071067811865476\n'
        f'EDGE_SE3:QUAT 0 1 1 2 3 0 0 0.7071067811865476 0.7071067811865476 {upper}\n'
    )
    graph = parse_g2o(text, 'se3')
    assert graph.group is Group.SE3 and graph.dof == 6
    assert (graph.node_count, graph.edge_count) == (2, 1)
    np.testing.assert_allclose(graph.information[0], info, rtol=1e-15)
    assert graph.poses is not None
    np.testing.assert_allclose(graph.poses[1, :3], [1, 2, 3])


def test_parse_g2o_default_source_name() -> None:
    with pytest.raises(ParseError, match=r'^<string>:1: unknown tag'):
        parse_g2o('NOPE 1 2 3\n')


# --- bad files: every error names the file and the line ----------------------------------

V = 'VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n'
BAD_LINES = {
    'unknown tag': (V + 'VERTEX_XY 2 0 0\n', 3, 'unknown tag'),
    'FIX without an id': (V + 'FIX\n', 3, 'FIX needs at least one vertex id'),
    'FIX of a non-integer': (V + 'FIX 0 one\n', 3, 'not an integer'),
    'FIX of an unknown vertex': (V + 'FIX 0\nFIX 4\n', 4, 'FIX of unknown vertex 4'),
    'non-UTF-8 byte': (V + '# caf\udce9\n', 3, 'not UTF-8 text: byte 0xe9 at column 6'),
    'edge with too few fields': (V + 'EDGE_SE2 0 1 1 0 0 10 0 0 10 0\n', 3, 'needs 11 fields'),
    'vertex with too many fields': (V + 'VERTEX_SE2 2 0 0 0 0\n', 3, 'needs 4 fields'),
    'non-numeric value': (V + 'VERTEX_SE2 2 zero 0 0\n', 3, 'not a number'),
    'non-integer id': (V + 'VERTEX_SE2 2.5 0 0 0\n', 3, 'not an integer'),
    'non-integer edge id': (V + f'EDGE_SE2 0 b 1 0 0 {SE2_INFO}\n', 3, 'not an integer'),
    'nan information': (V + 'EDGE_SE2 0 1 1 0 0 10 0 0 nan 0 100\n', 3, 'not finite'),
    'inf pose': (V + 'VERTEX_SE2 2 inf 0 0\n', 3, 'not finite'),
    'negative inf measurement': (V + f'EDGE_SE2 0 1 -inf 0 0 {SE2_INFO}\n', 3, 'not finite'),
    'non-PSD information': (
        V + f'EDGE_SE2 0 1 1 0 0 {SE2_INFO}\nEDGE_SE2 1 0 1 0 0 10 0 0 10 0 -1\n',
        4,
        'positive semi-definite',
    ),
    'indefinite information': (
        V + 'EDGE_SE2 0 1 1 0 0 1 5 0 1 0 1\n',
        3,
        'positive semi-definite',
    ),
    'edge to unknown vertex': (V + f'EDGE_SE2 0 9 1 0 0 {SE2_INFO}\n', 3, 'unknown vertex 9'),
    'self-loop': (V + f'EDGE_SE2 1 1 0 0 0 {SE2_INFO}\n', 3, 'to itself'),
    'duplicate vertex': (V + 'VERTEX_SE2 1 5 5 0\n', 3, 'already defined on line 2'),
    'mixed SE2 and SE3': (V + 'VERTEX_SE3:QUAT 2 0 0 0 0 0 0 1\n', 3, 'in a SE2 file'),
    'zero quaternion': (
        'VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 0 0 0 0 0 0 0\n',
        2,
        'quaternion is zero',
    ),
    'zero measurement quaternion': (
        'VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 0 0 0 0 0 0 1\n'
        f'EDGE_SE3:QUAT 0 1 0 0 0 0 0 0 0 {SE3_INFO}\n',
        3,
        'quaternion is zero',
    ),
}


@pytest.mark.parametrize('case', sorted(BAD_LINES))
def test_bad_line_raises_parse_error_naming_file_and_line(tmp_path: Path, case: str) -> None:
    text, line, reason = BAD_LINES[case]
    path = _write(tmp_path, text.encode('utf-8', errors='surrogateescape'))
    # --repair-information changes nothing but PSD failures
    for repair in (False,) if 'semi-definite' in reason else (False, True):
        with pytest.raises(ParseError) as info:
            read_g2o_file(path, repair_information=repair)
        assert f'{path}:{line}: ' in str(info.value)
        assert reason in str(info.value)
        assert (info.value.source, info.value.line) == (str(path), line)
    if '\udce9' not in text:
        with pytest.raises(ParseError, match=f'^src:{line}: '):
            parse_g2o(text, 'src')


BAD_FILES: dict[str, tuple[Callable[[Path], Path], str]] = {
    'empty file': (lambda d: _write(d, ''), 'no vertices and no edges'),
    'comment-only file': (lambda d: _write(d, '# nothing\n\n   \n# here\n'), 'no vertices'),
    'missing file': (lambda d: d / 'absent.g2o', 'cannot read'),
    'directory': (lambda d: d, 'cannot read'),
}


@pytest.mark.parametrize('case', sorted(BAD_FILES))
def test_bad_file_raises_parse_error_naming_the_file(tmp_path: Path, case: str) -> None:
    make, reason = BAD_FILES[case]
    path = make(tmp_path)
    with pytest.raises(ParseError) as info:
        read_g2o(path)
    # a problem with the whole file has no line: the message starts with the file name
    assert str(info.value).startswith(f'{path}: ')
    assert reason in str(info.value)
    assert info.value.line is None


# --- merging parallel edges --------------------------------------------------------------


def test_parallel_edges_are_merged_by_adding_information() -> None:
    text = (
        V
        + 'VERTEX_SE2 2 2 0 0\n'
        + 'EDGE_SE2 0 1 1 0 0 10 1 0 10 0 100\n'
        + 'EDGE_SE2 1 2 1 0 0 10 0 0 10 0 100\n'
        + 'EDGE_SE2 0 1 1 0 0 5 0 2 6 0 7\n'
        + 'EDGE_SE2 1 0 -1 0 0 1 0 0 1 0 1\n'
    )
    graph = parse_g2o(text)
    assert graph.edge_count == 2
    assert graph.edges.tolist() == [[0, 1], [1, 2]]
    np.testing.assert_array_equal(graph.information[0], [[16, 1, 2], [1, 17, 0], [2, 0, 108]])
    # merging leaves Y (a sum over edges) unchanged
    once = parse_g2o(
        V
        + 'VERTEX_SE2 2 2 0 0\n'
        + 'EDGE_SE2 0 1 1 0 0 16 1 2 17 0 108\n'
        + 'EDGE_SE2 1 2 1 0 0 10 0 0 10 0 100\n'
    )
    assert (fim_matrix(graph).matrix != fim_matrix(once).matrix).nnz == 0


def _edge_records(path: Path) -> list[tuple[tuple[int, int], np.ndarray]]:
    """``(pair, information)`` of every EDGE_SE2 line, read by the test itself."""
    records = []
    for raw in path.read_text(encoding='utf-8').splitlines():
        tokens = raw.split()
        if tokens and tokens[0] == 'EDGE_SE2':
            u = [float(t) for t in tokens[6:12]]
            info = np.array([[u[0], u[1], u[2]], [u[1], u[3], u[4]], [u[2], u[4], u[5]]])
            records.append(((int(tokens[1]), int(tokens[2])), info))
    return records


def test_csail_repeated_pair_is_merged() -> None:
    records = _edge_records(DATA / 'CSAIL.g2o')
    assert len(records) == 1172
    pairs = [frozenset(p) for p, _ in records]
    repeated = [p for p in set(pairs) if pairs.count(p) > 1]
    assert len(repeated) == 1
    graph = dataset('CSAIL')
    assert graph.edge_count == 1171
    expected = sum(info for p, info in records if frozenset(p) == repeated[0])
    i, k = sorted(repeated[0])
    index = {int(v): p for p, v in enumerate(graph.ids)}
    row = [j for j, (a, b) in enumerate(graph.edges.tolist()) if {a, b} == {index[i], index[k]}]
    assert len(row) == 1
    np.testing.assert_allclose(graph.information[row[0]], expected, rtol=1e-15)


# --- files of edges only -----------------------------------------------------------------


def _se2(x: float, y: float, theta: float) -> np.ndarray:
    return pose_matrix(Group.SE2, np.array([x, y, theta]))


def test_edges_only_file_gets_chained_poses() -> None:
    # a tree over ids 10..13, lines out of order, the edge to 13 recorded from 13 to 12
    z = {
        (11, 12): (2.0, 0.5, -0.3),
        (13, 12): (0.5, -1.0, 1.0),
        (10, 11): (1.0, 0.0, math.pi / 2),
    }
    text = ''.join(f'EDGE_SE2 {i} {k} {x} {y} {t} {SE2_INFO}\n' for (i, k), (x, y, t) in z.items())
    graph = parse_g2o(text)
    assert graph.ids.tolist() == [10, 11, 12, 13]
    t10 = np.eye(3)
    t11 = t10 @ _se2(*z[(10, 11)])
    t12 = t11 @ _se2(*z[(11, 12)])
    t13 = t12 @ np.linalg.inv(_se2(*z[(13, 12)]))
    assert graph.poses is not None
    for pose, expected in zip(graph.poses, (t10, t11, t12, t13), strict=True):
        np.testing.assert_allclose(pose_matrix(Group.SE2, pose), expected, atol=1e-12)
    # and the chained poses make the measurements exact: Z_ik = T_i^-1 T_k
    for (i, k), meas in z.items():
        ti = pose_matrix(Group.SE2, graph.poses[i - 10])
        tk = pose_matrix(Group.SE2, graph.poses[k - 10])
        np.testing.assert_allclose(np.linalg.inv(ti) @ tk, _se2(*meas), atol=1e-12)


def test_edges_only_chaining_against_the_edge_direction() -> None:
    # 1 -> 0 only: vertex 1 sits at Z^-1 of the lowest id
    graph = parse_g2o(f'EDGE_SE2 1 0 2.0 1.0 0.5 {SE2_INFO}\n')
    assert graph.poses is not None
    np.testing.assert_allclose(graph.poses[0], [0, 0, 0], atol=1e-15)
    expected = np.linalg.inv(_se2(2.0, 1.0, 0.5))
    np.testing.assert_allclose(pose_matrix(Group.SE2, graph.poses[1]), expected, atol=1e-12)


def test_edges_only_se3_chaining_composes_transforms() -> None:
    rng = np.random.default_rng(11)
    z01 = random_transform(rng, Group.SE3, 2.0)
    z21 = random_transform(rng, Group.SE3, 2.0)
    upper = ' '.join('9' if r == c else '0' for r in range(6) for c in range(r, 6))

    def line(i: int, k: int, z: np.ndarray) -> str:
        m = ' '.join(repr(float(v)) for v in matrix_pose(Group.SE3, z))
        return f'EDGE_SE3:QUAT {i} {k} {m} {upper}'

    graph = parse_g2o(line(0, 1, z01) + '\n' + line(2, 1, z21) + '\n')
    assert graph.poses is not None
    expected = [np.eye(4), z01, z01 @ np.linalg.inv(z21)]
    for pose, t in zip(graph.poses, expected, strict=True):
        np.testing.assert_allclose(pose_matrix(Group.SE3, pose), t, atol=1e-12)


def test_edges_only_disconnected_file_has_no_poses(tmp_path: Path) -> None:
    text = f'EDGE_SE2 0 1 1 0 0 {SE2_INFO}\nEDGE_SE2 2 3 1 0 0 {SE2_INFO}\n'
    graph = read_g2o(_write(tmp_path, text))
    assert graph.poses is None
    assert graph.node_count == 4
    with pytest.raises(FrameError):
        fim_matrix(graph, Frame.ADJOINT)
    with pytest.raises(FrameError):
        edge_information(graph, Frame.ROTATED)
    y = fim_matrix(graph, Frame.LOCAL)
    assert y.degenerate
    criteria = y.criteria()
    assert criteria[Criterion.D] == 0.0 and criteria[Criterion.E] == 0.0
    # T of Y_r: vertices 1, 2, 3 each touch one edge of trace 120; N = 3 * 3
    assert criteria[Criterion.T] == pytest.approx(3 * 120 / 9)


def test_kitti_edges_only_dataset_is_chained() -> None:
    records = _edge_records(DATA / 'kitti_00.g2o')
    assert len(records) == 4677
    graph = dataset('kitti_00')
    assert graph.group is Group.SE2
    assert graph.node_count == 4541
    assert graph.edge_count == len({frozenset(p) for p, _ in records})
    assert graph.poses is not None
    np.testing.assert_array_equal(graph.poses[0], [0.0, 0.0, 0.0])
    # the odometry edge 0 -> 1 places vertex 1 at its measurement
    (pair, _), line = records[0], (DATA / 'kitti_00.g2o').read_text().splitlines()[0].split()
    assert pair == (0, 1)
    np.testing.assert_allclose(graph.poses[1], [float(v) for v in line[3:6]], atol=1e-12)


# --- bundled datasets --------------------------------------------------------------------

COUNTS = {
    'MITb': (808, 827),
    'CSAIL': (1045, 1171),
    'INTEL': (1228, 1483),
    'garage': (1661, 6275),
    'M3500': (3500, 5453),
    'city10000': (10000, 20687),
}


@pytest.mark.parametrize('name', sorted(COUNTS))
def test_bundled_dataset_counts(name: str) -> None:
    graph = dataset(name)
    assert (graph.node_count, graph.edge_count) == COUNTS[name]
    assert graph.poses is not None
    assert graph.anchor_id == int(graph.ids.min())


@pytest.mark.parametrize('name', sorted(p.stem for p in DATA.glob('*.g2o')))
def test_every_bundled_dataset_matches_its_own_lines(name: str) -> None:
    """Vertices = VERTEX lines (or edge endpoints), edges = distinct pairs: counted here."""
    vertices, pairs = set(), set()
    for raw in (DATA / f'{name}.g2o').read_text(encoding='utf-8').splitlines():
        tokens = raw.split()
        if tokens and tokens[0].startswith('VERTEX'):
            vertices.add(int(tokens[1]))
        elif tokens and tokens[0].startswith('EDGE'):
            pairs.add(frozenset((int(tokens[1]), int(tokens[2]))))
    if not vertices:
        vertices = set().union(*pairs)
    graph: PoseGraph = dataset(name)
    assert graph.ids.tolist() == sorted(vertices)
    assert graph.edge_count == len(pairs)
    assert np.all(graph.edges[:, 0] != graph.edges[:, 1])


# --- g2o as real tools write it: FIX, byte-order mark, trailing comments -----------------

#: Four vertices, a loop, non-isotropic information: the anchored criteria depend on the anchor.
LOOP_SE2 = """VERTEX_SE2 0 0 0 0
VERTEX_SE2 1 1 0 0
VERTEX_SE2 2 1 1 0.5
VERTEX_SE2 3 0 1 1.0
EDGE_SE2 0 1 1 0 0 10 1 0 20 0 300
EDGE_SE2 1 2 0 1 0.5 40 0 2 10 0 100
EDGE_SE2 2 3 -1 0 0.5 10 0 0 10 0 50
EDGE_SE2 3 0 0 -1 -1 30 2 0 5 1 80
"""


def _relabelled(text: str, new_id: dict[int, int]) -> str:
    """``text`` with vertex ids replaced (``new_id``), every other token unchanged."""
    lines = []
    for raw in text.splitlines():
        tokens = raw.split()
        count = 2 if tokens[0].startswith('EDGE') else 1
        ids = [str(new_id[int(v)]) for v in tokens[1 : 1 + count]]
        lines.append(' '.join([tokens[0], *ids, *tokens[1 + count :]]))
    return '\n'.join(lines) + '\n'


def test_fix_line_makes_its_vertex_the_anchor() -> None:
    from graph_opt.core.criteria.analysis import analyse_graph

    free = parse_g2o(LOOP_SE2)
    fixed = parse_g2o_file(LOOP_SE2 + 'FIX 2\n')
    assert (free.anchor_id, fixed.anchor_id, fixed.fixed_ids) == (0, 2, (2,))
    np.testing.assert_array_equal(fixed.graph.ids, free.ids)
    # the same graph with vertex 2 renamed to the lowest id: anchored there by convention
    moved = parse_g2o(_relabelled(LOOP_SE2, {0: 10, 1: 11, 2: -1, 3: 13}))
    assert moved.anchor_id == -1
    got = analyse_graph(fixed.graph).as_json()
    assert got['anchor'] == 2
    want = analyse_graph(moved).as_json()
    other = analyse_graph(free).as_json()
    for key in ('fim', 'laplacian'):
        for c in Criterion:
            assert got[key][c.value] == pytest.approx(want[key][c.value], rel=1e-12)
    # D (a determinant, eq. 4) does not depend on the anchor; T and E do, so the test can fail
    assert got['fim']['D'] == pytest.approx(other['fim']['D'], rel=1e-12)
    assert got['fim']['T'] != pytest.approx(other['fim']['T'], rel=1e-6)
    assert got['fim']['E'] != pytest.approx(other['fim']['E'], rel=1e-6)


def test_several_fixed_vertices_anchor_the_lowest_fixed_id() -> None:
    got = parse_g2o_file(LOOP_SE2 + 'FIX 3\nFIX 2 3\n')
    assert (got.anchor_id, got.fixed_ids) == (2, (3, 2))
    assert parse_g2o_file(LOOP_SE2 + 'FIX 0\n').anchor_id == 0


def test_fix_in_an_edges_only_file_and_in_growth_subgraphs() -> None:
    edges = ''.join(line + '\n' for line in LOOP_SE2.splitlines() if line.startswith('EDGE'))
    graph = parse_g2o(edges + 'FIX 3\n')
    assert graph.poses is not None and graph.anchor_id == 3
    assert graph.induced_by_first(4).anchor_id == 3
    # the first three vertices do not hold the anchor: anchored at their lowest id
    assert graph.induced_by_first(3).anchor_id == 0
    with pytest.raises(ParseError, match=r'^<string>:5: FIX of unknown vertex 9$'):
        parse_g2o(edges + 'FIX 9\n')


def test_gauge_edges_swap_the_anchor_with_vertex_zero() -> None:
    graph = parse_g2o(LOOP_SE2 + 'FIX 2\n')
    assert graph.edges.tolist() == [[0, 1], [1, 2], [2, 3], [3, 0]]
    assert graph.gauge_edges.tolist() == [[2, 1], [1, 0], [0, 3], [3, 2]]
    free = parse_g2o(LOOP_SE2)
    assert free.gauge_edges is free.edges
    with pytest.raises(GraphError, match='the anchor 7 is not a vertex'):
        PoseGraph.from_arrays(Group.SE2, [0, 1], None, [[0, 1]], [np.eye(3)], anchor_id=7)


def test_fisher_information_keeps_vertex_order_with_a_fixed_vertex() -> None:
    from graph_opt.core.information.fim import fisher_information

    fixed = parse_g2o(LOOP_SE2 + 'FIX 2\n')
    free = parse_g2o(LOOP_SE2)
    a, b = fisher_information(fixed), fisher_information(free)
    assert (a != b).nnz == 0


def test_byte_order_mark_and_trailing_comments(tmp_path: Path) -> None:
    plain = parse_g2o(GOOD_SE2)
    commented = ''.join(
        f'{line}  # line {n}: measured\n' if line else '\n'
        for n, line in enumerate(GOOD_SE2.splitlines(), start=1)
    )
    assert 'EDGE_SE2 3 5 1.0 0.0 -0.25 10 1 2 20 3 300  # line 6: measured' in commented
    for graph in (
        parse_g2o('\ufeff' + GOOD_SE2),
        parse_g2o(commented),
        read_g2o(_write(tmp_path, b'\xef\xbb\xbf' + commented.encode('utf-8'))),
        parse_g2o(GOOD_SE2.replace('VERTEX_SE2 3 0.0 0.0 0.0', 'VERTEX_SE2 3 0.0 0.0 0.0#x')),
    ):
        assert graph.ids.tolist() == plain.ids.tolist()
        np.testing.assert_array_equal(graph.information, plain.information)
    with pytest.raises(ParseError, match=r'^<string>:2: unknown tag'):
        parse_g2o('VERTEX_SE2 0 0 0 0\n\ufeffVERTEX_SE2 1 0 0 0\n')


def test_undecodable_byte_names_file_line_and_column(tmp_path: Path) -> None:
    path = _write(tmp_path, b'\xef\xbb\xbfVERTEX_SE2 0 0 0 0\r\n# \xff\xfe\nVERTEX_SE2 1 0 0 0\n')
    with pytest.raises(ParseError) as info:
        read_g2o(path)
    assert str(info.value) == f'{path}:2: not UTF-8 text: byte 0xff at column 3'
    assert info.value.line == 2


# --- repairing indefinite information ----------------------------------------------------

#: SE(2) information with eigenvalues -4, 6 and 100 (upper triangle 1 5 0 1 0 100).
INDEFINITE_SE2 = '1 5 0 1 0 100'


def test_repair_information_projects_onto_the_psd_cone() -> None:
    from graph_opt.core.graph.pose_graph import information_problems, repair_information

    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    lam = np.array([-6e6, -2.0, 0.5, 3.0, 1e3, 4e6])
    bad = q @ np.diag(lam) @ q.T
    good = np.diag([1.0, 2, 3, 4, 5, 6])
    nan = np.full((6, 6), np.nan)
    asymmetric = good.copy()
    asymmetric[0, 1] = 1.0
    got = repair_information(np.stack([good, bad, nan, asymmetric]))
    assert got.repaired.tolist() == [1] and got.count == 1
    assert got.smallest_eigenvalue == pytest.approx(-6e6, rel=1e-9)
    want = q @ np.diag(np.maximum(lam, 0.0)) @ q.T
    np.testing.assert_allclose(got.information[1], want, rtol=0, atol=1e-9 * 4e6)
    np.testing.assert_allclose(
        np.linalg.eigvalsh(got.information[1]),
        [0, 0, 0.5, 3, 1e3, 4e6],
        rtol=1e-9,
        atol=1e-9 * 4e6,
    )
    np.testing.assert_array_equal(got.information[0], good)
    assert np.isnan(got.information[2]).all()
    np.testing.assert_array_equal(got.information[3], asymmetric)
    assert [j for j, _ in information_problems(got.information)] == [2, 3]
    empty = repair_information(np.zeros((0, 3, 3)))
    assert empty.count == 0 and empty.smallest_eigenvalue == 0.0


def test_repair_information_flag_of_the_reader(tmp_path: Path) -> None:
    from graph_opt.core.criteria.analysis import analyse_graph
    from graph_opt.core.graph.pose_graph import repair_information

    text = LOOP_SE2.replace('0 1 1 0 0 10 1 0 20 0 300', f'0 1 1 0 0 {INDEFINITE_SE2}')
    text = text.replace('2 3 -1 0 0.5 10 0 0 10 0 50', f'2 3 -1 0 0.5 {INDEFINITE_SE2}')
    path = _write(tmp_path, text)
    with pytest.raises(ParseError, match=rf'^{path}:5: .*semi-definite \(eigenvalue -4\)'):
        read_g2o(path)
    got = read_g2o_file(path, repair_information=True)
    assert got.repaired_lines == (5, 7) and got.repaired_edges == 2
    assert got.smallest_eigenvalue == pytest.approx(-4.0)
    phi = parse_g2o(LOOP_SE2).information.copy()
    upper = np.array([1.0, 5, 0, 1, 0, 100])
    rows, cols = np.triu_indices(3)
    for j in (0, 2):
        phi[j][rows, cols] = upper
        phi[j][cols, rows] = upper
    projected = repair_information(phi).information
    assert np.linalg.eigvalsh(projected[0]).min() >= -1e-12
    np.testing.assert_allclose(got.graph.information, projected, rtol=1e-15, atol=0)
    want = PoseGraph.from_arrays(
        Group.SE2,
        [0, 1, 2, 3],
        parse_g2o(LOOP_SE2).poses,
        [[0, 1], [1, 2], [2, 3], [3, 0]],
        projected,
    )
    a, b = analyse_graph(got.graph).as_json(), analyse_graph(want).as_json()
    assert a['fim'] == b['fim'] and a['laplacian'] == b['laplacian']
    clean = read_g2o_file(_write(tmp_path, LOOP_SE2, 'clean.g2o'), repair_information=True)
    assert clean.repaired_edges == 0 and clean.smallest_eigenvalue == 0.0
    np.testing.assert_array_equal(clean.graph.information, parse_g2o(LOOP_SE2).information)


def test_information_problems_follow_the_documented_rule_matrix_by_matrix() -> None:
    """The stacked check against the rule of :func:`information_problems` applied to each
    matrix alone (scaled by its largest entry, symmetric to the tolerance, smallest eigenvalue
    of the symmetric part at least ``-tol max(1 / scale, lambda_max)``)."""
    from graph_opt.core.graph.pose_graph import PSD_TOLERANCE, information_problems

    rng = np.random.default_rng(11)
    for dof in (3, 6):
        g = rng.standard_normal((300, dof, dof)) * np.exp(rng.uniform(-30, 30, (300, 1, 1)))
        info = g @ np.swapaxes(g, 1, 2)
        info[::7] -= np.abs(info[::7]).max(axis=(1, 2))[:, None, None] * np.eye(dof)
        info[1::11, 0, 1] += 1e-3 * np.abs(info[1::11]).max(axis=(1, 2))  # not symmetric
        info[2::13, 1, 1] = np.nan
        info[3::17] = np.diag(rng.uniform(0.0, 1.0, dof))
        info[4::19] = 1e307 * np.ones((dof, dof))  # PSD of rank one, near the float limit
        want = []
        for j, a in enumerate(info):
            if not np.isfinite(a).all():
                want.append((j, 'information is not finite'))
                continue
            scale = np.abs(a).max() or 1.0
            unit = a / scale
            if np.abs(unit - unit.T).max() > PSD_TOLERANCE:
                want.append((j, 'information is not symmetric'))
                continue
            eig = np.linalg.eigvalsh(0.5 * (unit + unit.T))
            if eig[0] < -PSD_TOLERANCE * max(1.0 / scale, eig[-1]):
                want.append((j, 'not PSD'))
        found = information_problems(info)
        got = [(j, 'not PSD' if 'semi-definite' in r else r) for j, r in found]
        assert got == want and got
