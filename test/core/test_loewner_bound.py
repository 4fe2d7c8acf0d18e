"""The log-determinant bound of a block Laplacian whose blocks are perturbed in Loewner order,
against the exact difference of perturbed and unperturbed matrices."""

from __future__ import annotations

import numpy as np
import pytest
from graphs import dense_block_laplacian

from graph_opt.core.linalg.checked_log_det import loewner_log_det_bound


def _reduced(node_count: int, edges: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    b = blocks.shape[-1]
    return dense_block_laplacian(node_count, edges, blocks)[b:, b:]


def _log_det(m: np.ndarray) -> float:
    sign, value = np.linalg.slogdet(m)
    assert sign > 0
    return float(value)


@pytest.mark.parametrize('seed', range(6))
@pytest.mark.parametrize('block', [1, 3, 6])
def test_the_bound_holds_and_one_bad_block_costs_about_b_d(seed: int, block: int) -> None:
    rng = np.random.default_rng(seed)
    n = 12
    tree = np.array([[int(rng.integers(0, i)), i] for i in range(1, n)])
    extra = rng.integers(0, n, (8, 2))
    edges = np.vstack([tree, extra[extra[:, 0] != extra[:, 1]]])
    roots = rng.standard_normal((edges.shape[0], block, block)) + 3.0 * np.eye(block)
    blocks = roots.transpose(0, 2, 1) @ roots
    d = np.full(edges.shape[0], 1e-9)
    d[0] = 1e-3 if seed % 2 else 0.3  # one block known far worse than the others
    perturbed = np.empty_like(blocks)
    for j, (root, dj) in enumerate(zip(roots, d, strict=True)):
        # B' = R^T (I + D) R with ||D||_2 = d_j: (1 - d_j) B <= B' <= (1 + d_j) B.
        q, _ = np.linalg.qr(rng.standard_normal((block, block)))
        signs = rng.choice([-1.0, 1.0], block)
        signs[0] = 1.0 if seed % 3 else -1.0
        shift = q @ np.diag(dj * signs) @ q.T
        perturbed[j] = root.T @ (np.eye(block) + shift) @ root
    exact = abs(_log_det(_reduced(n, edges, blocks)) - _log_det(_reduced(n, edges, perturbed)))
    size = (n - 1) * block
    bound = loewner_log_det_bound(d, block, size)
    assert exact <= bound
    # The rank argument: about b * sum(d), far below every eigenvalue's d_max when N > b.
    e = d / (1 - d)
    assert bound <= block * e.sum() * (-np.log1p(-e.max()) / e.max()) * (1 + 1e-12)
    assert bound <= -size * np.log1p(-d.max()) * (1 + 1e-12)
    if block < size:
        assert bound < -size * np.log1p(-d.max())


def test_no_error_is_no_bound_and_an_unresolved_block_is_infinite() -> None:
    assert loewner_log_det_bound(np.zeros(4), 3, 9) == 0.0
    assert loewner_log_det_bound(np.array([]), 3, 9) == 0.0
    assert loewner_log_det_bound(np.array([1.0, 0.0]), 3, 9) == np.inf
    # From d = 0.5 on, only each eigenvalue's bound is used.
    assert loewner_log_det_bound(np.array([0.6]), 3, 9) == pytest.approx(-9 * np.log1p(-0.6))
