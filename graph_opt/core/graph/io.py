"""Reading pose graphs from g2o text files, as g2o and the tools around it write them.

Supported lines: ``VERTEX_SE2 id x y theta``, ``EDGE_SE2 i j dx dy dtheta`` + 6 upper-triangular
information entries, ``VERTEX_SE3:QUAT id x y z qx qy qz qw``, ``EDGE_SE3:QUAT i j`` + 7
measurement values + 21 upper-triangular information entries, and ``FIX id [id ...]`` (vertices
held fixed). A ``#`` starts a comment, at the start of a line or after its data; blank lines are
skipped; a UTF-8 byte-order mark is accepted. Anything else is an error naming the file and
line, so nothing is silently dropped.

The anchor: the gauge anchor of the graph (the vertex the anchored ``Y_r`` and ``L_r`` leave
out) is the fixed vertex; with several fixed vertices, the one with the lowest id (the others
are treated as free vertices: a criterion averages ``N = l (n - 1)`` eigenvalues, one anchor);
without ``FIX`` lines, the vertex with the lowest id. :class:`G2oFile` lists them all.
"""

from __future__ import annotations

import math
import re
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graph_opt.core.base.errors import GraphError, ParseError
from graph_opt.core.base.limits import (
    DEFAULT_BOUNDS,
    MAX_LINE_BYTES,
    Bounds,
    coordinate_problem,
    information_problem,
)
from graph_opt.core.graph import lie
from graph_opt.core.graph.g2o_bulk import collect_bulk
from graph_opt.core.graph.g2o_fast import (
    TAGS,
    Collected,
    collect_fast,
    long_line,
    newline_positions,
)
from graph_opt.core.graph.pose_graph import (
    FloatArray,
    Group,
    IntArray,
    PoseGraph,
    information_problems,
    upper_information_problems,
    vertex_indices,
)
from graph_opt.core.graph.pose_graph import repair_information as repair_information_matrices

#: A quaternion whose norm is off 1 by more than this was not written as a unit one: its
#: normalisation is reported (:attr:`G2oFile.normalised_lines`). Nine printed digits leave
#: 1e-9, six 1e-6.
QUATERNION_NORM_TOLERANCE = 1e-4


@dataclass(frozen=True)
class G2oFile:
    """A g2o file read: the graph and what the reader did to get it.

    Attributes
    ----------
    graph
        The pose graph, anchored at :attr:`anchor_id`.
    fixed_ids
        Ids named by ``FIX`` lines, in file order without repeats (empty: none).
    repaired_lines
        Lines of the edges whose indefinite information was projected onto the PSD cone
        (``repair_information=True``; empty otherwise).
    smallest_eigenvalue
        The most negative eigenvalue of the repaired information (``0.0`` when none was).
    normalised_lines
        Lines of the SE(3) vertices and edges whose quaternion's norm is off 1 by more than
        :data:`QUATERNION_NORM_TOLERANCE` (printing rounds a unit quaternion's by far less);
        they were normalised, as every quaternion is.
    quaternion_norms
        The smallest and largest of those norms (``(1.0, 1.0)`` when there were none).
    """

    graph: PoseGraph
    fixed_ids: tuple[int, ...] = ()
    repaired_lines: tuple[int, ...] = ()
    smallest_eigenvalue: float = 0.0
    normalised_lines: tuple[int, ...] = ()
    quaternion_norms: tuple[float, float] = (1.0, 1.0)

    @property
    def anchor_id(self) -> int:
        """The gauge anchor: the lowest fixed id, else the lowest id."""
        return self.graph.anchor_id

    @property
    def repaired_edges(self) -> int:
        """Number of edge lines whose information was repaired."""
        return len(self.repaired_lines)


#: Vertex ids are stored as int64.
_ID_RANGE = (-(2**63), 2**63 - 1)


#: An integer as g2o's C++ reader takes it: ASCII digits, an optional minus sign (no ``+``,
#: no ``_`` separators, no other scripts' digits, all of which Python's ``int`` accepts).
_INTEGER = re.compile(r'-?[0-9]+')
#: A decimal number in ASCII (``strtod``'s form without hexadecimal); ``nan`` and ``inf`` are
#: matched to be refused as not finite.
#: Written without nested choices over digits, so that a refused token of 10^5 digits costs
#: linear time (``[0-9]+\.?[0-9]*`` backtracks quadratically: 190 s on such a token).
_NUMBER = re.compile(
    r'[+-]?(?:(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|nan|inf|infinity)',
    re.IGNORECASE,
)
#: Fields are separated by ASCII whitespace only (``str.split()`` would also split on U+0085,
#: U+00A0, U+2028 and the other Unicode spaces).
_FIELD_SEPARATOR = re.compile(r'[ \t\r\f\v]+')


#: Longest quote of an offending token in a message, in characters.
_QUOTE = 60


def quote(token: str) -> str:
    """``repr(token)``, its middle cut out when long (a message quotes about 80 characters).

    Examples
    --------
    >>> quote('12')
    "'12'"
    >>> quote('7' * 100_000)
    "'77777777777777777777777777777777777777777777...7777777777' (100000 characters)"
    """
    if len(token) <= _QUOTE:
        return repr(token)
    return f'{token[:44] + "..." + token[-10:]!r} ({len(token)} characters)'


def _parse_int(token: str, source: str, line: int, what: str) -> int:
    if _INTEGER.fullmatch(token) is None:
        raise ParseError(source, line, f'{what} {quote(token)} is not an integer')
    # Decided on the digits: int() refuses strings of more than 4300 digits by itself.
    if len(token.lstrip('-').lstrip('0')) > 19:
        raise ParseError(source, line, f'{what} {quote(token)} is out of the int64 range')
    value = int(token)
    if not _ID_RANGE[0] <= value <= _ID_RANGE[1]:
        raise ParseError(source, line, f'{what} {quote(token)} is out of the int64 range')
    return value


def _parse_floats(tokens: list[str], source: str, line: int) -> list[float]:
    values = []
    for token in tokens:
        if _NUMBER.fullmatch(token) is None:
            raise ParseError(source, line, f'{quote(token)} is not a number')
        value = float(token)
        if not math.isfinite(value):
            raise ParseError(source, line, f'{quote(token)} is not finite')
        values.append(value)
    return values


def split_lines(text: str) -> list[str]:
    """Lines of ``text`` split at ``\\n`` only, a ``\\r`` before it dropped.

    :meth:`str.splitlines` also breaks at U+0085, U+2028, form feeds and lone ``\\r``, which a
    comment may hold; g2o and every C++ reader break lines at ``\\n`` only.

    Examples
    --------
    >>> split_lines('a\\r\\nb # x\\u2028y\\nc')
    ['a', 'b # x\\u2028y', 'c']
    """
    lines = text.split('\n')
    if lines and lines[-1] == '':
        lines.pop()
    return [line.removesuffix('\r') for line in lines]


def _collect(text: str, source: str, bounds: Bounds) -> Collected:
    """The lines of ``text`` one by one: the reference reader, which names the bad line."""
    vertex_ids: list[int] = []
    vertex_lines: list[int] = []
    poses: list[list[float]] = []
    edge_ids: list[tuple[int, int]] = []
    edge_lines: list[int] = []
    values: list[list[float]] = []
    out = Collected()
    for number, raw in enumerate(split_lines(text.removeprefix('\ufeff')), start=1):
        if len(raw) > MAX_LINE_BYTES:
            raise ParseError(source, number, _long_line_reason(len(raw), 'characters'))
        tokens = [t for t in _FIELD_SEPARATOR.split(raw.split('#', 1)[0]) if t]
        if not tokens:
            continue
        if tokens[0] == 'FIX':
            if len(tokens) == 1:
                raise ParseError(source, number, 'FIX needs at least one vertex id')
            for token in tokens[1:]:
                out.fixed_ids.append(_parse_int(token, source, number, 'vertex id'))
                out.fixed_lines.append(number)
            continue
        tag = TAGS.get(tokens[0])
        if tag is None:
            raise ParseError(source, number, f'unknown tag {quote(tokens[0])}')
        if len(tokens) != tag.tokens:
            raise ParseError(
                source, number, f'{tokens[0]} needs {tag.tokens - 1} fields, got {len(tokens) - 1}'
            )
        if out.group is None:
            out.group = tag.group
        elif out.group is not tag.group:
            raise ParseError(source, number, f'{tokens[0]} in a {out.group.value} file')
        if tag.is_edge:
            i = _parse_int(tokens[1], source, number, 'vertex id')
            k = _parse_int(tokens[2], source, number, 'vertex id')
            width = tag.group.pose_width
            numbers = _parse_floats(tokens[3:], source, number)
            _check_bounds(numbers[:width], numbers[width:], bounds, source, number)
            edge_ids.append((i, k))
            edge_lines.append(number)
            values.append(numbers)
        else:
            vertex_ids.append(_parse_int(tokens[1], source, number, 'vertex id'))
            vertex_lines.append(number)
            pose = _parse_floats(tokens[2:], source, number)
            _check_bounds(pose, [], bounds, source, number)
            poses.append(pose)
    if out.group is not None:
        width, dof = out.group.pose_width, out.group.dof
        out.vertex_ids = np.asarray(vertex_ids, dtype=np.int64).reshape(-1)
        out.vertex_lines = np.asarray(vertex_lines, dtype=np.int64)
        out.edge_lines = np.asarray(edge_lines, dtype=np.int64)
        out.poses = np.asarray(poses, dtype=np.float64).reshape(-1, width)
        out.edge_ids = np.asarray(edge_ids, dtype=np.int64).reshape(-1, 2)
        table = np.asarray(values, dtype=np.float64).reshape(-1, width + dof * (dof + 1) // 2)
        out.measurements, out.upper = table[:, :width], table[:, width:]
    return out


def _long_line_reason(length: int, unit: str) -> str:
    return (
        f'line of {length} {unit} is longer than the limit of {MAX_LINE_BYTES} '
        '(MAX_LINE_BYTES: no g2o line needs more)'
    )


def _check_bounds(
    coordinates: list[float], upper: list[float], bounds: Bounds, source: str, line: int
) -> None:
    """ParseError naming the line when a value is beyond ``bounds``."""
    for found in (
        coordinate_problem([coordinates], bounds.max_coordinate),
        information_problem([upper], bounds.max_information) if upper else None,
    ):
        if found is not None:
            raise ParseError(source, line, found[1])


def _information_from_upper(upper: FloatArray, dof: int) -> FloatArray:
    rows, cols = np.triu_indices(dof)
    where = np.zeros((dof, dof), dtype=np.int64)
    where[rows, cols] = where[cols, rows] = np.arange(rows.size)
    return np.asarray(np.take(upper, where.ravel(), axis=1), dtype=np.float64).reshape(
        -1, dof, dof
    )


def _to_matrix(group: Group, poses: FloatArray) -> FloatArray:
    return lie.se2_to_matrix(poses) if group is Group.SE2 else lie.se3_to_matrix(poses)


def _from_matrix(group: Group, t: FloatArray) -> FloatArray:
    return lie.se2_from_matrix(t) if group is Group.SE2 else lie.se3_from_matrix(t)


def chain_poses(
    group: Group, ids: list[int], edge_ids: list[tuple[int, int]], measurements: FloatArray
) -> FloatArray | None:
    """Vertex poses composed from relative measurements, from the lowest id outwards.

    Poses follow a breadth-first spanning tree rooted at the lowest id, which sits at the
    origin: ``T_k = T_i Z_ik`` along an edge ``i -> k`` and ``T_i = T_k Z_ik^-1`` against it.

    Returns
    -------
    numpy.ndarray or None
        Poses in the order of sorted ``ids``, or ``None`` when some vertex cannot be reached.
    """
    order = sorted(ids)
    position = {vid: p for p, vid in enumerate(order)}
    z = _to_matrix(group, measurements)
    neighbours: list[list[tuple[int, int, bool]]] = [[] for _ in order]
    for j, (i, k) in enumerate(edge_ids):
        neighbours[position[i]].append((position[k], j, True))
        neighbours[position[k]].append((position[i], j, False))
    size = 3 if group is Group.SE2 else 4
    t = np.zeros((len(order), size, size))
    seen = np.zeros(len(order), dtype=bool)
    t[0] = np.eye(size)
    seen[0] = True
    queue = deque([0])
    while queue:
        a = queue.popleft()
        for b, j, forward in neighbours[a]:
            if not seen[b]:
                step = z[j] if forward else lie.homogeneous_inverse(z[j])
                t[b] = t[a] @ step
                seen[b] = True
                queue.append(b)
    if not seen.all():
        return None
    return _from_matrix(group, t)


def parse_g2o(text: str, source: str = '<string>') -> PoseGraph:
    """Parse g2o text into a :class:`PoseGraph`; see :func:`parse_g2o_file`.

    Examples
    --------
    >>> g = parse_g2o('VERTEX_SE2 0 0 0 0\\nVERTEX_SE2 1 1 0 0\\n'
    ...               'EDGE_SE2 0 1 1 0 0 10 0 0 10 0 100\\n')
    >>> g.node_count, g.edge_count, g.group.value
    (2, 1, 'SE2')
    """
    return parse_g2o_file(text, source).graph


def parse_g2o_file(
    text: str,
    source: str = '<string>',
    *,
    repair_information: bool = False,
    bounds: Bounds = DEFAULT_BOUNDS,
) -> G2oFile:
    """Parse g2o text into a :class:`G2oFile` (the graph, its fixed vertices, any repairs).

    Parameters
    ----------
    text
        The file's contents.
    source
        Name used in error messages.
    repair_information
        Project edge information that is not positive semi-definite onto the PSD cone
        (:func:`~graph_opt.core.graph.pose_graph.repair_information`) instead of refusing it.
    bounds
        Largest coordinate (of poses and measurements) and information entry accepted
        (:class:`~graph_opt.core.base.limits.Bounds`).

    Returns
    -------
    G2oFile
        Its graph has the vertex poses of the VERTEX lines; for a file of edges only, vertices
        are the edges' endpoints and poses are chained from the measurements
        (:func:`chain_poses`), or ``None`` when the edges do not connect every vertex to the
        lowest id. The anchor is the lowest id of a ``FIX`` line, else the lowest id.

    Raises
    ------
    ParseError
        Unknown tag, wrong field count, non-numeric or non-finite value (numbers and ids are
        ASCII: ``1_000``, ``+7`` as an id and other scripts' digits are refused; lines end at
        ``\\n`` only), a value beyond ``bounds``, a vertex id outside int64, information that
        is not positive semi-definite (unless repaired) or not symmetric, an edge to an unknown
        vertex or to itself, a ``FIX`` of an unknown vertex,
        a duplicate vertex id, mixed SE2/SE3 lines, or a file with no vertices and no edges;
        the message names ``source`` and the line. Problems of the whole file (poses chained
        from the edges that overflow or exceed ``bounds``, parallel edges whose summed
        information overflows) name
        ``source`` only.

    Examples
    --------
    >>> got = parse_g2o_file('VERTEX_SE2 5 0 0 0\\nVERTEX_SE2 9 1 0 0  # the second pose\\n'
    ...                      'FIX 9\\nEDGE_SE2 5 9 1 0 0 1 3 0 1 0 1\\n',
    ...                      repair_information=True)
    >>> got.anchor_id, got.fixed_ids, got.repaired_lines, got.smallest_eigenvalue
    (9, (9,), (4,), -2.0)
    """
    got = None
    if text.isascii():
        got = _collect_bytes(text.encode('ascii'), source, bounds)
    if got is None:
        got = _collect(text, source, bounds)
    return _assemble(got, source, repair_information, bounds)


def _collect_bytes(
    data: bytes, source: str, bounds: Bounds, *, checked: bool = False
) -> Collected | None:
    """The fast paths on ASCII ``data`` after the line-length bound; ``None``: line by line."""
    got = collect_bulk(data, bounds)
    if got is not None:
        return got
    newlines = newline_positions(data)
    if not checked:
        _check_line_lengths(data, newlines, source)
    return collect_fast(data, bounds, newlines)


def _check_line_lengths(data: bytes, newlines: IntArray, source: str) -> None:
    """ParseError naming the first line longer than :data:`MAX_LINE_BYTES` bytes."""
    found = long_line(newlines, len(data), MAX_LINE_BYTES)
    if found is not None:
        raise ParseError(source, found[0], _long_line_reason(found[1], 'bytes'))


def _first_bad_edge(got: Collected) -> int | None:
    """Index of the first edge that is a self-loop or names an unknown vertex, else ``None``."""
    edges = got.edge_ids
    bad = edges[:, 0] == edges[:, 1]
    if got.vertex_ids.size:
        ids = got.vertex_ids
        if not (np.diff(ids) > 0).all():
            ids = np.sort(ids)
        bad |= ~vertex_indices(ids, edges)[1].all(axis=1)
    found = np.flatnonzero(bad)
    return int(found[0]) if found.size else None


def _assemble(got: Collected, source: str, repair_information: bool, bounds: Bounds) -> G2oFile:
    """The graph of the collected lines, after the checks that need the whole file."""
    if got.group is None:
        raise ParseError(source, None, 'no vertices and no edges')
    group = got.group
    dof = group.dof
    info = _information_from_upper(got.upper, dof)
    repaired_lines: tuple[int, ...] = ()
    smallest = 0.0
    if repair_information and info.shape[0]:
        repair = repair_information_matrices(info)
        info = repair.information
        repaired_lines = tuple(int(got.edge_lines[int(j)]) for j in repair.repaired)
        smallest = repair.smallest_eigenvalue
        problems = information_problems(info)
    else:
        problems = upper_information_problems(got.upper, dof)
    if problems:
        j, reason = problems[0]
        raise ParseError(source, int(got.edge_lines[j]), reason)
    vertex_ids = got.vertex_ids
    if not (np.diff(vertex_ids) > 0).all() and (np.diff(np.sort(vertex_ids)) == 0).any():
        line_of_vertex: dict[int, int] = {}
        for vid, number in zip(vertex_ids.tolist(), got.vertex_lines.tolist(), strict=True):
            if vid in line_of_vertex:
                raise ParseError(
                    source, number, f'vertex {vid} already defined on line {line_of_vertex[vid]}'
                )
            line_of_vertex[vid] = number
    bad = _first_bad_edge(got)
    if bad is not None:
        i, k = (int(v) for v in got.edge_ids[bad])
        number = int(got.edge_lines[bad])
        if i == k:
            raise ParseError(source, number, f'edge joins vertex {i} to itself')
        unknown = k if (vertex_ids == i).any() else i
        raise ParseError(source, number, f'edge refers to unknown vertex {unknown}')
    measurements = got.measurements
    norms: list[FloatArray] = []
    norm_lines: list[IntArray] = []
    if group is Group.SE3 and measurements.size:
        norm = np.linalg.norm(measurements[:, 3:7], axis=1)
        bad_rows = np.flatnonzero(norm < 1e-12)
        if bad_rows.size:
            raise ParseError(
                source, int(got.edge_lines[int(bad_rows[0])]), 'measurement quaternion is zero'
            )
        norms.append(norm)
        norm_lines.append(np.asarray(got.edge_lines, dtype=np.int64))
    edge_pairs: list[tuple[int, int]] = []
    if vertex_ids.size:
        ids: IntArray = vertex_ids
        poses: FloatArray | None = got.poses
        if group is Group.SE3:
            assert poses is not None
            norm = np.linalg.norm(poses[:, 3:7], axis=1)
            bad_rows = np.flatnonzero(norm < 1e-12)
            if bad_rows.size:
                line = int(got.vertex_lines[int(bad_rows[0])])
                raise ParseError(source, line, 'quaternion is zero')
            norms.append(norm)
            norm_lines.append(np.asarray(got.vertex_lines, dtype=np.int64))
            off = np.abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE
            if off.any():  # the others are normalised where used (lie), bit for bit as read
                poses = poses.copy()
                poses[off, 3:7] /= norm[off, None]
    else:
        edge_pairs = [(int(i), int(k)) for i, k in got.edge_ids.tolist()]
        id_list = sorted({v for pair in edge_pairs for v in pair})
        ids = np.asarray(id_list, dtype=np.int64)
        with np.errstate(over='ignore', invalid='ignore'):
            poses = chain_poses(group, id_list, edge_pairs, measurements)
        if poses is not None and not np.isfinite(poses).all():
            vid = id_list[int(np.flatnonzero(~np.isfinite(poses).all(axis=1))[0])]
            raise ParseError(
                source, None, f'pose of vertex {vid} chained from the edges overflows'
            )
        far = None if poses is None else coordinate_problem(poses, bounds.max_coordinate)
        if far is not None:
            raise ParseError(
                source, None, f'pose of vertex {id_list[far[0]]} chained from the edges: {far[1]}'
            )
    known = np.isin(np.asarray(got.fixed_ids, dtype=np.int64), ids)
    for vid, number, ok in zip(got.fixed_ids, got.fixed_lines, known.tolist(), strict=True):
        if not ok:
            raise ParseError(source, number, f'FIX of unknown vertex {vid}')
    fixed = tuple(dict.fromkeys(got.fixed_ids))
    try:
        graph = PoseGraph.from_arrays(
            group,
            ids,
            poses,
            got.edge_ids,
            info,
            min(fixed) if fixed else None,
            information_checked=True,
        )
    except GraphError as exc:
        raise ParseError(source, None, str(exc)) from None
    normalised: tuple[int, ...] = ()
    extremes = (1.0, 1.0)
    if norms:
        norm, lines = np.concatenate(norms), np.concatenate(norm_lines)
        off = np.abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE
        if off.any():
            normalised = tuple(sorted(lines[off].tolist()))
            extremes = (float(norm[off].min()), float(norm[off].max()))
    return G2oFile(graph, fixed, repaired_lines, smallest, normalised, extremes)


def read_g2o(path: str | Path) -> PoseGraph:
    """Read a g2o file; see :func:`read_g2o_file`."""
    return read_g2o_file(path).graph


def read_g2o_file(
    path: str | Path, *, repair_information: bool = False, bounds: Bounds = DEFAULT_BOUNDS
) -> G2oFile:
    """Read a g2o file; see :func:`parse_g2o_file`.

    Raises
    ------
    ParseError
        As :func:`parse_g2o_file`; when the file cannot be read (no line); when it is not
        UTF-8 text, naming the line of the first undecodable byte.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ParseError(str(path), None, f'cannot read: {exc}') from None
    source = str(path)
    data = data.removeprefix(b'\xef\xbb\xbf')
    got = collect_bulk(data, bounds)
    if got is None:
        # Bounded before a line is split or the bytes are decoded (a 200 MB line is refused).
        newlines = newline_positions(data)
        _check_line_lengths(data, newlines, source)
        got = collect_fast(data, bounds, newlines) if data.isascii() else None
    if got is None:
        got = _collect(decode_text(data, source), source, bounds)
    return _assemble(got, source, repair_information, bounds)


def decode_text(data: bytes, source: str) -> str:
    """UTF-8 ``data`` as text, without a leading byte-order mark.

    Raises
    ------
    ParseError
        At the first byte that is not UTF-8, naming its line (counted at ``\\n``, like the
        parser) and column.

    Examples
    --------
    >>> decode_text(b'\\xef\\xbb\\xbfFIX 0\\n', 'f.g2o')
    'FIX 0\\n'
    >>> decode_text(b'# ok\\nFIX \\xff\\n', 'f.g2o')
    Traceback (most recent call last):
    ...
    graph_opt.core.base.errors.ParseError: f.g2o:2: not UTF-8 text: byte 0xff at column 5
    """
    data = data.removeprefix(b'\xef\xbb\xbf')
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError as exc:
        before = data[: exc.start].decode('utf-8')
        line = before.count('\n') + 1
        column = len(before) - before.rfind('\n')
        byte = data[exc.start]
        raise ParseError(
            source, line, f'not UTF-8 text: byte 0x{byte:02x} at column {column}'
        ) from None
