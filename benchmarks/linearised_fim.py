"""Benchmark: which of graph_opt's FIMs is the one a real back end linearises.

For each bundled dataset, GTSAM linearises the dataset's own graph (``BetweenFactor`` s with
the recorded information) at two points:

* ``truth``: the dataset's poses, with measurements ``T_i^-1 T_j`` of those poses (zero
  residuals);
* ``estimate``: GTSAM's Levenberg-Marquardt estimate from measurements drawn with noise
  ``N(0, Phi^-1)`` (seed 0), started at the truth.

The Hessian ``H_r = J^T Omega J`` of each, anchored at vertex 0 (its block removed, as
graph_opt's ``Y_r``; :func:`graph_opt.core.loop.backend.linearised_information`), is compared with
graph_opt's ``Y_r`` in each frame (local, rotated, adjoint) and with the adjoint frame taken at
each edge's *to* vertex, ``sum_j E_j (x) Ad(T_j^-1)^T Phi_j Ad(T_j^-1)``: D (log-determinant
from a sparse LU) and T (trace) on every dataset, and, where ``N = l (n-1)`` is at most
``--dense-limit``, A, E and Etilde from all eigenvalues (dense ``eigvalsh``, the same routine
for every matrix). It prints the relative difference of each criterion from ``H_r``'s.
Run from the repository root:

    .venv/bin/python benchmarks/linearised_fim.py [MITb INTEL ...] [--dense-limit 3000]
                                                 [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from graph_opt.core.base.kiefer import ALL_CRITERIA, kiefer_mean
from graph_opt.core.graph import lie
from graph_opt.core.graph.graph_structure import is_connected
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.core.information.fim import Frame, fim_matrix
from graph_opt.core.linalg.gauged import BlockLaplacian
from graph_opt.core.loop import backend
from graph_opt.paper import DATA_DIR

DATASETS = ('MITb', 'INTEL', 'FRH', 'M3500', 'tinyGrid3D', 'smallGrid3D')
TO_ADJOINT = 'adjoint_at_to'


def _criteria(matrix: sp.spmatrix, dense: bool) -> dict[str, float]:
    """D and T of a sparse SPD matrix, and with ``dense`` every criterion from eigvalsh."""
    size = matrix.shape[0]
    if dense:
        eigenvalues = np.linalg.eigvalsh(matrix.toarray())
        return {c.value: kiefer_mean(eigenvalues, c) for c in ALL_CRITERIA}
    lu = splu(sp.csc_matrix(matrix), permc_spec='MMD_AT_PLUS_A', diag_pivot_thresh=0.0)
    log_det = float(np.sum(np.log(np.abs(lu.U.diagonal()))))
    return {'D': math.exp(log_det / size), 'T': float(matrix.diagonal().sum()) / size}


def _relabelled(graph: PoseGraph) -> PoseGraph:
    """The graph with its anchor as vertex 0 (the linearised Hessian drops vertex 0)."""
    if graph.anchor == 0:
        return graph
    assert graph.poses is not None
    order = np.arange(graph.node_count)
    order[[0, graph.anchor]] = [graph.anchor, 0]
    position = np.argsort(order)
    return PoseGraph.from_arrays(
        graph.group,
        np.arange(graph.node_count),
        graph.poses[order],
        position[graph.edges],
        graph.information,
    )


def compare(graph: PoseGraph, dense_limit: int) -> dict[str, object]:
    """Criteria of GTSAM's anchored Hessian at the truth and at its estimate, and of each
    frame's ``Y_r``, with relative differences."""
    graph = _relabelled(graph)
    assert graph.poses is not None
    group = graph.group
    truth = backend.pose_matrices(group, graph.poses)
    ends = graph.edges
    exact = lie.homogeneous_inverse(truth[ends[:, 0]]) @ truth[ends[:, 1]]
    size = graph.dof * (graph.node_count - 1)
    dense = size <= dense_limit
    started = time.perf_counter()
    noisy = backend.draw_measurements(
        group, truth, ends, graph.information, np.random.default_rng(0)
    )
    estimate = backend.optimise(group, ends, noisy, graph.information, truth)
    points = {
        'truth': backend.linearised_information(group, ends, exact, graph.information, truth),
        'estimate': backend.linearised_information(
            group, ends, noisy, graph.information, estimate
        ),
    }
    gtsam_seconds = time.perf_counter() - started
    ours: dict[str, dict[str, float]] = {
        frame.value: _criteria(fim_matrix(graph, frame).reduced, dense) for frame in Frame
    }
    adjoint = lie.se2_adjoint if group is Group.SE2 else lie.se3_adjoint
    to_inverse = adjoint(lie.homogeneous_inverse(truth[ends[:, 1]]))
    blocks = np.swapaxes(to_inverse, 1, 2) @ graph.information @ to_inverse
    at_to = BlockLaplacian(graph.node_count, ends, blocks, is_connected(graph.node_count, ends))
    ours[TO_ADJOINT] = _criteria(at_to.reduced, dense)
    result: dict[str, object] = {
        'nodes': graph.node_count,
        'size': size,
        'dense': dense,
        'gtsam_seconds': gtsam_seconds,
        'frames': ours,
    }
    for name, hessian in points.items():
        values = _criteria(hessian, dense)
        result[name] = {
            'criteria': values,
            'relative_difference': {
                frame: {k: (v[k] - values[k]) / abs(values[k]) for k in values}
                for frame, v in ours.items()
            },
        }
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('datasets', nargs='*', default=list(DATASETS))
    parser.add_argument('--dense-limit', type=int, default=3000)
    parser.add_argument('--json', type=Path, default=None)
    args = parser.parse_args()
    print(f'load average: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores')
    report = {}
    for name in args.datasets:
        started = time.perf_counter()
        graph = read_g2o(DATA_DIR / f'{name}.g2o')
        entry = compare(graph, args.dense_limit)
        report[name] = entry
        keys = [c.value for c in ALL_CRITERIA] if entry['dense'] else ['T', 'D']
        print(
            f'\n{name}: n={entry["nodes"]}, N={entry["size"]} '
            f'({time.perf_counter() - started:.1f} s)'
        )
        for point in ('truth', 'estimate'):
            data = entry[point]
            assert isinstance(data, dict)
            values = data['criteria']
            print(f'  H_r at the {point}: ' + ', '.join(f'{k} {values[k]:.6g}' for k in keys))
            for frame, diff in data['relative_difference'].items():
                cells = ', '.join(f'{k} {diff[k]:+.2e}' for k in keys)
                print(f'    {frame:>14}: {cells}')
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=2))


if __name__ == '__main__':
    main()
