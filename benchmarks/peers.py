"""Benchmark: scoring candidates under D, graph_opt against its peers, side by side (issue 10).

For each dataset, in one process with BLAS on one thread, on the whole graph and one batch of
random candidates (the ``agreement`` generator, the dataset's median edge FIM, as
``python -m graph_opt score --random``), every method scores the same expected graphs (the
geometry of :class:`graph_opt.core.scoring.candidates.CandidateScorer`):

1. the paper authors' method (as in their active_graph_slam exploration node): a networkx
   copy of the graph per candidate, the new edges weighted by the D-opt of their FIM from a
   dense eigendecomposition, the anchored Laplacian from networkx and a dense ``slogdet``;
2. the sparse rebuild: each expected graph's reduced Laplacian assembled (its upper triangle,
   as graph_opt assembles it) and re-factored by the sparse ``L D L^T`` graph_opt itself uses
   (``qdldl``, its AMD order included), its log-determinant from the pivots ``D``: the fastest
   rebuild available here, so the ratios do not flatter graph_opt;
3. graph_opt, ``cold`` (a new :class:`CandidateScorer`: factorization included),
   ``prepared`` (the graph state built, a first batch) and ``warm`` (the same batch again).

D of every candidate is checked equal across methods (largest relative difference
reported). Costs are per candidate, also in units of one factorization of the current
reduced ``L_gamma`` (``qdldl`` through graph_opt's ``Factor``, as the ``score`` command times
it) and of one solve with it. Each run of graph_opt starts with nothing kept from an earlier
scorer (``edge_weights.forget()``).
The authors' method is dense ``O(n^3)`` per candidate, so it scores only the first
``--authors-candidates`` candidates on graphs above 2,000 vertices.

    .venv/bin/python benchmarks/peers.py [--datasets MITb INTEL M3500 city10000]
        [--candidates 100] [--repeat 3] [--json out/peers.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from live_server import machine  # noqa: E402

DATASETS = ['MITb', 'INTEL', 'M3500', 'city10000']
#: Above this many vertices the dense authors' method scores only a few candidates.
DENSE_ALL_LIMIT = 2000


def _median_seconds(run: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def _factor(upper: Any) -> Any:
    """graph_opt's factorization of a reduced scalar ``L_r`` given its upper triangle."""
    from graph_opt.core.linalg.block_factor import Factor
    from graph_opt.core.linalg.ordering import Ordering

    return Factor(upper, ordering=Ordering.AMD, upper=True)


def authors_d(graph: Any, extension: Any, base: Any) -> float:
    """D of one expected graph the authors' way: networkx copy, dense anchored ``slogdet``."""
    import networkx as nx

    from graph_opt.core.base.kiefer import Criterion, kiefer_matrix_norms

    copy = nx.Graph(base)
    n = graph.node_count
    for k in range(extension.ids.size):
        copy.add_node(n + k)
    for (i, j), info in zip(extension.edges, extension.information, strict=True):
        # One dense eigendecomposition per new edge for its weight (D-opt of its FIM).
        weight = float(kiefer_matrix_norms(info[None], Criterion.D)[0])
        copy.add_edge(int(i), int(j), weight=weight)
    order = sorted(copy.nodes)
    laplacian = nx.laplacian_matrix(copy, nodelist=order, weight='weight')
    anchored = laplacian[1:, 1:].toarray()
    sign, log_det = np.linalg.slogdet(anchored)
    return float(np.exp(log_det / anchored.shape[0])) if sign > 0 else 0.0


def rebuild_d(graph: Any, extension: Any, weights: Any) -> float:
    """D of one expected graph by a sparse rebuild: assemble the upper triangle of ``L_r``,
    factor it with ``qdldl`` (AMD), sum the logs of the pivots."""
    import qdldl

    from graph_opt.core.base.kiefer import Criterion, kiefer_matrix_norms
    from graph_opt.core.linalg.gauged import scalar_reduced_upper

    n = graph.node_count + extension.ids.size
    edges = np.vstack([graph.edges, extension.edges])
    new = kiefer_matrix_norms(extension.information, Criterion.D)
    upper = scalar_reduced_upper(n, edges, np.concatenate([weights, new]))
    pivots = qdldl.Solver(upper, upper=True).factors()[1]
    return float(np.exp(np.log(pivots).sum() / (n - 1)))


def measure(name: str, candidates: int, repeat: int, authors_count: int) -> dict[str, Any]:
    """All timings of one dataset."""
    import networkx as nx

    from graph_opt.commands.score import random_candidates
    from graph_opt.core.base.kiefer import Criterion, kiefer_matrix_norms
    from graph_opt.core.graph.io import read_g2o
    from graph_opt.core.information import edge_weights
    from graph_opt.core.information.laplacian import laplacian_matrix
    from graph_opt.core.scoring.agreement import dataset_model, typical_spacing
    from graph_opt.core.scoring.candidates import CandidateScorer, Utility
    from graph_opt.paper import DATA_DIR

    graph = read_g2o(DATA_DIR / f'{name}.g2o')
    assert graph.anchor == 0, f'{name}: the rebuilds drop vertex 0, not the anchor'
    spacing = typical_spacing(graph)
    model = dataset_model(graph, spacing, 2.0 * spacing)
    paths = random_candidates(graph, candidates, 0)
    criteria = [Criterion.D]
    weights = kiefer_matrix_norms(graph.information, Criterion.D)
    upper = laplacian_matrix(graph, weights).reduced_upper
    factorization = _median_seconds(lambda: _factor(upper), 5)
    lu = _factor(upper).lu
    rhs = np.random.default_rng(0).standard_normal(upper.shape[0])
    solve = _median_seconds(lambda: lu.solve(rhs), 21)

    def cold_scorer() -> CandidateScorer:
        edge_weights.forget()  # nothing kept from an earlier scorer of this graph
        return CandidateScorer(graph, criteria, model)

    def prepared_scorer() -> CandidateScorer:
        scorer = cold_scorer()
        scorer.current()
        return scorer

    extensions = prepared_scorer().extensions(paths)
    values = prepared_scorer().score(paths, Utility.ABSOLUTE)[:, 0]

    cold = _median_seconds(lambda: cold_scorer().score(paths, Utility.ABSOLUTE), repeat)
    prepared_times = []
    for _ in range(repeat):
        scorer = prepared_scorer()
        start = time.perf_counter()
        scorer.score(paths, Utility.ABSOLUTE)
        prepared_times.append(time.perf_counter() - start)
    prepared = statistics.median(prepared_times)
    warm = _median_seconds(lambda: scorer.score(paths, Utility.ABSOLUTE), repeat)

    rebuild_times, rebuild_values = [], []
    for extension in extensions:
        start = time.perf_counter()
        rebuild_values.append(rebuild_d(graph, extension, weights))
        rebuild_times.append(time.perf_counter() - start)

    base = nx.Graph()
    base.add_nodes_from(range(graph.node_count))
    for (i, j), w in zip(graph.edges, weights, strict=True):
        base.add_edge(int(i), int(j), weight=float(w))
    count = len(extensions) if graph.node_count <= DENSE_ALL_LIMIT else authors_count
    authors_times, authors_values = [], []
    for extension in extensions[:count]:
        start = time.perf_counter()
        authors_values.append(authors_d(graph, extension, base))
        authors_times.append(time.perf_counter() - start)

    def rel(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.max(np.abs(a - b) / np.abs(b)))

    per = {
        'authors': statistics.median(authors_times),
        'rebuild': statistics.median(rebuild_times),
        'cold': cold / len(paths),
        'prepared': prepared / len(paths),
        'warm': warm / len(paths),
    }
    return {
        'dataset': name,
        'nodes': graph.node_count,
        'edges': graph.edge_count,
        'candidates': len(paths),
        'authors_candidates': count,
        'loop_closures': int(sum(e.loop_closure_count for e in extensions)),
        'factorization_seconds': factorization,
        'solve_seconds': solve,
        'batch_seconds': {'cold': cold, 'prepared': prepared, 'warm': warm},
        'per_candidate_seconds': per,
        'per_candidate_factorizations': {k: v / factorization for k, v in per.items()},
        'per_candidate_solves': {k: v / solve for k, v in per.items()},
        'batch_factorizations': {
            'cold': cold / factorization,
            'prepared': prepared / factorization,
            'warm': warm / factorization,
        },
        'd_max_relative_difference': {
            'rebuild': rel(np.array(rebuild_values), values),
            'authors': rel(np.array(authors_values), values[:count]),
        },
    }


def _ms(seconds: float) -> str:
    return f'{seconds * 1e3:.3g} ms' if seconds < 1 else f'{seconds:.3g} s'


def table(rows: list[dict[str, Any]]) -> str:
    """The README's tables: ratios first, then the absolute figures."""
    lines = [
        '| graph | authors / graph_opt (prepared) | rebuild / graph_opt (cold / prepared) '
        '| graph_opt batch of '
        f'{rows[0]["candidates"]} (cold / prepared / warm) in factorizations '
        '| graph_opt per candidate (prepared) in solves | D equal to |',
        '|---|---|---|---|---|---|',
    ]
    for r in rows:
        per, fac = r['per_candidate_seconds'], r['batch_factorizations']
        sol = r['per_candidate_solves']
        diff = max(r['d_max_relative_difference'].values())
        lines.append(
            f'| {r["dataset"]} | {per["authors"] / per["prepared"]:,.0f}x '
            f'| {per["rebuild"] / per["cold"]:,.0f}x / {per["rebuild"] / per["prepared"]:,.0f}x '
            f'| {fac["cold"]:.2f} / {fac["prepared"]:.2f} / {fac["warm"]:.2f} '
            f'| {sol["prepared"]:.1f} | {diff:.0e} |'
        )
    lines += [
        '',
        '| graph | n | one factorization of L_r | one solve | authors per candidate | rebuild per '
        'candidate | graph_opt per candidate (cold / prepared / warm) |',
        '|---|---|---|---|---|---|---|',
    ]
    for r in rows:
        per = r['per_candidate_seconds']
        lines.append(
            f'| {r["dataset"]} | {r["nodes"]} | {_ms(r["factorization_seconds"])} '
            f'| {_ms(r["solve_seconds"])} | {_ms(per["authors"])} '
            f'(of {r["authors_candidates"]}) | {_ms(per["rebuild"])} '
            f'| {_ms(per["cold"])} / {_ms(per["prepared"])} / {_ms(per["warm"])} |'
        )
    return '\n'.join(lines)


def main() -> None:
    from graph_opt.core.base.blas import single_threaded_blas

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--datasets', nargs='*', default=DATASETS)
    parser.add_argument('--candidates', type=int, default=100)
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument(
        '--authors-candidates',
        type=int,
        default=2,
        help='candidates scored the dense way on graphs above 2,000 vertices',
    )
    parser.add_argument('--json', type=Path, default=Path('out/peers.json'))
    args = parser.parse_args()
    rows = []
    with single_threaded_blas():
        for name in args.datasets:
            rows.append(measure(name, args.candidates, args.repeat, args.authors_candidates))
            print(json.dumps(rows[-1]['per_candidate_factorizations']), file=sys.stderr)
    report = {'machine': machine(), 'rows': rows}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=1))
    print(table(rows))
    print(f'\nmachine: {report["machine"]}')


if __name__ == '__main__':
    main()
