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
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from graph_opt.core.base.errors import GraphError, ParseError
from graph_opt.core.base.limits import (
    DEFAULT_BOUNDS,
    Bounds,
    coordinate_problem,
    information_problem,
)
from graph_opt.core.graph import lie
from graph_opt.core.graph.pose_graph import (
    FloatArray,
    Group,
    PoseGraph,
    information_problems,
)
from graph_opt.core.graph.pose_graph import repair_information as repair_information_matrices


@dataclass(frozen=True)
class _Tag:
    group: Group
    is_edge: bool
    tokens: int


_TAGS = {
    'VERTEX_SE2': _Tag(Group.SE2, False, 5),
    'EDGE_SE2': _Tag(Group.SE2, True, 12),
    'VERTEX_SE3:QUAT': _Tag(Group.SE3, False, 9),
    'EDGE_SE3:QUAT': _Tag(Group.SE3, True, 31),
}


@dataclass
class _Collected:
    group: Group | None = None
    vertex_ids: list[int] = field(default_factory=list)
    vertex_lines: list[int] = field(default_factory=list)
    poses: list[list[float]] = field(default_factory=list)
    edge_ids: list[tuple[int, int]] = field(default_factory=list)
    edge_lines: list[int] = field(default_factory=list)
    measurements: list[list[float]] = field(default_factory=list)
    upper: list[list[float]] = field(default_factory=list)
    fixed_ids: list[int] = field(default_factory=list)
    fixed_lines: list[int] = field(default_factory=list)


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
    """

    graph: PoseGraph
    fixed_ids: tuple[int, ...] = ()
    repaired_lines: tuple[int, ...] = ()
    smallest_eigenvalue: float = 0.0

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
_NUMBER = re.compile(
    r'[+-]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|nan|inf|infinity)', re.IGNORECASE
)
#: Fields are separated by ASCII whitespace only (``str.split()`` would also split on U+0085,
#: U+00A0, U+2028 and the other Unicode spaces).
_FIELD_SEPARATOR = re.compile(r'[ \t\r\f\v]+')


def _parse_int(token: str, source: str, line: int, what: str) -> int:
    if _INTEGER.fullmatch(token) is None:
        raise ParseError(source, line, f'{what} {token!r} is not an integer')
    value = int(token)
    if not _ID_RANGE[0] <= value <= _ID_RANGE[1]:
        raise ParseError(source, line, f'{what} {token!r} is out of the int64 range')
    return value


def _parse_floats(tokens: list[str], source: str, line: int) -> list[float]:
    values = []
    for token in tokens:
        if _NUMBER.fullmatch(token) is None:
            raise ParseError(source, line, f'{token!r} is not a number')
        value = float(token)
        if not math.isfinite(value):
            raise ParseError(source, line, f'{token!r} is not finite')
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


def _collect(text: str, source: str, bounds: Bounds) -> _Collected:
    out = _Collected()
    for number, raw in enumerate(split_lines(text.removeprefix('\ufeff')), start=1):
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
        tag = _TAGS.get(tokens[0])
        if tag is None:
            raise ParseError(source, number, f'unknown tag {tokens[0]!r}')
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
            values = _parse_floats(tokens[3:], source, number)
            _check_bounds(values[:width], values[width:], bounds, source, number)
            out.edge_ids.append((i, k))
            out.edge_lines.append(number)
            out.measurements.append(values[:width])
            out.upper.append(values[width:])
        else:
            out.vertex_ids.append(_parse_int(tokens[1], source, number, 'vertex id'))
            out.vertex_lines.append(number)
            pose = _parse_floats(tokens[2:], source, number)
            _check_bounds(pose, [], bounds, source, number)
            out.poses.append(pose)
    return out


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
    info = np.zeros((upper.shape[0], dof, dof))
    info[:, rows, cols] = upper
    info[:, cols, rows] = upper
    return info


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
    got = _collect(text, source, bounds)
    if got.group is None:
        raise ParseError(source, None, 'no vertices and no edges')
    group = got.group
    dof = group.dof
    upper = np.asarray(got.upper, dtype=np.float64).reshape(-1, dof * (dof + 1) // 2)
    info = _information_from_upper(upper, dof)
    repaired_lines: tuple[int, ...] = ()
    smallest = 0.0
    if repair_information and info.shape[0]:
        repair = repair_information_matrices(info)
        info = repair.information
        repaired_lines = tuple(got.edge_lines[int(j)] for j in repair.repaired)
        smallest = repair.smallest_eigenvalue
    problems = information_problems(info)
    if problems:
        j, reason = problems[0]
        raise ParseError(source, got.edge_lines[j], reason)
    line_of_vertex: dict[int, int] = {}
    for vid, number in zip(got.vertex_ids, got.vertex_lines, strict=True):
        if vid in line_of_vertex:
            raise ParseError(
                source, number, f'vertex {vid} already defined on line {line_of_vertex[vid]}'
            )
        line_of_vertex[vid] = number
    for (i, k), number in zip(got.edge_ids, got.edge_lines, strict=True):
        if i == k:
            raise ParseError(source, number, f'edge joins vertex {i} to itself')
        if got.vertex_ids:
            for vid in (i, k):
                if vid not in line_of_vertex:
                    raise ParseError(source, number, f'edge refers to unknown vertex {vid}')
    measurements = np.asarray(got.measurements, dtype=np.float64).reshape(-1, group.pose_width)
    if group is Group.SE3 and measurements.size:
        bad = np.flatnonzero(np.linalg.norm(measurements[:, 3:7], axis=1) < 1e-12)
        if bad.size:
            raise ParseError(source, got.edge_lines[int(bad[0])], 'measurement quaternion is zero')
    if got.vertex_ids:
        ids: list[int] = got.vertex_ids
        poses: FloatArray | None = np.asarray(got.poses, dtype=np.float64)
        if group is Group.SE3:
            assert poses is not None
            bad = np.flatnonzero(np.linalg.norm(poses[:, 3:7], axis=1) < 1e-12)
            if bad.size:
                raise ParseError(source, got.vertex_lines[int(bad[0])], 'quaternion is zero')
    else:
        ids = sorted({v for pair in got.edge_ids for v in pair})
        with np.errstate(over='ignore', invalid='ignore'):
            poses = chain_poses(group, ids, got.edge_ids, measurements)
        if poses is not None and not np.isfinite(poses).all():
            vid = ids[int(np.flatnonzero(~np.isfinite(poses).all(axis=1))[0])]
            raise ParseError(
                source, None, f'pose of vertex {vid} chained from the edges overflows'
            )
        far = None if poses is None else coordinate_problem(poses, bounds.max_coordinate)
        if far is not None:
            raise ParseError(
                source, None, f'pose of vertex {ids[far[0]]} chained from the edges: {far[1]}'
            )
    known = set(ids)
    for vid, number in zip(got.fixed_ids, got.fixed_lines, strict=True):
        if vid not in known:
            raise ParseError(source, number, f'FIX of unknown vertex {vid}')
    fixed = tuple(dict.fromkeys(got.fixed_ids))
    try:
        graph = PoseGraph.from_arrays(
            group, ids, poses, got.edge_ids, info, min(fixed) if fixed else None
        )
    except GraphError as exc:
        raise ParseError(source, None, str(exc)) from None
    return G2oFile(graph, fixed, repaired_lines, smallest)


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
    return parse_g2o_file(
        decode_text(data, str(path)),
        str(path),
        repair_information=repair_information,
        bounds=bounds,
    )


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
