"""``simulate --task explore --noise`` one strategy per process, then one report and its plots.

The explore table of docs/closed_loop.md needs every strategy of a dataset; on the larger datasets
``fim`` (the exact ``Y`` of every expected graph) dominates and ``laplacian`` carries the same
cost again for its decision agreement, so running the strategies as separate processes lets
two cores work at once. Each ``run`` writes ``DIR/NAME.STRATEGY.pkl`` (the
:class:`~graph_opt.core.loop.exploration.ExplorationReport` of that strategy, with the first seed's
error trace, and the run's wall and user seconds); ``merge`` joins a dataset's parts into
``DIR/NAME.json``, the JSON ``simulate --json`` prints for all strategies, and with ``--plot``
writes the same figures as ``simulate --plot``. Settings are ``simulate``'s defaults
(node utility, 8 frontiers, ``utility_server`` parameters), noise seeds ``0 .. --seeds - 1``.
Run from the repository root:

    for s in fim laplacian nearest random; do
      .venv/bin/python benchmarks/explore_parts.py run FRH out --strategy $s &
    done; wait
    .venv/bin/python benchmarks/explore_parts.py merge FRH out --plot docs/figures/explore
    .venv/bin/python benchmarks/explore_table.py out FRH
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import resource
import sys
import time
from pathlib import Path

from graph_opt.commands.simulate import scoring_from_settings
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.loop.exploration import ExplorationReport, ExploreUtility, explore
from graph_opt.core.loop.strategies import Strategy

DATA = Path(__file__).resolve().parents[1] / 'graph_opt' / 'data'


def run(name: str, strategy: Strategy, directory: Path, seeds: int, budget: float | None) -> None:
    """Explore ``name`` with one strategy and pickle its report."""
    graph = read_g2o(DATA / f'{name}.g2o')
    start = time.perf_counter()
    report = explore(
        graph,
        [strategy],
        scoring_from_settings(graph, None),
        ExploreUtility.NODE,
        budget=budget,
        noise_seeds=list(range(seeds)),
        error_trace=True,
    )
    meta = {
        'wall': time.perf_counter() - start,
        'user': resource.getrusage(resource.RUSAGE_SELF).ru_utime,
        'load_at_end': os.getloadavg(),
        'budget': budget,
    }
    directory.mkdir(parents=True, exist_ok=True)
    (directory / f'{name}.{strategy.value}.pkl').write_bytes(pickle.dumps((report, meta)))
    print(name, strategy.value, json.dumps(meta), flush=True)


def merge(name: str, directory: Path, plot: Path | None) -> None:
    """Join the parts of ``name`` into ``DIR/NAME.json`` (and the figures)."""
    runs = {}
    agreement = None
    seeds: list[int] = []
    for strategy in Strategy:
        path = directory / f'{name}.{strategy.value}.pkl'
        if not path.exists():
            continue
        report, meta = pickle.loads(path.read_bytes())
        print(f'{name} {strategy.value}: {meta}', file=sys.stderr)
        runs.update(report.runs)
        seeds = report.seeds
        if strategy is Strategy.LAPLACIAN:
            agreement = report.decision_agreement
    merged = ExplorationReport(runs, agreement, seeds)
    if plot is not None:
        from graph_opt.plots.simulation import plot_exploration

        graph = read_g2o(DATA / f'{name}.g2o')
        for written in plot_exploration(graph, merged, plot, name):
            print(f'wrote {written}', file=sys.stderr)
    (directory / f'{name}.json').write_text(json.dumps(merged.as_json(), indent=1) + '\n')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('mode', choices=['run', 'merge'])
    parser.add_argument('name', help='bundled dataset (MITb, INTEL, FRH, M3500, ...)')
    parser.add_argument('directory', type=Path)
    parser.add_argument('--strategy', choices=[s.value for s in Strategy])
    parser.add_argument('--seeds', type=int, default=3)
    parser.add_argument('--budget', type=float, default=None, metavar='METRES')
    parser.add_argument('--plot', type=Path, default=None, metavar='DIR')
    args = parser.parse_args()
    if args.mode == 'run':
        if args.strategy is None:
            parser.error('run needs --strategy')
        run(args.name, Strategy(args.strategy), args.directory, args.seeds, args.budget)
    else:
        merge(args.name, args.directory, args.plot)


if __name__ == '__main__':
    main()
