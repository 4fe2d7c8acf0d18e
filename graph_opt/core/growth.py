"""The paper's growth experiment: criteria of ``Y`` and ``L_gamma`` as a pose graph is built.

Step ``k`` adds vertex ``k`` (in id order) and its edges to vertices ``< k``; at every ``K``-th
step all five criteria are computed on the FIM and on the weighted Laplacians (paper Sec. V).

Instead of refactoring at each step, :class:`GrowingInverse` keeps ``Z = M_r^-1`` of a block
Laplacian exact under growth: a vertex hanging off one edge extends ``Z`` by one block row in
``O(N b^2)``, and every further edge is a rank-``b`` Woodbury update in ``O(N^2 b)``. With
``Z`` at hand D (log-determinant by the matrix determinant lemma) and A (trace of ``Z``) cost
nothing per step, E is the largest eigenvalue of ``Z`` by warm-started power iteration, T is
a running sum, and E~ is Lanczos on the sparse matrix.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from graph_opt.core.criteria import ALL_CRITERIA, Criterion, Spectrum, kiefer_matrix_norms
from graph_opt.core.errors import GraphError
from graph_opt.core.fim import Frame, edge_information
from graph_opt.core.gauged import BlockLaplacian, extreme_eigenpair
from graph_opt.core.graph_structure import is_connected
from graph_opt.core.growth_checks import (
    FIRST_LOG_DET_CHECK,
    PROBE_TOLERANCE,
    StepAccuracy,
    log_det_agrees,
    norm_bound,
    probe_backward_error,
)
from graph_opt.core.pose_graph import FloatArray, IntArray, PoseGraph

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
#: Largest ``Z`` kept dense (``N = l (n - 1)`` rows of the FIM: 800 MB), and the most
#: Woodbury work (``loop-closing edges x N^2 l`` multiply-adds) worth paying over the growth;
#: beyond either, criteria are computed from the sparse matrix rebuilt at each evaluated step
#: instead (the path a lost ``Z`` takes), which ``--every K`` makes affordable. The choice is
#: made once, on the FIM's sizes, for both sides (:func:`dense_growth`).
MAX_DENSE_SIZE = 10_000
MAX_WOODBURY_WORK = 1e12
#: A change of a criterion below this fraction of its value counts as no change (sign 0)
#: in :meth:`ExperimentResult.trend_agreement`.
TREND_TOLERANCE = 1e-9
#: Vertices further apart than this in growth order are joined by a loop-closing edge.
LOOP_GAP = 10


class Weighting(enum.Enum):
    """Edge weights of ``L_gamma`` in the growth experiment.

    ``P``: ``gamma_j = ||Phi_j||_p`` for the criterion of exponent ``p`` (eq. 41, the
    approximation). ``INF``: ``gamma_j = ||Phi_j||_inf = lambda_max(Phi_j)`` for every
    criterion, which bounds ``Y`` from above, ``X(Y) <= X(L_gamma)`` for every ``p`` (eq. 40,
    Loewner order as eq. 31-32).
    """

    P = 'p'
    INF = 'inf'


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
        Most vertices the graph will have (``Z`` is preallocated).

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

    **The drift this class once had** (issue 15): ``G`` is symmetric in exact arithmetic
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

    ``lost`` turns true when an update cannot be made (singular ``M_r``) or shows lost accuracy
    (``det(I + B S) < 1``, impossible in exact arithmetic); callers then rebuild.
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
    z: FloatArray = field(init=False, repr=False)
    _eigenvector: FloatArray | None = field(init=False, default=None, repr=False)
    _pseudo_eigenvector: FloatArray | None = field(init=False, default=None, repr=False)

    def __post_init__(self) -> None:
        size = max(self.capacity - 1, 0) * self.block if self.dense else 0
        self.z = np.zeros((size, size))
        # Without a dense Z every criterion comes from the rebuilt sparse matrix.
        self.lost = self.lost or not self.dense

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
        n_old = self.size
        p = self._rows(self.nodes)
        z = self.z
        cov = np.linalg.inv(blocks[first])
        cov = 0.5 * (cov + cov.T)
        if j == 0:
            z[p, :n_old] = 0.0
            z[:n_old, p] = 0.0
            z[p, p] = cov
        else:
            rj = self._rows(j)
            z[p, :n_old] = z[rj, :n_old]
            z[:n_old, p] = z[:n_old, rj]
            z[p, p] = z[rj, rj] + cov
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
        if self.lost:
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
        self.unprobed = True
        ug = u @ gain
        for lo in range(0, n, _UPDATE_ROWS):
            hi = min(n, lo + _UPDATE_ROWS)
            self.z[lo:hi, :n] -= ug[lo:hi] @ u.T

    def reset(self, inverse: FloatArray, log_det: float) -> None:
        """Replace ``Z`` and the log-determinant by freshly computed ones (a rebuild)."""
        n = self.size
        self.z[:n, :n] = 0.5 * (inverse + inverse.T)
        self.log_det = log_det
        self.unprobed = True
        self._eigenvector = self._pseudo_eigenvector = None

    def apply(self, v: FloatArray) -> FloatArray:
        """``Z v``."""
        n = self.size
        return np.asarray(self.z[:n, :n] @ v)

    def smallest_eigenvalue(self, spectrum: Spectrum, notes: list[str]) -> float:
        """``lambda_min(M_r)`` or the smallest non-gauge eigenvalue of ``M``."""
        n = self.size
        z = self.z[:n, :n]
        if spectrum is Spectrum.ANCHORED:
            start = self._extend(self._eigenvector, n)
            lam, self._eigenvector, converged = _dominant_eigenpair(lambda v: z @ v, start)
        else:
            b, nodes = self.block, self.nodes
            full = nodes * b

            def project(v: FloatArray) -> FloatArray:
                mean = v.reshape(nodes, b).mean(axis=0)
                return v - np.tile(mean, nodes)

            def pseudo_inverse(v: FloatArray) -> FloatArray:
                v = project(v)
                x = np.zeros(full)
                x[b:] = z @ v[b:]
                return project(x)

            start = project(self._extend(self._pseudo_eigenvector, full))
            if np.linalg.norm(start) == 0.0:
                start = project(np.linspace(1.0, 2.0, full))
            lam, self._pseudo_eigenvector, converged = _dominant_eigenpair(pseudo_inverse, start)
        if not converged:
            notes.append(
                f'E: the eigensolver on the kept inverse did not converge in '
                f'{_POWER_ITERATIONS} power steps and {_ARPACK_MAX_RESTARTS} ARPACK restarts'
            )
        return 1.0 / lam

    @staticmethod
    def _extend(vector: FloatArray | None, size: int) -> FloatArray:
        out = np.linspace(1.0, 2.0, size)
        if vector is not None:
            count = min(size, vector.shape[0])
            out[:count] = vector[:count]
            out[count:] = vector[count - 1] if count else 1.0
        return out

    def criterion(self, criterion: Criterion, spectrum: Spectrum, notes: list[str]) -> float:
        """D, A or E of the current matrix (T and E~ come from :class:`GrowthState`)."""
        n = self.size
        if n == 0:
            return math.nan
        if criterion is Criterion.E:
            return self.smallest_eigenvalue(spectrum, notes)
        if criterion is Criterion.D:
            extra = self.block * math.log(self.nodes) if spectrum is Spectrum.NONZERO else 0.0
            return math.exp((self.log_det + extra) / n)
        if criterion is Criterion.A:
            z = self.z[:n, :n]
            trace = float(np.trace(z))
            if spectrum is Spectrum.NONZERO:
                k, b = self.nodes - 1, self.block
                kernel = z.reshape(k, b, k, b).sum(axis=(0, 2))
                trace -= float(np.trace(kernel)) / self.nodes
            return n / trace
        raise ValueError(f'{criterion.value} is not kept by GrowingInverse')


@dataclass
class GrowthState:
    """One block Laplacian under growth: all five criteria at any step, self-checked.

    Holds a :class:`GrowingInverse` per criterion that needs one (the FIM shares one; each
    Laplacian weighting has its own) and running traces; E~ is Lanczos on products formed
    from the edges added so far. ``Z`` is kept dense only while it is affordable (at most
    :data:`MAX_DENSE_SIZE` rows and :data:`MAX_WOODBURY_WORK` of Woodbury work over the
    growth); otherwise D, A and E come from the sparse matrix rebuilt at each evaluated step.
    Every evaluation first runs the checks of :mod:`growth_checks` on each kept inverse
    (their time is kept in :attr:`check_seconds`); :attr:`accuracy` says what the last
    evaluation found.
    """

    node_count: int
    edges: IntArray
    blocks: dict[Criterion, FloatArray]
    spectrum: Spectrum
    #: Keep ``Z`` dense (``None``: decide by :func:`dense_growth` on this matrix's block).
    dense: bool | None = None
    inverses: dict[Criterion, GrowingInverse] = field(init=False)
    nodes: int = field(init=False, default=1)
    check_seconds: float = field(init=False, default=0.0)
    accuracy: StepAccuracy = field(init=False, default_factory=StepAccuracy)
    _edge_end: IntArray = field(init=False, repr=False)
    _incidence: sp.csr_matrix = field(init=False, repr=False)
    _incidence_t: sp.csr_matrix = field(init=False, repr=False)
    _trace: dict[Criterion, float] = field(init=False, repr=False)
    _top: dict[Criterion, FloatArray] = field(default_factory=dict, init=False, repr=False)
    _norms: dict[int, FloatArray] = field(default_factory=dict, init=False, repr=False)
    _next_log_det_check: int = field(init=False, default=FIRST_LOG_DET_CHECK, repr=False)

    def __post_init__(self) -> None:
        self._edge_end = np.searchsorted(
            self.edges.max(axis=1), np.arange(self.node_count), 'right'
        )
        shared: dict[int, GrowingInverse] = {}
        self.inverses = {}
        b = self.block
        dense = self.dense
        if dense is None:
            dense = dense_growth(self.node_count, self.edges.shape[0], b)
        for c in (Criterion.D, Criterion.A, Criterion.E):
            key = id(self.blocks[c])
            if key not in shared:
                shared[key] = GrowingInverse(b, self.node_count, dense)
            self.inverses[c] = shared[key]
        self._trace = dict.fromkeys((Criterion.T, Criterion.ETILDE), 0.0)
        m = self.edges.shape[0]
        idx = np.arange(b)
        cols = np.stack([self.edges[:, 0, None] * b + idx, self.edges[:, 1, None] * b + idx], -1)
        self._incidence = sp.csr_matrix(
            (np.tile([1.0, -1.0], m * b), (np.repeat(np.arange(m * b), 2), cols.reshape(-1))),
            shape=(m * b, self.node_count * b),
        )
        self._incidence_t = sp.csr_matrix(self._incidence.T)

    @property
    def block(self) -> int:
        """Block size ``b``."""
        return int(self.blocks[Criterion.T].shape[-1])

    @property
    def edge_count(self) -> int:
        """Edges among the vertices grown so far."""
        return int(self._edge_end[self.nodes - 1])

    def _distinct(self) -> list[tuple[Criterion, GrowingInverse]]:
        """Each kept inverse once, with the first criterion that uses it."""
        seen: dict[int, tuple[Criterion, GrowingInverse]] = {}
        for c, inverse in self.inverses.items():
            seen.setdefault(id(inverse), (c, inverse))
        return list(seen.values())

    def grow(self) -> None:
        """Add the next vertex and its edges to earlier vertices."""
        k = self.nodes
        lo, hi = self._edge_end[k - 1], self._edge_end[k]
        pair = self.edges[lo:hi]
        neighbours = np.where(pair[:, 0] == k, pair[:, 1], pair[:, 0])
        for c, inverse in self._distinct():
            inverse.add_vertex(neighbours, self.blocks[c][lo:hi])
        touches_anchor = (pair == 0).any(axis=1)
        ends = np.where(touches_anchor, 1.0, 2.0)
        if self.spectrum is Spectrum.NONZERO:
            ends = np.full_like(ends, 2.0)
        self._trace[Criterion.T] += float(
            (ends * np.trace(self.blocks[Criterion.T][lo:hi], axis1=1, axis2=2)).sum()
        )
        self.nodes += 1

    def _product(
        self, criterion: Criterion, spectrum: Spectrum | None = None
    ) -> Callable[[FloatArray], FloatArray]:
        """``v -> M v`` of the current matrix (``M_r``: the anchor's block dropped)."""
        b = self.block
        rows = self._edge_end[self.nodes - 1] * b
        anchored = (spectrum or self.spectrum) is Spectrum.ANCHORED
        first = b if anchored else 0
        stop = self.nodes * b
        blocks = self.blocks[criterion]
        incidence, transposed = self._incidence, self._incidence_t

        def apply(v: FloatArray) -> FloatArray:
            # Products with the whole graph's incidence, the later edges and vertices masked:
            # cheaper at this size than slicing sparse matrices at every step.
            full = np.zeros(incidence.shape[1])
            full[first:stop] = v
            d = incidence @ full
            d[rows:] = 0.0
            if b == 1:
                w = blocks[:, 0, 0] * d
            else:
                w = (blocks @ d.reshape(-1, b, 1)).reshape(-1)
            return np.asarray(transposed @ w)[first:stop]

        return apply

    def _rebuilt(self, criterion: Criterion) -> BlockLaplacian:
        """The matrix so far built from scratch: the reference path, used once ``Z`` is lost."""
        m = self.edge_count
        blocks = self.blocks[criterion][:m]
        informative = np.linalg.eigvalsh(blocks)[:, -1] > 0.0
        edges = self.edges[:m]
        return BlockLaplacian(
            self.nodes, edges, blocks, is_connected(self.nodes, edges[informative])
        )

    def _norm_bound(self, criterion: Criterion) -> float:
        blocks = self.blocks[criterion]
        key = id(blocks)
        if key not in self._norms:
            self._norms[key] = np.abs(np.linalg.eigvalsh(blocks)).max(axis=1)
        m = self.edge_count
        return norm_bound(self.nodes, self.edges[:m], self._norms[key][:m])

    def _probe(self, criterion: Criterion, inverse: GrowingInverse) -> float:
        inverse.probe = probe_backward_error(
            inverse.apply,
            self._product(criterion, Spectrum.ANCHORED),
            inverse.size,
            self._norm_bound(criterion),
            seed=self.nodes,
        )
        inverse.unprobed = False
        return inverse.probe

    def _rebuild(self, criterion: Criterion, inverse: GrowingInverse, why: str) -> None:
        """Refill ``Z`` from a fresh factorization; the sparse path if that fails its probe."""
        fresh = self._rebuilt(criterion)
        label = f'{criterion.value} inverse' if self.block == 1 else 'inverse'
        if fresh.degenerate:
            inverse.lost = True
            self.accuracy.rebuilt.append(f'{label}: {why}; singular, sparse path from here')
            return
        inverse.reset(fresh.solve(np.eye(inverse.size)), fresh.reduced_log_det())
        error = self._probe(criterion, inverse)
        if error > PROBE_TOLERANCE:
            inverse.lost = True
            self.accuracy.rebuilt.append(
                f'{label}: {why}; the rebuilt inverse fails its probe too ({error:.1e}), '
                'sparse path from here'
            )
            return
        self.accuracy.rebuilt.append(f'{label}: {why}; rebuilt from a fresh factorization')

    def check(self, final: bool = False) -> None:
        """Probe the kept inverses, and at doubling vertex counts (and ``final``) the log-dets.

        An inverse is probed when a Woodbury update or a rebuild changed it since its last
        probe (and at the first evaluation and ``final``): a vertex joined by one edge
        extends ``Z`` by copies of a block row plus ``B^-1``, exact to rounding, which leaves
        the backward error of the last probe as it was. A failed check rebuilds (see
        :mod:`growth_checks`); the outcome goes to :attr:`accuracy`.
        """
        start = time.perf_counter()
        log_det_step = final or self.nodes >= self._next_log_det_check
        if log_det_step:
            while self._next_log_det_check <= self.nodes:
                self._next_log_det_check *= 2
        for c, inverse in self._distinct():
            if inverse.lost or inverse.size == 0:
                continue
            error = self._probe(c, inverse) if inverse.unprobed or final else inverse.probe
            self.accuracy.probe = max(self.accuracy.probe, error)
            if error > PROBE_TOLERANCE:
                self._rebuild(c, inverse, f'probe backward error {error:.1e} at n={self.nodes}')
                continue
            if log_det_step:
                fresh = self._rebuilt(c)
                factored = -math.inf if fresh.degenerate else fresh.reduced_log_det()
                if not log_det_agrees(inverse.log_det, factored, inverse.size):
                    why = (
                        f'kept log det {inverse.log_det:.12g} against {factored:.12g} '
                        f'factored at n={self.nodes}'
                    )
                    self._rebuild(c, inverse, why)
        self.check_seconds += time.perf_counter() - start

    def criteria(
        self, which: tuple[Criterion, ...] = ALL_CRITERIA, final: bool = False
    ) -> Values:
        """The criteria of the graph grown so far, after :meth:`check` (``final``: last step)."""
        self.accuracy = StepAccuracy()
        self.check(final)
        b = self.block
        size = b * (self.nodes - 1)
        out: Values = {}
        rebuilt: dict[int, BlockLaplacian] = {}
        notes = self.accuracy.notes
        for c in which:
            inverse = self.inverses.get(c)
            if size == 0:
                out[c] = math.nan
            elif inverse is not None and inverse.lost:
                if id(inverse) not in rebuilt:
                    rebuilt[id(inverse)] = self._rebuilt(c)
                out[c] = rebuilt[id(inverse)].criterion(c, self.spectrum)
            elif inverse is not None:
                out[c] = inverse.criterion(c, self.spectrum, notes)
            elif c is Criterion.T:
                out[c] = self._trace[Criterion.T] / size
            else:
                full = size if self.spectrum is Spectrum.ANCHORED else size + b
                start = GrowingInverse._extend(self._top.get(c), full)
                out[c], self._top[c] = extreme_eigenpair(self._product(c), full, start, notes)
        for matrix in rebuilt.values():
            notes.extend(matrix.notes())
        self.accuracy.notes[:] = list(dict.fromkeys(notes))
        return out


def dense_growth(node_count: int, edge_count: int, block: int) -> bool:
    """Whether a growth keeps dense inverses (:data:`MAX_DENSE_SIZE`, :data:`MAX_WOODBURY_WORK`).

    ``N = block (n - 1)``; every edge beyond a spanning tree is a Woodbury update of about
    ``N^2 block`` multiply-adds.
    """
    size = block * max(node_count - 1, 0)
    extra_edges = max(edge_count - (node_count - 1), 0)
    return size <= MAX_DENSE_SIZE and extra_edges * float(size) ** 2 * block <= MAX_WOODBURY_WORK


def fim_growth(
    graph: PoseGraph, frame: Frame, spectrum: Spectrum, dense: bool | None = None
) -> GrowthState:
    """Growth of the FIM ``Y``: one inverse shared by D, A and E."""
    phi = edge_information(graph, frame)
    return GrowthState(
        graph.node_count, graph.edges, dict.fromkeys(ALL_CRITERIA, phi), spectrum, dense
    )


def laplacian_growth(
    graph: PoseGraph,
    frame: Frame,
    spectrum: Spectrum,
    weighting: Weighting = Weighting.P,
    dense: bool | None = None,
) -> GrowthState:
    """Growth of ``L_gamma``: ``gamma_j = ||Phi_j||_p`` per criterion, or ``||Phi_j||_inf``.

    With :attr:`Weighting.INF` every criterion shares one Laplacian (and one inverse).
    """
    phi = edge_information(graph, frame)
    if weighting is Weighting.INF:
        upper = kiefer_matrix_norms(phi, Criterion.ETILDE).reshape(-1, 1, 1)
        weights = dict.fromkeys(ALL_CRITERIA, upper)
    else:
        weights = {c: kiefer_matrix_norms(phi, c).reshape(-1, 1, 1) for c in ALL_CRITERIA}
    return GrowthState(graph.node_count, graph.edges, weights, spectrum, dense)


def growth_order(graph: PoseGraph) -> PoseGraph:
    """The graph with edges sorted by their later endpoint (the order growth adds them)."""
    return graph.select_edges(np.argsort(graph.edges.max(axis=1), kind='stable'))


def first_loop_vertex(graph: PoseGraph, gap: int = LOOP_GAP) -> int | None:
    """Vertex count at which the growth adds its first loop-closing edge (``None``: never).

    A loop-closing edge joins vertices more than ``gap`` apart in growth order (vertex index):
    the robot returning to a place it saw long before. Edges between near neighbours in the
    sequence are local constraints (FRH records an ``i -> i+2`` edge beside each odometry
    edge), not loop closures, although they close short cycles. The returned ``k`` is the
    later endpoint of the first such edge; the graph grown to ``k`` vertices has none.
    """
    edges = graph.edges
    closing = np.abs(edges[:, 0] - edges[:, 1]) > gap
    if not closing.any():
        return None
    return int(edges[closing].max(axis=1).min())


def until_first_loop(graph: PoseGraph, gap: int = LOOP_GAP) -> PoseGraph:
    """The path before the first loop closure, purely exploratory: the paper's "reduced FRH".

    Parameters
    ----------
    graph
        A pose graph grown in vertex id order.
    gap
        An edge joining vertices more than ``gap`` apart in growth order closes a loop.

    Returns
    -------
    PoseGraph
        The ``k`` vertices grown before the first loop-closing edge
        (:func:`first_loop_vertex`; all vertices when there is none) and, among them, only the
        odometry edges ``(i, i+1)``: a chain, a tree.

    Raises
    ------
    GraphError
        When a vertex of the path has no odometry edge to its predecessor (the chain would
        fall apart).

    Notes
    -----
    The paper (Sec. V-A, Fig. 2) uses "a reduced trajectory of the FRH 2D dataset that
    contains the path before the first loop closure occurs (purely exploratory)"; its edges
    are odometry or loop closures (Fig. 1: ``Y_1`` odometry, ``Y_10`` loop closure), and its
    FRH has ``m = 1485 = (n - 1) + 170`` edges (Table I). The bundled FRH (2820 edges) also
    records an ``i -> i+2`` scan match beside every odometry edge, which the paper's file
    does not have; dropping them leaves the paper's purely exploratory graph: on FRH the first
    loop closure joins vertex 428 to vertex 39, so the reduced FRH has 428 vertices and 427
    edges. Vertex poses are kept; the anchor is kept if it is on the path, else vertex 0.
    """
    k = first_loop_vertex(graph, gap)
    prefix = graph if k is None else graph.induced_by_first(k)
    odometry = np.abs(prefix.edges[:, 0] - prefix.edges[:, 1]) == 1
    linked = np.zeros(prefix.node_count, dtype=bool)
    linked[prefix.edges[odometry].max(axis=1)] = True
    missing = np.flatnonzero(~linked[1:])
    if missing.size:
        vertex = int(prefix.ids[missing[0] + 1])
        raise GraphError(
            f'vertex {vertex} has no odometry edge to vertex {int(prefix.ids[missing[0]])}: '
            'the path before the first loop closure is not a chain'
        )
    return prefix.select_edges(odometry)


@dataclass
class ExperimentStep:
    """Criteria at one step of the growth."""

    nodes: int
    edges: int
    fim: Values | None
    laplacian: Values
    fim_seconds: float = math.nan
    laplacian_seconds: float = math.nan
    #: What the self-checks found on both sides (notes prefixed ``Y:`` / ``L_gamma:``).
    accuracy: StepAccuracy = field(default_factory=StepAccuracy)


@dataclass
class ExperimentResult:
    """The paper's table row for one dataset (Table I), and the per-step values."""

    nodes: int
    edges: int
    steps: list[ExperimentStep]
    seconds: dict[str, float]
    weighting: Weighting = Weighting.P

    @property
    def avg_degree(self) -> float:
        """``d = 2 m / n``."""
        return 2.0 * self.edges / self.nodes

    def median_error_pct(self) -> dict[Criterion, float]:
        """Median over steps of ``100 |X(L_gamma) - X(Y)| / |X(Y)|`` per criterion."""
        out: dict[Criterion, float] = {}
        for c in ALL_CRITERIA:
            errors = [
                100.0 * abs(s.laplacian[c] - s.fim[c]) / abs(s.fim[c])
                for s in self.steps
                if s.fim is not None and s.fim[c] != 0.0 and math.isfinite(s.fim[c])
            ]
            out[c] = float(np.median(errors)) if errors else math.nan
        return out

    def max_relative_error(self) -> dict[Criterion, float]:
        """Largest ``|X(L_gamma) - X(Y)| / |X(Y)|`` over the evaluated steps, per criterion."""
        out: dict[Criterion, float] = {}
        for c in ALL_CRITERIA:
            errors = [
                abs(s.laplacian[c] - s.fim[c]) / abs(s.fim[c])
                for s in self.steps
                if s.fim is not None and s.fim[c] != 0.0 and math.isfinite(s.fim[c])
            ]
            out[c] = max(errors) if errors else math.nan
        return out

    def trend_agreement(self) -> dict[Criterion, float]:
        """Fraction of consecutive evaluated steps where ``X(Y)`` and ``X(L_gamma)`` move alike.

        Notes
        -----
        The paper (Sec. V-B) states that the two curves always share their trend ("either
        both increase or decrease"). For each pair of consecutive evaluated steps the sign
        of the change of ``X(Y)`` is compared with that of ``X(L_gamma)``; a change below
        :data:`TREND_TOLERANCE` of the larger value counts as sign 0. Pairs with a missing or
        non-finite value are left out; NaN when none is left (e.g. ``--laplacian-only``).
        """

        def sign(before: float, after: float) -> int:
            change = after - before
            if abs(change) <= TREND_TOLERANCE * max(abs(before), abs(after)):
                return 0
            return 1 if change > 0 else -1

        out: dict[Criterion, float] = {}
        for c in ALL_CRITERIA:
            agree = total = 0
            for prev, step in zip(self.steps, self.steps[1:], strict=False):
                if prev.fim is None or step.fim is None:
                    continue
                values = (prev.fim[c], step.fim[c], prev.laplacian[c], step.laplacian[c])
                if not all(math.isfinite(v) for v in values):
                    continue
                total += 1
                agree += sign(values[0], values[1]) == sign(values[2], values[3])
            out[c] = agree / total if total else math.nan
        return out

    def uncertified_steps(self) -> list[ExperimentStep]:
        """The evaluated steps whose values a self-check could not certify."""
        return [s for s in self.steps if not s.accuracy.certified]

    def time_reduction_pct(self) -> float:
        """``100 (1 - t(L_gamma) / t(Y))``."""
        fim = self.seconds.get('fim', 0.0)
        return 100.0 * (1.0 - self.seconds['laplacian'] / fim) if fim > 0 else math.nan

    def as_json(self) -> dict[str, object]:
        """The ``experiment`` command's JSON contract."""

        def values(v: Values | None) -> dict[str, float] | None:
            return None if v is None else {c.value: x for c, x in v.items()}

        return {
            'nodes': self.nodes,
            'edges': self.edges,
            'avg_degree': self.avg_degree,
            'weights': self.weighting.value,
            'steps': [
                {
                    'nodes': s.nodes,
                    'edges': s.edges,
                    'fim': values(s.fim),
                    'laplacian': values(s.laplacian),
                    'seconds': {
                        'fim': s.fim_seconds if math.isfinite(s.fim_seconds) else None,
                        'laplacian': s.laplacian_seconds,
                    },
                    'accuracy': s.accuracy.as_json(),
                }
                for s in self.steps
            ],
            'median_error_pct': {
                c.value: (v if math.isfinite(v) else None)
                for c, v in self.median_error_pct().items()
            },
            'max_relative_error': {
                c.value: (v if math.isfinite(v) else None)
                for c, v in self.max_relative_error().items()
            },
            'trend_agreement': {
                c.value: (v if math.isfinite(v) else None)
                for c, v in self.trend_agreement().items()
            },
            'seconds': self.seconds,
            'accuracy': {
                'certified': not self.uncertified_steps(),
                'uncertified_steps': [s.nodes for s in self.uncertified_steps()],
                'rebuilds': sum(len(s.accuracy.rebuilt) for s in self.steps),
            },
            'time_reduction_pct': (
                self.time_reduction_pct() if math.isfinite(self.time_reduction_pct()) else None
            ),
        }


def experiment_steps(node_count: int, every: int) -> list[int]:
    """Vertex counts at which criteria are evaluated: every ``every``-th, and the last."""
    steps = list(range(2, node_count + 1, every))
    if steps and steps[-1] != node_count:
        steps.append(node_count)
    return steps


def _labelled(accuracy: StepAccuracy, side: str) -> StepAccuracy:
    return StepAccuracy(
        [f'{side}: {n}' for n in accuracy.notes],
        [f'{side}: {n}' for n in accuracy.rebuilt],
        accuracy.probe,
    )


def run_experiment(
    graph: PoseGraph,
    every: int = 1,
    frame: Frame = Frame.LOCAL,
    spectrum: Spectrum = Spectrum.ANCHORED,
    laplacian_only: bool = False,
    progress: Callable[[Iterator[int]], Iterator[int]] | None = None,
    weighting: Weighting = Weighting.P,
) -> ExperimentResult:
    """Replay the graph's growth and compute criteria of ``Y`` and ``L_gamma`` (Sec. V).

    Parameters
    ----------
    graph
        The whole pose graph; growth follows vertex id order.
    every
        Evaluate at every ``every``-th step (the state is still updated at every step).
    frame, spectrum
        As for :func:`graph_opt.core.analysis.fim_criteria`.
    laplacian_only
        Skip the FIM (its values are then ``None``).
    progress
        Wraps the step iterator (e.g. a progress bar).
    weighting
        ``gamma_j = ||Phi_j||_p`` (the approximation, default) or ``||Phi_j||_inf`` (the
        upper bound), see :class:`Weighting`.

    Returns
    -------
    ExperimentResult
        Per-step criteria, each step's :class:`~graph_opt.core.growth_checks.StepAccuracy`,
        and accumulated seconds for each side (``fim_checks`` and ``laplacian_checks``: the
        part of them spent on the self-checks of :mod:`~graph_opt.core.growth_checks`).

    Notes
    -----
    The growth anchors vertex 0, the first vertex grown (a vertex that g2o's ``FIX`` names
    elsewhere does not exist at the first steps); the anchored criteria of a step are those
    of the prefix graph anchored there.
    """
    ordered = growth_order(graph)
    # One choice for both sides, on the FIM's sizes: on the same path every operation on
    # L_gamma (blocks of 1) costs less than on Y (blocks of l).
    dense = dense_growth(graph.node_count, graph.edge_count, graph.dof)
    seconds = {'fim': 0.0, 'laplacian': 0.0}
    start = time.perf_counter()
    lap = laplacian_growth(ordered, frame, spectrum, weighting, dense)
    seconds['laplacian'] += time.perf_counter() - start
    fim = None
    if not laplacian_only:
        start = time.perf_counter()
        fim = fim_growth(ordered, frame, spectrum, dense)
        seconds['fim'] += time.perf_counter() - start
    evaluate = set(experiment_steps(graph.node_count, every))
    steps: list[ExperimentStep] = []
    counts: Iterator[int] = iter(range(2, graph.node_count + 1))
    if progress is not None:
        counts = progress(counts)
    since = {'fim': 0.0, 'laplacian': 0.0}
    for count in counts:
        evaluated = count in evaluate
        final = count == graph.node_count
        start = time.perf_counter()
        lap.grow()
        lap_values = lap.criteria(final=final) if evaluated else None
        since['laplacian'] += time.perf_counter() - start
        fim_values = None
        if fim is not None:
            start = time.perf_counter()
            fim.grow()
            fim_values = fim.criteria(final=final) if evaluated else None
            since['fim'] += time.perf_counter() - start
        if lap_values is not None:
            m = int(lap.edge_count)
            fim_seconds = since['fim'] if fim is not None else math.nan
            accuracy = _labelled(lap.accuracy, 'L_gamma')
            if fim is not None:
                accuracy = _labelled(fim.accuracy, 'Y').merged(accuracy)
            steps.append(
                ExperimentStep(
                    count, m, fim_values, lap_values, fim_seconds, since['laplacian'], accuracy
                )
            )
            for key in since:
                seconds[key] += since[key]
                since[key] = 0.0
    seconds['laplacian_checks'] = lap.check_seconds
    if laplacian_only:
        seconds.pop('fim')
    else:
        assert fim is not None
        seconds['fim_checks'] = fim.check_seconds
    return ExperimentResult(graph.node_count, graph.edge_count, steps, seconds, weighting)
