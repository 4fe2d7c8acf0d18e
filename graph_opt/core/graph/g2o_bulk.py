"""The bulk path of the g2o reader: every number of a plain file converted by one C call.

:func:`collect_bulk` maps the file's bytes once (:meth:`bytes.translate`) so that every field
stands on a line of its own, hands that text to SciPy's Matrix Market reader
(:func:`scipy.io.mmread`, whose C++ core converts decimal text with ``fast_float``, correctly
rounded, the value Python's ``float`` gives) as one column of numbers, and checks with a few
vectorised passes over the bytes that every field is what the line-by-line reader of
:mod:`graph_opt.core.graph.io` accepts:

- the alphabet: outside comments only ASCII digits, ``. e + -``, the separators
  ``space \\t \\v \\f`` and the line end, and the letters of the tags, which must all be
  the tags at the heads of lines (their count is checked against the heads');
- each line's first field one of the tags, and its field count that tag's;
- each number whole: a sign only at the start or after an ``e``, at most one ``.`` and one
  ``e`` and no ``.`` after the ``e``, an exponent with digits, no leading ``+`` (the C++
  converter stops at the first character that cannot continue a number and would drop the
  rest of a field);
- each id ``-?[0-9]+`` without leading zeros (its length against its value's digits), below
  ``2**53`` in magnitude (exact in float64);
- values finite and within the bounds, lines no longer than
  :data:`~graph_opt.core.base.limits.MAX_LINE_BYTES`.

When any check fails it returns ``None``: the block reader of
:mod:`graph_opt.core.graph.g2o_fast` runs (it takes upper-case ``E`` exponents, ids with
leading zeros or ``-0`` and ids beyond ``2**53``), then the line-by-line reader, which names
the offending line. Comments are blanked first; ``\\r\\n`` line ends are read as ``\\n``.
The converter runs on one thread and is fed by SciPy's private cursor functions (SciPy is
pinned); another SciPy without them gets the public :func:`scipy.io.mmread`.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np

from graph_opt.core.base.limits import MAX_LINE_BYTES, Bounds, first_over
from graph_opt.core.graph.g2o_fast import TAGS, Collected
from graph_opt.core.graph.pose_graph import FloatArray, IntArray

_DIGITS = b'0123456789'
#: Every byte of a tag that is not a digit: mapped to a space inside a field.
_TAG_LETTERS = b'ADEFGIQRSTUVX_:'
#: The map of :func:`collect_bulk`: separators and line ends to ``\n`` (one field per line),
#: tag letters to `` `` (kept inside their field, so that their count can be checked), number
#: characters to themselves, anything else to ``x`` (refused).
_TABLE = bytes(
    10
    if byte in b' \t\n\x0b\x0c'
    else 32
    if byte in _TAG_LETTERS
    else byte
    if byte in _DIGITS + b'.e+-'
    else ord('x')
    for byte in range(256)
)
#: Tags in a fixed order (their codes), with ``FIX``.
_NAMES = (*TAGS, 'FIX')
#: Bytes scanned at once (bounds the temporaries of a scan).
_CHUNK = 1 << 20
#: Bytes handed to the Matrix Market reader per read.
_READ = 1 << 20
#: Ids are converted as float64, exact below this magnitude.
_EXACT = 2**53
#: ``10**k`` for ``k = 0..18``.
_POWERS = 10 ** np.arange(19, dtype=np.int64)


class _Column:
    """A stream of a Matrix Market header, then a body read without a copy of it joined."""

    def __init__(self, head: bytes, body: bytes) -> None:
        self._head = head
        self._body = io.BytesIO(body)  # shares the bytes of ``body``

    def read(self, size: int = -1) -> bytes:
        if self._head:  # the first read: the header alone (a reader asks again for more)
            head, self._head = self._head, b''
            return head
        # SciPy's reader asks for 1 KiB at a time and takes whatever a read returns: 1 MiB
        # reads cost a thirtieth of the calls (12 ms of 75 on a 35 MB file)
        return self._body.read(size if size < 0 else max(size, _READ))


def _column(text: bytes, count: int, *, private: bool = True) -> FloatArray | None:
    """The ``count`` numbers of ``text`` (one per line, blank lines skipped), or ``None``.

    SciPy's Matrix Market reader on one thread (on a shared 2-core machine a second thread
    only contends: measured slower in wall and CPU time at load 2-8), through its private
    cursor functions; ``private=False``, or a SciPy without them: :func:`scipy.io.mmread`,
    on SciPy's own thread count.
    """
    head = b'%%%%MatrixMarket matrix array real general\n%d 1\n' % count
    stream = _Column(head, text)
    try:
        if private:
            try:
                from scipy.io._fast_matrix_market import _get_read_cursor, _read_body_array
            except ImportError:
                private = False
        if private:
            cursor, _ = _get_read_cursor(stream, 1)
            values = _read_body_array(cursor)
        else:
            from scipy.io import mmread

            values = mmread(stream)
    except (ValueError, OverflowError, RuntimeError):
        return None
    return np.asarray(values, dtype=np.float64).reshape(-1)


def _positions(view: np.ndarray, byte: int, count: int) -> tuple[IntArray, bool]:
    """Offsets of the ``count`` bytes ``byte`` of ``view``, scanned in chunks into one array,
    and whether two of them are adjacent."""
    out = np.empty(count, dtype=np.int64)
    filled, adjacent = 0, False
    for lo in range(0, view.size, _CHUNK):
        hits = np.flatnonzero(view[lo : lo + _CHUNK] == byte)
        if hits.size:
            np.add(hits, lo, out=out[filled : filled + hits.size])
            adjacent = adjacent or bool((np.diff(hits) == 1).any())
            adjacent = adjacent or filled > 0 and int(out[filled - 1]) == lo + int(hits[0]) - 1
            filled += hits.size
    return out, adjacent


def _without_comments(data: bytes) -> bytes:
    """``data`` with every comment (``#`` to the end of its line) replaced by spaces."""
    out = bytearray(data)
    start = data.find(b'#')
    while start >= 0:
        end = data.find(b'\n', start)
        end = len(data) if end < 0 else end
        out[start:end] = b' ' * (end - start)
        start = data.find(b'#', end)
    return bytes(out)


def _words(data: bytes, at: IntArray) -> np.ndarray:
    """The 8 bytes of ``data`` from each offset ``at`` as a little-endian uint64 (zero-padded)."""
    words = np.ndarray((max(len(data) - 7, 0),), dtype='<u8', buffer=data, strides=(1,))
    inside = at < words.size
    if inside.all():
        return words[at]
    out = np.zeros(at.size, dtype=np.uint64)
    out[inside] = words[at[inside]]
    for j in np.flatnonzero(~inside).tolist():
        out[j] = int.from_bytes(data[at[j] : at[j] + 8].ljust(8, b'\0'), 'little')
    return out


def _heads(data: bytes, at: IntArray, lengths: IntArray) -> IntArray:
    """Index in :data:`_NAMES` of the tag each field (offset ``at``, ``lengths``) spells, or -1."""
    code = np.full(at.size, -1, dtype=np.int64)
    for index, name in enumerate(_NAMES):
        rows = np.flatnonzero(lengths == len(name))
        if not rows.size:
            continue
        key = name.encode('ascii').ljust(16, b'\0')
        match = np.ones(rows.size, dtype=bool)
        for offset in range(0, len(name), 8):
            used = min(len(name) - offset, 8)
            word = _words(data, at[rows] + offset)
            if used < 8:
                word &= np.uint64((1 << (8 * used)) - 1)
            match &= word == np.uint64(int.from_bytes(key[offset : offset + 8], 'little'))
        code[rows[match]] = index
    return code


def _exponents(view: np.ndarray, at: IntArray) -> int | None:
    """How many of the ``e`` at offsets ``at`` take a sign; ``None`` unless each sits between
    a digit or ``.`` and an exponent of 1-5 digits that ends its field."""
    size = view.size

    def byte(offsets: IntArray) -> IntArray:
        return np.where(offsets < size, view[np.minimum(offsets, size - 1)], 10)

    before, after = view[np.maximum(at - 1, 0)], byte(at + 1)
    if (at == 0).any() or not (((before >= 48) & (before <= 57)) | (before == 46)).all():
        return None
    signed = (after == ord('-')) | (after == ord('+'))
    digit = at + 1 + signed
    ended = np.zeros(at.size, dtype=bool)
    for k in range(6):
        got = byte(digit + k)
        is_digit = (got >= 48) & (got <= 57)
        if k == 0 and not is_digit.all():
            return None
        if (~ended & ~is_digit & (got != 10)).any():
            return None
        ended |= got == 10
    return int(np.count_nonzero(signed)) if ended.all() else None


def _ids(values: FloatArray, lengths: IntArray) -> IntArray | None:
    """``values`` as int64 when each is an integer written in ``lengths`` characters
    (``-?[1-9][0-9]*`` or ``0``), else ``None``."""
    if values.size == 0:
        return np.zeros(values.shape, dtype=np.int64)
    values = np.ascontiguousarray(values)
    if not (np.abs(values) < _EXACT).all():
        return None
    ids = values.astype(np.int64)
    if not (ids == values).all():
        return None
    digits = lengths - (values < 0)  # the digits of each id's field
    if not ((digits >= 1) & (digits <= 16)).all():
        return None
    size = np.abs(ids)  # d digits without a leading zero: 10**(d-1) <= |id| < 10**d, or 0
    fits = (_POWERS[digits - 1] <= size) & (size < _POWERS[digits]) | (size == 0) & (digits == 1)
    return ids if fits.all() else None


@dataclass(frozen=True)
class _Fields:
    """The fields of the mapped text (runs of bytes other than ``\n``), by their offsets."""

    #: Offset just past each field (its separator, or the end of the text).
    ends: IntArray
    #: Offset of each field; ``None``: each starts just after the previous field's end.
    starts: IntArray | None

    @property
    def size(self) -> int:
        return int(self.ends.size)

    def start(self, index: IntArray) -> IntArray:
        if self.starts is not None:
            return self.starts[index]
        start = self.ends[index - 1] + 1  # index 0 wraps to the last end: set below
        start[index == 0] = 0
        return start

    def length(self, index: IntArray) -> IntArray:
        return self.ends[index] - self.start(index)

    def first_bytes(self, view: np.ndarray) -> np.ndarray:
        if self.starts is not None:
            return view[self.starts]
        out = np.empty(self.size, dtype=np.uint8)
        out[0] = view[0]
        out[1:] = view[1:][self.ends[:-1]]
        return out

    def holding(self, offsets: IntArray) -> IntArray:
        """The field of each of ``offsets`` (each inside a field)."""
        return np.searchsorted(self.ends, offsets)


def _fields(view: np.ndarray, data: bytes, count: int) -> tuple[_Fields, IntArray, IntArray]:
    """The fields of ``view``, which holds ``count`` ``\n``; the ends of the lines of ``data``
    (its ``\n`` and its end) and how many fields end before each."""
    separators, adjacent = _positions(view, 10, count)
    is_end = np.frombuffer(data, dtype=np.uint8)[separators] == 10
    ends = separators[is_end]
    if not count or int(separators[-1]) < view.size - 1:  # a last field without a separator
        separators = np.append(separators, view.size)
    if separators[0] > 0 and not adjacent:  # every separator ends a field: field k, the k-th
        fields = _Fields(separators, None)
        after = np.flatnonzero(is_end) + 1
    else:
        starts = np.concatenate([[0], separators[:-1] + 1])
        full = separators > starts
        fields = _Fields(separators[full], starts[full])
        after = np.searchsorted(fields.ends, ends, side='right')
    if not data.endswith(b'\n'):
        ends, after = np.append(ends, view.size), np.append(after, fields.size)
    return fields, ends, after


def collect_bulk(data: bytes, bounds: Bounds) -> Collected | None:
    """The lines of g2o ``data`` (bytes, without a byte-order mark) parsed at once, or ``None``.

    Returns
    -------
    Collected or None
        The same values as the line-by-line reader, with line numbers as arrays; ``None`` when
        anything in ``data`` is outside the plain form (see the module's docstring).
    """
    if b'\r' in data:
        data = data.replace(b'\r\n', b'\n')
        if b'\r' in data:
            return None
    if b'#' in data:
        if not data.isascii():
            return None  # a comment's bytes must be UTF-8: the line reader decodes them
        data = _without_comments(data)
    mapped = data.translate(_TABLE)
    marks = mapped.translate(None, _DIGITS)  # the non-digits of every field, line ends
    if b'x' in marks:
        return None
    view = np.frombuffer(mapped, dtype=np.uint8)
    fields, ends, after = _fields(view, data, marks.count(b'\n'))
    if not fields.size:
        return None
    if (np.diff(ends, prepend=-1) - 1 > MAX_LINE_BYTES).any():
        return None
    counts = np.diff(after, prepend=0)
    lines = np.flatnonzero(counts)
    first = after[lines] - counts[lines]
    head = fields.start(first)
    code = _heads(data, head, fields.ends[first] - head)
    if (code < 0).any():
        return None
    tally = np.bincount(code, minlength=len(_NAMES)).tolist()
    used = [name for name, k in zip(_NAMES, tally, strict=True) if k and name in TAGS]
    groups = {TAGS[name].group for name in used}
    if len(groups) != 1:
        return None
    letters = sum(
        k * sum(byte in _TAG_LETTERS for byte in name.encode('ascii'))
        for name, k in zip(_NAMES, tally, strict=True)
    )
    if marks.count(b' ') != letters:
        return None  # a tag letter outside the tags
    for c, name in enumerate(_NAMES):
        have = counts[lines[code == c]]
        if (have < 2).any() if name == 'FIX' else (have != TAGS[name].tokens).any():
            return None
    # every number whole: signs at the start of a field or after its e, one '.' before any e
    lead = fields.first_bytes(view)
    if (lead == ord('+')).any():
        return None
    signs = int(np.count_nonzero(lead == ord('-')))
    marked = np.frombuffer(marks, dtype=np.uint8)
    if ((marked[:-1] == 46) & (marked[1:] == 46)).any():
        return None
    inside_e = np.zeros(0, dtype=np.int64)
    exponents = marks.count(b'e') if b'e' in marks else 0
    if exponents:
        if exponents <= 4096:
            at = [mapped.find(b'e')]
            while len(at) < exponents:
                at.append(mapped.find(b'e', at[-1] + 1))
            found = np.asarray(at, dtype=np.int64)
        else:
            found = _positions(view, ord('e'), exponents)[0]
        signed = _exponents(view, found)
        if signed is None:
            return None
        signs += signed
        inside_e = fields.holding(found)
    if marks.count(b'-') + (marks.count(b'+') if b'+' in marks else 0) != signs:
        return None
    # every field but the heads of FIX lines (all spaces) is one number of the column
    fix_first = first[code == _NAMES.index('FIX')]
    column = _column(mapped, fields.size - int(fix_first.size))
    if column is None or not np.isfinite(column).all():
        return None
    negative = np.flatnonzero(lead == ord('-'))
    if fix_first.size:
        negative -= np.searchsorted(fix_first, negative)
    column[negative[column[negative] == 0.0]] = -0.0  # the converter drops a zero's sign
    return _table(column, code, first, counts[lines], fix_first, lines, fields, inside_e, bounds)


def _table(
    column: FloatArray,
    code: IntArray,
    first: IntArray,
    counts: IntArray,
    fix_first: IntArray,
    lines: IntArray,
    fields_of_text: _Fields,
    inside_e: IntArray,
    bounds: Bounds,
) -> Collected | None:
    """The :class:`Collected` of the converted ``column``, after the checks of each tag's rows.

    ``first``, ``counts``: each non-blank line's first field and field count; ``fix_first``:
    the first fields of ``FIX`` lines (not in the column); ``inside_e``: fields holding an
    ``e`` (not ids).
    """
    out = Collected()
    has_e = np.zeros(fields_of_text.size, dtype=bool)
    has_e[inside_e] = True
    for c, name in enumerate(_NAMES):
        rows = np.flatnonzero(code == c)
        if not rows.size or name == 'FIX':
            continue
        tag = TAGS[name]
        width, count = tag.tokens, 2 if tag.is_edge else 1
        head = first[rows]
        if fix_first.size:
            head = head - np.searchsorted(fix_first, head)
        if (np.diff(head) == width).all():
            table = column[head[0] : head[0] + rows.size * width].reshape(-1, width)
        else:
            table = column[head[:, None] + np.arange(width)]
        fields = first[rows][:, None] + np.arange(1, 1 + count)
        if has_e[fields].any():
            return None
        ids = _ids(table[:, 1 : 1 + count], fields_of_text.length(fields))
        if ids is None:
            return None
        values = table[:, 1 + count :]
        pose = tag.group.pose_width
        if first_over(values[:, :pose], bounds.max_coordinate) is not None:
            return None
        out.group = tag.group
        if tag.is_edge:
            if first_over(values[:, pose:], bounds.max_information) is not None:
                return None
            out.edge_ids, out.edge_lines = ids, lines[rows] + 1
            out.measurements, out.upper = values[:, :pose], values[:, pose:]
        else:
            out.vertex_ids, out.vertex_lines, out.poses = ids[:, 0], lines[rows] + 1, values
    fix = np.flatnonzero(code == _NAMES.index('FIX'))
    if fix.size:
        per_line = counts[fix] - 1  # the ids of each FIX line follow its head
        before = np.cumsum(per_line) - per_line
        offsets = np.arange(int(per_line.sum())) - np.repeat(before, per_line)
        fields = np.repeat(first[fix] + 1, per_line) + offsets
        if has_e[fields].any():
            return None
        at = column[fields - np.searchsorted(fix_first, fields)]
        ids = _ids(at, fields_of_text.length(fields))
        if ids is None:
            return None
        out.fixed_ids = ids.tolist()
        out.fixed_lines = np.repeat(lines[fix] + 1, per_line).tolist()
    return out.shaped()
