"""The yardstick: the fastest factorization + log det of a reduced ``L_r`` a pip wheel offers.

Each method is timed as the raw library call, given the matrix in the library's own format
(built beforehand and not timed): the factorization and ``log det L_r`` from the factor's
diagonal, medians of ``repeat`` runs.

- ``qdldl``: ``qdldl.Solver`` of the upper triangle (its own AMD) and ``sum log D`` from
  ``factors()`` (the pinned ``qdldl`` wheel);
- ``cholmod simplicial``: ``cvxopt.cholmod.symbolic`` + ``numeric`` with
  ``options['supernodal'] = 0`` (``L D L^T``, CHOLMOD's default ordering: AMD), ``log det``
  from ``D`` (``solve`` with ``sys=6`` of ones gives ``1 / d``);
- ``cholmod supernodal``: the same with ``options['supernodal'] = 2`` (``L L^T``), ``log det``
  ``2 sum log diag(L)`` (``cholmod.diag``);
- ``cholmod refactor``: ``numeric`` alone on a kept symbolic analysis (simplicial and
  supernodal), the numeric-only refactorization of a graph whose pattern did not change;
- ``graph_opt factor``: graph_opt's own :class:`~graph_opt.core.linalg.ordering.QdldlLU`
  (``qdldl`` with the unit lower factor, pivots, order and elimination tree kept as numpy,
  what selected inversion and the partial inverse read);
- ``cholmod simplicial, factor out`` and ``cholmod supernodal, factor out``: CHOLMOD's
  factorization with the same things taken out (``getfactor`` as scipy CSC with its unit
  diagonal, the pivots, the order from ``solve`` with ``sys=7``), what adopting CHOLMOD in
  place of ``qdldl`` would cost graph_opt. ``getfactor`` moves the values out and leaves
  CHOLMOD's factor symbolic, so the solves a prepare also needs (three on the D path) would
  then take a second numeric factorization or triangular solves outside CHOLMOD.

The log dets are checked equal (largest relative difference reported). The fastest full
factorization (symbolic + numeric) is the unit of ``benchmarks/peers.py``; a refactorization
needs the same pattern, so it is reported beside it, not as the unit.

    .venv/bin/python benchmarks/yardstick.py [--datasets MITb M3500 city10000 walk100k]
        [--repeat 7] [--clock cpu|wall]

``--clock cpu`` (default) times the CPU seconds of this process (BLAS on one thread): on a
machine shared with other work, wall time also counts the waits for a core.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

#: Factorizations that order and analyse the matrix themselves (candidates for the unit).
FULL = ('qdldl', 'cholmod simplicial', 'cholmod supernodal')


def cvxopt_lower(upper: sp.csc_matrix) -> Any:
    """The lower triangle of a symmetric matrix given by its upper one, as a ``cvxopt``
    ``spmatrix`` (what ``cholmod`` reads)."""
    from cvxopt import matrix, spmatrix

    lower = sp.csc_matrix(upper.T)
    lower.sort_indices()
    columns = np.repeat(np.arange(lower.shape[1]), np.diff(lower.indptr))
    return spmatrix(
        matrix(lower.data.astype(np.float64)),
        matrix(lower.indices.astype(np.int64)),
        matrix(columns.astype(np.int64)),
        lower.shape,
    )


def cholmod_log_det(factor: Any, size: int, supernodal: bool) -> float:
    """``log det`` from a numeric CHOLMOD factor's diagonal (``L L^T`` or ``L D L^T``)."""
    from cvxopt import cholmod, matrix

    if supernodal:
        return 2.0 * float(np.log(np.asarray(cholmod.diag(factor))).sum())
    inverse_pivots = matrix(1.0, (size, 1))
    cholmod.solve(factor, inverse_pivots, sys=6)
    return -float(np.log(np.asarray(inverse_pivots)).sum())


def methods(upper: sp.csc_matrix) -> dict[str, Callable[[], float]]:
    """Each method as a call returning ``log det``, on one matrix."""
    import qdldl
    from cvxopt import cholmod, matrix

    from graph_opt.core.linalg.ordering import QdldlLU

    size = upper.shape[0]
    lower = cvxopt_lower(upper)

    def raw_qdldl() -> float:
        return float(np.log(qdldl.Solver(upper, upper=True).factors()[1]).sum())

    def full(supernodal: bool) -> Callable[[], float]:
        def run() -> float:
            cholmod.options['supernodal'] = 2 if supernodal else 0
            factor = cholmod.symbolic(lower)
            cholmod.numeric(lower, factor)
            return cholmod_log_det(factor, size, supernodal)

        return run

    def factor_out(supernodal: bool) -> Callable[[], float]:
        def run() -> float:
            cholmod.options['supernodal'] = 2 if supernodal else 0
            factor = cholmod.symbolic(lower)
            cholmod.numeric(lower, factor)
            order = matrix(np.arange(size, dtype=np.float64))
            cholmod.solve(factor, order, sys=7)
            colptr, rowind, values = cholmod.getfactor(factor).CCS
            stored = sp.csc_matrix(
                (
                    np.asarray(values).ravel(),
                    np.asarray(rowind).ravel(),
                    np.asarray(colptr).ravel(),
                ),
                shape=(size, size),
            )
            diagonal = stored.data[stored.indptr[:-1]].copy()
            if supernodal:
                stored.data /= np.repeat(diagonal, np.diff(stored.indptr))
                diagonal *= diagonal
            else:
                stored.data[stored.indptr[:-1]] = 1.0
            return float(np.log(diagonal).sum())

        return run

    def graph_opt_factor() -> float:
        return float(np.log(QdldlLU(upper, upper=True).pivots).sum())

    def refactor(supernodal: bool) -> Callable[[], float]:
        cholmod.options['supernodal'] = 2 if supernodal else 0
        factor = cholmod.symbolic(lower)

        def run() -> float:
            cholmod.options['supernodal'] = 2 if supernodal else 0
            cholmod.numeric(lower, factor)
            return cholmod_log_det(factor, size, supernodal)

        return run

    return {
        'qdldl': raw_qdldl,
        'cholmod simplicial': full(False),
        'cholmod supernodal': full(True),
        'cholmod refactor simplicial': refactor(False),
        'cholmod refactor supernodal': refactor(True),
        'graph_opt factor': graph_opt_factor,
        'cholmod simplicial, factor out': factor_out(False),
        'cholmod supernodal, factor out': factor_out(True),
    }


def median_seconds(
    run: Callable[[], object], repeat: int, clock: Callable[[], float] = time.perf_counter
) -> float:
    """Median time of ``repeat`` calls on ``clock`` (wall by default)."""
    times = []
    for _ in range(repeat):
        start = clock()
        run()
        times.append(clock() - start)
    return statistics.median(times)


def measure(
    upper: sp.csc_matrix, repeat: int, clock: Callable[[], float] = time.perf_counter
) -> dict[str, Any]:
    """Seconds of every method on one upper triangle, the fastest full one named, and the
    largest relative difference of their log dets."""
    seconds, log_dets = {}, {}
    for name, run in methods(upper).items():
        log_dets[name] = run()
        seconds[name] = median_seconds(run, repeat, clock)
    fastest = min(FULL, key=seconds.__getitem__)
    values = np.array(list(log_dets.values()))
    return {
        'size': upper.shape[0],
        'seconds': seconds,
        'fastest': fastest,
        'unit_seconds': seconds[fastest],
        'log_det_relative_difference': float(np.ptp(values) / abs(values[0])),
    }


def main() -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from graphs import WALK, load, reduced_upper_d

    from graph_opt.core.base.blas import single_threaded_blas

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--datasets', nargs='*', default=['MITb', 'M3500', 'city10000', WALK])
    parser.add_argument('--repeat', type=int, default=7)
    parser.add_argument('--clock', choices=['cpu', 'wall'], default='cpu')
    args = parser.parse_args()
    clock = time.process_time if args.clock == 'cpu' else time.perf_counter
    import os

    print(f'load before: {os.getloadavg()}')
    names = list(methods(sp.csc_matrix(np.eye(2))).keys())
    print('| graph | N | ' + ' | '.join(names) + ' | fastest | log det equal to |')
    print('|---|---|' + '---|' * len(names) + '---|---|')
    with single_threaded_blas():
        for name in args.datasets:
            row = measure(reduced_upper_d(load(name)), args.repeat, clock)
            unit = row['unit_seconds']
            cells = ' | '.join(
                f'{row["seconds"][m] * 1e3:.2f} ms ({row["seconds"][m] / unit:.2f})' for m in names
            )
            print(
                f'| {name} | {row["size"]} | {cells} | {row["fastest"]} '
                f'| {row["log_det_relative_difference"]:.0e} |',
                flush=True,
            )
    print(f'clock: {args.clock}; load after: {os.getloadavg()}')


if __name__ == '__main__':
    main()
