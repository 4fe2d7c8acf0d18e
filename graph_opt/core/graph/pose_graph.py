"""The pose graph: vertices with ids and poses, edges with information matrices.

A :class:`PoseGraph` is immutable and validated on construction: every edge joins two known,
distinct vertices, every information matrix is finite, symmetric and positive semi-definite,
and parallel edges between one pair of vertices are merged by adding their information (the
FIM is a sum over edges, paper eq. 29, so merging changes neither ``Y`` nor its criteria).
Vertices are kept sorted by id. The gauge anchor, the vertex whose block the anchored matrices
``Y_r`` and ``L_r`` leave out, is a fixed vertex when the source names one (g2o's ``FIX``), else
the vertex with the lowest id (index 0).

:func:`repair_information` projects indefinite edge information onto the PSD cone, for sources
that write it (the reader's ``--repair-information``).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from graph_opt.core.base.errors import GraphError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Relative tolerance of the symmetry and positive semi-definiteness checks.
PSD_TOLERANCE = 1e-9
#: Smallest positive diagonal entry an information matrix may have (0 is allowed: no
#: information). Below it the covariance ``1 / d`` squared overflows float64 (``d < 1e-154``)
#: in the edge weights and the criteria; no measurement is that uncertain (a standard deviation
#: of 1e50 m or rad), so such an entry is refused rather than computed as infinity.
MIN_INFORMATION_DIAGONAL = 1e-100


class Group(enum.Enum):
    """The Lie group of the poses, and with it the tangent dimension ``l`` (ell)."""

    SE2 = 'SE2'
    SE3 = 'SE3'

    @property
    def dof(self) -> int:
        """Tangent dimension: 3 for SE(2), 6 for SE(3)."""
        return 3 if self is Group.SE2 else 6

    @property
    def pose_width(self) -> int:
        """Columns of a pose row: ``x, y, theta`` or ``x, y, z, qx, qy, qz, qw``."""
        return 3 if self is Group.SE2 else 7

    @classmethod
    def from_dof(cls, dof: int) -> Group:
        """The group whose tangent dimension is ``dof`` (3 or 6)."""
        for group in cls:
            if group.dof == dof:
                return group
        raise GraphError(f'information matrices must be 3x3 (SE2) or 6x6 (SE3), not {dof}x{dof}')


def information_problems(information: FloatArray) -> list[tuple[int, str]]:
    """Which of a stack of information matrices are not finite, symmetric and PSD.

    Parameters
    ----------
    information
        Array of shape ``(m, l, l)``.

    Returns
    -------
    list of (index, reason)
        One entry per bad matrix, in index order; empty when all are valid.

    Notes
    -----
    A matrix ``A`` passes when ``|A - A^T| <= tol * max|A|`` entry-wise and its smallest
    eigenvalue is ``>= -tol * max(1, lambda_max)``, with ``tol =`` :data:`PSD_TOLERANCE`.
    Both are checked on ``A / max|A|``, so entries near the float64 limit (``1e308``) do not
    overflow. A PSD matrix with a positive diagonal entry below
    :data:`MIN_INFORMATION_DIAGONAL` is refused too (its covariance would overflow).
    """
    problems: list[tuple[int, str]] = []
    if information.shape[0] == 0:
        return problems
    checks = _check_information(information)
    for index in np.flatnonzero(~checks.finite):
        problems.append((int(index), 'information is not finite'))
    for index in np.flatnonzero(checks.finite & ~checks.symmetric):
        problems.append((int(index), 'information is not symmetric'))
    for index in np.flatnonzero(checks.symmetric & ~checks.psd):
        smallest = float(checks.smallest[index])
        problems.append(
            (int(index), f'information is not positive semi-definite (eigenvalue {smallest:.3g})')
        )
    diagonal = np.diagonal(information, axis1=1, axis2=2)
    tiny = (diagonal > 0.0) & (diagonal < MIN_INFORMATION_DIAGONAL)
    for index in np.flatnonzero(checks.psd & tiny.any(axis=1)):
        entry = float(diagonal[index][tiny[index]].min())
        problems.append(
            (
                int(index),
                f'information diagonal entry {entry:.3g} is below MIN_INFORMATION_DIAGONAL '
                f'{MIN_INFORMATION_DIAGONAL:g} (write 0 for no information)',
            )
        )
    problems.sort()
    return problems


def upper_information_problems(upper: FloatArray, dof: int) -> list[tuple[int, str]]:
    """:func:`information_problems` of symmetric matrices given by their upper triangles.

    Parameters
    ----------
    upper
        ``(m, l (l + 1) / 2)``: each matrix's upper triangle, row by row (as g2o writes it).
    dof
        ``l``.

    Returns
    -------
    list of (index, reason)
        What :func:`information_problems` returns for the full symmetric matrices: the
        Gershgorin discs are computed on the rows of ``upper`` (scaled by each matrix's
        largest entry, as there), and only the matrices they do not certify are built and
        checked in full.

    Examples
    --------
    >>> upper_information_problems(np.array([[1.0, 0, 0, 1, 0, 1], [1.0, 3, 0, 1, 0, 1]]), 3)
    [(1, 'information is not positive semi-definite (eigenvalue -2)')]
    """
    rows, cols = np.triu_indices(dof)
    where = np.zeros((dof, dof), dtype=np.int64)
    where[rows, cols] = where[cols, rows] = np.arange(rows.size)
    if upper.shape[0] == 0:
        return []
    unit = np.array(upper.T, order='C')  # an entry per row: fast sums over the columns
    np.abs(unit, out=unit)
    scale = unit.max(axis=0)
    unit /= np.where(scale > 0.0, scale, 1.0)
    lower = np.full(upper.shape[0], np.inf)
    negative = np.zeros(upper.shape[0], dtype=bool)
    for r in range(dof):
        total = unit[where[r, 0]].copy()
        for c in range(1, dof):
            total += unit[where[r, c]]
        np.minimum(lower, 2.0 * unit[where[r, r]] - total, out=lower)
        # |diagonal| is used above: a matrix with a negative one is left to the full check,
        # as is one with a diagonal entry too small (MIN_INFORMATION_DIAGONAL)
        d = upper[:, where[r, r]]
        negative |= (d < 0.0) | ((d > 0.0) & (d < MIN_INFORMATION_DIAGONAL))
    rest = np.flatnonzero(~(lower >= 0.0) | negative)
    if not rest.size:
        return []
    full = upper[rest][:, where.ravel()].reshape(-1, dof, dof)
    return [(int(rest[j]), reason) for j, reason in information_problems(full)]


@dataclass(frozen=True)
class _InformationChecks:
    finite: NDArray[np.bool_]
    symmetric: NDArray[np.bool_]
    psd: NDArray[np.bool_]
    #: Smallest eigenvalue of each matrix's symmetric part (0 where not finite; where its
    #: Gershgorin discs certify it PSD, their lower bound instead, which is not above it).
    smallest: FloatArray


def _check_information(information: FloatArray) -> _InformationChecks:
    # Entry-major (l*l, m): each step is one vectorised operation over all matrices, where
    # reductions over the small trailing axes of (m, l, l) cost most of the time. The sums run
    # over the columns in order, as numpy sums a short row, so the values are the same.
    m, dof = information.shape[0], information.shape[-1]
    flat = np.ascontiguousarray(information.reshape(m, dof * dof).T)
    finite: NDArray[np.bool_] = np.asarray(np.isfinite(flat).all(axis=0))
    safe = flat if finite.all() else np.where(finite, flat, 0.0)
    scale = np.abs(safe).max(axis=0) if m else np.zeros(0)
    scale = np.where(scale > 0.0, scale, 1.0)
    unit = safe / scale
    mirror = np.arange(dof * dof).reshape(dof, dof).T.ravel()
    asym = np.zeros(m)
    for r in range(dof):
        for c in range(r + 1, dof):
            np.maximum(asym, np.abs(unit[r * dof + c] - unit[c * dof + r]), out=asym)
    symmetric = finite & (asym <= PSD_TOLERANCE)
    sym = 0.5 * (unit + unit[mirror])
    # Gershgorin: a diagonal entry at least its row's off-diagonal sum in every row is PSD;
    # eigenvalues are computed only for the others (most information matrices are certified).
    magnitude = np.abs(sym)
    lower = np.full(m, np.inf)
    for r in range(dof):
        total = magnitude[r * dof].copy()
        for c in range(1, dof):
            total += magnitude[r * dof + c]
        np.minimum(lower, 2.0 * sym[r * dof + r] - total, out=lower)
    psd = lower >= 0.0
    low = lower.copy()
    rest = np.flatnonzero(~psd)
    if rest.size:
        eig = np.linalg.eigvalsh(sym[:, rest].T.reshape(-1, dof, dof))
        with np.errstate(over='ignore'):
            floor = np.maximum(1.0 / scale[rest], eig[:, -1])
        psd[rest] = eig[:, 0] >= -PSD_TOLERANCE * floor
        low[rest] = eig[:, 0]
    psd &= symmetric
    with np.errstate(over='ignore'):
        smallest: FloatArray = np.asarray(low * scale, dtype=np.float64)
    return _InformationChecks(finite, symmetric, psd, smallest)


@dataclass(frozen=True)
class InformationRepair:
    """What :func:`repair_information` did.

    Attributes
    ----------
    information
        The matrices, ``(m, l, l)``: the repaired ones projected, the others unchanged.
    repaired
        Indices of the projected matrices, increasing.
    smallest_eigenvalue
        The most negative eigenvalue among them before the repair (``0.0`` when none was).
    """

    information: FloatArray
    repaired: IntArray
    smallest_eigenvalue: float

    @property
    def count(self) -> int:
        """Number of matrices projected."""
        return int(self.repaired.shape[0])


def repair_information(information: ArrayLike) -> InformationRepair:
    """Project indefinite information matrices onto the PSD cone (negative eigenvalues to 0).

    Parameters
    ----------
    information
        A stack of ``(m, l, l)`` edge information matrices.

    Returns
    -------
    InformationRepair
        Every finite, symmetric matrix that fails the PSD check of
        :func:`information_problems` replaced by its projection; matrices that are not finite
        or not symmetric are left as they are, so that validation still rejects them.

    Notes
    -----
    With ``A = V diag(lambda) V^T`` the symmetric part of an edge's information, the nearest
    PSD matrix in the Frobenius norm is ``A_+ = V diag(max(lambda, 0)) V^T`` (Higham 1988).
    The FIM is the sum over edges ``Y = sum_j E_j (x) Phi_j`` (paper eq. 29): a projected edge
    adds only the directions it is certain about, and none with negative information.

    Examples
    --------
    >>> fixed = repair_information([[[1.0, 2.0], [2.0, 1.0]], [[2.0, 0.0], [0.0, 1.0]]])
    >>> fixed.repaired.tolist(), round(fixed.smallest_eigenvalue, 12)
    ([0], -1.0)
    >>> fixed.information[0].round(12).tolist()
    [[1.5, 1.5], [1.5, 1.5]]
    """
    info = np.array(information, dtype=np.float64)
    if info.ndim != 3 or info.shape[1] != info.shape[2]:
        raise GraphError(f'expected a stack of square information matrices, got {info.shape}')
    if info.shape[0] == 0:
        return InformationRepair(info, np.zeros(0, dtype=np.int64), 0.0)
    checks = _check_information(info)
    repaired = np.flatnonzero(checks.symmetric & ~checks.psd).astype(np.int64)
    if not repaired.size:
        return InformationRepair(info, repaired, 0.0)
    bad = info[repaired]
    lam, vec = np.linalg.eigh(0.5 * (bad + np.swapaxes(bad, 1, 2)))
    projected = (vec * np.maximum(lam, 0.0)[:, None, :]) @ np.swapaxes(vec, 1, 2)
    info[repaired] = 0.5 * (projected + np.swapaxes(projected, 1, 2))
    return InformationRepair(info, repaired, float(checks.smallest[repaired].min()))


@dataclass(frozen=True, eq=False)
class PoseGraph:
    """A validated pose graph over SE(2) or SE(3).

    Attributes
    ----------
    group
        :class:`Group` of the poses.
    ids
        Vertex ids, shape ``(n,)``, strictly increasing.
    poses
        Vertex poses, shape ``(n, 3)`` or ``(n, 7)`` (see :mod:`graph_opt.core.graph.lie`), or
        ``None`` when the source gave none and they could not be chained from odometry.
    edges
        Vertex indices (not ids) of each edge, shape ``(m, 2)``: ``from, to``.
    information
        Edge information matrices in the frame of ``from`` as recorded, ``(m, l, l)``.
    anchor
        Vertex index (not id) of the gauge anchor: 0, the lowest id, unless the source fixed
        another vertex (:meth:`from_arrays` ``anchor_id``).
    reversed_information
        ``(m, l, l)``: the part of each merged edge's ``information`` that was recorded in the
        opposite direction (``to -> from``, so in the frame of ``to``), zero where there was
        none; ``None`` when no merged edge had such a part. The frames that depend on poses
        transform this part with the pose of ``to``
        (:func:`graph_opt.core.information.fim.edge_information`).
    """

    group: Group
    ids: IntArray
    poses: FloatArray | None
    edges: IntArray
    information: FloatArray
    anchor: int = 0
    reversed_information: FloatArray | None = None

    def select_edges(self, keep: IntArray | NDArray[np.bool_]) -> PoseGraph:
        """The graph with only the edges ``keep`` (indices or mask), in that order."""
        reversed_part = self.reversed_information
        return replace(
            self,
            edges=self.edges[keep],
            information=self.information[keep],
            reversed_information=None if reversed_part is None else reversed_part[keep],
        )

    @property
    def dof(self) -> int:
        """Tangent dimension ``l`` (3 or 6)."""
        return self.group.dof

    @property
    def node_count(self) -> int:
        """Number of vertices ``n``."""
        return int(self.ids.shape[0])

    @property
    def edge_count(self) -> int:
        """Number of (merged) edges ``m``."""
        return int(self.edges.shape[0])

    @property
    def anchor_id(self) -> int:
        """Id of the gauge anchor: the fixed vertex, else the vertex with the lowest id."""
        if self.node_count == 0:
            raise GraphError('an empty graph has no anchor')
        return int(self.ids[self.anchor])

    @property
    def gauge_edges(self) -> IntArray:
        """``edges`` relabelled so that the anchor is vertex 0, for the gauged matrices.

        :class:`~graph_opt.core.linalg.gauged.BlockLaplacian` leaves out the block of vertex 0;
        with the anchor's index and 0 swapped it leaves out the anchor's. A relabelling permutes
        ``Y`` and ``L`` symmetrically (``P^T M P``), so it changes no eigenvalue of the full
        matrices, only which block the anchored ones drop. ``edges`` itself when the anchor is
        index 0.
        """
        if self.anchor == 0:
            return self.edges
        swap = np.arange(self.node_count, dtype=np.int64)
        swap[[0, self.anchor]] = [self.anchor, 0]
        return swap[self.edges]

    @classmethod
    def from_arrays(
        cls,
        group: Group,
        ids: ArrayLike,
        poses: ArrayLike | None,
        edge_ids: ArrayLike,
        information: ArrayLike,
        anchor_id: int | None = None,
        *,
        information_checked: bool = False,
    ) -> PoseGraph:
        """Validate arrays that refer to vertices by id and build a graph.

        Parameters
        ----------
        group
            The pose group.
        ids
            Vertex ids, ``(n,)``, unique, any order.
        poses
            ``(n, pose_width)`` in the order of ``ids``, or ``None``.
        edge_ids
            ``(m, 2)`` vertex ids ``from, to`` of each edge.
        information
            ``(m, l, l)`` information matrices.
        anchor_id
            Id of the vertex held fixed (the gauge anchor); ``None``: the lowest id.
        information_checked
            The caller has checked ``information`` with :func:`information_problems` and
            found none (a reader that names the line of a bad one), and each matrix is
            exactly symmetric (built from its upper triangle); it is neither checked nor
            symmetrised again.

        Returns
        -------
        PoseGraph
            Vertices sorted by id, parallel edges merged.

        Raises
        ------
        GraphError
            Duplicate vertex ids, unknown or identical endpoints, bad shapes, non-finite poses,
            information that is not finite, symmetric and PSD, parallel edges whose summed
            information overflows float64, or an ``anchor_id`` that is not a vertex; the
            message names the offending vertex or edge (by position in the input and by ids).
        """
        ids_arr = np.asarray(ids, dtype=np.int64).reshape(-1)
        dof = group.dof
        edge_arr = np.asarray(edge_ids, dtype=np.int64).reshape(-1, 2)
        info = np.asarray(information, dtype=np.float64)
        if info.size == 0:
            info = info.reshape(0, dof, dof)
        if info.shape != (edge_arr.shape[0], dof, dof):
            raise GraphError(
                f'expected {edge_arr.shape[0]} information matrices of {dof}x{dof} '
                f'for {group.value}, got shape {info.shape}'
            )
        increasing = bool((np.diff(ids_arr) > 0).all())
        order = None if increasing else np.argsort(ids_arr, kind='stable')
        sorted_ids = ids_arr if order is None else ids_arr[order]
        dup = np.flatnonzero(np.diff(sorted_ids) == 0)
        if dup.size:
            raise GraphError(f'vertex id {int(sorted_ids[dup[0]])} appears more than once')
        anchor = 0
        if anchor_id is not None:
            anchor = int(np.searchsorted(sorted_ids, anchor_id))
            if anchor >= sorted_ids.size or int(sorted_ids[anchor]) != anchor_id:
                raise GraphError(f'the anchor {anchor_id} is not a vertex')
        pose_arr: FloatArray | None = None
        if poses is not None:
            pose_arr = np.asarray(poses, dtype=np.float64)
            if pose_arr.shape != (ids_arr.shape[0], group.pose_width):
                raise GraphError(
                    f'expected poses of shape ({ids_arr.shape[0]}, {group.pose_width}), '
                    f'got {pose_arr.shape}'
                )
            bad = np.zeros(0, dtype=np.int64)
            if not np.isfinite(pose_arr).all():
                bad = np.flatnonzero(~np.isfinite(pose_arr).all(axis=1))
            if bad.size:
                raise GraphError(f'vertex {int(ids_arr[bad[0]])}: pose is not finite')
            if group is Group.SE3:
                norms = np.linalg.norm(pose_arr[:, 3:7], axis=1)
                bad = np.flatnonzero(norms < 1e-12)
                if bad.size:
                    raise GraphError(f'vertex {int(ids_arr[bad[0]])}: quaternion is zero')
            pose_arr = pose_arr if order is None else pose_arr[order]
        if edge_arr.shape[0] and not sorted_ids.size:
            raise GraphError(f'edge 0 refers to unknown vertex {int(edge_arr[0, 0])}')
        index, known = vertex_indices(sorted_ids, edge_arr)
        unknown = np.flatnonzero(~known.all(axis=1))
        if unknown.size:
            j = int(unknown[0])
            missing = [int(v) for v, ok in zip(edge_arr[j], known[j], strict=True) if not ok]
            raise GraphError(
                f'edge {j} ({int(edge_arr[j, 0])} -> {int(edge_arr[j, 1])}) '
                f'refers to unknown vertex {missing[0]}'
            )
        loops = np.flatnonzero(edge_arr[:, 0] == edge_arr[:, 1])
        if loops.size:
            j = int(loops[0])
            raise GraphError(f'edge {j} joins vertex {int(edge_arr[j, 0])} to itself')
        problems = [] if information_checked else information_problems(info)
        if problems:
            j, reason = problems[0]
            pair = f'{int(edge_arr[j, 0])} -> {int(edge_arr[j, 1])}'
            raise GraphError(f'edge {j} ({pair}): {reason}')
        if not information_checked:
            info = 0.5 * info + 0.5 * np.swapaxes(info, 1, 2)
        edges, info, reversed_info = merge_parallel_edges(index.astype(np.int64), info)
        overflow = np.zeros(0, dtype=np.int64)
        if not np.isfinite(info).all():
            overflow = np.flatnonzero(~np.isfinite(info).all(axis=(1, 2)))
        if overflow.size:
            i, k = (int(v) for v in sorted_ids[edges[overflow[0]]])
            raise GraphError(f'merged information of the edges between {i} and {k} overflows')
        return cls(group, sorted_ids, pose_arr, edges, info, anchor, reversed_info)

    def induced_by_first(self, count: int) -> PoseGraph:
        """The subgraph of the ``count`` lowest-id vertices and the edges among them.

        It keeps the anchor when the anchor is among those vertices; otherwise its anchor is
        its lowest id.
        """
        keep: NDArray[np.bool_] = np.asarray((self.edges < count).all(axis=1), dtype=bool)
        return replace(
            self.select_edges(keep),
            ids=self.ids[:count],
            poses=None if self.poses is None else self.poses[:count],
            anchor=self.anchor if self.anchor < count else 0,
        )


def vertex_indices(sorted_ids: IntArray, edge_ids: IntArray) -> tuple[IntArray, NDArray[np.bool_]]:
    """Positions of ``edge_ids`` in the strictly increasing ``sorted_ids``, and which are there.

    Ids ``a, a + 1, ..., a + n - 1`` (the usual numbering) are located by a subtraction, others
    by binary search.

    Examples
    --------
    >>> index, known = vertex_indices(np.array([3, 4, 5]), np.array([[3, 5], [5, 7]]))
    >>> index.tolist(), known.tolist()
    ([[0, 2], [2, 3]], [[True, True], [True, False]])
    """
    size = sorted_ids.size
    if size and int(sorted_ids[-1]) - int(sorted_ids[0]) == size - 1:
        index = edge_ids - sorted_ids[0]
        known: NDArray[np.bool_] = (index >= 0) & (index < size)
        return np.where(known, index, size), known
    index = np.searchsorted(sorted_ids, edge_ids)
    known = np.asarray(sorted_ids[np.minimum(index, max(size - 1, 0))] == edge_ids, dtype=bool)
    return index, known


def merge_parallel_edges(
    edges: IntArray, information: FloatArray
) -> tuple[IntArray, FloatArray, FloatArray | None]:
    """Merge edges that join the same pair of vertices by adding their information.

    The merged edge keeps the direction and position of the pair's first edge. Information of
    a later edge is added as recorded (in the local frame the direction of an edge does not
    change ``E_j``, paper eq. 29); the part recorded in the opposite direction is also summed
    on its own, because the frames that depend on poses must transform it with the pose of
    the other endpoint before it is added
    (:func:`graph_opt.core.information.fim.edge_information`).

    Returns
    -------
    edges, information, reversed_information
        Arrays with one row per distinct unordered pair, in first-appearance order; the third
        holds each pair's sum over its edges recorded against the merged direction (``None``
        when no pair has one).
    """
    if edges.shape[0] == 0:
        return edges.reshape(0, 2), information, None
    lo = np.minimum(edges[:, 0], edges[:, 1])
    hi = np.maximum(edges[:, 0], edges[:, 1])
    key = lo * (int(hi.max()) + 1) + hi
    if (np.diff(np.sort(key)) != 0).all():  # no parallel edges (a sort, not an argsort)
        return edges, information, None
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    if first.size == edges.shape[0]:
        return edges, information, None
    inverse = inverse.reshape(-1)
    against = edges[:, 0] != edges[first[inverse], 0]
    merged = np.zeros((first.size,) + information.shape[1:])
    np.add.at(merged, inverse, information)
    order = np.argsort(first)
    reversed_info = None
    if against.any():
        reversed_info = np.zeros_like(merged)
        np.add.at(reversed_info, inverse[against], information[against])
        reversed_info = reversed_info[order]
    return edges[first[order]], merged[order], reversed_info
