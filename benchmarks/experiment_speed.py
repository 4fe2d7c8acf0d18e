"""Benchmark: the whole growth experiment on the Laplacian side (issue 2's speed target).

Runs ``experiment --laplacian-only`` on a bundled dataset (every step, all five criteria) the
given number of times in one process and prints the median wall time, next to the paper's
reported time for the same Laplacian work. Run from the repository root:

    .venv/bin/python benchmarks/experiment_speed.py [DATASET] [--repeat N] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from graph_opt.commands.threads import single_threaded_blas
from graph_opt.core.experiment import run_experiment
from graph_opt.core.io import read_g2o
from graph_opt.paper import DATA_DIR
from graph_opt.paper.table import PAPER_TABLE


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('dataset', nargs='?', default='MITb')
    parser.add_argument('--repeat', type=int, default=5)
    parser.add_argument('--json', type=Path, default=None)
    args = parser.parse_args()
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


if __name__ == '__main__':
    main()
