"""A block Laplacian's log-determinant with a bound on its error, and the fallbacks behind it.

A sparse factorization ``L D L^T`` of ``M_r`` is exact for ``M_r + E``; to first order its
log-determinant is off by ``tr(M_r^-1 E)``, at most ``||E||_2 tr(M_r^-1)`` (von Neumann's trace
inequality; the growth experiment's :func:`~graph_opt.core.growth.growth_checks.log_det_trust`).
:func:`log_det_estimate` takes the pivots' sum when that bound is small, else the sum over the
pieces a graph's bridges leave (:mod:`~graph_opt.core.linalg.pieces`, each piece checked the
same way), else the dense square root's singular values, and returns the value with the smallest
bound, which D (eq. 4) is certified or marked by.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from graph_opt.core.base.kiefer import Criterion, Spectrum, kiefer_mean, kiefer_norm_errors
from graph_opt.core.graph.pose_graph import FloatArray, IntArray
from graph_opt.core.linalg.block_factor import Factor
from graph_opt.core.linalg.eigensolvers import extreme_eigenpair
from graph_opt.core.linalg.gauged_operator import (
    CERTIFIED_RESIDUAL,
    dense_relative_errors,
    joined_names,
    singular_value_notes,
    unresolved_blocks_note,
)
from graph_opt.core.linalg.pieces import block_log_dets, piece_decomposition, piece_members
from graph_opt.core.linalg.resistance_bounds import tree_trace_bound


class BlockLaplacian(Protocol):
    """What these checks read of a :class:`~graph_opt.core.linalg.gauged.BlockLaplacian`
    (a protocol, so that module can import this one)."""

    node_count: int
    edges: IntArray
    blocks: FloatArray
    label: str
    accuracy_notes: list[str]
    root_blocks: FloatArray | None
    eigenvectors: dict[tuple[Criterion, Spectrum], FloatArray]

    @property
    def size(self) -> int: ...
    @property
    def block(self) -> int: ...
    @property
    def factor(self) -> Factor: ...
    @property
    def definite(self) -> bool: ...
    @property
    def degenerate(self) -> bool: ...
    @property
    def unresolved(self) -> bool: ...
    @property
    def factor_is_accurate(self) -> bool: ...
    @property
    def probe_change(self) -> float: ...
    @property
    def log_det_estimate(self) -> tuple[float, float, str]: ...
    @property
    def piece_tree(self) -> PieceTree | None: ...
    def part(self, node_count: int, edges: IntArray, blocks: FloatArray) -> BlockLaplacian: ...
    def notes(self) -> list[str]: ...
    def solve(self, rhs: FloatArray) -> FloatArray: ...
    def apply_reduced(self, v: FloatArray) -> FloatArray: ...
    def eigenvalues(self, spectrum: Spectrum = ...) -> FloatArray: ...
    def eigenvector_guess(self, which: Criterion, spectrum: Spectrum) -> FloatArray | None: ...
    def certify_eigenpair(
        self,
        name: str,
        value: float,
        vector: FloatArray,
        product: Callable[[FloatArray], FloatArray],
    ) -> bool: ...


#: Largest ``N`` whose criteria fall back to the dense square root's singular values when
#: the sparse path cannot vouch for them (a few seconds at this size).
DENSE_FALLBACK_SIZE = 1500
#: Most work ``N nnz(L)`` spent on refined solves of every unit column for an exact trace of
#: the inverse when the factor is not accurate enough for selected inversion (1-5 s here).
EXACT_TRACE_WORK = 2e8
#: Largest relative error of D (uncertainty of ``log det M_r`` per eigenvalue) certified.
D_CERTIFIED = CERTIFIED_RESIDUAL

Estimate = tuple[float, float, str]


#: A block's Cholesky pivot above this fraction of its diagonal entry is a true one: a
#: rank-deficient ``b x b`` block leaves round-off pivots of ``~ b eps`` of it.
DEFINITE_BLOCK_PIVOT = 1e-12


def positive_definite_blocks(blocks: FloatArray) -> np.ndarray:
    """Which ``(m, b, b)`` blocks are positive definite beyond round-off, ``(m,)`` booleans.

    A block counts when Cholesky factors it with every pivot above
    :data:`DEFINITE_BLOCK_PIVOT` of its diagonal entry.

    Examples
    --------
    >>> blocks = np.stack([np.eye(2), np.diag([1.0, 0.0]), np.ones((2, 2))])
    >>> positive_definite_blocks(blocks).tolist()
    [True, False, False]
    """
    found = np.zeros(blocks.shape[0], dtype=bool)
    diagonal = np.diagonal(blocks, axis1=1, axis2=2)
    for j, block in enumerate(blocks):
        try:
            root = np.linalg.cholesky(block)
        except np.linalg.LinAlgError:
            continue
        pivots = np.diagonal(root) ** 2
        found[j] = bool(np.all(pivots > DEFINITE_BLOCK_PIVOT * diagonal[j]))
    return found


def square_root_errors(matrix: BlockLaplacian) -> FloatArray:
    """Per edge, a bound ``d_j`` on the relative error of the block that double precision
    stands for: ``(1 - d_j) B_j <= B'_j <= (1 + d_j) B_j`` in Loewner order, computed once.

    Notes
    -----
    The dense square root is made of Cholesky factors of the blocks (of
    :attr:`~graph_opt.core.linalg.gauged.BlockLaplacian.root_blocks`, the recorded ones, when
    the caller formed the roots from them), exact for blocks perturbed componentwise by a few
    ``eps`` of their entries, which is at most ``4 b eps kappa_s`` of the block in Loewner
    order, ``kappa_s`` the condition of the diagonally scaled block
    (:func:`~graph_opt.core.base.kiefer.kiefer_norm_errors`); assembling the matrix rounds
    the blocks' entries alike. A block of condition 1e15 whose axes are not the coordinate
    axes is not resolved at all (``d_j ~ 1``). Infinite for the blocks that are not positive
    definite (their root is ``eigh``'s, left out).
    """
    found = matrix.__dict__.get('_square_root_errors')
    if found is None:
        source = matrix.root_blocks if matrix.root_blocks is not None else matrix.blocks
        found = matrix.__dict__['_square_root_errors'] = kiefer_norm_errors(source, Criterion.D)
    return np.asarray(found)


def square_root_error(matrix: BlockLaplacian) -> float:
    """The largest finite :func:`square_root_errors` (0 when none): every eigenvalue of the
    matrix the dense square root stands for is within that relative distance of ``M_r``'s
    (the Loewner bounds sum over the edges, and eigenvalues are monotone in that order)."""
    errors = square_root_errors(matrix)
    finite = errors[np.isfinite(errors)]
    return float(finite.max()) if finite.size else 0.0


def loewner_log_det_bound(errors: FloatArray, block: int, size: int) -> float:
    """A bound on ``|log det M_r - log det M'_r|`` when each edge block of ``M'`` is within
    ``errors[j] = d_j`` of ``M``'s in Loewner order, ``(1 - d_j) B_j <= B'_j <= (1 + d_j) B_j``
    (``b = block``, ``N = size``; infinite when some ``d_j >= 1``).

    Notes
    -----
    With ``e_j = d_j / (1 - d_j)``, ``-sum_j e_j T'_j <= M_r - M'_r <= sum_j e_j T'_j`` for the
    edges' terms ``T'_j`` of ``M'_r``. Each ``T'_j <= M'_r`` has rank at most ``b``, so
    ``K = M'^-1/2 (sum_j e_j T'_j) M'^-1/2`` has ``tr K <= b sum_j e_j`` and ``K <= e_max I``;
    by concavity of ``log det`` the difference is at most ``tr K (-log(1 - e_max) / e_max)``.
    It is also at most ``-N log(1 - d_max)``, each eigenvalue being within ``d_max`` of itself;
    the smaller is returned. One poorly resolved block thus costs about ``b d_j``, not ``N d_j``.

    Examples
    --------
    One SE(2) block (``b = 3``) known to 1e-6 among 1,000 unknowns: about ``3e-6``, where
    every eigenvalue's own bound sums to ``1e-3``.

    >>> f'{loewner_log_det_bound(np.array([1e-6, 0.0]), 3, 1000):.3g}'
    '3e-06'
    """
    d = np.asarray(errors, dtype=float)
    if not d.size or float(d.max()) == 0.0:
        return 0.0
    d_max = float(d.max())
    if d_max >= 1.0:
        return math.inf
    whole = -size * math.log1p(-d_max)
    if d_max >= 0.5:
        return whole
    e = d / (1.0 - d)
    e_max = float(e.max())
    return min(whole, block * math.fsum(e.tolist()) * (-math.log1p(-e_max) / e_max))


def square_root_log_det_error(matrix: BlockLaplacian) -> float:
    """:func:`loewner_log_det_bound` of the matrix the dense square root stands for (its
    blocks within :func:`square_root_errors` of ``M``'s; the blocks that are not positive
    definite left out, as there)."""
    errors = square_root_errors(matrix)
    return loewner_log_det_bound(errors[np.isfinite(errors)], matrix.block, matrix.size)


def square_root_notes(
    matrix: BlockLaplacian, which: tuple[Criterion, ...], lam: FloatArray
) -> list[str]:
    """Notes naming D, A and E (those in ``which``) of ``matrix`` for the dense methods: the
    edge blocks whose :func:`square_root_errors` pass 1e-6; those its eigenvalues ``lam`` (if
    any) leave unresolved (``singular_value_notes``)."""
    names = [c.value for c in (Criterion.D, Criterion.A, Criterion.E) if c in which]
    if not names:
        return []
    errors = square_root_errors(matrix)
    name = f'{joined_names(names)} of {matrix.label}'
    note = unresolved_blocks_note(name, errors, np.isfinite(errors), 'block')
    return ([note] if note else []) + singular_value_notes(lam, which, matrix.label)


def log_det_estimate(matrix: BlockLaplacian) -> Estimate:
    """The best ``log det M_r`` of ``matrix``, a bound on its error, and how it was found.

    In turn, stopping at the first whose bound is at most :data:`D_CERTIFIED` per eigenvalue:
    the factorization's pivots (:func:`factored_uncertainty`), the sum over pieces and
    bridges (:func:`piecewise_log_det`), the dense square root (``N`` up to
    :data:`DENSE_FALLBACK_SIZE`, :func:`dense_relative_errors` and the blocks'
    :func:`square_root_log_det_error`). Otherwise the one with the
    smallest bound; NaN with an infinite bound when none had a value.
    """
    if matrix.size == 0:
        return 0.0, 0.0, 'empty matrix'
    limit = D_CERTIFIED * max(matrix.size, 1)
    best: Estimate = (math.nan, math.inf, 'no factorization, bridge or dense fallback')
    factor = matrix.factor
    if factor.lu is not None:
        best = (factor.log_det, factored_uncertainty(matrix), 'factorization')
        if best[1] <= limit:
            return best
    pieces = piecewise_log_det(matrix)
    if pieces is not None and pieces[1] < best[1]:
        best = pieces
        if best[1] <= limit:
            return best
    if matrix.size <= DENSE_FALLBACK_SIZE:
        lam = matrix.eigenvalues(Spectrum.ANCHORED)
        drift = square_root_log_det_error(matrix)
        if lam.size and lam[0] > 0.0 and math.isfinite(drift):
            error = float(dense_relative_errors(lam).sum()) + drift
            if error < best[1]:
                best = (float(math.fsum(np.log(lam))), error, 'dense square root')
    return best


def factored_uncertainty(matrix: BlockLaplacian) -> float:
    """``||E||_2 tr(M_r^-1)`` plus summation rounding for the factorization's log det.

    ``||E||_2`` is estimated by the residual of one unrefined solve of a random right-hand
    side against the square-root product (the residual is ``E x``); ``tr(M_r^-1)`` is the
    trace A uses when it is known, else selected inversion's.
    """
    factor = matrix.factor
    lu = factor.lu
    assert lu is not None
    size = matrix.size
    probe = np.random.default_rng(1).standard_normal(size)
    x = np.asarray(lu.solve(probe))
    norm = float(np.linalg.norm(x))
    if not math.isfinite(norm) or norm == 0.0:
        return math.inf
    backward = float(np.linalg.norm(probe - matrix.apply_reduced(x))) / norm
    rounding = 16.0 * float(np.finfo(float).eps) * (size + abs(factor.log_det))
    known = matrix.__dict__.get('_reduced_trace_of_inverse')
    if known is not None:
        trace = float(known)
    else:
        trace = tree_trace_bound(matrix.node_count, matrix.edges, matrix.blocks)
        if not backward * trace + rounding <= D_CERTIFIED * size:
            trace = float(np.abs(factor.inverse_diagonal()).sum())
    if not math.isfinite(trace):
        return math.inf
    return backward * trace + rounding


def piecewise_log_det(matrix: BlockLaplacian) -> Estimate | None:
    """``log det M_r`` summed over the pieces and the bridges' blocks
    (:func:`~graph_opt.core.linalg.pieces.piece_decomposition`); None without a bridge, or
    when a bridge's block is not positive definite."""
    if not matrix.definite or matrix.edges.shape[0] == 0:
        return None
    pieces = piece_decomposition(matrix.node_count, matrix.edges)
    if not pieces.bridges.any():
        return None
    logs, errors = block_log_dets(matrix.blocks[pieces.bridges])
    if not np.all(np.isfinite(logs)):
        return None
    terms, uncertainty = logs.tolist(), float(errors.sum())
    for vertices, ids, local in piece_members(pieces, matrix.edges):
        part = matrix.part(vertices.size, local, matrix.blocks[ids])
        value, error, _ = part.log_det_estimate
        terms.append(value)
        uncertainty += error
    bridges = int(pieces.bridges.sum())
    how = f'sum over {pieces.count} pieces joined by {bridges} bridges'
    return float(math.fsum(terms)), uncertainty, how


@dataclass
class PieceTree:
    """A block Laplacian cut at its bridges, the pieces in a tree rooted at the anchor's.

    ``order`` lists the pieces root first, each after its parent; ``parts[k]`` is piece
    ``order[k]``'s own Laplacian (vertices ``vertices[k]``, the one its parent bridge reaches
    first); ``bridges[k]`` (``k >= 1``) is ``(edge, vertex on the parent's side)``.
    """

    order: list[int]
    vertices: list[IntArray]
    parts: list[BlockLaplacian | None]
    bridges: list[tuple[int, int]]
    subtree: FloatArray
    labels: IntArray


def piece_tree(matrix: BlockLaplacian) -> PieceTree | None:
    """The :class:`PieceTree` of ``matrix`` (None without a bridge or when not definite)."""
    if not matrix.definite or matrix.edges.shape[0] == 0 or matrix.node_count <= 1:
        return None
    n, edges = matrix.node_count, matrix.edges
    pieces = piece_decomposition(n, edges)
    if not pieces.bridges.any():
        return None
    labels = pieces.labels
    hanging: dict[int, list[tuple[int, int, int]]] = {}
    for e in np.flatnonzero(pieces.bridges).tolist():
        i, k = int(edges[e, 0]), int(edges[e, 1])
        hanging.setdefault(int(labels[i]), []).append((e, i, k))
        hanging.setdefault(int(labels[k]), []).append((e, k, i))
    root = int(labels[0])
    attach, parent = {root: 0}, {root: (-1, -1)}
    order = [root]
    for piece in order:
        for e, here, there in hanging.get(piece, []):
            child = int(labels[there])
            if child not in attach:
                attach[child], parent[child] = there, (e, here)
                order.append(child)
    subtree = np.bincount(labels, minlength=pieces.count).astype(float)
    for child in reversed(order[1:]):
        subtree[labels[parent[child][1]]] += subtree[child]
    members = {
        int(labels[v[0]]): (v, ids, local) for v, ids, local in piece_members(pieces, edges)
    }
    vertices: list[IntArray] = []
    parts: list[BlockLaplacian | None] = []
    for piece in order:
        if piece not in members:
            vertices.append(np.array([attach[piece]]))
            parts.append(None)
            continue
        found, ids, local = members[piece]
        first = int(np.flatnonzero(found == attach[piece])[0])
        swapped = local.copy()
        swapped[local == 0], swapped[local == first] = first, 0
        found = found.copy()
        found[[0, first]] = found[[first, 0]]
        vertices.append(found)
        parts.append(matrix.part(found.size, swapped, matrix.blocks[ids]))
    bridges = [parent[piece] for piece in order]
    return PieceTree(order, vertices, parts, bridges, subtree, labels)


def piecewise_trace_of_inverse(matrix: BlockLaplacian) -> tuple[float, str] | None:
    """``tr(M_r^-1)`` assembled over the pieces and bridges; None when there is no bridge or
    a piece's inverse diagonal cannot be certified.

    Notes
    -----
    Along the tree of pieces rooted at the anchor's, ``x_w`` is the sum of independent
    increments (:func:`~graph_opt.core.linalg.pieces.piece_decomposition`): each piece's
    anchored variable at the vertex the path leaves it by (``w`` itself in ``w``'s piece),
    and ``z_e ~ N(0, B_e^-1)`` for each bridge crossed. So ``tr(M_r^-1) = sum_e s_e
    tr(B_e^-1) + sum_P sum_u h_u tr(C^P_uu)``, with ``s_e`` the vertices beyond bridge ``e``,
    ``C^P`` piece ``P``'s reduced inverse anchored at the vertex its parent bridge reaches,
    and ``h_u`` one plus the vertices hanging off ``u`` through bridges. Each piece's diagonal
    comes from refined solves of its unit columns (work up to
    :data:`EXACT_TRACE_WORK`) or from selected inversion of an
    accurate factor, and must leave no note.
    """
    tree = matrix.piece_tree
    if tree is None:
        return None
    weight = np.ones(matrix.node_count)
    blocks, beyond = [], []
    for k in range(1, len(tree.order)):
        e, here = tree.bridges[k]
        weight[here] += tree.subtree[tree.order[k]]
        blocks.append(matrix.blocks[e])
        beyond.append(tree.subtree[tree.order[k]])
    inverses = np.linalg.inv(np.array(blocks))
    terms = (np.trace(inverses, axis1=1, axis2=2) * np.array(beyond)).tolist()
    for vertices, part in zip(tree.vertices, tree.parts, strict=True):
        if part is None:
            continue
        diagonal = _certified_inverse_diagonal(part)
        if diagonal is None:
            return None
        per_vertex = diagonal.reshape(-1, matrix.block).sum(axis=1)
        terms.extend((per_vertex * weight[vertices[1:]]).tolist())
    return float(math.fsum(terms)), f'sum over {len(tree.order)} pieces'


def piecewise_inverse(matrix: BlockLaplacian) -> Callable[[FloatArray], FloatArray] | None:
    """``v -> M_r^-1 v`` assembled over the pieces (None without a piece tree, or when a
    piece has no factorization).

    ``M_r^-1 = T C T^T`` with ``C`` block-diagonal (each piece's reduced inverse, each
    bridge's ``B_e^-1``) and ``T`` the 0/1 map from increments to vertices
    (:func:`piecewise_trace_of_inverse`): ``T^T v`` sums ``v`` over subtrees, ``T z``
    accumulates increments from the root down. Each piece's solves are its refined ones.
    """
    tree = matrix.piece_tree
    if tree is None or any(p is not None and p.factor.lu is None for p in tree.parts):
        return None
    b, n = matrix.block, matrix.node_count
    depth_first = tree.order
    bridge_inverse = {
        k: np.linalg.inv(matrix.blocks[tree.bridges[k][0]]) for k in range(1, len(depth_first))
    }

    def apply(v: FloatArray) -> FloatArray:
        full = np.zeros((n, b))
        full[1:] = np.asarray(v).reshape(n - 1, b)
        sums = full.copy()  # subtree sums through each vertex, bottom up
        for k in range(len(depth_first) - 1, 0, -1):
            vertices = tree.vertices[k]
            sums[tree.bridges[k][1]] += sums[vertices].sum(axis=0)
        out = np.zeros((n, b))
        for k in range(len(depth_first)):
            vertices, part = tree.vertices[k], tree.parts[k]
            base = np.zeros(b)
            if k > 0:
                here = tree.bridges[k][1]
                subtotal = sums[vertices].sum(axis=0)
                base = out[here] + bridge_inverse[k] @ subtotal
            out[vertices] = base
            if part is not None:
                local = part.solve(sums[vertices[1:]].reshape(-1))
                out[vertices[1:]] += np.asarray(local).reshape(-1, b)
        return out[1:].reshape(-1)

    return apply


def piecewise_criterion(
    matrix: BlockLaplacian, criterion: Criterion, spectrum: Spectrum
) -> float | None:
    """A or E of ``matrix`` from its pieces and bridges, or None when they cannot vouch for it.

    Notes
    -----
    Anchored: ``A = N / tr(M_r^-1)`` (:func:`piecewise_trace_of_inverse`) and ``E = 1 /
    lambda_max(M_r^-1)`` by Lanczos on :func:`piecewise_inverse`. The nonzero spectrum's
    from the pseudo-inverse ``M^+ = P X P`` (``X`` the zero-padded ``M_r^-1``, ``P = I - K
    K^T``, ``K = 1 (x) I_b / sqrt(n)``): ``tr(M^+) = tr(M_r^-1) - tr(U^T M_r^-1 U) / n``
    (``U`` the ``b`` indicator columns of the non-anchor vertices) and ``1 / E`` the largest
    eigenvalue of ``M^+``. A value counts when no piece's solves leave a note and, for E,
    the eigenpair's residual against the operator is below 1e-6 of it.
    """
    inverse = piecewise_inverse(matrix)
    tree = matrix.piece_tree
    if inverse is None or tree is None:
        return None
    parts = [p for p in tree.parts if p is not None]
    b, n = matrix.block, matrix.node_count
    kernel = np.zeros((matrix.size, b))
    for c in range(b):
        kernel[c::b, c] = 1.0
    if criterion is Criterion.A:
        found = piecewise_trace_of_inverse(matrix)
        if found is None:
            return None
        total = found[0]
        if spectrum is Spectrum.NONZERO:
            total -= math.fsum(float(kernel[:, c] @ inverse(kernel[:, c])) for c in range(b)) / n
        if any(p.notes() for p in parts) or not total > 0.0:
            return None
        return matrix.size / total
    operator, size = inverse, matrix.size
    if spectrum is Spectrum.NONZERO:
        basis = np.vstack([np.eye(b), kernel]) / math.sqrt(n)

        def pseudo_inverse(v: FloatArray) -> FloatArray:
            v = v - basis @ (basis.T @ v)
            x = np.zeros_like(v)
            x[b:] = inverse(v[b:])
            return x - basis @ (basis.T @ x)

        operator, size = pseudo_inverse, n * b
    tried: list[str] = []
    start = matrix.eigenvector_guess(Criterion.E, spectrum)
    value, vector = extreme_eigenpair(operator, size, start, tried)
    if tried or any(p.notes() for p in parts):
        return None
    if not matrix.certify_eigenpair('E', value, vector, operator):
        return None
    matrix.eigenvectors[Criterion.E, spectrum] = vector
    return 1.0 / value


def _certified_inverse_diagonal(part: BlockLaplacian) -> FloatArray | None:
    """The diagonal of a piece's reduced inverse, or None when it cannot be certified."""
    lu = part.factor.lu
    if lu is None:
        return None
    size = part.size
    if float(size) * lu.L.nnz <= EXACT_TRACE_WORK:
        diagonal = np.empty(size)
        for start in range(0, size, 256):
            stop = min(size, start + 256)
            cols = np.arange(stop - start)
            rhs = np.zeros((size, stop - start))
            rhs[start + cols, cols] = 1.0
            diagonal[start:stop] = part.solve(rhs)[start + cols, cols]
    elif part.probe_change <= 1e-6:
        diagonal = part.factor.inverse_diagonal()
    else:
        return None
    if part.notes() or not np.all(diagonal > 0.0):
        return None
    return diagonal


def fallback_criterion(
    matrix: BlockLaplacian, criterion: Criterion, spectrum: Spectrum
) -> float | None:
    """A, E of a matrix the sparse path cannot vouch for, another way (None: the usual way).

    A from :func:`piecewise_trace_of_inverse` and E by Lanczos on :func:`piecewise_inverse`
    (certified by its residual) when the factorization cannot resolve the matrix or its
    solves need refinement, in either spectrum (:func:`piecewise_criterion`); A and E of an
    unresolved matrix from the dense square root (``N`` up to :data:`DENSE_FALLBACK_SIZE`, a
    note when it does not resolve the smallest eigenvalue to 1e-6), else NaN with a note.
    """
    if (
        criterion in (Criterion.A, Criterion.E)
        and matrix.size > 0
        and (matrix.unresolved or (not matrix.degenerate and not matrix.factor_is_accurate))
    ):
        found = piecewise_criterion(matrix, criterion, spectrum)
        if found is not None:
            return found
    if criterion in (Criterion.A, Criterion.E) and matrix.size > 0 and matrix.unresolved:
        if matrix.size > DENSE_FALLBACK_SIZE:
            matrix.accuracy_notes.append(
                f'{criterion.value} of {matrix.label}: a pivot of its factorization is not '
                f'positive although the matrix is positive definite by its structure, and '
                f'N = {matrix.size} is beyond the dense fallback ({DENSE_FALLBACK_SIZE})'
            )
            return math.nan
        lam = matrix.eigenvalues(spectrum)
        value = kiefer_mean(lam, criterion)
        error = float(dense_relative_errors(lam)[0]) + square_root_error(matrix)
        if error > CERTIFIED_RESIDUAL:
            matrix.accuracy_notes.append(
                f'{criterion.value} of {matrix.label}: dense square root resolves its '
                f'smallest eigenvalue to {error:.1e} only (certified below '
                f'{CERTIFIED_RESIDUAL:.0e})'
            )
        return value
    return None
