"""Benchmark: the whole growth experiment on the Laplacian side.

Runs ``experiment --laplacian-only`` on a bundled dataset (every step, all five criteria) the
given number of times in one process and prints the median wall time, next to the paper's
reported time for the same Laplacian work. With ``--chain N`` it runs the whole ``experiment``
(both sides, every step) on an ``N``-vertex SE(2) odometry chain
(:func:`graph_opt.core.information.synthetic.chain_graph`; target: 3,000 vertices in 30 s) and
prints each side's time, the self-checks' part and the load average; with ``--varying`` also on
the same chain with each edge's information scaled by a factor in ``[0.5, 2]``, and the ratio of
the two (target: within 1.5x). Run from the repository root:

    .venv/bin/python benchmarks/experiment_speed.py [DATASET] [--repeat N] [--json OUT]
    .venv/bin/python benchmarks/experiment_speed.py --chain 3000 [--varying] [--repeat N]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from graph_opt.core.base.blas import single_threaded_blas
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.growth.experiment import run_experiment
from graph_opt.core.information.synthetic import chain_graph
from graph_opt.paper import DATA_DIR
from graph_opt.paper.table import PAPER_TABLE


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('dataset', nargs='?', default='MITb')
    parser.add_argument('--repeat', type=int, default=5)
    parser.add_argument('--json', type=Path, default=None)
    parser.add_argument('--chain', type=int, default=None, metavar='N', help='an N-vertex chain')
    parser.add_argument(
        '--varying', action='store_true', help='--chain also with per-edge varying information'
    )
    args = parser.parse_args()
    if args.chain is not None:
        constant = chain(args.chain, args.repeat, args.json)
        if args.varying:
            out = None if args.json is None else args.json.with_suffix('.varying.json')
            varying = chain(args.chain, args.repeat, out, varying=True)
            print(
                f'chain {args.chain}: varying information {varying:.1f} s against constant '
                f'{constant:.1f} s: {varying / constant:.2f}x (target: within 1.5x)'
            )
        return
    graph = read_g2o(DATA_DIR / f'{args.dataset}.g2o')
    times = []
    with single_threaded_blas():
        for _ in range(args.repeat):
            start = time.perf_counter()
            run_experiment(graph, every=1, laplacian_only=True)
            times.append(time.perf_counter() - start)
    median = statistics.median(times)
    result = {
        'dataset': args.dataset,
        'nodes': graph.node_count,
        'repeat': args.repeat,
        'seconds': times,
        'median_seconds': median,
    }
    paper = PAPER_TABLE.get(args.dataset)
    line = f'{args.dataset}: experiment --laplacian-only, every step: median {median:.2f} s'
    if paper is not None:
        result['paper_laplacian_seconds'] = paper.laplacian_minutes * 60
        line += f' over {args.repeat} runs (paper: {paper.laplacian_minutes * 60:.0f} s)'
    print(line)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1))


def _load() -> str:
    path = Path('/proc/loadavg')
    return ' '.join(path.read_text().split()[:3]) if path.exists() else '?'


def chain(n: int, repeat: int, out: Path | None, varying: bool = False) -> float:
    """The whole experiment (both sides, every step) on an ``n``-vertex chain; its median."""
    graph = chain_graph(n, varying=varying)
    label = f'chain {n}' + (' (varying information)' if varying else '')
    rows = []
    with single_threaded_blas():
        for _ in range(repeat):
            load = _load()
            start = time.perf_counter()
            result = run_experiment(graph, every=1)
            wall = time.perf_counter() - start
            rows.append({'wall': wall, 'seconds': result.seconds, 'load': [load, _load()]})
            certified = not result.uncertified_steps()
            sides = result.seconds
            print(
                f'{label}: experiment, every step: {wall:.1f} s wall (Y {sides["fim"]:.1f} s '
                f'of which checks {sides["fim_checks"]:.2f} s, L_gamma {sides["laplacian"]:.1f} '
                f's of which checks {sides["laplacian_checks"]:.2f} s), every step certified: '
                f'{certified}; load {load} -> {_load()}'
            )
    median = statistics.median(row['wall'] for row in rows)
    print(f'{label}: median {median:.1f} s over {repeat} runs (target 30 s at 3,000 vertices)')
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        record = {'chain': n, 'varying': varying, 'runs': rows, 'median_seconds': median}
        out.write_text(json.dumps(record, indent=1))
    return median


if __name__ == '__main__':
    main()
