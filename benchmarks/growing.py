"""Benchmark: a growing graph's prepare with what earlier updates keep, against from scratch.

A node builds a :class:`~graph_opt.core.candidates.CandidateScorer` (and its current criteria)
for every graph update. This replays city10000 as a SLAM node would publish it: its edges in
the order they were made (by their newer vertex), the graph of the first ``n`` vertices for
``n = 9,000, 9,100, ..., 10,000``, then the whole graph again with moved poses (a republish
after re-optimization: the same information, so the same ``L_gamma``), then with every loop
closure's information scaled by 1.2 (re-estimated: the same edges, other weights). Each update is
prepared twice, alternately: ``kept`` after the previous update was prepared (the edge weights
of :mod:`graph_opt.core.edge_weights` and the Laplacians of
:mod:`graph_opt.core.kept_laplacians` from it), ``scratch`` after ``forget()``; both with the
node's default settings and BLAS on one thread. Times are medians of ``--runs`` (5) and are
also given in factorizations of that update's ``L_r``
(:func:`graph_opt.commands.score.factorization_seconds`, measured right after); the scores
of a batch of 100 candidates on each are compared.

    .venv/bin/python benchmarks/growing.py
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

import numpy as np


def main() -> None:
    from graph_opt.commands.score import factorization_seconds, random_candidates
    from graph_opt.core import edge_weights
    from graph_opt.core.blas import single_threaded_blas
    from graph_opt.core.io import read_g2o
    from graph_opt.paper import DATA_DIR
    from graph_opt.ros.settings import settings_from_yaml

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=5)
    args = parser.parse_args()
    whole = read_g2o(DATA_DIR / 'city10000.g2o')
    whole = whole.select_edges(np.argsort(whole.edges.max(axis=1), kind='stable'))
    counts = list(range(9_000, 10_001, 100))
    updates = [whole.induced_by_first(n) for n in counts]
    assert whole.poses is not None
    updates.append(replace(whole, poses=whole.poses + np.array([0.01, -0.02, 0.001])))
    closures = np.abs(whole.edges[:, 1] - whole.edges[:, 0]) > 1
    scale = np.where(closures, 1.2, 1.0)[:, None, None]
    updates.append(replace(whole, information=whole.information * scale))
    labels = [f'{n:,} vertices' for n in counts]
    labels += ['10,000 republished', '10,000, loop closures re-weighted']
    settings = settings_from_yaml(None)
    print(f'load before: {os.getloadavg()}')
    print('| update | kept | scratch | kept / scratch | kept, scratch [factorizations] |')
    print('|---|---|---|---|---|')
    ratios = []
    with single_threaded_blas():
        for index, (label, graph) in enumerate(zip(labels, updates, strict=True)):
            previous = updates[index - 1] if index else None
            paths = random_candidates(graph, 100, 0)
            times: dict[str, list[float]] = {'kept': [], 'scratch': []}
            scores = {}
            for _ in range(args.runs):
                for mode in ('kept', 'scratch'):
                    edge_weights.forget()
                    if mode == 'kept' and previous is not None:
                        settings.scorer(previous).current()
                    start = time.perf_counter()
                    scorer = settings.scorer(graph)
                    scorer.current()
                    times[mode].append(time.perf_counter() - start)
                    scores[mode] = scorer.score(paths, settings.utility)
            factorization = factorization_seconds(graph, settings)
            kept, scratch = (float(np.median(times[m])) for m in ('kept', 'scratch'))
            if not np.array_equal(scores['kept'], scores['scratch']):
                raise SystemExit(f'{label}: the kept and scratch scores differ')
            ratios.append(kept / scratch)
            print(
                f'| {label} | {kept * 1e3:.1f} ms | {scratch * 1e3:.1f} ms | '
                f'{kept / scratch:.2f} | {kept / factorization:.2f}, '
                f'{scratch / factorization:.2f} |',
                flush=True,
            )
    print(f'median kept / scratch over the grown updates: {np.median(ratios[1:-2]):.2f}')
    print(f'load after: {os.getloadavg()}')


if __name__ == '__main__':
    main()
