"""Benchmark: sparse factorizations for the reduced Laplacian and FIM, measured side by side.

graph_opt needs a symmetric positive definite factorization that exposes its pivots (for
log-determinants) and its factor (for selected inversion) and installs from PyPI with the
README's one set-up command. Candidates measured here: scipy's SuperLU in symmetric mode with
two orderings, and qdldl (AMD ordering, L D L^T). Not measurable here: scikit-sparse/CHOLMOD
(PyPI has no wheel; building it needs SuiteSparse headers from the system package manager)
and pypardiso (needs MKL, x86 only, and exposes no factor).

    .venv/bin/python benchmarks/factorization.py [--repeat 5] [--json out/factorization.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import qdldl
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from graph_opt.core.base.blas import single_threaded_blas
from graph_opt.core.base.kiefer import Criterion
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.information.fim import fim_matrix
from graph_opt.core.information.laplacian import edge_weights, laplacian_matrix
from graph_opt.core.information.synthetic import grid_world
from graph_opt.paper import DATA_DIR


def _median(run: Callable[[], object], repeat: int) -> tuple[float, object]:
    times, value = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        value = run()
        times.append(time.perf_counter() - start)
    return statistics.median(times), value


def superlu(matrix: sp.csc_matrix, ordering: str) -> tuple[float, Callable[[np.ndarray], object]]:
    lu = spla.splu(
        matrix, permc_spec=ordering, diag_pivot_thresh=0.0, options={'SymmetricMode': True}
    )
    return float(np.log(lu.U.diagonal()).sum()), lu.solve


def ldl(matrix: sp.csc_matrix) -> tuple[float, Callable[[np.ndarray], object]]:
    solver = qdldl.Solver(matrix)
    _, pivots, _ = solver.factors()
    return float(np.log(pivots).sum()), solver.solve


def matrices() -> list[tuple[str, sp.csc_matrix]]:
    out = []
    for name in ('MITb', 'city10000'):
        g = read_g2o(DATA_DIR / f'{name}.g2o')
        out.append((f'{name} L_r', laplacian_matrix(g, edge_weights(g, Criterion.D)).reduced))
    grid = grid_world(316, 317)
    out.append(('grid100k L_r', laplacian_matrix(grid, edge_weights(grid, Criterion.D)).reduced))
    garage = read_g2o(DATA_DIR / 'garage.g2o')
    out.append(('garage Y_r', fim_matrix(garage).reduced))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=5)
    parser.add_argument('--json', type=Path, default=Path('out/factorization.json'))
    args = parser.parse_args()
    methods: dict[str, Callable[[sp.csc_matrix], tuple[float, Callable[[np.ndarray], object]]]]
    methods = {
        'SuperLU MMD_AT_PLUS_A': lambda m: superlu(m, 'MMD_AT_PLUS_A'),
        'SuperLU COLAMD': lambda m: superlu(m, 'COLAMD'),
        'qdldl (AMD)': ldl,
    }
    rows = []
    with single_threaded_blas():
        for label, matrix in matrices():
            matrix = sp.csc_matrix(matrix)
            rhs = np.ones(matrix.shape[0])
            reference = None
            for method, factor in methods.items():
                seconds, (log_det, solve) = _median(lambda f=factor, m=matrix: f(m), args.repeat)
                solve_seconds, _ = _median(lambda s=solve, b=rhs: s(b), args.repeat)
                reference = log_det if reference is None else reference
                rows.append(
                    {
                        'matrix': label,
                        'size': matrix.shape[0],
                        'method': method,
                        'factor_seconds': seconds,
                        'solve_seconds': solve_seconds,
                        'log_det_relative_difference': abs(log_det - reference) / abs(reference),
                    }
                )
    print('| matrix | N | method | factor | solve | log det vs SuperLU |')
    print('|---|---|---|---|---|---|')
    for r in rows:
        print(
            f'| {r["matrix"]} | {r["size"]} | {r["method"]} | {r["factor_seconds"] * 1e3:.1f} ms '
            f'| {r["solve_seconds"] * 1e3:.2f} ms | {r["log_det_relative_difference"]:.1e} |'
        )
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(rows, indent=1))


if __name__ == '__main__':
    main()
