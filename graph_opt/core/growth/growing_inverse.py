"""The kept inverse of the growth experiment: ``Z = M_r^-1`` of a block Laplacian under growth.

:class:`GrowingInverse` keeps ``Z`` exact while vertices and edges are added: held by the
spanning tree until the first cycle (``O(b^3)`` per vertex), then dense, where a vertex hanging
off one edge extends ``Z`` by one block row in ``O(N b^2)`` and every further edge is a
rank-``b`` Woodbury update in ``O(N^2 b)``. With ``Z`` at hand D (log-determinant by the matrix
determinant lemma) and A (trace of ``Z``) cost nothing per step and E is the largest eigenvalue
of ``Z`` by warm-started power iteration. Its self-checks are in :mod:`growth_checks`; the
state that holds one per criterion is :class:`graph_opt.core.growth.growth.GrowthState`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse.linalg as spla

from graph_opt.core.base.kiefer import Criterion, Spectrum
from graph_opt.core.graph.pose_graph import FloatArray, IntArray
from graph_opt.core.linalg.eigensolvers import extreme_eigenpair

Values = dict[Criterion, float]


#: Power iterations for E before falling back to Lanczos.
_POWER_ITERATIONS = 60
#: Most ARPACK restarts after them (a bounded cost; a note says when they did not suffice).
_ARPACK_MAX_RESTARTS = 100
#: ``det(I + B S) >= 1`` in exact arithmetic; below ``exp(-this)`` ``Z`` has lost accuracy.
_LOST_TOLERANCE = 1e-9
#: Smallest ratio of a vertex's first edge block's extreme eigenvalues for inverting it.
_INVERTIBLE = 1e-13
#: Rows of ``Z`` updated at once by a Woodbury step (bounds the temporary to rows x N).
_UPDATE_ROWS = 1024
#: Relative residual at which power iteration stops; the eigenvalue's error is about
#: residual^2 / relative gap (measured: 1e-13 against the rebuild on MITb).
_POWER_TOLERANCE = 1e-6


def _dominant_eigenpair(
    apply: Callable[[FloatArray], FloatArray], start: FloatArray
) -> tuple[float, FloatArray, bool]:
    """Largest eigenvalue of a symmetric PSD operator, warm-started from ``start``.

    Power iteration, then (if it has not converged) ARPACK with at most
    ``_ARPACK_MAX_RESTARTS`` restarts; the flag says whether either converged.
    """
    size = start.shape[0]
    v = start / np.linalg.norm(start)
    for _ in range(_POWER_ITERATIONS):
        w = apply(v)
        theta = float(v @ w)
        residual = float(np.linalg.norm(w - theta * v))
        norm = float(np.linalg.norm(w))
        if norm == 0.0:
            return 0.0, v, True
        if residual <= _POWER_TOLERANCE * abs(theta):
            return theta, w / norm, True
        v = w / norm
    if size <= 2:
        dense = np.column_stack([apply(c) for c in np.eye(size)])
        lam, vec = np.linalg.eigh(0.5 * (dense + dense.T))
        return float(lam[-1]), vec[:, -1], True
    op = spla.LinearOperator((size, size), matvec=apply, dtype=float)
    try:
        lam, vec = spla.eigsh(op, k=1, which='LA', v0=v, tol=1e-12, maxiter=_ARPACK_MAX_RESTARTS)
    except spla.ArpackNoConvergence as failed:
        if failed.eigenvalues.size:
            return float(failed.eigenvalues[-1]), failed.eigenvectors[:, -1], False
        return theta, v, False
    return float(lam[0]), vec[:, 0], True


@dataclass
class GrowingInverse:
    """``Z = M_r^-1`` of a block Laplacian kept exact while vertices and edges are added.

    Parameters
    ----------
    block
        Block size ``b`` (1 for ``L_gamma``, ``l`` for ``Y``).
    capacity
        Most vertices the graph will have (``Z`` is allocated for them when it is formed).
    dense
        Whether a dense ``Z`` may be formed (``N^2`` floats).

    Notes
    -----
    A new vertex ``p`` joined to ``j`` by a positive definite block ``B`` gives
    ``Z_pp = Z_jj + B^-1`` and ``Z_pa = Z_ja`` (0 when ``j`` is the anchor), and multiplies the
    determinant by ``det B``; a vertex with no positive definite edge makes ``M_r`` singular.
    An edge ``(a, c)`` with block ``B`` between present vertices,
    ``M_r' = M_r + Q B Q^T``, with ``U = Z Q`` and ``S = Q^T Z Q``, gives
    ``Z' = Z - U G U^T`` with ``G = (I + B S)^-1 B`` (Woodbury) and
    ``det M_r' = det M_r det(I + B S)`` (matrix determinant lemma). ``tr Z`` and, for the
    pseudo-inverse of the unreduced matrix, ``tr(M^+) = tr Z - tr(K^T Z K) / n`` (``K`` the
    stacked identities) are read off ``Z`` when asked for.

    **Drift**: ``G`` is symmetric in exact arithmetic
    (``(I + B S)^-1 B = B (I + S B)^-1``), but ``solve(I + B S, B)`` returns it with a
    rounding-level antisymmetric part when ``b > 1``. ``Z - U G U^T`` then is not symmetric,
    and the next update, which reads ``U = Z Q`` from columns of ``Z`` and uses ``U^T`` for its
    rows, is no longer the Woodbury update of the matrix it holds: the antisymmetric part grew
    by orders of magnitude at every loop closure (INTEL under constant information:
    ``max |Z - Z^T|`` 3e-14 at vertex 150, 1e-10 at 200, 7e-5 at 350; ``|Z M_r - I|`` 1e-3 at
    350; by the last vertex A and E of ``Y`` were off by 1e26 and 1e44, while ``L_gamma``
    (``b = 1``, scalar ``G``) stayed exact). Symmetrizing ``G`` keeps ``max |Z - Z^T|`` at
    5e-15 and ``|Z M_r - I|`` at 1e-12 over the whole of INTEL. The ``det(I + B S) >= 1`` test
    did not see the drift (``det`` stays above 1); the probes of :mod:`growth_checks` do.

    **No dense ``Z`` while the graph is a tree**: before the first edge that closes a cycle,
    ``Z = P C P^T`` (``P`` the path matrix of the spanning tree, ``C`` its edges' covariances),
    so the tree itself is kept (each vertex's parent and ``B^-1``, and the diagonal blocks
    ``Z_pp`` for the trace); :meth:`apply` is two sweeps over it, and the dense ``Z`` is formed
    (:meth:`materialize`, replaying the rows above) only when a Woodbury update, a rebuild or
    the power iteration on ``Z`` needs it. A chain's whole growth needs none.

    ``lost`` turns true when an update cannot be made (singular ``M_r``), shows lost accuracy
    (``det(I + B S) < 1``, impossible in exact arithmetic) or needs a dense ``Z`` that may not
    be formed (:attr:`dense` false); callers then rebuild.
    """

    block: int
    capacity: int
    dense: bool = True
    nodes: int = 1
    log_det: float = 0.0
    lost: bool = False
    #: Whether a Woodbury update (or a rebuild) changed ``Z`` since its last probe.
    unprobed: bool = True
    #: The last probe's backward error (:mod:`growth_checks`).
    probe: float = 0.0
    #: How far ``log_det`` may be from ``log det M_r``: as the last log-determinant check left
    #: it (:class:`~graph_opt.core.growth.growth_checks.LogDetCheck`; 0 before the first check)
    #: plus each later edge update's rounding (:meth:`add_edge`).
    log_det_uncertainty: float = 0.0
    z: FloatArray = field(init=False, repr=False)
    #: ``Z`` is held implicitly by its spanning tree (no Woodbury update or rebuild yet).
    tree: bool = field(init=False, default=True)
    _parent: IntArray = field(init=False, repr=False)
    _cov: FloatArray = field(init=False, repr=False)
    _diagonal: FloatArray = field(init=False, repr=False)
    _eigenvector: FloatArray | None = field(init=False, default=None, repr=False)
    _pseudo_eigenvector: FloatArray | None = field(init=False, default=None, repr=False)

    def __post_init__(self) -> None:
        b = self.block
        self.z = np.zeros((0, 0))
        self._parent = np.zeros(self.capacity, dtype=np.int64)
        self._cov = np.zeros((self.capacity, b, b))
        self._diagonal = np.zeros((self.capacity, b, b))

    def materialize(self) -> bool:
        """Form the dense ``Z`` from the tree (``O(N^2)``, once); ``False`` if it may not be.

        Needed by the first Woodbury update, a rebuild and the power iteration on ``Z``. An
        inverse that may not be dense (:attr:`dense` false: too large) is lost instead, and
        its criteria come from the rebuilt sparse matrix from then on.
        """
        if self.lost:
            return False
        if not self.tree:
            return True
        if not self.dense:
            self.lost = True
            return False
        self._allocate()
        nodes, self.nodes = self.nodes, 1
        for vertex in range(1, nodes):
            self._extend_rows(int(self._parent[vertex]), self._cov[vertex])
            self.nodes += 1
        return True

    def _allocate(self) -> None:
        """The dense ``Z`` for :attr:`capacity` vertices, zero; the tree is given up."""
        size = max(self.capacity - 1, 0) * self.block
        self.z = np.zeros((size, size))
        self.tree = False

    def _extend_rows(self, j: int, cov: FloatArray) -> None:
        """The next vertex's rows and columns of the dense ``Z``, joined to ``j`` by ``cov^-1``."""
        n_old = self.size
        p = self._rows(self.nodes)
        z = self.z
        if j == 0:
            z[p, :n_old] = 0.0
            z[:n_old, p] = 0.0
            z[p, p] = cov
        else:
            rj = self._rows(j)
            z[p, :n_old] = z[rj, :n_old]
            z[:n_old, p] = z[:n_old, rj]
            z[p, p] = z[rj, rj] + cov

    @property
    def size(self) -> int:
        """``N = b (n - 1)``: the current size of ``Z``."""
        return (self.nodes - 1) * self.block

    def _rows(self, vertex: int) -> slice:
        return slice((vertex - 1) * self.block, vertex * self.block)

    def add_vertex(self, neighbours: IntArray, blocks: FloatArray) -> None:
        """Add the next vertex and its edges to present vertices ``neighbours``."""
        if self.lost:
            self.nodes += 1
            return
        smallest: FloatArray
        largest: FloatArray
        if not len(neighbours):
            smallest = largest = np.zeros(0)
        elif self.block == 1:
            smallest = largest = blocks[:, 0, 0]
        else:
            spectra = np.asarray(np.linalg.eigvalsh(blocks), dtype=float)
            smallest, largest = spectra[:, 0], spectra[:, -1]
        # A block joins the vertex only when it is safely invertible (condition below
        # 1 / _INVERTIBLE, the factorizations' singular-pivot level); else the next one does,
        # and with none the growth goes on from the rebuilt sparse matrix.
        order = [
            int(i)
            for i in np.argsort(-smallest, kind='stable')
            if smallest[i] > _INVERTIBLE * largest[i] and smallest[i] > 0.0
        ]
        if not order:
            self.nodes += 1
            self.lost = True
            return
        first = order[0]
        j = int(neighbours[first])
        cov = np.linalg.inv(blocks[first])
        cov = 0.5 * (cov + cov.T)
        k = self.nodes
        self._parent[k] = j
        self._cov[k] = cov
        self._diagonal[k] = cov if j == 0 else self._diagonal[j] + cov
        if not self.tree:
            self._extend_rows(j, cov)
        self.nodes += 1
        self.log_det += float(np.linalg.slogdet(blocks[first])[1])
        for index in range(len(neighbours)):
            if index != first:
                self.add_edge(int(neighbours[index]), self.nodes - 1, blocks[index])

    def _edge_columns(self, a: int, c: int) -> FloatArray:
        n = self.size
        u = np.zeros((n, self.block))
        if a:
            u += self.z[:n, self._rows(a)]
        if c:
            u -= self.z[:n, self._rows(c)]
        return u

    def add_edge(self, a: int, c: int, block: FloatArray) -> None:
        """Add an edge with PSD ``block`` between present vertices ``a`` and ``c``."""
        if not self.materialize():
            return
        b = self.block
        n = self.size
        u = self._edge_columns(a, c)
        s = np.zeros((b, b))
        if a:
            s += u[self._rows(a)]
        if c:
            s -= u[self._rows(c)]
        core = np.eye(b) + block @ s
        sign, logdet = np.linalg.slogdet(core)
        if sign <= 0 or logdet < -_LOST_TOLERANCE:
            self.lost = True
            return
        gain = np.linalg.solve(core, block)
        # Symmetric in exact arithmetic; its rounding asymmetry made Z drift (class Notes).
        gain = 0.5 * (gain + gain.T)
        self.log_det += float(logdet)
        self.log_det_uncertainty += self._update_rounding(a, c, s, gain)
        self.unprobed = True
        ug = u @ gain
        for lo in range(0, n, _UPDATE_ROWS):
            hi = min(n, lo + _UPDATE_ROWS)
            self.z[lo:hi, :n] -= ug[lo:hi] @ u.T

    def _update_rounding(self, a: int, c: int, s: FloatArray, gain: FloatArray) -> float:
        """First-order bound on the rounding of one update's ``log det(I + Phi S)``.

        ``S = Z_aa - Z_ac - Z_ca + Z_cc`` is formed from entries accurate to about ``eps``
        relative to themselves; where they are far larger than ``S`` (an edge within a piece
        that hangs off the anchor by a weak bridge: the bridge's covariance is common to
        both ends and cancels) ``S`` loses ``log10(kappa)`` digits, ``kappa`` the entries'
        size over ``S``'s, and the log-determinant moves by ``tr((I + Phi S)^-1 Phi dS)``,
        at most ``b ||gain|| ||dS||`` with ``gain = (I + Phi S)^-1 Phi``.
        """
        rows = [self._rows(v) for v in (a, c) if v]
        size = max((float(np.abs(self.z[r][:, q]).max()) for r in rows for q in rows), default=0.0)
        error = 4.0 * np.finfo(float).eps * size * self.block
        return self.block * float(np.linalg.norm(gain, 2)) * error

    def reset(self, inverse: FloatArray, log_det: float, uncertainty: float = 0.0) -> None:
        """Replace ``Z`` and the log-determinant by freshly computed ones (a rebuild)."""
        n = self.size
        if self.tree:
            self._allocate()
        self.z[:n, :n] = 0.5 * (inverse + inverse.T)
        self.log_det = log_det
        self.log_det_uncertainty = uncertainty
        self.unprobed = True
        self._eigenvector = self._pseudo_eigenvector = None

    def apply(self, v: FloatArray) -> FloatArray:
        """``Z v`` (``v`` of ``N`` rows, one or more columns).

        On the tree, ``Z = P C P^T`` with ``P`` the vertex-by-edge path matrix (``I`` where
        the tree edge lies on the path from the anchor to the vertex) and ``C`` the edges'
        covariances ``B^-1``: ``P^T v`` sums ``v`` over each edge's subtree, ``P`` sums the
        result along each vertex's path (two sweeps, no dense ``Z``).
        """
        n = self.size
        if not self.tree:
            return np.asarray(self.z[:n, :n] @ v)
        if n == 0:
            return np.zeros_like(v)
        nodes, b = self.nodes, self.block
        parent = self._parent
        sums = np.zeros((nodes, b, v.size // n))
        sums[1:] = v.reshape(nodes - 1, b, -1)
        for vertex in range(nodes - 1, 0, -1):
            sums[parent[vertex]] += sums[vertex]
        edge = self._cov[1:nodes] @ sums[1:]
        paths = np.zeros_like(sums)
        for vertex in range(1, nodes):
            paths[vertex] = paths[parent[vertex]] + edge[vertex - 1]
        return paths[1:].reshape(v.shape)

    def trace(self) -> float:
        """``tr Z``."""
        n = self.size
        if self.tree:
            return float(np.trace(self._diagonal[1 : self.nodes], axis1=1, axis2=2).sum())
        return float(np.trace(self.z[:n, :n]))

    def smallest_eigenpair(
        self,
        spectrum: Spectrum,
        notes: list[str],
        solve: Callable[[FloatArray], FloatArray] | None = None,
    ) -> tuple[float, FloatArray]:
        """``lambda_min(M_r)`` (or the smallest non-gauge eigenvalue of ``M``) and its vector.

        Power iteration (then ARPACK) on ``Z``, warm-started from the last step's vector.
        With ``solve``, another ``v -> M_r^-1 v`` (the banded factorization of
        :class:`~graph_opt.core.growth.growth_band.GrowthBand`), Lanczos on it instead
        (:func:`~graph_opt.core.linalg.eigensolvers.extreme_eigenpair`: a solve costs more than a
        product with ``Z`` of that size, and Lanczos needs fewer). The vector has
        ``N`` entries (anchored) or ``N + b`` (non-zero spectrum: the unreduced ``M``).

        Notes
        -----
        A residual puts ``mu`` near *an* eigenvalue of ``Z``, not the largest: a warm start
        that is an eigenvector of the grown matrix stays one (a cluster hung on a weaker
        bridge since the last step leaves the old weakest mode exact and adds a weaker one:
        E of ``Y`` 20 % off). ``mu`` is the largest when ``2 mu^2 > ||Z||_F^2 = sum mu_i^2``
        (no other eigenvalue of the PSD ``Z`` can then pass it; the pseudo-inverse's are
        bounded by the same sum), an ``O(N^2)`` pass (after the ``O(N)`` sufficient test
        ``2 mu > tr Z``). When that does not
        hold, Lanczos runs from the warm start mixed with a fixed pseudo-random vector
        (:func:`~graph_opt.core.linalg.eigensolvers.extreme_eigenpair`), which has a part along
        every eigenvector, and the larger ``mu`` is kept.
        """
        n = self.size
        if solve is None and not self.materialize():
            raise ValueError('no dense Z for power iteration: the inverse is lost')
        z = self.z[:n, :n]
        inverse = solve if solve is not None else (lambda v: z @ v)

        def top(
            apply: Callable[[FloatArray], FloatArray], start: FloatArray
        ) -> tuple[float, FloatArray, bool]:
            if solve is None:
                return _dominant_eigenpair(apply, start)
            tried: list[str] = []
            value, vector = extreme_eigenpair(apply, start.shape[0], start, tried)
            return value, vector, not tried

        def largest(
            apply: Callable[[FloatArray], FloatArray], start: FloatArray
        ) -> tuple[float, FloatArray, bool]:
            found = top(apply, start)
            if solve is not None or 2.0 * found[0] > self.trace():
                return found  # mu holds more than half of tr Z: the largest (cheaper test)
            if 2.0 * found[0] ** 2 > float(np.einsum('ij,ij->', z, z)):  # no copy of the view
                return found
            # Lanczos from the warm start mixed with 10 % of a fixed pseudo-random vector.
            tried: list[str] = []
            value, vector = extreme_eigenpair(apply, start.shape[0], start, tried)
            return (value, vector, not tried) if value > found[0] else found

        if spectrum is Spectrum.ANCHORED:
            start = self._extend(self._eigenvector, n)
            lam, vector, converged = largest(inverse, start)
            self._eigenvector = vector
        else:
            b, nodes = self.block, self.nodes
            full = nodes * b

            def project(v: FloatArray) -> FloatArray:
                mean = v.reshape(nodes, b).mean(axis=0)
                return v - np.tile(mean, nodes)

            def pseudo_inverse(v: FloatArray) -> FloatArray:
                v = project(v)
                x = np.zeros(full)
                x[b:] = inverse(v[b:])
                return project(x)

            start = project(self._extend(self._pseudo_eigenvector, full))
            if np.linalg.norm(start) == 0.0:
                start = project(np.linspace(1.0, 2.0, full))
            lam, vector, converged = largest(pseudo_inverse, start)
            self._pseudo_eigenvector = vector
        if not converged:
            notes.append(
                f'E: the eigensolver on the kept inverse did not converge in '
                f'{_POWER_ITERATIONS} power steps and {_ARPACK_MAX_RESTARTS} ARPACK restarts'
            )
        return 1.0 / lam, vector

    @staticmethod
    def _extend(vector: FloatArray | None, size: int) -> FloatArray:
        out = np.linspace(1.0, 2.0, size)
        if vector is not None:
            count = min(size, vector.shape[0])
            out[:count] = vector[:count]
            # new entries at the old vector's root-mean-square, not its last entry: a cluster
            # hung by a weak bridge on another branch makes the grown Z's top eigenvector live
            # where the old one is ~0, and power iteration keeps a start with no part there
            out[count:] = float(np.sqrt(np.mean(vector[:count] ** 2))) if count else 1.0
        return out

    def criterion(self, criterion: Criterion, spectrum: Spectrum, notes: list[str]) -> float:
        """D, A or E of the current matrix (T and E~ come from :class:`GrowthState`)."""
        n = self.size
        if n == 0:
            return math.nan
        if criterion is Criterion.E:
            return self.smallest_eigenpair(spectrum, notes)[0]
        if criterion is Criterion.D:
            extra = self.block * math.log(self.nodes) if spectrum is Spectrum.NONZERO else 0.0
            return math.exp((self.log_det + extra) / n)
        if criterion is Criterion.A:
            trace = self.trace()
            if spectrum is Spectrum.NONZERO:
                # tr(K^T Z K) = sum_d s_d^T Z s_d, s_d selecting component d of every vertex:
                # one BLAS pass over Z (a strided 4-D sum of it took 38 s of INTEL's 94 s).
                b = self.block
                select = np.zeros((n, b))
                select[np.arange(n), np.arange(n) % b] = 1.0
                trace -= float(np.sum(select * self.apply(select))) / self.nodes
            return n / trace
        raise ValueError(f'{criterion.value} is not kept by GrowingInverse')
