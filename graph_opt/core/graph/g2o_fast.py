"""The fast path of the g2o reader: whole blocks of lines parsed by numpy at once.

:func:`collect_fast` takes the file's bytes, finds its lines with one vectorised scan,
sorts them by tag from their first bytes, and parses all lines of one tag in one
:func:`numpy.loadtxt` call (ids as int64, values as float64). It accepts only what the
line-by-line reader of :mod:`graph_opt.core.graph.io` accepts and returns the same values;
whenever a block holds anything unusual (a non-ASCII or control byte, a token starting with
``+``, a wrong field count, a non-number, a non-finite value, a value beyond the bounds, an
unknown tag, mixed SE2/SE3 lines) it returns ``None`` and the line-by-line reader runs
instead, which finds the offending line and names it.

:func:`newline_positions` and :func:`long_line` bound a line's length before any line is
split (:data:`~graph_opt.core.base.limits.MAX_LINE_BYTES`).
"""

from __future__ import annotations

import io
import re
import warnings
from dataclasses import dataclass, field

import numpy as np

from graph_opt.core.base.limits import Bounds, first_over
from graph_opt.core.graph.pose_graph import FloatArray, Group, IntArray

#: Bytes scanned at once for newlines (bounds the temporary of the scan).
_CHUNK = 1 << 24


@dataclass
class Collected:
    """What the lines of a g2o file hold, in file order, with each entry's line number."""

    group: Group | None = None
    vertex_ids: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    vertex_lines: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    poses: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    edge_ids: IntArray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    edge_lines: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    measurements: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    upper: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    fixed_ids: list[int] = field(default_factory=list)
    fixed_lines: list[int] = field(default_factory=list)

    def shaped(self) -> Collected:
        """Itself with its empty arrays in the shapes of its group (no change without one)."""
        if self.group is not None:
            width, dof = self.group.pose_width, self.group.dof
            self.poses = self.poses.reshape(-1, width)
            self.measurements = self.measurements.reshape(-1, width)
            self.upper = self.upper.reshape(-1, dof * (dof + 1) // 2)
            self.edge_ids = self.edge_ids.reshape(-1, 2)
        return self


@dataclass(frozen=True)
class Tag:
    """A g2o line tag: its group, whether it is an edge, its token count (tag included)."""

    group: Group
    is_edge: bool
    tokens: int


TAGS = {
    'VERTEX_SE2': Tag(Group.SE2, False, 5),
    'EDGE_SE2': Tag(Group.SE2, True, 12),
    'VERTEX_SE3:QUAT': Tag(Group.SE3, False, 9),
    'EDGE_SE3:QUAT': Tag(Group.SE3, True, 31),
}

#: Control bytes the fast path leaves to the line-by-line reader: those other than the
#: separators ``\t \v \f`` and the line end (``numpy.loadtxt`` splits at ``\x1c-\x1f`` too,
#: which the reader keeps inside a token); anything outside ASCII goes there as well.
_SEPARATORS = (b'\n', b'\t', b'\x0b', b'\x0c')
#: Longest tag, with its separator: the line heads compared against the tags.
_HEAD = 16
#: An id or an integer as the reader takes it (``numpy.loadtxt`` also accepts ``+7``).
_INTEGER = re.compile(rb'-?[0-9]+')


def newline_positions(data: bytes) -> IntArray:
    """Offsets of every ``\\n`` in ``data``, scanned in chunks (a temporary of 16 MiB at most).

    Examples
    --------
    >>> newline_positions(b'a\\nbc\\n\\nd').tolist()
    [1, 4, 5]
    """
    view = np.frombuffer(data, dtype=np.uint8)
    parts = [
        np.flatnonzero(view[lo : lo + _CHUNK] == 10) + lo for lo in range(0, view.size, _CHUNK)
    ]
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)


def long_line(newlines: IntArray, size: int, limit: int) -> tuple[int, int] | None:
    """``(line, bytes)`` of the first line longer than ``limit`` bytes, else ``None``.

    ``newlines`` are the offsets of ``\\n`` in data of ``size`` bytes (a last line without one
    counts too); line numbers are 1-based.

    Examples
    --------
    >>> long_line(newline_positions(b'ab\\nabcdef\\nab'), 13, 4)
    (2, 6)
    """
    ends = np.append(newlines, size)
    starts = np.concatenate([[0], newlines + 1])
    lengths = ends - starts
    over = np.flatnonzero(lengths > limit)
    return (int(over[0]) + 1, int(lengths[over[0]])) if over.size else None


def _control_bytes(data: bytes) -> bool:
    """Whether ``data`` holds a control byte other than the separators and ``\n`` (or DEL)."""
    view = np.frombuffer(data, dtype=np.uint8)
    low = sum(
        int(np.count_nonzero(view[lo : lo + _CHUNK] < 32)) for lo in range(0, view.size, _CHUNK)
    )
    return low != sum(data.count(byte) for byte in _SEPARATORS) or b'\x7f' in data


def _block(data: bytes, rows: IntArray, starts: IntArray, ends: IntArray) -> str:
    """Lines ``rows`` of ``data`` (``starts``/``ends``: every line's), joined, as text.

    Consecutive lines form one run, copied with one slice.
    """
    if not rows.size:
        return ''
    breaks = np.flatnonzero(np.diff(rows) != 1) + 1
    first = rows[np.concatenate([[0], breaks])]
    last = rows[np.append(breaks - 1, rows.size - 1)]
    pieces = [
        data[a : b + 1] for a, b in zip(starts[first].tolist(), ends[last].tolist(), strict=True)
    ]
    return b''.join(pieces).decode('ascii')


def _blanked(data: bytes, matches: dict[str, np.ndarray]) -> bytes | None:
    """``data`` with the tags at the starts of their lines replaced by spaces.

    ``None`` when a tag also appears elsewhere (in a comment, inside a line): then only the
    tags at line starts may be cut, line by line.
    """
    for name, match in matches.items():
        key = name.encode('ascii')
        found = sum(data.count(key + separator) for separator in (b' ', b'\t'))
        if found != int(np.count_nonzero(match)):
            return None
        blank = b' ' * len(key)
        data = data.replace(key + b' ', blank + b' ').replace(key + b'\t', blank + b'\t')
    return data


def _fixed(data: bytes, starts: IntArray, ends: IntArray) -> list[int] | None:
    """The ids of ``FIX`` lines, or ``None`` when one is not a plain int64 integer."""
    ids: list[int] = []
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        tokens = data[a + 3 : b].split(b'#', 1)[0].split()
        if not tokens:
            return None
        for token in tokens:
            if _INTEGER.fullmatch(token) is None or len(token) > 20:
                return None
            value = int(token)
            if not -(2**63) <= value < 2**63:
                return None
            ids.append(value)
    return ids


def collect_fast(
    data: bytes, bounds: Bounds, newlines: IntArray | None = None
) -> Collected | None:
    """The lines of g2o ``data`` (ASCII bytes) parsed by blocks, or ``None`` to read line by line.

    Returns
    -------
    Collected or None
        The same values as the line-by-line reader; ``None`` when anything in ``data`` is
        outside the plain form (see the module's docstring), so that reader runs and names
        the line. ``newlines``: :func:`newline_positions` of ``data`` if already known.
    """
    edited = b'\r' in data
    if edited:
        data = data.replace(b'\r\n', b'\n')
        if b'\r' in data:
            return None
    if not data.isascii() or _control_bytes(data) or b' +' in data or b'\t+' in data:
        return None
    if not data.strip():
        return None
    if not data.endswith(b'\n'):
        data += b'\n'
        newlines = None
    if newlines is None or edited:
        newlines = newline_positions(data)
    ends = newlines
    starts = np.concatenate([[0], ends[:-1] + 1]).astype(np.int64)
    lengths = ends - starts
    view = np.frombuffer(data, dtype=np.uint8)
    heads = view[np.minimum(starts[:, None] + np.arange(_HEAD), view.size - 1)]
    claimed = (lengths == 0) | (heads[:, 0] == ord('#'))
    separated = {
        len(name): (heads[:, len(name)] == ord(' ')) | (heads[:, len(name)] == ord('\t'))
        for name in (*TAGS, 'FIX')
    }
    matches: dict[str, np.ndarray] = {}
    for name in (*TAGS, 'FIX'):
        key = np.frombuffer(name.encode('ascii'), dtype=np.uint8)
        match = (lengths > key.size) & separated[key.size] & (heads[:, : key.size] == key).all(1)
        if match.any():
            matches[name] = match
            claimed |= match
    if not claimed.all():
        return None
    out = Collected()
    groups = {TAGS[name].group for name in matches if name in TAGS}
    if len(groups) > 1:
        return None
    if 'FIX' in matches:
        rows = np.flatnonzero(matches['FIX'])
        fixed = _fixed(data, starts[rows], ends[rows])
        if fixed is None:
            return None
        counts = [
            len(data[a + 3 : b].split(b'#', 1)[0].split())
            for a, b in zip(starts[rows].tolist(), ends[rows].tolist(), strict=True)
        ]
        out.fixed_ids = fixed
        out.fixed_lines = np.repeat(rows + 1, counts).tolist()
    tagged = {name: match for name, match in matches.items() if name != 'FIX'}
    blanked = _blanked(data, tagged)
    for name, match in tagged.items():
        tag = TAGS[name]
        out.group = tag.group
        rows = np.flatnonzero(match)
        if blanked is not None:
            text = _block(blanked, rows, starts, ends)
        else:
            cut = zip((starts[rows] + len(name)).tolist(), ends[rows].tolist(), strict=True)
            text = b''.join([data[a : b + 1] for a, b in cut]).decode('ascii')
        width = tag.group.pose_width
        count = 2 if tag.is_edge else 1
        dtype = np.dtype(
            [('ids', np.int64, (count,)), ('values', np.float64, (tag.tokens - 1 - count,))]
        )
        try:
            with warnings.catch_warnings():
                warnings.simplefilter('ignore', UserWarning)  # a block of comments only
                table = np.loadtxt(io.StringIO(text), dtype=dtype, comments='#', ndmin=1)
        except ValueError:
            return None
        if table.shape[0] != rows.size:
            return None
        values = table['values']
        if not np.isfinite(values).all():
            return None
        if first_over(values[:, :width], bounds.max_coordinate) is not None:
            return None
        lines = (rows + 1).astype(np.int64)
        if tag.is_edge:
            if first_over(values[:, width:], bounds.max_information) is not None:
                return None
            out.edge_ids = table['ids']
            out.edge_lines = lines
            out.measurements = values[:, :width]
            out.upper = values[:, width:]
        else:
            out.vertex_ids = table['ids'][:, 0]
            out.vertex_lines = lines
            out.poses = values
    return out.shaped()
