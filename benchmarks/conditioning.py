"""Benchmark: `criteria --frame adjoint` against `--frame local`.

The adjoint frame (paper eq. 28) turns long lever arms into FIMs of condition beyond 1e15.
This measures, side by side in one process, the whole ``criteria`` computation
(:func:`graph_opt.core.criteria.analysis.analyse_graph`: FIM and Laplacian criteria and bounds) in
both frames on INTEL (adjoint FIM: E~ 6e12, E 6e-4) and on the synthetic stiff graph of the tests
(:func:`graph_opt.core.information.synthetic.stiff_lever_graph`, condition 2.5e17 at 60 vertices),
the two frames alternating, median of ``--repeat`` runs each. It reports the ratio adjoint / local
(target: at most 3), whether each result was certified, and for the synthetic graph (up to 1000
vertices) the largest relative error against the dense reference (all eigenvalues). Run from the
repository root:

    .venv/bin/python benchmarks/conditioning.py [--repeat 3] [--stiff-vertices 600] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time
from pathlib import Path

from graph_opt.core.base.blas import single_threaded_blas
from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion, kiefer_mean
from graph_opt.core.criteria.analysis import GraphReport, analyse_graph
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.graph.pose_graph import PoseGraph
from graph_opt.core.information.fim import Frame, fim_matrix
from graph_opt.core.information.synthetic import stiff_lever_graph
from graph_opt.core.linalg.gauged import Method
from graph_opt.paper import DATA_DIR

#: What ``--frame adjoint`` may cost, as a multiple of ``--frame local``.
TARGET_RATIO = 3.0
#: Largest synthetic graph checked against the dense ``O(N^3)`` reference.
MAX_REFERENCE_VERTICES = 1000


def _timed(graph: PoseGraph, frame: Frame) -> tuple[float, GraphReport]:
    start = time.perf_counter()
    report = analyse_graph(graph, frame)
    return time.perf_counter() - start, report


def _reference_error(graph: PoseGraph, report: GraphReport) -> float:
    """Largest relative error of the sparse path's FIM criteria against all eigenvalues."""
    lam = fim_matrix(graph, report.frame).eigenvalues(report.spectrum, Method.DENSE)
    return max(
        abs(report.fim[c] - kiefer_mean(lam, c)) / abs(kiefer_mean(lam, c)) for c in ALL_CRITERIA
    )


def measure(name: str, graph: PoseGraph, repeat: int, reference: bool) -> dict[str, object]:
    """Both frames on one graph, alternating, ``repeat`` times each."""
    seconds: dict[Frame, list[float]] = {Frame.LOCAL: [], Frame.ADJOINT: []}
    reports: dict[Frame, GraphReport] = {}
    for _ in range(repeat):
        for frame in (Frame.LOCAL, Frame.ADJOINT):
            took, reports[frame] = _timed(graph, frame)
            seconds[frame].append(took)
    median = {frame: statistics.median(times) for frame, times in seconds.items()}
    adjoint = reports[Frame.ADJOINT]
    condition = adjoint.fim[Criterion.ETILDE] / adjoint.fim[Criterion.E]
    row: dict[str, object] = {
        'graph': name,
        'nodes': graph.node_count,
        'edges': graph.edge_count,
        'adjoint_condition': condition,
        'seconds': {frame.value: times for frame, times in seconds.items()},
        'median_seconds': {frame.value: t for frame, t in median.items()},
        'ratio': median[Frame.ADJOINT] / median[Frame.LOCAL],
        'certified': {frame.value: not r.accuracy_notes for frame, r in reports.items()},
        'notes': {frame.value: r.accuracy_notes for frame, r in reports.items()},
    }
    if reference:
        row['max_relative_error'] = {
            frame.value: _reference_error(graph, r) for frame, r in reports.items()
        }
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument(
        '--stiff-vertices', type=int, default=600, help='vertices of the synthetic stiff graph'
    )
    parser.add_argument('--json', type=Path, default=None)
    args = parser.parse_args()
    graphs = [
        ('INTEL', read_g2o(DATA_DIR / 'INTEL.g2o'), False),
        (
            f'stiff_lever_graph({args.stiff_vertices})',
            stiff_lever_graph(args.stiff_vertices),
            args.stiff_vertices <= MAX_REFERENCE_VERTICES,
        ),
    ]
    rows = []
    with single_threaded_blas():
        for name, graph, reference in graphs:
            row = measure(name, graph, args.repeat, reference)
            rows.append(row)
            med = row['median_seconds']
            assert isinstance(med, dict)
            certified = row['certified']
            assert isinstance(certified, dict)
            line = (
                f'{name}: n={graph.node_count}, adjoint condition '
                f'{row["adjoint_condition"]:.1e}: median of {args.repeat} local '
                f'{med["local"]:.3f} s, adjoint {med["adjoint"]:.3f} s, ratio '
                f'{row["ratio"]:.2f} (target <= {TARGET_RATIO:g}); certified local '
                f'{certified["local"]}, adjoint {certified["adjoint"]}'
            )
            errors = row.get('max_relative_error')
            if isinstance(errors, dict):
                line += (
                    f'; max relative error vs dense reference: local {errors["local"]:.1e}, '
                    f'adjoint {errors["adjoint"]:.1e}'
                )
            print(line, flush=True)
    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else math.nan
    print(f'load average (1 min) at the end: {load:.2f} on {os.cpu_count()} cores')
    if args.json is not None:
        args.json.write_text(json.dumps({'rows': rows, 'load_average': load}, indent=1))


if __name__ == '__main__':
    main()
