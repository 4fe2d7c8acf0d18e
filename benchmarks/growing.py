"""Benchmark: a growing graph's prepare with what earlier updates keep, against from scratch.

A node builds a :class:`~graph_opt.core.scoring.candidates.CandidateScorer` (and its current
criteria) for every graph update. This replays city10000 as a SLAM node would publish it: its edges
in the order they were made (by their newer vertex), the graph of the first ``n`` vertices for ``n
= 9,000, 9,100, ..., 10,000``, then the whole graph again with moved poses (a republish after
re-optimization: the same information, so the same ``L_gamma``), then with every loop closure's
information scaled by 1.2 (re-estimated: the same edges, other weights), then the graph of 9,950
vertices grown by 1 to 32 (a node publishing per keyframe: scored on the predecessor's
factorization, :mod:`graph_opt.core.scoring.grown_scorer`). Each update is prepared and scored
twice, alternately: ``kept`` after its previous update was prepared (the edge weights of
:mod:`graph_opt.core.information.edge_weights` and the Laplacians of
:mod:`graph_opt.core.information.kept_laplacians` from it), ``scratch`` after ``forget()``; both
with the node's default settings and BLAS on one thread, glibc's mmap and trim thresholds fixed as
:mod:`cold_score` fixes them (the script runs itself again with them set). Times are medians of
``--runs`` (5), the prepare also in factorizations of that update's ``L_r``
(:func:`graph_opt.commands.score.factorization_seconds`, measured right after); the batch (100
random candidates) utilities of both are compared (largest difference relative to the largest
utility).

    .venv/bin/python benchmarks/growing.py
    .venv/bin/python benchmarks/growing.py --walk --runs 3   # the 100,000-vertex walk
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from typing import Any

import numpy as np


def _row(
    graph: Any, previous: Any, settings: Any, runs: int
) -> tuple[float, float, float, float, float, float]:
    """Medians of prepare and batch, kept and from scratch, one factorization, and the largest
    relative difference of the batch's utilities."""
    from graph_opt.commands.score import factorization_seconds, random_candidates
    from graph_opt.core.information import edge_weights

    paths = random_candidates(graph, 100, 0)
    times: dict[str, list[tuple[float, float]]] = {'kept': [], 'scratch': []}
    scores = {}
    for _ in range(runs):
        for mode in ('kept', 'scratch'):
            edge_weights.forget()
            if mode == 'kept' and previous is not None:
                settings.scorer(previous).current()
            start = time.perf_counter()
            scorer = settings.scorer(graph)
            scorer.current()
            prepared = time.perf_counter()
            scores[mode] = scorer.score(paths, settings.utility)
            times[mode].append((prepared - start, time.perf_counter() - prepared))
    factorization = factorization_seconds(graph, settings)
    kept, scratch = (np.median(np.array(times[m]), axis=0) for m in ('kept', 'scratch'))
    a, b = scores['kept'], scores['scratch']
    difference = float(np.max(np.abs(a - b)) / np.max(np.abs(b)))
    return kept[0], scratch[0], kept[1], scratch[1], factorization, difference


def main() -> None:
    from cold_score import MALLOC

    if any(os.environ.get(name) != value for name, value in MALLOC.items()):
        # glibc reads its thresholds at start-up: run again with them fixed (cold_score.py).
        os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, **MALLOC})
    from graph_opt.core.base.blas import single_threaded_blas
    from graph_opt.ros.settings import settings_from_yaml

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=5)
    parser.add_argument(
        '--walk', action='store_true', help='a 100,000-vertex random walk instead: three updates'
    )
    args = parser.parse_args()
    if args.walk:
        rows = _walk_rows()
    else:
        rows = _city_rows()
    settings = settings_from_yaml(None)
    print(f'load before: {os.getloadavg()}')
    print(
        '| update | prepare: kept, scratch | batch of 100: kept, scratch '
        '| prepare [factorizations]: kept, scratch | utilities: largest difference |'
    )
    print('|---|---|---|---|---|')
    with single_threaded_blas():
        for label, graph, previous in rows:
            kp, sp, kb, sb, factorization, difference = _row(graph, previous, settings, args.runs)
            print(
                f'| {label} | {kp * 1e3:.1f} ms, {sp * 1e3:.1f} ms | {kb * 1e3:.1f} ms, '
                f'{sb * 1e3:.1f} ms | {kp / factorization:.2f}, {sp / factorization:.2f} | '
                f'{difference:.1e} |',
                flush=True,
            )
    print(f'load after: {os.getloadavg()}')


def _walk_rows() -> list[tuple[str, Any, Any]]:
    """The 100k walk grown by 100 vertices, republished, and grown by 5."""
    from graph_opt.core.information.synthetic import random_walk_world

    whole = random_walk_world(100_000, seed=0)
    whole = whole.select_edges(np.argsort(whole.edges.max(axis=1), kind='stable'))
    assert whole.poses is not None
    moved = replace(whole, poses=whole.poses + np.array([0.01, -0.02, 0.001]))
    return [
        ('99,900 -> 100,000 vertices', whole, whole.induced_by_first(99_900)),
        ('100,000 republished', moved, whole),
        ('99,995 -> 100,000 vertices', whole, whole.induced_by_first(99_995)),
    ]


def _city_rows() -> list[tuple[str, Any, Any]]:
    """City10000's updates (the module docstring)."""
    from graph_opt.core.graph.io import read_g2o
    from graph_opt.paper import DATA_DIR

    whole = read_g2o(DATA_DIR / 'city10000.g2o')
    whole = whole.select_edges(np.argsort(whole.edges.max(axis=1), kind='stable'))
    assert whole.poses is not None
    counts = list(range(9_000, 10_001, 100))
    rows: list[tuple[str, Any, Any]] = []
    for n in counts:
        previous = whole.induced_by_first(n - 100) if n > counts[0] else None
        rows.append((f'{n - 100:,} -> {n:,} vertices', whole.induced_by_first(n), previous))
    rows.append(
        (
            '10,000 republished',
            replace(whole, poses=whole.poses + np.array([0.01, -0.02, 0.001])),
            whole,
        )
    )
    closures = np.abs(whole.edges[:, 1] - whole.edges[:, 0]) > 1
    scale = np.where(closures, 1.2, 1.0)[:, None, None]
    rows.append(
        (
            '10,000, loop closures re-weighted',
            replace(whole, information=whole.information * scale),
            whole,
        )
    )
    base = whole.induced_by_first(9_950)
    for grown_by in (1, 2, 5, 10, 20, 32):
        label = f'9,950 -> {9_950 + grown_by:,} vertices'
        rows.append((label, whole.induced_by_first(9_950 + grown_by), base))
    return rows


if __name__ == '__main__':
    main()
