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
  pivots of a fresh sparse factorization of the same prefix graph.

A failed check rebuilds ``Z`` (and the log-determinant) from a fresh factorization and the
growth goes on; if the rebuilt inverse fails the probe too, that matrix's criteria come from
the sparse matrix (the path a singular or too large ``Z`` takes) for the rest of the growth.
Each evaluated step records what it saw in a :class:`StepAccuracy`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from graph_opt.core.pose_graph import FloatArray, IntArray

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
#: Largest ``|log det kept - log det factored|`` per eigenvalue (``N`` of them): ``D``'s
#: relative error is about that difference divided by ``N``.
LOG_DET_TOLERANCE = 1e-10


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


def log_det_agrees(kept: float, factored: float, size: int) -> bool:
    """Whether a kept log-determinant matches a factorization's within the tolerance."""
    if not (math.isfinite(kept) and math.isfinite(factored)):
        return False
    return abs(kept - factored) <= LOG_DET_TOLERANCE * max(size, abs(factored), 1.0)
