"""Property-based fuzzing of the g2o reader: a valid graph or a ParseError, nothing else.

Two targets: arbitrary line-structured text (``g2o_text``) and structured mutations of valid
g2o files (``g2o_mutated``: tokens dropped, duplicated, swapped or replaced by NaN, inf,
1e308, -0, out-of-range integers or unicode digits; tags changed; lines truncated, repeated,
swapped or replaced by decoded random bytes). A third feeds raw bytes to :func:`read_g2o`
(``g2o_bytes``). Every input either parses to a :class:`PoseGraph` whose invariants hold, or
raises :class:`ParseError` whose message starts with the source and, when it names a line,
that line exists. Counts of inputs tried land in ``out/fuzz_counts.json`` (see fuzz_support).
"""

from __future__ import annotations

import math
import tempfile
import warnings
from pathlib import Path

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

from graph_opt.core.base.errors import ParseError
from graph_opt.core.base.limits import DEFAULT_BOUNDS
from graph_opt.core.graph.g2o_bulk import collect_bulk
from graph_opt.core.graph.g2o_fast import collect_fast
from graph_opt.core.graph.io import _collect, parse_g2o, read_g2o
from graph_opt.core.graph.pose_graph import Group

SOURCE = 'fuzz.g2o'
TAGS = ('VERTEX_SE2', 'EDGE_SE2', 'VERTEX_SE3:QUAT', 'EDGE_SE3:QUAT')
#: Tokens that stress number parsing: non-finite, extreme, signed zero, out-of-range ints,
#: digits Python's int() accepts (unicode, underscores), near-misses.
SPECIAL_TOKENS = (
    'nan',
    'NaN',
    '-nan',
    'inf',
    '-inf',
    'Infinity',
    '1e308',
    '-1e308',
    '1.7976931348623157e308',
    '1e309',
    '1e-320',
    '5e-324',
    '-0',
    '-0.0',
    '0',
    '+1',
    '1_000',
    '0x10',
    '1e',
    '.',
    '-',
    '9223372036854775807',
    '-9223372036854775808',
    '9223372036854775808',
    '-9223372036854775809',
    '99999999999999999999999999',
    '٣',
    '１２',
    '½',
    '1.5',
    '1e3',
    '#',
    '#x',
    'VERTEX_SE2',
    'EDGE_SE3:QUAT',
    '\x00',
    'é',
    '\U0001f600',
)
LINE_BREAKS = ('\n', '\r\n', '\r', '\x0b', '\x1c', '\u2028', '\x85')


def check(text: str, target: str) -> None:
    """Parse ``text``: a valid graph or a ParseError naming the source (and a real line)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', RuntimeWarning)
            graph = parse_g2o(text, SOURCE)
    except ParseError as err:
        assert type(err) is ParseError
        assert err.source == SOURCE and err.reason
        if err.line is None:
            assert str(err) == f'{SOURCE}: {err.reason}'
        else:
            assert 1 <= err.line <= len(text.splitlines()), (err.line, text)
            assert str(err) == f'{SOURCE}:{err.line}: {err.reason}'
        count(target, 'ParseError')
        return
    assert_valid_graph(graph)
    count(target, 'ok')


# --- (a) arbitrary text ------------------------------------------------------------------

_number = st.one_of(
    st.integers(-(2**70), 2**70).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(SPECIAL_TOKENS),
)
_token = st.one_of(_number, st.sampled_from(TAGS), st.text(min_size=1, max_size=8))
_spaces = st.sampled_from([' ', '  ', '\t', ' \t ', '\xa0', '\u3000', '\x0c'])


@st.composite
def token_line(draw: st.DrawFn) -> str:
    """A line of a tag (mostly) and numbers joined by assorted whitespace."""
    tag = draw(st.one_of(st.sampled_from(TAGS), _token))
    width = draw(st.sampled_from([4, 11, 8, 30, draw(st.integers(0, 35))]))
    tokens = [tag] + draw(st.lists(_token, min_size=width, max_size=width))
    sep = draw(_spaces)
    return draw(st.sampled_from(['', ' ', '\t'])) + sep.join(tokens)


_line = st.one_of(token_line(), st.text(max_size=40), st.just(''), st.just('# comment'))


@st.composite
def g2o_like_text(draw: st.DrawFn) -> str:
    lines = draw(st.lists(_line, max_size=12))
    breaks = draw(st.lists(st.sampled_from(LINE_BREAKS), min_size=len(lines), max_size=len(lines)))
    return ''.join(line + brk for line, brk in zip(lines, breaks, strict=True))


@pytest.mark.timeout(TIMEOUT)
@FUZZ
@given(text=st.one_of(g2o_like_text(), st.text(max_size=300)))
def test_arbitrary_text_parses_or_raises_parse_error(text: str) -> None:
    check(text, 'g2o_text')


# --- (b) mutations of valid files --------------------------------------------------------


def _fmt(value: float) -> str:
    return repr(float(value))


@st.composite
def valid_g2o_lines(draw: st.DrawFn) -> list[list[str]]:
    """Tokens of the lines of a valid g2o file: a small graph, SE2 or SE3, maybe edges only."""
    group = draw(st.sampled_from(Group))
    n = draw(st.integers(1, 6))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    ids = sorted(int(v) for v in rng.choice(50, n, replace=False) + draw(st.integers(-5, 5)))
    pairs = [(ids[int(rng.integers(0, k))], ids[k]) for k in range(1, n)]
    pairs += [
        tuple(int(v) for v in rng.choice(ids, 2, replace=False))
        for _ in range(draw(st.integers(0, 3)) if n > 1 else 0)
    ]
    dof = group.dof
    lines: list[list[str]] = []
    with_vertices = draw(st.booleans()) or not pairs
    if with_vertices:
        for vid in ids:
            if group is Group.SE2:
                pose = [*rng.uniform(-10, 10, 2), rng.uniform(-math.pi, math.pi)]
            else:
                q = rng.standard_normal(4)
                pose = [*rng.uniform(-10, 10, 3), *(q / np.linalg.norm(q))]
            lines.append(
                [f'VERTEX_{group.value}' + (':QUAT' if group is Group.SE3 else '')]
                + [str(vid)]
                + [_fmt(v) for v in pose]
            )
    for i, k in pairs:
        if group is Group.SE2:
            z = [*rng.uniform(-2, 2, 2), rng.uniform(-1, 1)]
        else:
            q = rng.standard_normal(4)
            z = [*rng.uniform(-2, 2, 3), *(q / np.linalg.norm(q))]
        g = rng.standard_normal((dof, dof))
        info = g @ g.T + np.eye(dof) * float(rng.choice([0.0, 1.0, 1e6]))
        upper = info[np.triu_indices(dof)]
        tag = 'EDGE_SE2' if group is Group.SE2 else 'EDGE_SE3:QUAT'
        lines.append([tag, str(i), str(k)] + [_fmt(v) for v in z] + [_fmt(v) for v in upper])
    order = draw(st.permutations(range(len(lines))))
    return [lines[p] for p in order]


_replacement = st.one_of(st.sampled_from(SPECIAL_TOKENS), _number, st.text(min_size=1, max_size=6))
_random_bytes_line = st.one_of(
    st.binary(max_size=40).map(lambda b: b.decode('utf-8', errors='replace')),
    st.binary(max_size=40).map(lambda b: b.decode('latin-1')),
)


@st.composite
def mutated_g2o(draw: st.DrawFn) -> str:
    """A valid file with one to six structural mutations applied."""
    lines = [list(line) for line in draw(valid_g2o_lines())]
    for _ in range(draw(st.integers(1, 6))):
        if not lines:
            lines.append(draw(token_line()).split())
            continue
        r = draw(st.integers(0, len(lines) - 1))
        line = lines[r]
        kind = draw(
            st.sampled_from(
                [
                    'drop',
                    'duplicate',
                    'swap',
                    'replace',
                    'replace',
                    'replace',
                    'tag',
                    'truncate',
                    'repeat_line',
                    'delete_line',
                    'swap_lines',
                    'bytes_line',
                    'comment',
                ]
            )
        )
        c = draw(st.integers(0, max(len(line) - 1, 0)))
        if kind == 'drop' and line:
            del line[c]
        elif kind == 'duplicate' and line:
            line.insert(c, line[c])
        elif kind == 'swap' and len(line) > 1:
            d = draw(st.integers(0, len(line) - 1))
            line[c], line[d] = line[d], line[c]
        elif kind == 'replace' and line:
            line[c] = draw(_replacement)
        elif kind == 'tag' and line:
            line[0] = draw(
                st.one_of(
                    st.sampled_from(TAGS + ('VERTEX_SE2 ', 'vertex_se2', 'EDGE_SE3', 'FIX', '')),
                    st.text(max_size=10),
                )
            )
        elif kind == 'truncate':
            text = ' '.join(line)
            lines[r] = text[: draw(st.integers(0, len(text)))].split(' ')
        elif kind == 'repeat_line':
            lines.insert(r, list(line))
        elif kind == 'delete_line':
            del lines[r]
        elif kind == 'swap_lines':
            s = draw(st.integers(0, len(lines) - 1))
            lines[r], lines[s] = lines[s], lines[r]
        elif kind == 'bytes_line':
            lines.insert(r, [draw(_random_bytes_line)])
        elif kind == 'comment':
            lines[r] = ['#'] + line
    return '\n'.join(' '.join(line) for line in lines) + draw(st.sampled_from(['', '\n']))


@pytest.mark.timeout(TIMEOUT)
@FUZZ
@given(text=mutated_g2o())
def test_mutated_files_parse_or_raise_parse_error(text: str) -> None:
    check(text, 'g2o_mutated')


@pytest.mark.timeout(TIMEOUT)
@FUZZ
@given(lines=valid_g2o_lines())
def test_unmutated_files_parse(lines: list[list[str]]) -> None:
    """The mutation base is valid: the parser accepts every generated file."""
    text = '\n'.join(' '.join(line) for line in lines)
    graph = parse_g2o(text, SOURCE)
    assert_valid_graph(graph)
    # a plain valid file is read by both fast paths
    assert collect_fast(text.encode('ascii'), DEFAULT_BOUNDS) is not None
    assert collect_bulk(text.encode('ascii'), DEFAULT_BOUNDS) is not None
    count('g2o_valid', 'ok')


@pytest.mark.timeout(TIMEOUT)
@pytest.mark.parametrize('path', ['g2o_fast', 'g2o_bulk'])
@FUZZ
@given(text=st.one_of(mutated_g2o(), g2o_like_text()))
def test_fast_path_takes_only_what_the_line_reader_takes(path: str, text: str) -> None:
    """Each fast path returns the line reader's values exactly, or leaves the text to it."""
    if not text.isascii():
        return
    collect = collect_fast if path == 'g2o_fast' else collect_bulk
    fast = collect(text.encode('ascii'), DEFAULT_BOUNDS)
    if fast is None:
        count(path, 'line by line')
        return
    slow = _collect(text, SOURCE, DEFAULT_BOUNDS)  # accepted by the fast path: valid lines
    assert fast.group is slow.group
    for name in ('vertex_ids', 'poses', 'edge_ids', 'measurements', 'upper'):
        a, b = getattr(fast, name), getattr(slow, name)
        assert a.shape == b.shape and np.array_equal(a, b), name
    for name in ('vertex_lines', 'edge_lines', 'fixed_ids', 'fixed_lines'):
        assert list(getattr(fast, name)) == list(getattr(slow, name)), name
    count(path, 'fast')


# --- raw bytes through read_g2o ----------------------------------------------------------


@pytest.mark.timeout(TIMEOUT)
@FUZZ
@given(
    data=st.one_of(
        st.binary(max_size=300),
        mutated_g2o().map(lambda t: t.encode('utf-8', errors='surrogatepass')),
    )
)
def test_read_g2o_of_raw_bytes(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / 'fuzz bytes.g2o'
        path.write_bytes(data)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter('ignore', RuntimeWarning)
                graph = read_g2o(path)
        except ParseError as err:
            assert type(err) is ParseError
            assert err.source == str(path) and str(err).startswith(str(path))
            count('g2o_bytes', 'ParseError')
            return
    assert_valid_graph(graph)
    count('g2o_bytes', 'ok')


# --- long variants (opt in with -m slow) -------------------------------------------------


@pytest.mark.slow
@pytest.mark.timeout(3600)
@FUZZ_SLOW
@given(text=st.one_of(mutated_g2o(), g2o_like_text(), st.text(max_size=2000)))
def test_long_g2o_fuzz(text: str) -> None:
    check(text, 'g2o_long')
