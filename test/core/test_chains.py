"""E and E~ on long odometry chains, whose extreme eigenvalues cluster, against eig_banded.

A chain of ``n`` vertices has a block-tridiagonal ``Y_r``: LAPACK's banded symmetric
eigensolver gives all its eigenvalues exactly enough to be the reference (``O(N b^2)``), and
the top of the spectrum is clustered (relative gaps about ``1 / n^2``), which once made ARPACK
return a Rayleigh quotient for E~ and the bound ``X(L_max)`` fall below ``E~(Y)``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla
from graphs import assert_close, random_spd

from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion, Spectrum
from graph_opt.core.criteria.analysis import analyse_graph
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.core.information.fim import Frame, fim_matrix


def _chain(group: Group, n: int, seed: int) -> PoseGraph:
    rng = np.random.default_rng(seed)
    poses = np.zeros((n, group.pose_width))
    poses[:, 0] = np.arange(n)
    if group is Group.SE3:
        poses[:, 6] = 1.0
    phi = random_spd(rng, group.dof, 40.0)
    # equal edges: the most clustered top (every edge alike), plus a few stronger ones
    information = np.repeat(phi[None], n - 1, axis=0)
    information[:: n // 7] *= 3.0
    edges = np.column_stack([np.arange(n - 1), np.arange(1, n)])
    return PoseGraph.from_arrays(group, np.arange(n), poses, edges, information)


def _banded_eigenvalues(graph: PoseGraph) -> np.ndarray:
    reduced = fim_matrix(graph, Frame.LOCAL).reduced.tocoo()
    size, upper = reduced.shape[0], 2 * graph.dof - 1
    bands = np.zeros((upper + 1, size))
    keep = reduced.row <= reduced.col
    bands[upper + reduced.row[keep] - reduced.col[keep], reduced.col[keep]] = reduced.data[keep]
    return sla.eig_banded(bands, eigvals_only=True)


@pytest.mark.parametrize('group', list(Group))
def test_extreme_eigenvalues_of_a_long_chain(group: Group) -> None:
    graph = _chain(group, 2000, 5)
    lam = _banded_eigenvalues(graph)
    report = analyse_graph(graph, Frame.LOCAL, Spectrum.ANCHORED)
    expected = {
        Criterion.ETILDE: lam[-1],
        Criterion.T: lam.mean(),
        Criterion.D: math.exp(np.log(lam).mean()),
        Criterion.A: lam.size / np.sum(1.0 / lam),
        Criterion.E: lam[0],
    }
    certified = not report.accuracy_notes
    for c in ALL_CRITERIA:
        value = report.fim[c]
        if certified:
            assert_close(value, expected[c], 1e-6, f'{group.value} chain {c.value}')
        low, high = report.bounds[c]
        # Every printed bound holds, certified or not, up to the reference's own accuracy:
        # a backward-stable eigensolver is exact to a few eps * ||Y_r|| absolutely (E here
        # is 3e-5 of lambda_max; its last digits follow the BLAS kernel).
        slack = 1e-12 * expected[c] + 64 * np.finfo(float).eps * lam[-1]
        assert low <= expected[c] + slack, (c, low, expected[c])
        assert high >= expected[c] - slack, (c, high, expected[c])
    assert certified, report.accuracy_notes
