"""Benchmark: graph_opt at scale, 1,000 to 1,000,000 vertices, side by side in one run.

Graphs come from the generators of :mod:`graph_opt.core.information.synthetic`: lawnmower grids
(``grid_world``), random walks with loop closures (``random_walk_world``: 1 m steps in a
square arena, a loop closure to the nearest vertex within 1.5 m at least 20 ids back,
information of two shapes scaled by a random factor per edge), chains and stars (hub the
anchor, or the last vertex). Each case runs in its own process, BLAS on one thread, so that
its peak resident memory is its own; the cases are:

- ``orderings``: one factorization of the reduced ``L`` (unit weights) by graph_opt's
  choice (:mod:`graph_opt.core.linalg.ordering`, ordering included), SuperLU's COLAMD and SuperLU's
  MMD(A^T A + A), with ``nnz(L)``;
- ``score``: cold ``score`` (a new ``CandidateScorer`` for the node's default settings,
  current criteria, one batch of 100 random candidates of the ``agreement`` generator), in
  seconds and in factorizations of ``L_r`` as
  :func:`graph_opt.commands.score.factorization_seconds` times them;
- ``criteria``: all five criteria of ``Y`` and ``L_gamma`` (``analyse_graph``, the
  ``criteria`` command) with the time of each part;
- ``laplacian_td``: T and D of ``L_gamma`` alone.

    .venv/bin/python benchmarks/scale.py [--quick] [--json out/scale.json]

prints the Markdown tables of docs/scale.md. ``--quick`` stops at 10,000 vertices.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

KINDS = ('grid', 'walk', 'chain', 'star', 'star_hub_last')


def make_graph(kind: str, n: int) -> Any:
    """The ``kind`` graph of about ``n`` vertices."""
    from graph_opt.core.information import synthetic

    if kind == 'grid':
        side = round(n**0.5)
        return synthetic.grid_world(side, side, seed=0)
    if kind == 'walk':
        return synthetic.random_walk_world(n, seed=0)
    if kind == 'chain':
        return synthetic.chain_graph(n)
    if kind == 'star':
        return synthetic.star_graph(n)
    if kind == 'star_hub_last':
        return synthetic.star_graph(n, hub_last=True)
    if kind == 'city10000':
        from graph_opt.core.graph.io import read_g2o

        return read_g2o(Path(__file__).resolve().parents[1] / 'graph_opt/data/city10000.g2o')
    raise ValueError(kind)


def _timed(run: Any) -> tuple[float, Any]:
    start = time.perf_counter()
    out = run()
    return time.perf_counter() - start, out


def case_orderings(kind: str, n: int, with_mmd: bool) -> dict[str, Any]:
    import qdldl  # noqa: F401 (imported before the clock starts)
    import scipy.sparse.linalg as spla

    from graph_opt.core.information.laplacian import laplacian_of_edges
    from graph_opt.core.linalg.block_factor import Factor
    from graph_opt.core.linalg.ordering import Ordering, choose_ordering, reduced_vertex_pattern

    graph = make_graph(kind, n)
    lap = laplacian_of_edges(graph.node_count, graph.gauge_edges, np.ones(graph.edge_count))
    reduced = lap.reduced
    row: dict[str, Any] = {
        'chosen': choose_ordering(
            reduced_vertex_pattern(graph.node_count, graph.gauge_edges)
        ).value
    }
    seconds, factor = _timed(lambda: lap.factor)
    row['graph_opt'] = [seconds, int(factor.lu.L.nnz)]
    for name, spec in (('colamd', 'COLAMD'), ('mmd', 'MMD_AT_PLUS_A')):
        if name == 'mmd' and not with_mmd:
            continue
        seconds, lu = _timed(
            lambda spec=spec: spla.splu(
                reduced, permc_spec=spec, diag_pivot_thresh=0.0, options={'SymmetricMode': True}
            )
        )
        row[name] = [seconds, int(lu.L.nnz)]
    seconds, factor = _timed(lambda: Factor(reduced, ordering=Ordering.AMD))
    row['amd'] = [seconds, int(factor.lu.L.nnz)]
    return row


def case_score(kind: str, n: int) -> dict[str, Any]:
    from graph_opt.commands.score import (
        factorization_seconds,
        random_candidates,
        timed_cold_score,
    )
    from graph_opt.ros.settings import settings_from_yaml

    graph = make_graph(kind, n)
    settings = settings_from_yaml(None)
    paths = random_candidates(graph, 100, 0)
    _, prepare, batch = timed_cold_score(graph, settings, paths)
    factorization = factorization_seconds(graph, settings)
    return {
        'prepare': prepare,
        'batch': batch,
        'factorization': factorization,
        'cold_factorizations': (prepare + batch) / factorization,
    }


def case_criteria(kind: str, n: int) -> dict[str, Any]:
    from graph_opt.core.base.kiefer import ALL_CRITERIA, kiefer_matrix_norms
    from graph_opt.core.information.fim import Frame, edge_information, fim_matrix
    from graph_opt.core.information.laplacian import laplacian_matrix

    graph = make_graph(kind, n)
    parts: dict[str, float] = {}
    start = time.perf_counter()
    phi = edge_information(graph, Frame.LOCAL)
    parts['edge information'] = time.perf_counter() - start
    operators = {
        'Y': lambda c: fim_matrix(graph, Frame.LOCAL),
        'L': lambda c: laplacian_matrix(graph, kiefer_matrix_norms(phi, c)),
    }
    for name, make in operators.items():
        shared = make(None) if name == 'Y' else None
        for c in ALL_CRITERIA:
            operator = shared if shared is not None else make(c)
            seconds, _ = _timed(lambda operator=operator: operator.factor)
            parts[f'{name} factorization'] = parts.get(f'{name} factorization', 0.0) + seconds
            seconds, _ = _timed(lambda operator=operator, c=c: operator.criterion(c))
            parts[f'{name} {c.value}'] = seconds
    parts['total'] = time.perf_counter() - start
    return parts


def case_laplacian_td(kind: str, n: int) -> dict[str, Any]:
    from graph_opt.core.base.kiefer import Criterion, kiefer_matrix_norms
    from graph_opt.core.information.fim import Frame, edge_information
    from graph_opt.core.information.laplacian import laplacian_matrix

    graph = make_graph(kind, n)
    start = time.perf_counter()
    phi = edge_information(graph, Frame.LOCAL)
    values = {}
    for c in (Criterion.T, Criterion.D):
        values[c.value] = laplacian_matrix(graph, kiefer_matrix_norms(phi, c)).criterion(c)
    return {'seconds': time.perf_counter() - start, **values}


CASES = {
    'orderings': case_orderings,
    'score': case_score,
    'criteria': case_criteria,
    'laplacian_td': case_laplacian_td,
}


def run_case(case: str, kind: str, n: int, extra: list[str]) -> dict[str, Any]:
    """One case in a child process: its JSON, wall seconds and peak RSS [MB]."""
    with tempfile.NamedTemporaryFile(suffix='.json', delete=False) as out:
        path = out.name
    command = [sys.executable, __file__, '--case', case, kind, str(n), path, *extra]
    start = time.perf_counter()
    child = subprocess.Popen(command)
    _, status, usage = os.wait4(child.pid, 0)
    child.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - start
    result: dict[str, Any] = {'case': case, 'kind': kind, 'n': n, 'wall': wall}
    result['peak_rss_mb'] = usage.ru_maxrss / 1024
    if child.returncode == 0:
        result.update(json.loads(Path(path).read_text()))
    else:
        result['error'] = f'exit {child.returncode}'
    os.unlink(path)
    print(json.dumps(result), file=sys.stderr, flush=True)
    return result


def _child(arguments: list[str]) -> None:
    from threadpoolctl import threadpool_limits

    case, kind, n, path, *extra = arguments
    with threadpool_limits(1):
        if case == 'orderings':
            result = case_orderings(kind, int(n), '--with-mmd' in extra)
        else:
            result = CASES[case](kind, int(n))
    Path(path).write_text(json.dumps(result))


def _s(seconds: float) -> str:
    return f'{seconds * 1e3:.3g} ms' if seconds < 1 else f'{seconds:.3g} s'


def tables(rows: list[dict[str, Any]]) -> str:
    """Markdown tables of all cases."""
    lines: list[str] = []
    pick = [r for r in rows if r['case'] == 'orderings' and 'error' not in r]
    if pick:
        lines += [
            '| graph | n | chosen for Y | graph_opt (order + factor) | AMD (qdldl) '
            '| SuperLU COLAMD | SuperLU MMD(AᵀA+A) |',
            '|---|---|---|---|---|---|---|',
        ]
        for r in pick:
            cells = [
                f'{_s(r[k][0])}, nnz(L) {r[k][1]:,}' if k in r else '-'
                for k in ('graph_opt', 'amd', 'colamd', 'mmd')
            ]
            lines.append(
                f'| {r["kind"]} | {r["n"]:,} | {r["chosen"]} | ' + ' | '.join(cells) + ' |'
            )
        lines.append('')
    pick = [r for r in rows if r['case'] == 'score']
    if pick:
        lines += [
            '| graph | n | prepare | batch of 100 | one factorization of L_r | cold in '
            'factorizations | peak RSS |',
            '|---|---|---|---|---|---|---|',
        ]
        for r in pick:
            if 'error' in r:
                lines.append(f'| {r["kind"]} | {r["n"]:,} | {r["error"]} | | | | |')
                continue
            lines.append(
                f'| {r["kind"]} | {r["n"]:,} | {_s(r["prepare"])} | {_s(r["batch"])} '
                f'| {_s(r["factorization"])} | {r["cold_factorizations"]:.2f} '
                f'| {r["peak_rss_mb"]:.0f} MB |'
            )
        lines.append('')
    pick = [r for r in rows if r['case'] == 'criteria']
    if pick:
        lines += [
            '| graph | n | total | factorizations (Y, L) | A (Y, L) | E (Y, L) | Ẽ (Y, L) '
            '| T, D (Y, L) | peak RSS |',
            '|---|---|---|---|---|---|---|---|---|',
        ]
        for r in pick:
            if 'error' in r:
                lines.append(f'| {r["kind"]} | {r["n"]:,} | {r["error"]} | | | | | | |')
                continue

            def pair(name: str, r: dict[str, Any] = r) -> str:
                return f'{_s(r[f"Y {name}"])}, {_s(r[f"L {name}"])}'

            td = sum(r[f'{m} {c}'] for m in 'YL' for c in ('T', 'D'))
            lines.append(
                f'| {r["kind"]} | {r["n"]:,} | {_s(r["total"])} | {pair("factorization")} '
                f'| {pair("A")} | {pair("E")} | {pair("Etilde")} | {_s(td)} '
                f'| {r["peak_rss_mb"]:.0f} MB |'
            )
        lines.append('')
    pick = [r for r in rows if r['case'] == 'laplacian_td']
    if pick:
        lines += ['| graph | n | T and D of L_gamma | peak RSS |', '|---|---|---|---|']
        for r in pick:
            cell = r.get('error') or _s(r['seconds'])
            lines.append(f'| {r["kind"]} | {r["n"]:,} | {cell} | {r["peak_rss_mb"]:.0f} MB |')
    return '\n'.join(lines)


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == '--case':
        _child(sys.argv[2:])
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='stop at 10,000 vertices')
    parser.add_argument('--cases', nargs='*', default=list(CASES), choices=list(CASES))
    parser.add_argument('--json', type=Path, default=Path('out/scale.json'))
    args = parser.parse_args()
    big = [1_000, 10_000] if args.quick else [1_000, 10_000, 100_000]
    plan: list[tuple[str, str, int, list[str]]] = []
    if 'orderings' in args.cases:
        for n in big[1:]:
            for kind in KINDS:
                mmd = n <= 10_000 or kind != 'walk'  # MMD: 45-50 s on the 100k walk
                plan.append(('orderings', kind, n, ['--with-mmd'] if mmd else []))
    if 'score' in args.cases:
        plan += [('score', 'city10000', 10_000, [])]
        plan += [('score', kind, n, []) for n in big for kind in ('grid', 'walk')]
    if 'criteria' in args.cases:
        # The chain's E~ of Y (ARPACK on a clustered top spectrum) took 43 s at 10,000.
        plan += [('criteria', 'chain', big[-2], [])]
        plan += [('criteria', kind, big[-1], []) for kind in KINDS if kind != 'chain']
    if 'laplacian_td' in args.cases:
        top = 10 * big[-1]
        plan += [('laplacian_td', kind, top, []) for kind in ('grid', 'walk', 'chain')]
    load = Path('/proc/loadavg').read_text().split()[:3] if Path('/proc/loadavg').exists() else []
    rows = [run_case(*item) for item in plan]
    load_end = Path('/proc/loadavg').read_text().split()[:3] if load else []
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({'load': [load, load_end], 'rows': rows}, indent=1))
    print(f'load average at start {" ".join(load)}, at end {" ".join(load_end)}')
    print(tables(rows))


if __name__ == '__main__':
    main()
