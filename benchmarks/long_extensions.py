"""Benchmark: seconds per explore decision of the incremental scorer, before and after the
long-extension routes (:mod:`graph_opt.core.scoring.long_extensions`), beside the rebuild.

The states are those the ``laplacian`` strategy meets in ``simulate --task explore`` on the
dataset (its first ``--decisions`` decisions, default settings). At each state with two or more
candidates, in one process and in turn (median of ``--repeats``):

* ``dense``: the incremental scorer with every extension in the padded dense stack (the
  scorer before the long routes: ``LONG_NEW_VERTICES`` set past any candidate);
* ``long``: the incremental scorer as it is (long extensions banded or refactored);
* ``rebuild``: ``CandidateScorer(..., Scoring.REBUILD)``, every expected graph built and
  scored from scratch (the reference).

Each timing is the node's whole decision (scorer construction, current criteria, the batch).
It prints per state the times and the largest relative difference of ``dense`` and ``long``
from ``rebuild``, then medians and totals, whether any decision changed, and the load.
``--routes`` also times both long routes on every long candidate (CPU seconds) against
``t^3 / (nnz(L) + k)``, the ratio :data:`~graph_opt.core.scoring.long_extensions.BANDED_WORK_RATIO`
is set from. Run from the repository root:

    .venv/bin/python benchmarks/long_extensions.py [MITb] [--decisions 30] [--routes]
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

import graph_opt.core.scoring.batched_extensions as batched_extensions
import graph_opt.core.scoring.long_extensions as long_extensions
from graph_opt.core.base.kiefer import Criterion
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.graph.pose_graph import FloatArray, PoseGraph
from graph_opt.core.loop.exploration import ExploreUtility, explore_decider, run_exploration
from graph_opt.core.loop.roadmap import Candidate, Roadmap
from graph_opt.core.loop.strategies import DecisionScoring, Strategy, laplacian_utilities
from graph_opt.core.scoring.candidate_geometry import extension_batch
from graph_opt.core.scoring.candidates import CandidateScorer, Scoring

DATA = Path(__file__).resolve().parents[1] / 'graph_opt' / 'data'


class _Stop(Exception):
    pass


def explore_states(
    graph: PoseGraph, scoring: DecisionScoring, limit: int
) -> list[tuple[PoseGraph, list[Candidate]]]:
    """The first ``limit`` decision states of the ``laplacian`` strategy's exploration."""
    states: list[tuple[PoseGraph, list[Candidate]]] = []
    inner = explore_decider(Strategy.LAPLACIAN, scoring, ExploreUtility.NODE)

    class Recorder:
        def choose(self, state: PoseGraph, candidates: list[Candidate]) -> int:
            states.append((state, list(candidates)))
            if len(states) >= limit:
                raise _Stop
            return inner.choose(state, candidates)

    try:
        run_exploration(Roadmap.of(graph), Strategy.LAPLACIAN, scoring, decider=Recorder())
    except _Stop:
        pass
    return states


def rebuilt_utilities(
    graph: PoseGraph, candidates: list[Candidate], scoring: DecisionScoring
) -> FloatArray:
    """The node's utilities with every expected graph rebuilt (``Scoring.REBUILD``)."""
    scorer = CandidateScorer(
        graph, scoring.criteria, scoring.model, scoring.frame, scoring.spectrum, Scoring.REBUILD
    )
    return scorer.score([c.points for c in candidates], scoring.utility)


def timed(
    function: Callable[..., FloatArray], repeats: int, *args: object
) -> tuple[float, FloatArray]:
    """Median wall seconds of ``function(*args)`` and its last value."""
    seconds = []
    value = np.zeros(0)
    for _ in range(repeats):
        start = time.perf_counter()
        value = function(*args)
        seconds.append(time.perf_counter() - start)
    return float(np.median(seconds)), value


def decisions(states: list, scoring: DecisionScoring, repeats: int) -> None:
    """Print the three scorers' seconds per decision, side by side."""
    long_limit = batched_extensions.LONG_NEW_VERTICES
    times: dict[str, list[float]] = {'dense': [], 'long': [], 'rebuild': []}
    worst = {'dense': 0.0, 'long': 0.0}
    changed = 0
    print('state vertices candidates   dense    long  rebuild  [s]   rel. diff dense / long')
    for i, (graph, candidates) in enumerate(states):
        if len(candidates) < 2:
            continue
        state = (graph, candidates, scoring)
        batched_extensions.LONG_NEW_VERTICES = 1 << 62
        try:
            dense, dense_values = timed(laplacian_utilities, repeats, *state)
        finally:
            batched_extensions.LONG_NEW_VERTICES = long_limit
        long, long_values = timed(laplacian_utilities, repeats, *state)
        rebuild, want = timed(rebuilt_utilities, repeats, *state)
        scale = np.maximum(np.abs(want), 1e-300)
        diffs = {
            'dense': float(np.max(np.abs(dense_values - want) / scale)),
            'long': float(np.max(np.abs(long_values - want) / scale)),
        }
        for name in worst:
            worst[name] = max(worst[name], diffs[name])
        changed += int(np.argmax(dense_values[:, 0]) != np.argmax(long_values[:, 0]))
        for name, value in (('dense', dense), ('long', long), ('rebuild', rebuild)):
            times[name].append(value)
        print(
            f'{i:5d} {graph.node_count:8d} {len(candidates):10d} {dense:7.4f} {long:7.4f} '
            f'{rebuild:8.4f}        {diffs["dense"]:.1e} / {diffs["long"]:.1e}'
        )
    print(f'{len(times["long"])} decisions scored')
    for name, values in times.items():
        print(f'{name:8s} median {np.median(values):.4f} s, total {np.sum(values):.3f} s')
    print(
        f'largest rel. difference from rebuild: dense {worst["dense"]:.1e}, '
        f'long {worst["long"]:.1e}; decisions changed dense -> long: {changed}'
    )


def routes(states: list, scoring: DecisionScoring, repeats: int) -> None:
    """CPU seconds of both long routes on every long candidate, by predicted work ratio."""
    rows = []
    for graph, candidates in states:
        if len(candidates) < 2:
            continue
        scorer = CandidateScorer(
            graph, scoring.criteria, scoring.model, scoring.frame, scoring.spectrum
        )
        scorer.current()
        extensions = scorer._extensions
        assert extensions is not None
        batch = extension_batch(
            graph, [c.points for c in candidates], scoring.model, scorer._index, scorer.bounds
        )
        weights = scorer._weights(batch)[Criterion.D]
        edges = scorer._gauged(batch.edges)
        base = extensions.bases[Criterion.D]
        block = extensions._partial(Criterion.D)
        lu = base.factor.lu
        assert lu is not None
        n = graph.node_count
        for j in range(batch.counts.size):
            part = batched_extensions.batch_subset(
                np.array([j]), batch.counts, edges, batch.candidate, weights
            )
            if part[0][0] <= long_extensions.LONG_NEW_VERTICES:
                continue
            seconds = {}
            for route in long_extensions.LongRoute:
                runs = []
                for _ in range(repeats):
                    start = time.process_time()
                    long_extensions.long_log_dets(block, base, *part, route)
                    runs.append(time.process_time() - start)
                seconds[route] = float(np.median(runs))
            old = part[1][part[1] < n]
            touched = np.unique(old[old != 0]).size
            k = int(part[0][0])
            rows.append((touched**3 / (lu.L.nnz + k), n, k, touched, seconds))
    rows.sort(key=lambda r: r[0])
    print('t^3/(nnz+k)  vertices    k    t   banded  rebuild [ms CPU]')
    for ratio, n, k, touched, seconds in rows[:: max(1, len(rows) // 30)]:
        banded, rebuilt = (1e3 * seconds[r] for r in long_extensions.LongRoute)
        print(f'{ratio:11.1f} {n:9d} {k:4d} {touched:4d} {banded:8.2f} {rebuilt:8.2f}')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('dataset', nargs='?', default='MITb')
    parser.add_argument('--decisions', type=int, default=30)
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--routes', action='store_true')
    args = parser.parse_args()
    scoring = DecisionScoring()
    graph = read_g2o(DATA / f'{args.dataset}.g2o')
    states = explore_states(graph, scoring, args.decisions)
    print(f'{args.dataset}: {len(states)} states, load {os.getloadavg()[0]:.1f}')
    decisions(states, scoring, args.repeats)
    if args.routes:
        routes(states, scoring, args.repeats)
    print(f'load average at the end {os.getloadavg()[0]:.1f}')


if __name__ == '__main__':
    main()
