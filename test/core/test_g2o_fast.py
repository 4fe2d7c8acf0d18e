"""The g2o reader's fast path against the line-by-line reader; the writer; hostile lines."""

from __future__ import annotations

from pathlib import Path

import g2o_cases
import numpy as np
import pytest
from g2o_cases import E, V
from graphs import DATA

from graph_opt.commands.entry_points import main
from graph_opt.core.base.errors import ParseError
from graph_opt.core.base.limits import DEFAULT_BOUNDS, MAX_LINE_BYTES
from graph_opt.core.graph.g2o_fast import Collected, collect_fast
from graph_opt.core.graph.g2o_writer import format_g2o, write_g2o
from graph_opt.core.graph.io import _collect, parse_g2o, parse_g2o_file, read_g2o_file
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.core.information.synthetic import chain_graph, grid_world, random_walk_world


def assert_same(fast: Collected, slow: Collected) -> None:
    assert fast.group is slow.group
    for name in ('vertex_ids', 'poses', 'edge_ids', 'measurements', 'upper'):
        a, b = getattr(fast, name), getattr(slow, name)
        assert a.shape == b.shape and a.dtype == b.dtype, name
        # The same numbers exactly: both paths round each decimal token correctly.
        assert np.array_equal(a, b), name
    for name in ('vertex_lines', 'edge_lines', 'fixed_ids', 'fixed_lines'):
        assert list(getattr(fast, name)) == list(getattr(slow, name)), name


def both(text: str) -> tuple[Collected | None, Collected]:
    return collect_fast(text.encode('ascii'), DEFAULT_BOUNDS), _collect(text, 's', DEFAULT_BOUNDS)


@pytest.mark.parametrize('name', ['MITb', 'INTEL', 'tinyGrid3D', 'M3500'])
def test_fast_path_reads_bundled_datasets_as_the_line_reader(name: str) -> None:
    path = next(DATA.glob(f'{name}.g2o'))
    text = path.read_text(encoding='utf-8')
    fast, slow = both(text)
    assert fast is not None, 'a plain g2o file takes the fast path'
    assert_same(fast, slow)


PLAIN = {
    **g2o_cases.PLAIN,
    'exponents, signs, leading zeros': 'VERTEX_SE2 -0 1e+00 -2.5E-3 .5\nVERTEX_SE2 007 5. 0 0\n',
}


@pytest.mark.parametrize('case', sorted(PLAIN))
def test_fast_path_equals_the_line_reader(case: str) -> None:
    fast, slow = both(PLAIN[case])
    if case != 'SE3':
        assert fast is not None
    if fast is not None:
        assert_same(fast, slow)


UNUSUAL = {
    'plus id': V + 'EDGE_SE2 +0 1 1 0 0 10 0 0 10 0 100\n',
    'tag inside a line': V + 'EDGE_SE2 0 1 EDGE_SE2 1 0 0 10 0 0 10 0 100\n',
    'too few fields': V + 'EDGE_SE2 0 1 1 0 0 10 0 0 10 0\n',
    'fields compensating': V
    + 'EDGE_SE2 0 1 1 0 0 10 0 0 10 0\nEDGE_SE2 0 1 1 0 0 10 0 0 10 0 100 7\n',
    'file separator byte': V + 'EDGE_SE2 0 1 1\x1c0 0 10 0 0 10 0 100\n',
    'underscore': V + 'EDGE_SE2 0 1 1_0 0 0 10 0 0 10 0 100\n',
    'nan': V + 'EDGE_SE2 0 1 nan 0 0 10 0 0 10 0 100\n',
    'huge id': 'VERTEX_SE2 ' + '9' * 30 + ' 0 0 0\n',
    'beyond max_coordinate': 'VERTEX_SE2 0 1e300 0 0\n',
    'leading space': ' ' + V,
    'blank line of spaces': V + '  \n' + E,
    'mixed groups': V + 'VERTEX_SE3:QUAT 2 0 0 0 0 0 0 1\n',
    'empty tag line': V + 'EDGE_SE2 \n',
    'lone CR': V.replace('\n', '\r', 1),
}


@pytest.mark.parametrize('case', sorted(UNUSUAL))
def test_unusual_lines_go_line_by_line_and_are_named(case: str) -> None:
    text = UNUSUAL[case]
    assert collect_fast(text.encode('ascii'), DEFAULT_BOUNDS) is None
    if case in ('leading space', 'blank line of spaces'):
        parse_g2o(text, 's')  # valid: the line reader takes it
        return
    with pytest.raises(ParseError, match=r'^s:\d+: '):
        parse_g2o(text, 's')


def _se3_graph() -> PoseGraph:
    rng = np.random.default_rng(3)
    q = rng.standard_normal((4, 4))
    poses = np.hstack([rng.uniform(-5, 5, (4, 3)), q / np.linalg.norm(q, axis=1)[:, None]])
    g = rng.standard_normal((4, 6, 6))
    info = g @ np.swapaxes(g, 1, 2) + np.eye(6)
    return PoseGraph.from_arrays(
        Group.SE3, [2, 4, 6, 8], poses, [[2, 4], [4, 6], [6, 8], [8, 2]], info, anchor_id=6
    )


@pytest.mark.parametrize(
    'make', [lambda: random_walk_world(300), lambda: grid_world(5, 7), _se3_graph], ids=str
)
def test_writer_round_trips_exactly(tmp_path: Path, make: object) -> None:
    graph = make()  # type: ignore[operator]
    got = read_g2o_file(write_g2o(graph, tmp_path / 'g.g2o')).graph
    assert got.anchor_id == graph.anchor_id
    assert np.array_equal(got.ids, graph.ids) and np.array_equal(got.edges, graph.edges)
    assert np.array_equal(got.information, graph.information)
    assert got.poses is not None and graph.poses is not None
    np.testing.assert_allclose(got.poses, graph.poses, rtol=0, atol=1e-12)
    assert parse_g2o(format_g2o(graph)).edge_count == graph.edge_count


# --- hostile lines: bounded before they are split, refused in one line -------------------


def test_a_line_longer_than_the_limit_is_refused_naming_it(tmp_path: Path) -> None:
    giant = 'EDGE_SE2 ' + '1 ' * (MAX_LINE_BYTES // 2 + 10)
    path = tmp_path / 'giant.g2o'
    path.write_text(V + giant + '\n' + E, encoding='ascii')
    for reader in (lambda: read_g2o_file(path), lambda: parse_g2o_file(V + giant, str(path))):
        with pytest.raises(ParseError) as info:
            reader()
        assert info.value.line == 3 and 'MAX_LINE_BYTES' in str(info.value)
        assert len(str(info.value)) < 200
    # a non-ASCII file is bounded before it is decoded
    path.write_text('# é\n' + V + giant + '\n', encoding='utf-8')
    with pytest.raises(ParseError, match=r'giant.g2o:4: line of \d+ bytes'):
        read_g2o_file(path)


@pytest.mark.parametrize('digits', [4301, 100_000])
def test_an_id_of_thousands_of_digits_is_one_line_naming_file_and_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], digits: int
) -> None:
    path = tmp_path / 'ids.g2o'
    path.write_text(V + f'VERTEX_SE2 {"7" * digits} 0 0 0\n', encoding='ascii')
    with pytest.raises(ParseError, match='out of the int64 range') as info:
        read_g2o_file(path)
    assert info.value.line == 3
    assert main(['criteria', str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f'{path}:3: ' in err[0] and 'Traceback' not in err[0]
    quoted = err[0].split("'")[1]
    assert len(quoted) <= 80 and f'({digits} characters)' in err[0]


def test_a_number_of_100000_digits_is_quoted_short(tmp_path: Path) -> None:
    with pytest.raises(ParseError) as info:
        parse_g2o(V + f'VERTEX_SE2 2 {"1" * 50_000}x{"2" * 50_000} 0 0\n', 's')
    message = str(info.value)
    assert message.startswith('s:3: ') and 'not a number' in message
    assert len(message) < 140


def test_chain_files_take_the_fast_path() -> None:
    text = format_g2o(chain_graph(50))
    fast, slow = both(text)
    assert fast is not None
    assert_same(fast, slow)
