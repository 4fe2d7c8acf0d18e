"""Run-time certificates of the growth experiment's kept inverses (:mod:`growth`).

The growth keeps ``Z = M_r^-1`` up to date by Woodbury updates instead of factoring ``M_r`` at
each step. An update has no way to see its own rounding errors, so the engine checks itself as
it goes, at a cost bounded by a fraction of the growth's own work:

* at every evaluated step where a Woodbury update changed ``Z`` since its last probe (an
  extension by a vertex on one edge copies rows exactly), a **probe**: for a random ``y``,
  ``w = Z y`` and the backward error
  ``||M_r w - y|| / (nu ||w||)`` with ``M_r w`` formed from edge differences (the square-root
  product, no cancellation of large entries) and ``nu >= ||M_r||_2`` a Gershgorin bound;
  a kept inverse that has drifted from ``M_r^-1`` shows a backward error far above round-off
  (``O(eps sqrt(N))`` for an accurate ``Z``);
* at a geometric sequence of evaluated steps (vertex counts doubling from
  :data:`FIRST_LOG_DET_CHECK`) and at the last one, the kept **log-determinant** against the
  pivots of a fresh sparse factorization of the same prefix graph, within what either number
  can be trusted to (:func:`log_det_trust`, :func:`compare_log_dets`).

A failed probe rebuilds ``Z`` (and the log-determinant) from a fresh factorization and the
growth goes on; if the rebuilt inverse fails the probe too, that matrix's criteria come from
the sparse matrix (the path a singular or too large ``Z`` takes) for the rest of the growth.
A log-determinant that disagrees beyond both trust bounds while ``Z`` passes its probe is
replaced by the factorization's, and ``Z`` is kept: re-inverting an ill-conditioned matrix
from its factorization gives a *less* accurate ``Z`` than the Woodbury updates (INTEL in the
adjoint frame: the rebuilt inverse failed its next probe and sent the rest of the growth down
the sparse path, 1360 s instead of 67 s). Each evaluated step records what it saw in a
:class:`StepAccuracy`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from graph_opt.core.graph.pose_graph import FloatArray, IntArray
from graph_opt.core.linalg.gauged_operator import CERTIFIED_RESIDUAL

#: Largest probe backward error of a certified kept inverse. Measured at the evaluated steps
#: of the bundled datasets (both frames, both informations): 1e-17 to 4e-14, except INTEL's
#: recorded FIMs (condition 2.4e11), whose kept inverse reaches 9e-13 while its criteria stay
#: within 5e-11 of the reference (a tolerance of 1e-12 rebuilt it three times for nothing);
#: the drift this check was written for grew ``|Z M_r - I|`` from 6e-13 at INTEL's vertex 200
#: to 2e-9 at 250 and 3e-5 at 300.
PROBE_TOLERANCE = 1e-10
#: The first vertex count at which the kept log-determinant is compared with a factorization;
#: the next check comes at twice the vertex count of the previous one.
FIRST_LOG_DET_CHECK = 64
#: Largest relative error of D (``|error of log det| / N``) a step is certified with; the
#: level at which ``criteria`` certifies an eigenvalue (its residual bound).
D_CERTIFIED = CERTIFIED_RESIDUAL


@dataclass
class StepAccuracy:
    """What the self-checks of one evaluated step found.

    Attributes
    ----------
    notes
        Why a value of this step is not certified (empty: every check passed).
    rebuilt
        Repairs made before the step's values were computed (a failed probe or log-determinant
        check, followed by a rebuild that passed); they do not make the step uncertified.
    probe
        The largest probe backward error of a kept inverse at this step (0 when none is kept).
    """

    notes: list[str] = field(default_factory=list)
    rebuilt: list[str] = field(default_factory=list)
    probe: float = 0.0

    @property
    def certified(self) -> bool:
        """True when no check failed (repairs that passed their re-check allowed)."""
        return not self.notes

    def merged(self, other: StepAccuracy) -> StepAccuracy:
        """Both steps' notes and repairs, in order, without repeats."""
        return StepAccuracy(
            list(dict.fromkeys(self.notes + other.notes)),
            list(dict.fromkeys(self.rebuilt + other.rebuilt)),
            max(self.probe, other.probe),
        )

    def as_json(self) -> dict[str, object]:
        """``{'certified', 'notes', 'rebuilt', 'probe'}``; the first two as ``criteria``'s."""
        return {
            'certified': self.certified,
            'notes': self.notes,
            'rebuilt': self.rebuilt,
            'probe': self.probe,
        }


def norm_bound(node_count: int, edges: IntArray, block_norms: FloatArray) -> float:
    """``nu >= ||M||_2 >= ||M_r||_2`` of a block Laplacian (Gershgorin over block rows).

    Notes
    -----
    Row ``i`` of ``M = sum_j E_j (x) B_j`` holds ``sum_{j ~ i} B_j`` on the diagonal and
    ``-B_j`` off it, so its absolute block row sum is at most ``2 sum_{j ~ i} ||B_j||_2``;
    the spectral norm of a symmetric matrix is at most the largest such sum.
    """
    if edges.shape[0] == 0:
        return 0.0
    per_vertex = np.bincount(
        edges.reshape(-1), weights=np.repeat(block_norms, 2), minlength=node_count
    )
    return float(2.0 * per_vertex.max())


def probe_backward_error(
    apply_inverse: Callable[[FloatArray], FloatArray],
    apply_matrix: Callable[[FloatArray], FloatArray],
    size: int,
    bound: float,
    seed: int,
) -> float:
    """Backward error ``||M w - y|| / (nu ||w||)`` of ``w = Z y`` for a random ``y``.

    Parameters
    ----------
    apply_inverse
        ``y -> Z y``, the kept inverse.
    apply_matrix
        ``w -> M_r w``, accurately (from edge differences).
    size
        ``N``.
    bound
        ``nu >= ||M_r||_2`` (:func:`norm_bound`).
    seed
        Seeds the probe (reproducible runs).

    Returns
    -------
    float
        0 for an empty matrix; ``inf`` when ``w`` is not finite.
    """
    if size == 0:
        return 0.0
    y = np.random.default_rng(seed).standard_normal(size)
    w = apply_inverse(y)
    norm = float(np.linalg.norm(w))
    if not math.isfinite(norm) or norm == 0.0 or bound <= 0.0:
        return math.inf
    return float(np.linalg.norm(apply_matrix(w) - y) / (bound * norm))


def eigenpair_residual(
    apply_matrix: Callable[[FloatArray], FloatArray], value: float, vector: FloatArray
) -> float:
    """``||M v - value v|| / value`` for ``v`` normalized: an eigenvalue of ``M`` lies within
    ``value`` times this of ``value`` (0 for a zero vector or a non-positive value)."""
    norm = float(np.linalg.norm(vector))
    if norm == 0.0 or not math.isfinite(value) or value <= 0.0:
        return 0.0
    v = vector / norm
    return float(np.linalg.norm(apply_matrix(v) - value * v) / value)


def solve_backward_error(
    solve: Callable[[FloatArray], FloatArray],
    apply_matrix: Callable[[FloatArray], FloatArray],
    size: int,
    seed: int,
) -> float:
    """``||y - M x|| / ||x||`` for ``x`` an unrefined solve of ``M x = y``, ``y`` random.

    A factorization ``F = L D L^T`` of ``M`` is exact for ``M + E`` with ``E = F - M``; the
    residual of one of its solves is ``E x``, so this estimates ``||E||_2`` from below (one
    random direction; within a small factor of it in practice, see :func:`log_det_trust`).
    ``apply_matrix`` must be accurate (the square-root product), else it measures its own
    cancellation. 0 for an empty matrix, ``inf`` when the solve is not finite.
    """
    if size == 0:
        return 0.0
    y = np.random.default_rng(seed).standard_normal(size)
    x = np.asarray(solve(y))
    norm = float(np.linalg.norm(x))
    if not math.isfinite(norm) or norm == 0.0:
        return math.inf
    return float(np.linalg.norm(y - apply_matrix(x)) / norm)


def log_det_trust(backward_error: float, inverse_trace: float) -> float:
    """How far ``log det`` of a matrix ``E``-close to ``M`` can be from ``log det M``.

    Parameters
    ----------
    backward_error
        An estimate of ``||E||_2`` (:func:`solve_backward_error` for a factorization; the
        probe's ``||M Z y - y|| / ||Z y||`` for a kept inverse ``Z = (M + E)^-1``).
    inverse_trace
        ``tr(M^-1)`` (``tr Z`` of a kept inverse that passed its probe).

    Returns
    -------
    float
        ``||E||_2 tr(M^-1)``.

    Notes
    -----
    To first order ``log det(M + E) - log det M = tr(M^-1 E)``, and for ``M^-1`` positive
    definite ``|tr(M^-1 E)| <= ||E||_2 tr(M^-1)`` (von Neumann's trace inequality). A
    factorization's pivots give ``log det F`` with ``F = M + E``; the bound is the error of the
    factored log-determinant D (eq. 4) is computed from. Measured against squared singular
    values of the square root (the dense reference) on the bundled datasets: the factored
    log-determinant's error was 1/5 to 1/3000 of this bound (INTEL, adjoint frame, 765 rows:
    3.6e-4 against 6.6e-3; local frame, 1533 rows: 1.3e-3 against 4.1e-2), while the kept
    log-determinant was 3e-9 (adjoint) and 1e-7 (local) off: at condition 1e16 the Woodbury
    updates are the more accurate of the two.
    """
    return backward_error * inverse_trace


@dataclass(frozen=True)
class LogDetCheck:
    """The outcome of comparing a kept log-determinant with a factorization's.

    Attributes
    ----------
    agree
        ``|kept - factored|`` is within both numbers' trust bounds (and summation rounding):
        the factorization cannot tell the kept value wrong.
    uncertainty
        What the check leaves known about ``log det M``: ``|kept - factored| + trust`` of the
        factorization when they agree (the kept value is no further than that from the true
        one), the factorization's trust when they do not (its value is then adopted).
    """

    agree: bool
    uncertainty: float
    factored_trust: float
    kept_trust: float

    def relative(self, size: int) -> float:
        """The uncertainty per eigenvalue: about the relative error of D (``N = size``)."""
        return self.uncertainty / max(size, 1)


def compare_log_dets(
    kept: float,
    factored: float,
    size: int,
    inverse_trace: float,
    kept_error: float,
    factored_error: float,
) -> LogDetCheck:
    """Compare a kept and a factored ``log det M_r`` within what either can be trusted to.

    ``kept_error`` and ``factored_error`` estimate ``||E||_2`` of the kept inverse and of the
    factorization (:func:`log_det_trust`); a floor of ``16 eps (N + |log det|)`` covers the
    rounding of summing ``N`` logarithms. Not finite numbers never agree.
    """
    if not (math.isfinite(kept) and math.isfinite(factored)):
        return LogDetCheck(False, math.inf, math.inf, math.inf)
    factored_trust = log_det_trust(factored_error, inverse_trace)
    kept_trust = log_det_trust(kept_error, inverse_trace)
    rounding = 16.0 * np.finfo(float).eps * (size + abs(factored))
    difference = abs(kept - factored)
    if difference <= factored_trust + kept_trust + rounding:
        return LogDetCheck(True, difference + factored_trust, factored_trust, kept_trust)
    return LogDetCheck(False, factored_trust + rounding, factored_trust, kept_trust)
