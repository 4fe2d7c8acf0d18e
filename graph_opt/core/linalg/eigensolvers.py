"""Extreme eigenpairs of symmetric operators given as products, with a bounded cost.

:func:`extreme_eigenpair` is Lanczos (a short restarted one, then ARPACK with a bounded number
of restarts) on a product ``v -> M v``; a note says when neither converged, so the caller can
mark the value as not certified.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.linalg as sla
import scipy.sparse.linalg as spla

from graph_opt.core.graph.pose_graph import FloatArray

#: Lanczos steps between restarts, restarts, and the relative residual that ends them: an
#: eigenvalue error of about residual^2 / gap.
_LANCZOS_STEPS = 12
_LANCZOS_RESTARTS = 6
_LANCZOS_TOLERANCE = 1e-9
#: Lanczos steps before the first convergence check (warm starts mixed with 10% noise took
#: 5 to 7 steps over a 600-vertex chain's growth).
_FIRST_CONVERGENCE_CHECK = 4


#: ``sigma / nu`` of a shift-invert (``nu`` a Gershgorin bound): ``sigma I - M`` is then
#: positive definite however tight the bound.
SHIFT_ABOVE_GERSHGORIN = 1.0 + 1e-6

#: Most ARPACK restarts (each about 20 operator applications): bounds the cost of an
#: eigenvalue on an ill-conditioned operator instead of ARPACK's default ``10 N``.
_ARPACK_MAX_RESTARTS = 100


def extreme_eigenpair(
    apply: Callable[[FloatArray], FloatArray],
    size: int,
    start: FloatArray | None = None,
    notes: list[str] | None = None,
    restarts: int = _ARPACK_MAX_RESTARTS,
) -> tuple[float, FloatArray]:
    """Largest eigenvalue and its eigenvector of a symmetric operator of ``size``.

    Dense below 64. Otherwise Lanczos from ``start`` (a guess of the eigenvector) mixed with
    a fixed pseudo-random vector: reproducible, and never orthogonal to the top eigenvector
    (a guess alone can be, when the top mode moves to another part of the graph). With a
    guess, a short Lanczos run restarted from its Ritz vector usually converges in one or two
    rounds; otherwise, or if it does not, ARPACK with at most ``restarts`` restarts (a
    bounded cost, ``_ARPACK_MAX_RESTARTS`` by default); if ARPACK does not converge within
    them, its best Ritz pair is returned and a note is appended to ``notes``.
    """
    if size <= 64:
        dense = np.column_stack([apply(col) for col in np.eye(size)])
        lam, vec = np.linalg.eigh(0.5 * (dense + dense.T))
        return float(lam[-1]), vec[:, -1]
    v0 = np.random.default_rng(0).standard_normal(size)
    if start is not None and start.shape == (size,) and np.linalg.norm(start) > 0:
        v0 = start / np.linalg.norm(start) + 0.1 * v0 / np.linalg.norm(v0)
        found = _short_lanczos(apply, v0)
        if found is not None:
            return found
    if not np.any(apply(v0)):  # the zero operator (no edges): ARPACK cannot start from it
        return 0.0, v0 / np.linalg.norm(v0)
    op = spla.LinearOperator((size, size), matvec=apply, dtype=float)
    try:
        lam, vec = spla.eigsh(op, k=1, which='LA', v0=v0, tol=1e-12, maxiter=restarts)
    except spla.ArpackNoConvergence as failed:
        if notes is not None:
            notes.append(f'eigenvalue: ARPACK did not converge in {restarts} restarts')
        if failed.eigenvalues.size:
            return float(failed.eigenvalues[-1]), failed.eigenvectors[:, -1]
        v = v0 / np.linalg.norm(v0)
        return float(v @ apply(v)), v
    return float(lam[0]), vec[:, 0]


def shifted_inverse_top(
    solve_shifted: Callable[[FloatArray], FloatArray],
    sigma: float,
    size: int,
    start: FloatArray | None = None,
) -> tuple[float, FloatArray] | None:
    """``lambda_max(M) = sigma - 1 / mu_max((sigma I - M)^-1)`` from solves with ``sigma I - M``.

    ``sigma`` must lie above ``lambda_max(M)`` (a Gershgorin bound), so ``sigma I - M`` is
    positive definite and the top of ``M``, however clustered within its whole spectrum, is
    well separated in ``(sigma I - M)^-1`` (eigenvalues ``1 / (sigma - lambda_k)``). Lanczos
    by :func:`extreme_eigenpair`; ``None`` when ``mu <= 0`` (the shift was not above).
    """
    mu, vector = extreme_eigenpair(solve_shifted, size, start)
    if mu <= 0.0:
        return None
    return sigma - 1.0 / mu, vector


def _ritz_converged(alpha: FloatArray, beta: FloatArray) -> bool:
    """Whether the top Ritz pair of the Lanczos tridiagonal so far has converged.

    ``alpha`` (``j`` diagonal entries) and ``beta`` (``j`` off-diagonal ones, the last
    coupling to the next basis vector): the top Ritz pair ``(theta, V s)`` of ``T_j`` has
    residual ``|beta_j s_j|``, checked against ``_LANCZOS_TOLERANCE |theta|`` after every
    step, so a warm-started run stops as soon as it can (each step costs one product).
    """
    j = alpha.shape[0]
    if j < _FIRST_CONVERGENCE_CHECK:
        return False
    t = np.zeros((j, j))
    t.flat[:: j + 1] = alpha
    t.flat[j :: j + 1] = beta[:-1]
    lam, vec = np.linalg.eigh(t)  # reads the lower triangle
    return bool(abs(beta[-1] * vec[-1, -1]) <= _LANCZOS_TOLERANCE * abs(lam[-1]))


def _short_lanczos(
    apply: Callable[[FloatArray], FloatArray], start: FloatArray
) -> tuple[float, FloatArray] | None:
    """Lanczos with full reorthogonalization, ``_LANCZOS_STEPS`` at a time, restarted from the
    top Ritz vector until its residual is below ``_LANCZOS_TOLERANCE`` (``None`` if not)."""
    v = start / np.linalg.norm(start)
    steps = min(_LANCZOS_STEPS, v.shape[0] - 1)
    for _ in range(_LANCZOS_RESTARTS):
        basis = np.zeros((steps + 1, v.shape[0]))
        basis[0] = v
        alpha = np.zeros(steps)
        beta = np.zeros(steps)
        used = steps
        for j in range(steps):
            w = apply(basis[j])
            alpha[j] = basis[j] @ w
            w = w - basis[: j + 1].T @ (basis[: j + 1] @ w)
            w = w - basis[: j + 1].T @ (basis[: j + 1] @ w)
            beta[j] = float(np.linalg.norm(w))
            if beta[j] <= 1e-14 * max(abs(alpha[j]), 1e-300) or _ritz_converged(
                alpha[: j + 1], beta[: j + 1]
            ):
                used = j + 1
                break
            basis[j + 1] = w / beta[j]
        lam, vec = sla.eigh_tridiagonal(alpha[:used], beta[: used - 1])
        theta, s = float(lam[-1]), vec[:, -1]
        v = s @ basis[:used]
        residual = abs(beta[used - 1] * s[-1])
        if used < steps or residual <= _LANCZOS_TOLERANCE * abs(theta):
            return theta, v / np.linalg.norm(v)
    return None
