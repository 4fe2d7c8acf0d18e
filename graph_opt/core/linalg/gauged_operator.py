"""The gauge-fixed operator: what every block Laplacian answers, from a few reduced primitives.

A :class:`GaugedOperator` is a symmetric PSD matrix of ``n`` blocks of size ``b`` whose kernel
holds ``1 (x) I_b``; fixing the gauge removes the anchor's block, giving ``M_r``. From solves,
products, the log-determinant and the trace of the inverse of ``M_r`` it gives all five criteria
in either spectrum convention (anchored ``M_r`` or the non-zero eigenvalues of ``M``), the
extreme eigenvalues with certificates (residual bounds, shift-invert for a clustered top) and
the notes that say when a value is not certified. The sparse implementation is
:class:`graph_opt.core.linalg.gauged.BlockLaplacian`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable

import numpy as np

from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion, Spectrum
from graph_opt.core.graph.pose_graph import FloatArray
from graph_opt.core.linalg.eigensolvers import extreme_eigenpair

#: Relative residual bound ``||M_r v - lambda v|| / lambda`` an eigenpair must meet to be
#: certified (the distance to the nearest eigenvalue is at most the residual norm).
CERTIFIED_RESIDUAL = 1e-6


def joined_names(names: list[str]) -> str:
    """Names as a note's head lists them: ``'D'``, ``'D and A'``, ``'D, A and E'``.

    Examples
    --------
    >>> joined_names(['D', 'A', 'E'])
    'D, A and E'
    """
    return ', '.join(names[:-1]) + (' and ' if len(names) > 1 else '') + names[-1]


def unresolved_blocks_note(
    name: str, errors: FloatArray, considered: np.ndarray, what: str
) -> str:
    """A note naming the edge blocks (of those ``considered``) whose error bound ``errors``
    (relative) passes :data:`CERTIFIED_RESIDUAL`, for ``name`` (``'D of L_gamma'``); ``what``
    says what the bound is of. ``''`` when there are none.

    Examples
    --------
    >>> note = unresolved_blocks_note('A of Y', np.array([1e-9, 2e-3]), np.ones(2, bool), 'root')
    >>> note.split(' (')[0]
    'A of Y: 1 edge blocks beyond what double precision resolves'
    >>> note.split('; ')[1]
    'root error bound up to 2.0e-03 relative, certified below 1e-06)'
    >>> unresolved_blocks_note('D', np.array([np.inf]), np.ones(1, bool), 'weight')[-66:]
    'not positive definite to working precision, certified below 1e-06)'
    """
    beyond = np.flatnonzero((errors > CERTIFIED_RESIDUAL) & considered)
    if beyond.size == 0:
        return ''
    worst = float(errors[beyond].max())
    shown = ', '.join(str(int(j)) for j in beyond[:5]) + (', ...' if beyond.size > 5 else '')
    bound = (
        f'up to {worst:.1e} relative'
        if math.isfinite(worst)
        else 'unbounded: a block not positive definite to working precision'
    )
    return (
        f'{name}: {beyond.size} edge blocks beyond what double precision resolves (edges '
        f'{shown}; {what} error bound {bound}, certified below {CERTIFIED_RESIDUAL:.0e})'
    )


def dense_relative_errors(lam: FloatArray) -> FloatArray:
    """Bounds on the relative errors of eigenvalues ``lam`` (ascending) found as squared
    singular values of a square root: ``2 p eps sqrt(lambda_max / lambda)``, ``p = 4 sqrt(N)``
    (the SVD's absolute error ``p eps sigma_max``; infinite for a zero eigenvalue)."""
    eps = float(np.finfo(float).eps)
    factor = 8.0 * math.sqrt(lam.size) * eps
    with np.errstate(divide='ignore'):
        return np.asarray(factor * np.sqrt(lam[-1] / np.maximum(lam, 0.0)))


def singular_value_notes(lam: FloatArray, which: Iterable[Criterion], label: str) -> list[str]:
    """A note naming D, A and E (those in ``which``) of the matrix ``label`` whose value from
    eigenvalues ``lam`` (ascending, squared singular values of a square root, all positive)
    is not known to :data:`CERTIFIED_RESIDUAL` by :func:`dense_relative_errors` (``[]``: all
    are, or ``lam`` is empty).

    Notes
    -----
    To first order D's relative error is the mean of the eigenvalues' (the log-determinant's
    error per eigenvalue), A's their mean weighted by ``1 / lambda`` (``tr M_r^-1``), E's the
    smallest eigenvalue's. A bridge of 1e-13 beside lever arms that raise ``lambda_max`` to
    1e10 leaves A and E known to about 1e-5 only.

    Examples
    --------
    >>> lam = np.array([1e-14, 1.0, 1e10])
    >>> singular_value_notes(lam, ALL_CRITERIA, 'Y')[0].split(':')[0]
    'D, A and E of Y'
    >>> singular_value_notes(np.array([1.0, 2.0]), ALL_CRITERIA, 'Y')
    []
    """
    if lam.size == 0:
        return []
    errors = dense_relative_errors(lam)
    bounds = {
        Criterion.D: float(np.mean(errors)),
        Criterion.A: float(np.sum(errors / lam) / np.sum(1.0 / lam)),
        Criterion.E: float(errors[0]),
    }
    wanted = set(which)
    beyond = [c for c, bound in bounds.items() if c in wanted and not bound <= CERTIFIED_RESIDUAL]
    if not beyond:
        return []
    worst = max(bounds[c] for c in beyond)
    return [
        f'{joined_names([c.value for c in beyond])} of {label}: eigenvalues from the dense '
        f'square root known to {worst:.1e} relative only (its singular values to '
        f'p eps sigma_max; certified below {CERTIFIED_RESIDUAL:.0e})'
    ]


def scaled_norm(vector: FloatArray) -> float:
    """``||vector||``, computed on ``vector / max|vector|`` so that entries near 1e300 (solves
    with tiny information) do not overflow in the squares; ``inf`` when one is not finite.

    Examples
    --------
    >>> scaled_norm(np.array([3e300, 4e300]))
    5e+300
    """
    if vector.size == 0:
        return 0.0
    scale = float(np.max(np.abs(vector)))
    if not math.isfinite(scale):
        return math.inf
    if scale == 0.0:
        return 0.0
    return scale * float(np.linalg.norm(vector / scale))


class GaugedOperator(ABC):
    """A symmetric PSD matrix of ``n`` blocks of size ``b`` whose kernel holds ``1 (x) I_b``.

    Subclasses supply the reduced primitives (solves, products, log-determinant, trace of the
    inverse); the criteria of both spectra (:class:`~graph_opt.core.base.kiefer.Spectrum`) are
    derived here once. With ``K = 1 (x) I_b / sqrt(n)`` an orthonormal basis of the kernel,
    the unreduced pseudo-determinant is ``n^b det(M_r)`` and the pseudo-inverse is ``P X P``
    with ``X`` the zero-padded ``M_r^-1`` and ``P = I - K K^T``.
    """

    node_count: int
    #: The matrix's name in notes (``Y``, ``L_gamma``).
    label: str = 'M'
    #: Eigenvectors found by :meth:`smallest_eigenvalue` / :meth:`largest_eigenvalue`, kept to
    #: warm-start the eigensolvers of matrices derived from this one.
    eigenvectors: dict[tuple[Criterion, Spectrum], FloatArray]

    def notes(self) -> list[str]:
        """Why a result could not be certified accurate (empty: every check passed so far)."""
        found: list[str] = self.__dict__.setdefault('accuracy_notes', [])
        return found

    @property
    @abstractmethod
    def block(self) -> int:
        """Block size ``b``."""

    @property
    @abstractmethod
    def degenerate(self) -> bool:
        """True when ``M_r`` is singular (disconnected graph, rank-deficient information)."""

    @abstractmethod
    def solve(self, rhs: FloatArray) -> FloatArray:
        """``M_r^-1 rhs`` for a vector or a block of columns."""

    @abstractmethod
    def apply_reduced(self, v: FloatArray) -> FloatArray:
        """``M_r v``."""

    @abstractmethod
    def apply_full(self, v: FloatArray) -> FloatArray:
        """``M v`` for the unreduced matrix."""

    @abstractmethod
    def reduced_log_det(self) -> float:
        """``log det M_r`` (only called when not degenerate)."""

    @abstractmethod
    def reduced_trace_of_inverse(self) -> float:
        """``tr(M_r^-1)`` (only called when not degenerate)."""

    @abstractmethod
    def trace(self, spectrum: Spectrum = Spectrum.ANCHORED) -> float:
        """``tr(M_r)`` or ``tr(M)``."""

    def eigenvector_guess(self, which: Criterion, spectrum: Spectrum) -> FloatArray | None:
        """A start vector for the eigensolver of E or E~ (``None``: none known)."""
        return None

    @property
    def size(self) -> int:
        """Number of eigenvalues a criterion averages, ``N = b (n - 1)``."""
        return self.block * max(self.node_count - 1, 0)

    def log_det(self, spectrum: Spectrum = Spectrum.ANCHORED) -> float:
        """Log of the product of the ``N`` eigenvalues (``-inf`` when degenerate)."""
        if self.degenerate:
            return -math.inf
        if spectrum is Spectrum.ANCHORED:
            return self.reduced_log_det()
        return self.reduced_log_det() + self.block * math.log(self.node_count)

    def trace_of_inverse(self, spectrum: Spectrum = Spectrum.ANCHORED) -> float:
        """``tr(M_r^-1)``, or ``tr(M^+) = tr(M_r^-1) - tr(U^T M_r^-1 U) / n``; inf if degenerate.

        ``U`` stacks ``b`` indicator columns (one per tangent coordinate) of the non-anchor
        vertices.
        """
        if self.degenerate:
            return math.inf
        total = self.reduced_trace_of_inverse()
        if spectrum is Spectrum.ANCHORED:
            return total
        u = self._kernel_columns()
        return total - float(np.trace(u.T @ self.solve(u))) / self.node_count

    def _kernel_columns(self) -> FloatArray:
        u = np.zeros((self.size, self.block))
        for c in range(self.block):
            u[c :: self.block, c] = 1.0
        return u

    def smallest_eigenvalue(self, spectrum: Spectrum = Spectrum.ANCHORED) -> float:
        """``lambda_min(M_r)``, or the smallest non-gauge eigenvalue of ``M`` (0 if degenerate)."""
        if self.degenerate:
            return 0.0
        start = self.eigenvector_guess(Criterion.E, spectrum)
        tried: list[str] = []
        if spectrum is Spectrum.ANCHORED:
            value, vector = extreme_eigenpair(self.solve, self.size, start, tried)
            self._add_notes('E', tried)
            self.eigenvectors[Criterion.E, spectrum] = vector
            self._certify_eigenpair('E', value, vector, self.solve)
            return 1.0 / value
        b, n = self.block, self.node_count
        kernel = np.vstack([np.eye(b), self._kernel_columns()]) / math.sqrt(n)

        def pseudo_inverse(v: FloatArray) -> FloatArray:
            v = v - kernel @ (kernel.T @ v)
            x = np.zeros_like(v)
            x[b:] = self.solve(v[b:])
            return x - kernel @ (kernel.T @ x)

        value, vector = extreme_eigenpair(pseudo_inverse, n * b, start, tried)
        self._add_notes('E', tried)
        self.eigenvectors[Criterion.E, spectrum] = vector
        self._certify_eigenpair('E', value, vector, pseudo_inverse)
        return 1.0 / value

    def _add_notes(self, name: str, found: list[str]) -> None:
        """Append ``found`` to the notes, each naming criterion ``name`` and the matrix."""
        self.notes().extend(f'{name} of {self.label}: {note}' for note in found)

    def apply_full_accurately(self, v: FloatArray) -> FloatArray:
        """``M v`` as accurately as the operator can (default :meth:`apply_full`)."""
        return self.apply_full(v)

    def _certify_eigenpair(
        self,
        name: str,
        value: float,
        vector: FloatArray,
        product: Callable[[FloatArray], FloatArray] | None = None,
        record: bool = True,
    ) -> bool:
        """Whether ``||M v - value v|| <= CERTIFIED_RESIDUAL value`` (``v`` normalized).

        ``product`` is ``M_r``'s (default), ``M``'s, or for E the (refined) inverse the
        eigensolver ran on, whose largest eigenvalue is ``1 / E``; a residual ``r`` puts an
        eigenvalue of the operator within ``||r||`` of ``value``. A failure is noted when
        ``record``.
        """
        # Norms scaled (scaled_norm): entries near 1e300 (the inverse of tiny information)
        # have a norm, but their squares overflow.
        norm = scaled_norm(vector)
        if not math.isfinite(norm) or norm == 0.0 or not math.isfinite(value) or value <= 0.0:
            return True
        v = vector / float(np.max(np.abs(vector)))
        v = v / float(np.linalg.norm(v))
        apply = self.apply_reduced if product is None else product
        residual = scaled_norm(apply(v) - value * v)
        if residual > CERTIFIED_RESIDUAL * value:
            if record:
                self.notes().append(
                    f'{name} of {self.label}: eigenpair residual {residual / value:.1e} of the '
                    f'eigenvalue '
                    f'(certified below {CERTIFIED_RESIDUAL:.0e})'
                )
            return False
        return True

    def largest_by_shift_invert(
        self, spectrum: Spectrum, start: FloatArray | None
    ) -> tuple[float, FloatArray] | None:
        """``lambda_max`` by Lanczos on ``(sigma I - M)^-1`` (``None``: not available here)."""
        return None

    def largest_eigenvalue(self, spectrum: Spectrum = Spectrum.ANCHORED) -> float:
        """``lambda_max(M_r)`` or ``lambda_max(M)``."""
        start = self.eigenvector_guess(Criterion.ETILDE, spectrum)
        tried: list[str] = []
        if spectrum is Spectrum.ANCHORED:
            value, vector = extreme_eigenpair(self.apply_reduced, self.size, start, tried)
        else:
            value, vector = extreme_eigenpair(
                self.apply_full, self.node_count * self.block, start, tried
            )
        accurate = None if spectrum is Spectrum.ANCHORED else self.apply_full_accurately
        if not self._certify_eigenpair('Etilde', value, vector, accurate, record=False):
            # A clustered top (a chain's: relative gaps ~ 1 / n^2) defeats plain Lanczos;
            # shifted just above the Gershgorin bound the top becomes well separated.
            found = self.largest_by_shift_invert(spectrum, vector)
            if found is not None and self._certify_eigenpair(
                'Etilde', found[0], found[1], accurate, record=False
            ):
                value, vector = found
                tried = []
        self._add_notes('Etilde', tried)
        self.eigenvectors[Criterion.ETILDE, spectrum] = vector
        self._certify_eigenpair('Etilde', value, vector, accurate)
        return value

    def criterion(self, criterion: Criterion, spectrum: Spectrum = Spectrum.ANCHORED) -> float:
        """One criterion (NaN for a single vertex).

        Notes
        -----
        T = tr / N; D = exp(log det / N); A = N / tr(inverse); E = 1 / lambda_max(inverse)
        and E~ = lambda_max, by Lanczos (paper eq. 3-7).
        """
        n = self.size
        if n <= 0:
            return math.nan
        if criterion is Criterion.T:
            return self.trace(spectrum) / n
        if criterion is Criterion.ETILDE:
            return self.largest_eigenvalue(spectrum)
        if criterion is Criterion.D:
            return math.exp(self.log_det(spectrum) / n)
        if criterion is Criterion.A:
            return n / self.trace_of_inverse(spectrum)
        return self.smallest_eigenvalue(spectrum)

    def criteria(
        self, which: Iterable[Criterion] = ALL_CRITERIA, spectrum: Spectrum = Spectrum.ANCHORED
    ) -> dict[Criterion, float]:
        """Several criteria, sharing one factorization."""
        return {c: self.criterion(c, spectrum) for c in which}
