"""Benchmark: the paper's way against graph_opt's, side by side in one run.

For each dataset, in its own process (so peak memory is its own), at the whole graph:

1. the paper's way: dense ``eigvalsh`` of ``Y_r`` and networkx's Laplacian spectra of the
   four weighted graphs (as in the authors' published code);
2. exact sparse criteria of ``Y`` (factorization, selected inversion, Lanczos);
3. the sparse weighted Laplacians from scratch;
4. incremental: the last growth step scored from the previous step's state (its
   factorizations, trace of inverse and eigenvectors, kept by
   :class:`graph_opt.core.scoring.incremental.ExtensionScorer`), i.e. step k reusing step k-1; the
   time to build that state is reported separately (``previous_step_state_seconds``).

All five criteria each time; medians of ``--repeat`` runs. Also: the whole growth
experiment on ``L_gamma`` (incremental, every step) where the graph is small enough for its
dense inverses, 100 candidate paths scored (D-opt gain) per second, and peak RSS.

    .venv/bin/python benchmarks/speed.py [--datasets MITb INTEL ...] [--json out/speed.json]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

DATASETS = ['MITb', 'INTEL', 'garage', 'M3500', 'city10000', 'grid100k']
#: Above this many unknowns a dense eigendecomposition is not attempted (memory, hours).
DENSE_LIMIT = 12000
#: Largest graph whose whole growth experiment is run (dense inverses are n x n).
GROWTH_LIMIT = 2000


def _median_seconds(run: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def _load(name: str):  # type: ignore[no-untyped-def]
    from graph_opt.core.graph.io import read_g2o
    from graph_opt.core.information.synthetic import grid_world
    from graph_opt.paper import DATA_DIR

    if name == 'grid100k':
        return grid_world(316, 317)
    return read_g2o(DATA_DIR / f'{name}.g2o')


def _paths(graph, count: int, length: float, seed: int = 0) -> list[np.ndarray]:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    start = graph.poses[-1, :2]
    out = []
    for _ in range(count):
        angle = rng.uniform(-np.pi, np.pi)
        d = np.array([np.cos(angle), np.sin(angle)])
        out.append(np.array([start, start + 0.5 * length * d, start + length * d]))
    return out


def measure(name: str, repeat: int) -> dict[str, object]:
    """All timings of one dataset (run inside a dedicated process)."""
    import networkx as nx

    from graph_opt.core.base.blas import single_threaded_blas
    from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion, kiefer_matrix_norms
    from graph_opt.core.criteria.analysis import fim_criteria, laplacian_criteria
    from graph_opt.core.growth.experiment import run_experiment
    from graph_opt.core.information import edge_weights
    from graph_opt.core.information.fim import fim_matrix
    from graph_opt.core.scoring.candidate_model import ExpectedGraphModel
    from graph_opt.core.scoring.candidates import CandidateScorer, Utility
    from graph_opt.core.scoring.incremental import ExtensionScorer

    graph = _load(name)
    n, m, dof = graph.node_count, graph.edge_count, graph.dof
    row: dict[str, object] = {'dataset': name, 'nodes': n, 'edges': m, 'fim_size': dof * (n - 1)}
    with single_threaded_blas():
        if dof * (n - 1) <= DENSE_LIMIT:
            reduced = fim_matrix(graph).reduced.toarray()
            phi = graph.information
            weighted = []
            for c in (Criterion.ETILDE, Criterion.D, Criterion.A, Criterion.E):
                g = nx.Graph()
                g.add_nodes_from(range(n))
                for (i, k), w in zip(graph.edges, kiefer_matrix_norms(phi, c), strict=True):
                    g.add_edge(int(i), int(k), weight=float(w))
                weighted.append(g)

            def papers_way() -> None:
                np.linalg.eigvalsh(reduced)
                for g in weighted:
                    nx.laplacian_spectrum(g, weight='weight')

            row['paper_seconds'] = _median_seconds(papers_way, 1)
            del reduced
        else:
            row['paper_seconds'] = None
        row['fim_sparse_seconds'] = _median_seconds(lambda: fim_criteria(graph), repeat)
        row['laplacian_sparse_seconds'] = _median_seconds(
            lambda: laplacian_criteria(graph), repeat
        )

        previous = graph.induced_by_first(n - 1)
        last = graph.edges[(graph.edges == n - 1).any(axis=1)]
        weights_all = {c: kiefer_matrix_norms(graph.information, c) for c in ALL_CRITERIA}
        keep = (graph.edges < n - 1).all(axis=1)

        step_scorer = ExtensionScorer(
            n - 1, previous.edges, {c: w[keep] for c, w in weights_all.items()}
        )
        row['previous_step_state_seconds'] = _median_seconds(step_scorer.current, 1)

        def incremental_step() -> None:
            for base in step_scorer.bases.values():
                base.__dict__.pop('_inverse_columns', None)
            step_scorer.extended(1, last, {c: w[~keep] for c, w in weights_all.items()})

        row['incremental_step_seconds'] = _median_seconds(incremental_step, repeat)

        if n <= GROWTH_LIMIT:
            row['growth_experiment_seconds'] = _median_seconds(
                lambda: run_experiment(graph, laplacian_only=True), 1
            )
        else:
            row['growth_experiment_seconds'] = None

        if graph.poses is not None:
            width = 2 if dof == 3 else 3
            steps = np.linalg.norm(np.diff(graph.poses[:, :width], axis=0), axis=1)
            spacing = float(np.median(steps[steps > 0]))
            info = np.median(graph.information, axis=0)
            model = ExpectedGraphModel(
                node_spacing=spacing,
                odometry_information=info,
                loop_closure_radius=2 * spacing,
                loop_closure_information=info,
            )
            paths = _paths(graph, 100, 10 * spacing)
            edge_weights.forget()
            scorer = CandidateScorer(graph, [Criterion.D], model)
            start = time.perf_counter()
            scorer.current()
            row['graph_update_seconds'] = time.perf_counter() - start

            def cold() -> object:
                edge_weights.forget()  # nothing kept from an earlier scorer of this graph
                return CandidateScorer(graph, [Criterion.D], model).score(paths, Utility.GAIN)

            row['candidates_100_seconds'] = _median_seconds(cold, repeat)
            row['candidates_100_warm_seconds'] = _median_seconds(
                lambda: scorer.score(paths, Utility.GAIN), repeat
            )
    row['peak_rss_mb'] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return row


def _ratio(a: object, b: object) -> str:
    if isinstance(a, float) and isinstance(b, float) and b > 0:
        return f'{a / b:,.0f}x'
    return '-'


def _seconds(value: object) -> str:
    if not isinstance(value, float):
        return 'not run'
    return f'{value * 1e3:.1f} ms' if value < 1 else f'{value:.2f} s'


def table(rows: list[dict[str, object]]) -> str:
    """The README's markdown table."""
    lines = [
        '| dataset | n | m | (1) paper | (2) sparse Y | (3) sparse L_γ | (4) incremental '
        '| (1)/(4) | (2)/(4) | (3)/(4) | growth experiment | 100 candidates (cold / warm) '
        '| peak RSS |',
        '|---|---|---|---|---|---|---|---|---|---|---|---|---|',
    ]
    for r in rows:
        inc = r['incremental_step_seconds']
        lines.append(
            f'| {r["dataset"]} | {r["nodes"]} | {r["edges"]} | {_seconds(r["paper_seconds"])} '
            f'| {_seconds(r["fim_sparse_seconds"])} | {_seconds(r["laplacian_sparse_seconds"])} '
            f'| {_seconds(inc)} | {_ratio(r["paper_seconds"], inc)} '
            f'| {_ratio(r["fim_sparse_seconds"], inc)} '
            f'| {_ratio(r["laplacian_sparse_seconds"], inc)} '
            f'| {_seconds(r["growth_experiment_seconds"])} '
            f'| {_seconds(r.get("candidates_100_seconds"))} / '
            f'{_seconds(r.get("candidates_100_warm_seconds"))} '
            f'| {r["peak_rss_mb"]:.0f} MB |'
        )
    return '\n'.join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--datasets', nargs='*', default=DATASETS)
    parser.add_argument('--repeat', type=int, default=5)
    parser.add_argument('--json', type=Path, default=Path('out/speed.json'))
    parser.add_argument('--one', help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(measure(args.one, args.repeat)))
        return
    rows = []
    for name in args.datasets:
        done = subprocess.run(
            [sys.executable, __file__, '--one', name, '--repeat', str(args.repeat)],
            capture_output=True,
            text=True,
            check=True,
        )
        rows.append(json.loads(done.stdout.strip().splitlines()[-1]))
        print(table(rows[-1:]).splitlines()[-1], file=sys.stderr)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(rows, indent=1))
    print(table(rows))


if __name__ == '__main__':
    main()
