"""The g2o reader's bulk path against the line-by-line reader; the checks it leans on."""

from __future__ import annotations

from pathlib import Path

import g2o_cases
import numpy as np
import pytest
from g2o_cases import SE3, E, V
from graphs import DATA
from hypothesis import given, settings
from hypothesis import strategies as st

from graph_opt.core.base.errors import ParseError
from graph_opt.core.base.limits import DEFAULT_BOUNDS
from graph_opt.core.graph.g2o_bulk import collect_bulk
from graph_opt.core.graph.g2o_fast import Collected
from graph_opt.core.graph.g2o_writer import write_g2o
from graph_opt.core.graph.io import _assemble, _collect, parse_g2o_file, read_g2o_file
from graph_opt.core.graph.pose_graph import (
    Group,
    PoseGraph,
    information_problems,
    upper_information_problems,
    vertex_indices,
)
from graph_opt.core.information.synthetic import grid_world, random_walk_world


def assert_same(fast: Collected, slow: Collected) -> None:
    """The same values exactly (signs of zeros included) and the same line numbers."""
    assert fast.group is slow.group
    for name in ('vertex_ids', 'poses', 'edge_ids', 'measurements', 'upper'):
        a, b = getattr(fast, name), getattr(slow, name)
        assert a.shape == b.shape and a.dtype == b.dtype, name
        assert np.array_equal(a, b) and np.array_equal(np.signbit(a), np.signbit(b)), name
    for name in ('vertex_lines', 'edge_lines', 'fixed_ids', 'fixed_lines'):
        assert list(getattr(fast, name)) == list(getattr(slow, name)), name


def bulk_and_slow(text: str) -> tuple[Collected | None, Collected]:
    return collect_bulk(text.encode('ascii'), DEFAULT_BOUNDS), _collect(text, 's', DEFAULT_BOUNDS)


@pytest.mark.parametrize('path', sorted(DATA.glob('*.g2o')), ids=lambda p: p.stem)
def test_bulk_path_reads_bundled_datasets_as_the_line_reader(path: Path) -> None:
    fast, slow = bulk_and_slow(path.read_text(encoding='ascii'))
    assert fast is not None, 'a plain g2o file takes the bulk path'
    assert_same(fast, slow)


PLAIN = {
    **g2o_cases.PLAIN,
    'SE3 with FIX, no final line end': SE3.replace('\n', '\nFIX 1\n', 1),
    'leading space, blank line of spaces': ' ' + V + '  \n' + E,
    'trailing and double spaces, form feed': V.replace(' ', '  ') + E.replace('\n', ' \x0c\n'),
    'no final line end': V + E.rstrip('\n'),
    'signed zeros, exponents': 'VERTEX_SE2 -3 -0.0 -0 1e-05\nVERTEX_SE2 7 2.5e+3 -.5 5.\n'
    'EDGE_SE2 -3 7 1e0 -1E0 0 10 0 0 10 0 100\n'.replace('-1E0', '-1e0'),
    'FIX of many ids': V + 'VERTEX_SE2 2 0 1 0\n' + E + 'FIX 0 1 2 1\n',
}


@pytest.mark.parametrize('case', sorted(PLAIN))
def test_bulk_path_equals_the_line_reader(case: str) -> None:
    fast, slow = bulk_and_slow(PLAIN[case])
    assert fast is not None
    assert_same(fast, slow)


def _graphs(make: object, tmp_path: Path) -> tuple[Collected, Collected]:
    path = write_g2o(make(), tmp_path / 'g.g2o')  # type: ignore[operator]
    fast, slow = bulk_and_slow(path.read_text(encoding='ascii'))
    assert fast is not None
    return fast, slow


def _se3(n: int) -> PoseGraph:
    rng = np.random.default_rng(4)
    q = rng.standard_normal((n, 4))
    poses = np.hstack([rng.uniform(-50, 50, (n, 3)), q / np.linalg.norm(q, axis=1)[:, None]])
    pairs = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1) - 5
    g = rng.standard_normal((n - 1, 6, 6)) * 10.0 ** rng.integers(-6, 6, (n - 1, 1, 1))
    info = g @ np.swapaxes(g, 1, 2)
    return PoseGraph.from_arrays(Group.SE3, np.arange(n) - 5, poses, pairs, info, anchor_id=3)


@pytest.mark.parametrize(
    'make',
    [
        lambda: random_walk_world(2000, seed=1),
        lambda: grid_world(20, 30, seed=2),
        lambda: _se3(300),
    ],
    ids=['walk', 'grid', 'se3'],
)
def test_written_files_take_the_bulk_path_and_read_back_exactly(
    tmp_path: Path, make: object
) -> None:
    fast, slow = _graphs(make, tmp_path)
    assert_same(fast, slow)
    graph = make()  # type: ignore[operator]
    got = read_g2o_file(tmp_path / 'g.g2o').graph
    assert got.group is graph.group and got.anchor_id == graph.anchor_id
    assert np.array_equal(got.ids, graph.ids) and np.array_equal(got.edges, graph.edges)
    assert np.array_equal(got.information, graph.information)


#: Files the bulk path leaves to the other readers: each is one irregularity of a plain file.
UNUSUAL = {
    'two dots': V + E.replace('10 0 0', '1.2.3 0 0', 1),
    'a sign inside a number': V + E.replace('10 0 0', '1-2 0 0', 1),
    'an exponent without digits': V + E.replace('10 0 0', '1e 0 0', 1),
    'an exponent of a sign only': V + E.replace('10 0 0', '1e- 0 0', 1),
    'two exponents': V + E.replace('10 0 0', '1e5e3 0 0', 1),
    'a dot after the exponent': V + E.replace('10 0 0', '1e5.3 0 0', 1),
    'a doubled e': V + E.replace('10 0 0', '5ee3 0 0', 1),
    'a dot ending in a dot': V + E.replace('10 0 0', '1.5. 0 0', 1),
    'an e first': V + E.replace('10 0 0', 'e5 0 0', 1),
    'a lone sign': V + E.replace('10 0 0', '- 0 0', 1),
    'a lone dot': V + E.replace('10 0 0', '. 0 0', 1),
    'a letter between digits': V + E.replace('10 0 0', '1V2 0 0', 1),
    'a letter ending a number': V + E.replace('10 0 0', '12V 0 0', 1),
    'a letter as separator': V + 'EDGE_SE2 0 1 1 0 0 10 0 0 10 0V100\n',
    'a tag spelled wrong': 'VRETEX_SE2 0 0 0 0\n' + E,
    'a lower-case tag': 'vertex_se2 0 0 0 0\n' + E,
    'fields compensating': V
    + 'EDGE_SE2 0 1 1 0 0 10 0 0 10 0\nEDGE_SE2 0 1 1 0 0 10 0 0 10 0 100 2\n',
    'a tag inside a line': V + 'EDGE_SE2 0 1 EDGE_SE2 1 0 0 10 0 0 10 0 100\n',
    'a decimal id': V + E.replace('0 1', '0.0 1', 1),
    'an exponent id': 'VERTEX_SE2 1e2 0 0 0\n',
    'a leading zero id': 'VERTEX_SE2 007 0 0 0\n',
    'a negative zero id': 'VERTEX_SE2 -0 0 0 0\n',
    'an id beyond 2**53': f'VERTEX_SE2 {2**53 + 1} 0 0 0\n',
    'an id beyond int64': 'VERTEX_SE2 ' + '9' * 30 + ' 0 0 0\n',
    'a plus sign': V + E.replace('10 0 0', '+10 0 0', 1),
    'an upper-case exponent': V + E.replace('10 0 0', '1E1 0 0', 1),
    'nan': V + E.replace('10 0 0', 'nan 0 0', 1),
    'an overflowing number': V + E.replace('10 0 0', '1e400 0 0', 1),
    'beyond max_coordinate': 'VERTEX_SE2 0 1e300 0 0\n',
    'beyond max_information': V + E.replace('10 0 0', '1e16 0 0', 1),
    'a lone CR': V.replace('\n', '\r', 1) + E,
    'a file separator byte': V + E.replace(' ', '\x1c', 3),
    'a NUL byte': V + E.replace(' ', '\x00', 3),
    'an underscore': V + E.replace('10 0 0', '1_0 0 0', 1),
    'a percent sign': V + E.replace('10 0 0', '%1 0 0', 1),
    'mixed groups': V + 'VERTEX_SE3:QUAT 2 0 0 0 0 0 0 1\n',
    'an unknown tag': V + 'EDGE_SE4 0 1\n',
    'FIX without ids': V + 'FIX\n',
    'FIX of a decimal': V + 'FIX 1.5\n',
    'an empty tag line': V + 'EDGE_SE2 \n',
    'FIX only': 'FIX 0\n',
    'nothing': '\n \n',
}


def _outcome(read: object) -> object:
    try:
        got = read()  # type: ignore[operator]
    except ParseError as err:
        return str(err)
    graph = got.graph
    return (graph.ids.tolist(), graph.edges.tolist(), graph.information.tolist(), got.fixed_ids)


@pytest.mark.parametrize('case', sorted(UNUSUAL))
def test_unusual_files_leave_the_bulk_path_and_read_as_line_by_line(case: str) -> None:
    text = UNUSUAL[case]
    assert collect_bulk(text.encode('ascii'), DEFAULT_BOUNDS) is None
    reference = _outcome(
        lambda: _assemble(_collect(text, 's', DEFAULT_BOUNDS), 's', False, DEFAULT_BOUNDS)
    )
    assert _outcome(lambda: parse_g2o_file(text, 's')) == reference
    if isinstance(reference, str):
        assert reference.startswith('s:'), 'a refusal names the file (and the line)'


def test_a_refusal_from_a_file_names_its_line(tmp_path: Path) -> None:
    path = tmp_path / 'bad.g2o'
    path.write_text(V + E + E.replace('10 0 0', '1.2.3 0 0', 1), encoding='ascii')
    with pytest.raises(ParseError, match=r"bad\.g2o:4: '1\.2\.3' is not a number"):
        read_g2o_file(path)


def test_upper_information_check_equals_the_full_one() -> None:
    rng = np.random.default_rng(7)
    for dof in (3, 6):
        rows, cols = np.triu_indices(dof)
        g = rng.standard_normal((400, dof, dof))
        info = g @ np.swapaxes(g, 1, 2)
        info[::7] -= 3.0 * np.eye(dof)  # indefinite
        info[1::9, 0, 0] *= -1.0  # a negative diagonal entry
        info[2::11] = 0.0
        info[3::13] *= 1e300
        info[4::17] += 1e-3 * np.eye(dof)
        upper = info[:, rows, cols]
        full = np.zeros_like(info)
        full[:, rows, cols] = upper
        full[:, cols, rows] = upper
        found = upper_information_problems(upper, dof)
        assert found == information_problems(full) and found


def test_vertex_indices_of_contiguous_and_scattered_ids() -> None:
    queries = np.array([[10, 14], [9, 15], [12, 12], [-(2**63), 2**63 - 1]])
    for ids in (np.arange(10, 15), np.array([10, 11, 12, 14, 20])):
        index, known = vertex_indices(ids, queries)
        expected = np.isin(queries, ids)
        assert np.array_equal(known, expected)
        assert np.array_equal(ids[index[known]], queries[known])


_ALPHABET = '0123456789.e+-E \tVX_S:'


@settings(max_examples=300, deadline=None, derandomize=True)
@given(
    fields=st.lists(
        st.tuples(st.integers(0, 60), st.text(alphabet=_ALPHABET, min_size=0, max_size=7)),
        min_size=1,
        max_size=4,
    )
)
def test_fields_near_numbers_are_taken_only_as_the_line_reader_takes_them(
    fields: list[tuple[int, str]],
) -> None:
    """Fields replaced by strings of number characters, tag letters and separators: the bulk
    path returns the line reader's values exactly, or leaves the file to it."""
    lines = [line.split(' ') for line in (V + E + E.replace('0 1', '1 0')).splitlines()]
    flat = [(r, c) for r, line in enumerate(lines) for c in range(len(line))]
    for where, token in fields:
        r, c = flat[where % len(flat)]
        lines[r][c] = token
    text = '\n'.join(' '.join(line) for line in lines) + '\n'
    fast = collect_bulk(text.encode('ascii'), DEFAULT_BOUNDS)
    if fast is None:
        return
    assert_same(fast, _collect(text, 's', DEFAULT_BOUNDS))


def test_words_read_eight_bytes_at_any_offset() -> None:
    from graph_opt.core.graph.g2o_bulk import _words

    for data in (b'', b'abc', b'abcdefgh', b'VERTEX_SE2 0 1 2 3\nFIX 1'):
        at = np.arange(len(data) + 1)
        expected = [int.from_bytes(data[a : a + 8].ljust(8, b'\0'), 'little') for a in at]
        assert _words(data, at).tolist() == expected


def test_the_public_matrix_market_reader_gives_the_same_column() -> None:
    """The public :func:`scipy.io.mmread` (the bulk path's fallback) reads the same column."""
    from graph_opt.core.graph.g2o_bulk import _column

    text = b'1.5\n-0.0\n\n   2\n1e-05\n7\n'
    private, public = _column(text, 5), _column(text, 5, private=False)
    assert private is not None and public is not None
    assert np.array_equal(private, public) and private.tolist() == [1.5, 0.0, 2.0, 1e-05, 7.0]
    assert _column(text, 6) is None and _column(text, 6, private=False) is None
