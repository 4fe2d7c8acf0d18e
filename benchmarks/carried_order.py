"""Benchmark: would a grown graph's factorization be cheaper with the previous update's order?

The scorer factors the scalar ``L_r`` with ``qdldl``, which computes its own AMD order inside
the factorization and takes none; this measures whether keeping the order across a growing
graph's updates would be cheaper. A registry wheel for this Python whose factorization takes a
permutation and is not slower than ``qdldl`` in its own order is CHOLMOD's, through ``cvxopt``
(pinned in requirements.txt).
For a graph grown from ``n - k`` to ``n`` vertices (its edges in the order they were made) this
times, medians of ``--runs`` (15) in one process, BLAS on one thread:

* ``qdldl``: ``qdldl.Solver`` of the grown upper triangle (AMD and factorization), what the
  scorer does now;
* ``qdldl update``: its numeric refactorization in the same pattern (what keeping the order
  and symbolic analysis saves at most; a grown graph has another pattern, so it cannot be used);
* ``cholmod``: CHOLMOD's symbolic analysis (its own AMD) and numeric ``L D L^T`` (simplicial,
  the form whose ``L`` the touched-set solves read);
* ``cholmod carried``: the same with the previous update's AMD order, the new vertices
  appended last, given to the symbolic analysis;
* ``to cvxopt``: converting the scipy matrix to ``cvxopt``'s, which a CHOLMOD path would add.

The factor sizes ``nnz(L)`` show what the carried order costs in fill.

    .venv/bin/python benchmarks/carried_order.py
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np


def _median_ms(work: Callable[[], object], runs: int) -> float:
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        work()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e3


def _grown_pair(kind: str) -> tuple[Any, Any, int]:
    """The upper triangles of ``L_r`` (D weights) before and after the last growth step."""
    from graph_opt.core.base.kiefer import Criterion, kiefer_matrix_norms
    from graph_opt.core.graph.io import read_g2o
    from graph_opt.core.information.fim import edge_information
    from graph_opt.core.information.synthetic import random_walk_world
    from graph_opt.core.linalg.gauged import scalar_reduced_upper
    from graph_opt.paper import DATA_DIR

    if kind == 'city10000':
        graph, before = read_g2o(DATA_DIR / 'city10000.g2o'), 9_900
    else:
        graph, before = random_walk_world(100_000, seed=0), 99_000
    graph = graph.select_edges(np.argsort(graph.edges.max(axis=1), kind='stable'))
    edges = graph.gauge_edges
    weights = kiefer_matrix_norms(edge_information(graph), Criterion.D)
    m = int(np.searchsorted(edges.max(axis=1), before))
    old = scalar_reduced_upper(before, edges[:m], weights[:m])
    new = scalar_reduced_upper(graph.node_count, edges, weights)
    return old, new, before


def _row(kind: str, runs: int) -> str:
    """One graph's line of the table."""
    import cvxopt
    import qdldl
    from cvxopt import amd, cholmod

    old, new, before = _grown_pair(kind)
    size = new.shape[0]

    def to_cvxopt(upper: Any) -> Any:
        coo = upper.tocoo()
        return cvxopt.spmatrix(coo.data, coo.row.astype(int), coo.col.astype(int), upper.shape)

    a_old, a_new = to_cvxopt(old), to_cvxopt(new)
    carried = np.concatenate(
        [np.asarray(amd.order(a_old, uplo='U')).ravel(), np.arange(before - 1, size)]
    )
    p = cvxopt.matrix(carried.astype(int))

    def factor(matrix: Any, order: Any = None) -> Any:
        # With an order given, only that one (by default CHOLMOD also tries AMD and keeps
        # the better, which would time both).
        given = {} if order is None else {'p': order}
        cholmod.options['nmethods'] = 0 if order is None else 1
        f = cholmod.symbolic(matrix, uplo='U', **given)
        cholmod.numeric(matrix, f)
        return f

    solver = qdldl.Solver(new, upper=True)
    times = {
        'qdldl': _median_ms(lambda: qdldl.Solver(new, upper=True), runs),
        'update': _median_ms(lambda: solver.update(new, upper=True), runs),
        'cholmod': _median_ms(lambda: factor(a_new), runs),
        'carried': _median_ms(lambda: factor(a_new, p), runs),
        'convert': _median_ms(lambda: to_cvxopt(new), runs),
    }
    fills = [
        solver.factors()[0].nnz + size,
        len(cholmod.getfactor(factor(a_new)).V),
        len(cholmod.getfactor(factor(a_new, p)).V),
    ]
    return (
        f'| {kind} ({before:,} -> {size + 1:,}) | {times["qdldl"]:.1f} ms | '
        f'{times["update"]:.1f} ms | {times["cholmod"]:.1f} ms | {times["carried"]:.1f} ms | '
        f'{times["convert"]:.1f} ms | {fills[0]:,}, {fills[1]:,}, {fills[2]:,} |'
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=15)
    parser.add_argument('--graphs', nargs='*', default=['city10000', 'walk'])
    args = parser.parse_args()
    os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')  # before cvxopt loads its OpenBLAS
    try:
        from cvxopt import cholmod
    except ImportError:
        raise SystemExit('needs cvxopt: .venv/bin/pip install cvxopt==1.3.3') from None

    from graph_opt.core.base.blas import single_threaded_blas

    cholmod.options['supernodal'] = 0
    print(f'load before: {os.getloadavg()}')
    print(
        '| graph | qdldl | qdldl update | cholmod | cholmod carried | to cvxopt '
        '| nnz(L): qdldl, cholmod, carried |'
    )
    print('|---|---|---|---|---|---|---|')
    with single_threaded_blas():
        for kind in args.graphs:
            print(_row(kind, args.runs), flush=True)
    print(f'load after: {os.getloadavg()}')


if __name__ == '__main__':
    main()
