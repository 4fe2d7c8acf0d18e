"""Kiefer's optimality criteria of information matrices, exact, dense and sparse.

A criterion is the Kiefer p-mean of eigenvalues (paper eq. 2-7)::

    ||M||_p = (1/N sum_k lambda_k^p)^(1/p)

with ``p = inf`` (E~-opt, the largest), ``1`` (T-opt), ``0`` (D-opt, the geometric mean),
``-1`` (A-opt, the harmonic mean) and ``-inf`` (E-opt, the smallest). Larger is better for an
information matrix.

The matrices here are *gauged*: symmetric PSD of ``n`` blocks of size ``b`` whose kernel holds
``1 (x) I_b`` (a FIM ``Y`` with ``b = l``, a Laplacian with ``b = 1``). Which eigenvalues enter
is a :class:`Spectrum`:

* ``ANCHORED`` (default): all ``N = b (n - 1)`` eigenvalues of the matrix with the first block
  (the vertex with the lowest id) removed, ``M_r``.
* ``NONZERO``: the ``N = b (n - 1)`` eigenvalues of the unreduced ``M`` left when its ``b``
  gauge zeros are dropped: the paper's own convention (its Table), where E-opt of a Laplacian
  is the algebraic connectivity ``mu_2``.

For a connected graph both have ``N`` positive eigenvalues; for a disconnected one (or a
singular ``M_r``) D, A and E are 0 and the log-determinant is ``-inf``.
"""

from __future__ import annotations

import enum
import math

import numpy as np
from numpy.typing import NDArray

from graph_opt.core.base.text import quoted

FloatArray = NDArray[np.float64]

#: Columns solved at once when forming the trace of an inverse.
_TRACE_BLOCK = 256


class Criterion(enum.Enum):
    """A modern optimality criterion, by its Kiefer exponent ``p``."""

    ETILDE = 'Etilde'
    T = 'T'
    D = 'D'
    A = 'A'
    E = 'E'

    @property
    def p(self) -> float:
        """The Kiefer exponent: inf, 1, 0, -1 or -inf."""
        return _EXPONENTS[self]

    @classmethod
    def parse(cls, name: str) -> Criterion:
        """A criterion from its name, case-insensitive (``'d'``, ``'Etilde'``, ``'E~'``)."""
        key = name.strip().lower().replace('~', 'tilde')
        for criterion in cls:
            if criterion.value.lower() == key:
                return criterion
        valid = ', '.join(c.value for c in cls)
        raise ValueError(f'unknown criterion {quoted(name)} (choose from {valid})')


_EXPONENTS = {
    Criterion.ETILDE: math.inf,
    Criterion.T: 1.0,
    Criterion.D: 0.0,
    Criterion.A: -1.0,
    Criterion.E: -math.inf,
}

#: Every criterion, in the order of the paper's Table (E~, T, D, then A and E).
ALL_CRITERIA: tuple[Criterion, ...] = tuple(Criterion)


class Spectrum(enum.Enum):
    """Which eigenvalues of a gauged matrix a criterion averages (see the module notes)."""

    ANCHORED = 'anchored'
    NONZERO = 'nonzero'


def kiefer_mean(eigenvalues: FloatArray, criterion: Criterion) -> float:
    """Kiefer p-mean of eigenvalues (paper eq. 2).

    Parameters
    ----------
    eigenvalues
        Non-negative eigenvalues (tiny negative round-off counts as zero).
    criterion
        Which mean.

    Returns
    -------
    float
        ``(1/N sum lambda^p)^(1/p)``; for D ``exp(mean log lambda)``; for E / E~ the min / max.
        Any zero eigenvalue makes D, A and E zero. NaN for an empty array.

    Examples
    --------
    >>> lam = np.array([1.0, 4.0])
    >>> [round(kiefer_mean(lam, c), 6) for c in ALL_CRITERIA]
    [4.0, 2.5, 2.0, 1.6, 1.0]
    """
    lam = np.asarray(eigenvalues, dtype=float)
    if lam.size == 0:
        return math.nan
    lam = np.maximum(lam, 0.0)
    if criterion is Criterion.ETILDE:
        return float(lam.max())
    if criterion is Criterion.E:
        return float(lam.min())
    if criterion is Criterion.T:
        return float(lam.mean())
    if lam.min() <= 0.0:
        return 0.0
    if criterion is Criterion.D:
        return float(np.exp(np.log(lam).mean()))
    return float(1.0 / np.mean(1.0 / lam))


def kiefer_matrix_norms(matrices: FloatArray, criterion: Criterion) -> FloatArray:
    """``||Phi_j||_p`` of a stack of small symmetric PSD matrices, shape ``(m,)``.

    The weights ``gamma_j`` of the paper's weighted Laplacian (eq. 41); ``E~`` and ``E`` give
    the Loewner bounds ``lambda_min(Phi) I <= Phi <= lambda_max(Phi) I`` (eq. 31).

    Notes
    -----
    T is ``tr(Phi) / b``; E and E~ come from ``eigvalsh``. D and A need no eigenvalues:
    ``||Phi||_0 = det(Phi)^(1/b)`` and ``||Phi||_-1 = b / tr(Phi^-1)`` (eq. 2-7 at
    ``p = 0, -1``) follow from ``Phi = L D L^T`` (:func:`_ldl_norms`), which costs a tenth of
    ``eigvalsh`` on a stack of ``3 x 3`` blocks. That is used for the blocks whose condition
    bound ``kappa = g tr(Phi^-1)`` (``g`` the largest absolute row sum, ``>= lambda_max``) is
    at most :data:`_LDL_CONDITION`, where both ways agree to a few ``1e-15`` (both are
    backward stable, so they differ by about ``kappa`` units of round-off); ``eigvalsh``
    (clipped at 0) decides the other blocks. Weights accurate relative to themselves
    whatever the block's condition, with error bounds, are
    :func:`~graph_opt.core.information.laplacian.accurate_edge_weights`.

    Examples
    --------
    >>> phi = np.array([[[4.0, 0.0], [0.0, 1.0]]])
    >>> float(kiefer_matrix_norms(phi, Criterion.D)[0])
    2.0
    >>> float(kiefer_matrix_norms(phi, Criterion.A)[0])
    1.6
    """
    matrices = np.asarray(matrices, dtype=float)
    if criterion is Criterion.T:
        return np.trace(matrices, axis1=1, axis2=2) / matrices.shape[-1]
    if criterion in (Criterion.D, Criterion.A) and matrices.ndim == 3 and matrices.shape[-1]:
        values, trusted = _ldl_norms(matrices, criterion)
        rest = ~trusted
        if rest.any():
            values[rest] = _eigen_norms(matrices[rest], criterion)
        return values
    return _eigen_norms(matrices, criterion)


#: Largest condition bound ``g tr(Phi^-1)`` of a block whose D and A weights are taken from
#: its ``L D L^T`` (:func:`_ldl_norms`). At most this, the weights are within 5.4e-15 (D) and
#: 1.5e-14 (A) of ``eigvalsh``'s on random blocks of ``b = 3, 6`` (``test/core/test_criteria``);
#: every edge of city10000, M3500 and the synthetic grids and walks is below it.
_LDL_CONDITION = 100.0


def well_conditioned(matrices: FloatArray) -> NDArray[np.bool_]:
    """Which ``(m, b, b)`` blocks have the condition bound ``g tr(Phi^-1)`` of
    :func:`_ldl_norms` at most :data:`_LDL_CONDITION` (positive definite, condition number at
    most 100): their :func:`kiefer_matrix_norms` are accurate to ``4 b eps 100 < 3e-13``
    relative for every criterion (``eigvalsh``'s absolute error is ``eps lambda_max``).

    Examples
    --------
    >>> well_conditioned(np.stack([np.diag([1.0, 50.0]), np.diag([1.0, 1e3])])).tolist()
    [True, False]
    """
    return conditioned_norms(matrices, Criterion.A)[1]


def conditioned_norms(
    matrices: FloatArray, criterion: Criterion
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """:func:`kiefer_matrix_norms` of the :func:`well_conditioned` blocks (0 for the others)
    and which those are, sharing D's and A's ``L D L^T``."""
    matrices = np.asarray(matrices, dtype=float)
    m = matrices.shape[0]
    if m == 0 or matrices.shape[-1] == 0:
        return np.zeros(m), np.zeros(m, dtype=bool)
    values, trusted = _ldl_norms(
        matrices, Criterion.D if criterion is Criterion.D else Criterion.A
    )
    if criterion not in (Criterion.D, Criterion.A):
        values = np.zeros(m)
        values[trusted] = kiefer_matrix_norms(matrices[trusted], criterion)
    return values, trusted


def _ldl_norms(matrices: FloatArray, criterion: Criterion) -> tuple[FloatArray, NDArray[np.bool_]]:
    """D or A norms of ``(m, b, b)`` blocks from ``L D L^T``, and where they are trusted.

    Notes
    -----
    The factorization runs without pivoting on the lower triangles (as ``eigvalsh`` reads
    them), one column at a time across the whole stack (the stack laid out ``(b, b, m)``).
    With pivots ``d_k`` and unit lower ``L``, ``det Phi = prod d_k`` and ``tr(Phi^-1) = sum_k
    ||(L^-1)[k, :]||^2 / d_k``, so ``||Phi||_0 = exp(sum_k log(d_k) / b)`` and
    ``||Phi||_-1 = b / tr(Phi^-1)``. A block is trusted when every pivot is positive and
    finite and ``g tr(Phi^-1) <= _LDL_CONDITION``, where ``g = max_i sum_j |Phi_ij| >=
    lambda_max`` and ``tr(Phi^-1) >= 1 / lambda_min``, so the bound is at least the
    condition number.
    """
    x = np.moveaxis(matrices, 0, -1).copy()
    b = x.shape[0]
    bound = np.abs(x).sum(axis=1).max(axis=0)
    with np.errstate(all='ignore'):
        for k in range(b - 1):
            multipliers = x[k + 1 :, k] / x[k, k]
            x[k + 1 :, k + 1 :] -= multipliers[:, None, :] * x[k + 1 :, k][None, :, :]
            x[k + 1 :, k] = multipliers
        pivots = np.diagonal(x, axis1=0, axis2=1).T
        inverse = np.zeros_like(x)
        for i in range(b):
            inverse[i, i] = 1.0
            for j in range(i):
                inverse[i, :i] -= x[i, j] * inverse[j, :i]
        trace = np.einsum('kcm,kcm,km->m', inverse, inverse, 1.0 / pivots)
        trusted = (
            np.all(pivots > 0.0, axis=0)
            & np.all(np.isfinite(pivots), axis=0)
            & (bound * trace <= _LDL_CONDITION)
        )
        if criterion is Criterion.D:
            values = np.exp(np.log(pivots).sum(axis=0) / b)
        else:
            values = b / trace
    return np.where(trusted, values, 0.0), trusted


def _eigen_norms(matrices: FloatArray, criterion: Criterion) -> FloatArray:
    """``||Phi_j||_p`` from the clipped eigenvalues of each block (``eigvalsh``)."""
    lam = np.maximum(np.linalg.eigvalsh(matrices), 0.0)
    if criterion is Criterion.ETILDE:
        return lam[:, -1]
    if criterion is Criterion.E:
        return lam[:, 0]
    positive = lam[:, 0] > 0.0
    safe = np.where(positive[:, None], lam, 1.0)
    if criterion is Criterion.D:
        value = np.exp(np.log(safe).mean(axis=1))
    else:
        value = 1.0 / np.mean(1.0 / safe, axis=1)
    return np.where(positive, value, 0.0)


def kiefer_norm_errors(matrices: FloatArray, criterion: Criterion) -> FloatArray:
    """Bounds on the relative errors of ``||Phi_j||_p`` found from Cholesky, shape ``(m,)``.

    Notes
    -----
    T and E~ are accurate to ``4 b eps`` (a trace; the largest eigenvalue, whose absolute
    error is ``eps lambda_max``). D, A and E, found from the Cholesky factor ``R`` of
    ``Phi`` (``det``, ``||R^-1||_F``, ``||R^-1||_2``), to ``4 b eps kappa_s`` with ``kappa_s``
    the condition number of the diagonally scaled ``S Phi S`` (``S = diag(Phi)^-1/2``):
    Cholesky's componentwise backward error makes it, not ``Phi``'s own condition, what moves
    them (a block whose axes differ by 1e10 in scale is still resolved to round-off).
    Infinite for a block that is not positive definite.

    Examples
    --------
    >>> phi = np.array([[[1e10, 0.0], [0.0, 1.0]]])
    >>> bool(kiefer_norm_errors(phi, Criterion.E)[0] < 1e-14)
    True
    """
    matrices = np.asarray(matrices, dtype=float)
    b = matrices.shape[-1]
    eps = float(np.finfo(float).eps)
    if criterion in (Criterion.T, Criterion.ETILDE) or matrices.shape[0] == 0:
        return np.full(matrices.shape[0], 4.0 * b * eps)
    diagonal = np.diagonal(matrices, axis1=1, axis2=2)
    positive = np.all(diagonal > 0.0, axis=1)
    scale = 1.0 / np.sqrt(np.where(diagonal > 0.0, diagonal, 1.0))
    scaled = matrices * scale[:, :, None] * scale[:, None, :]
    lam = np.linalg.eigvalsh(scaled)
    definite = positive & (lam[:, 0] > 0.0)
    with np.errstate(divide='ignore', invalid='ignore'):
        kappa = np.where(definite, lam[:, -1] / np.where(definite, lam[:, 0], 1.0), np.inf)
    return np.asarray(4.0 * b * eps * kappa)
