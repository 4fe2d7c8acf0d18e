"""Sweeps: incremental scores and the growth experiment on cluster trees with weak bridges.

Cluster trees (``test/core/cluster_trees.py``: ring clusters joined by bridges of a given scale,
a chain hanging off them, an extended-precision reference) beyond the tests' cases:

* ``scores``: SE(2) and SE(3), bridges 1e-4 ... 1e-12, seeds 61-63, two sizes, both spectra,
  the frames given; 12 random candidates each (the ``agreement`` generator). A and E of each
  expected ``L_gamma`` from the incremental scorer must equal the rebuild's to 1e-6 or be named
  in a ``path i: A ...`` note. Prints the values checked, the violations, the criteria the
  updates' error bound sent to the rebuild (``CandidateScorer.rebuilt_criteria``), the batches
  the weight-range rule rebuilt and those refused (weights spanning over 1e12).
* ``growth``: SE(2) and SE(3), the bridge scales given, seeds 71-72, two sizes, all three
  frames; ``run_experiment(every=3)``, every criterion of ``Y`` and ``L_gamma`` at the last
  step against the exact reference, right to 1e-6 or named in a note.
* ``datasets``: per bundled dataset, 100 random candidates (``score --random 100``), A and E:
  the largest update error bound, the criteria rebuilt, and the microseconds per candidate of
  one bordered A and E (``BorderedLaplacian.criterion``, best of 5, CPU time, BLAS on one
  thread).

Run from the repository root:

    .venv/bin/python benchmarks/weak_bridges.py scores [--frames local adjoint rotated]
    .venv/bin/python benchmarks/weak_bridges.py growth [--scales 1e-4 1e-6 1e-8 1e-10 1e-12]
    .venv/bin/python benchmarks/weak_bridges.py datasets [--datasets MITb INTEL ...]
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time
import timeit
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.append(str(HERE.parent / 'test' / 'core'))  # after benchmarks/ (its graphs.py)
from cluster_trees import cluster_tree, exact_reference  # noqa: E402
from graphs import load  # noqa: E402

from graph_opt.core.base.errors import GraphError  # noqa: E402
from graph_opt.core.base.kiefer import Criterion, Spectrum  # noqa: E402
from graph_opt.core.graph.pose_graph import Group  # noqa: E402
from graph_opt.core.information.fim import Frame  # noqa: E402

TOLERANCE = 1e-6
SIZES = ((3, 10, 10), (4, 8, 6))


def scores(frames: list[Frame]) -> None:
    """The ``scores`` sweep (module notes)."""
    from graph_opt.core.scoring.agreement import candidate_batch, typical_spacing
    from graph_opt.core.scoring.candidates import CandidateScorer, Scoring, Utility
    from graph_opt.ros.settings import settings_from_yaml

    criteria = (Criterion.A, Criterion.E)
    checked = wrong = rebuilt = ranged = refused = 0
    for group, scale, seed, (clusters, size, chain), frame, spectrum in itertools.product(
        (Group.SE2, Group.SE3),
        (1e-4, 1e-6, 1e-8, 1e-10, 1e-12),
        (61, 62, 63),
        SIZES,
        frames,
        list(Spectrum),
    ):
        tree = cluster_tree(group, clusters, size, chain, bridge_scale=scale, seed=seed)
        graph = tree.graph
        model = settings_from_yaml(None).models[graph.group]
        rng = np.random.default_rng(seed)
        paths = candidate_batch(graph, 12, 10 * typical_spacing(graph), rng).paths
        try:
            fast = CandidateScorer(graph, criteria, model, frame, spectrum)
            got = fast.evaluate(paths, Utility.ABSOLUTE)
            slow = CandidateScorer(graph, criteria, model, frame, spectrum, Scoring.REBUILD)
            want = slow.evaluate(paths, Utility.ABSOLUTE).utilities
        except GraphError:
            refused += 1
            continue
        rebuilt += fast.rebuilt_criteria
        ranged += fast.fallbacks
        for i, (j, c) in itertools.product(range(len(paths)), enumerate(criteria)):
            checked += 1
            named = any(n.startswith(f'path {i}: {c.value} ') for n in got.notes)
            error = abs(got.utilities[i, j] - want[i, j]) / abs(want[i, j])
            if not error <= TOLERANCE and not named:
                wrong += 1
                print(
                    f'{group.value} {scale:g} seed {seed} {frame.value} {spectrum.value} '
                    f'path {i} {c.value}: {error:.1e} off the rebuild, unmarked'
                )
    print(
        f'scores, frames {[f.value for f in frames]}: {checked} values checked, {wrong} '
        f'violations; {rebuilt} criteria rebuilt by the update bound, {ranged} batches by '
        f'the weight range, {refused} refused; load {os.getloadavg()[0]:.1f}'
    )


def growth(scales: list[float]) -> None:
    """The ``growth`` sweep (module notes)."""
    from graph_opt.core.growth.experiment import run_experiment

    checked = wrong = 0
    for group, scale, seed, (clusters, size, chain), frame in itertools.product(
        (Group.SE2, Group.SE3), scales, (71, 72), ((3, 6, 4), (4, 7, 6)), list(Frame)
    ):
        tree = cluster_tree(group, clusters, size, chain, bridge_scale=scale, seed=seed)
        last = run_experiment(tree.graph, every=3, frame=frame).steps[-1]
        fim, laplacian, _ = exact_reference(tree, frame)
        notes = last.accuracy.notes
        for c in Criterion:
            for side, got, ref in (('Y', last.fim, fim), ('L_gamma', last.laplacian, laplacian)):
                assert got is not None
                checked += 1
                named = any(
                    n.startswith(f'{side}: ')
                    and (f'{c.value} ({side})' in n or f'{c.value} of' in n)
                    for n in notes
                )
                error = abs(got[c] - ref[c]) / abs(ref[c])
                if not error <= TOLERANCE and not named:
                    wrong += 1
                    print(
                        f'{group.value} {scale:g} seed {seed} {frame.value} {c.value} of '
                        f'{side}: {error:.1e} off the reference, unmarked'
                    )
    print(
        f'growth, bridges {scales}: {checked} values checked, {wrong} violations; load '
        f'{os.getloadavg()[0]:.1f}'
    )


def datasets(names: list[str]) -> None:
    """The ``datasets`` figures (module notes)."""
    from graph_opt.commands.score import random_candidates
    from graph_opt.core.base.blas import single_threaded_blas
    from graph_opt.core.scoring import incremental
    from graph_opt.core.scoring.agreement import dataset_model, typical_spacing
    from graph_opt.core.scoring.candidates import CandidateScorer, Utility

    made: list[incremental.BorderedLaplacian] = []
    criterion = incremental.BorderedLaplacian.criterion

    def kept(self: incremental.BorderedLaplacian, c: Criterion, s: Spectrum) -> float:
        made.append(self)
        return criterion(self, c, s)

    for name in names:
        graph = load(name)
        spacing = typical_spacing(graph)
        model = dataset_model(graph, spacing, 2.0 * spacing)
        paths = random_candidates(graph, 100, 0)
        row = [name]
        for c in (Criterion.A, Criterion.E):
            made.clear()
            incremental.BorderedLaplacian.criterion = kept  # type: ignore[method-assign]
            scorer = CandidateScorer(graph, [c], model)
            scorer.evaluate(paths, Utility.GAIN)
            incremental.BorderedLaplacian.criterion = criterion  # type: ignore[method-assign]
            # getattr: the same figures of a checkout from before the update bounds
            bound = max(getattr(m, 'update_errors', {}).get(c, 0.0) for m in made)
            parts = [(m.base, m.new_count, m.edges, m.weights) for m in made]

            def run(parts: list = parts, c: Criterion = c) -> None:  # type: ignore[type-arg]
                for p in parts:
                    incremental.BorderedLaplacian(*p).criterion(c, Spectrum.ANCHORED)

            with single_threaded_blas():
                times = timeit.repeat(run, number=1, repeat=5, timer=time.process_time)
            seconds = min(times) / len(parts)
            rebuilt = getattr(scorer, 'rebuilt_criteria', 0)
            row.append(
                f'{c.value}: bound up to {bound:.1e}, {rebuilt} rebuilt, '
                f'{1e6 * seconds:.0f} us per candidate'
            )
        print(' | '.join(row) + f' | load {os.getloadavg()[0]:.1f}')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    sub = parser.add_subparsers(dest='sweep', required=True)
    sub.add_parser('scores').add_argument('--frames', nargs='+', default=['local'])
    sub.add_parser('growth').add_argument(
        '--scales', nargs='+', type=float, default=[1e-4, 1e-6, 1e-8, 1e-10, 1e-12]
    )
    sub.add_parser('datasets').add_argument(
        '--datasets', nargs='+', default=['MITb', 'INTEL', 'M3500', 'CSAIL', 'FRH', 'kitti_00']
    )
    args = parser.parse_args()
    if args.sweep == 'scores':
        scores([Frame(f) for f in args.frames])
    elif args.sweep == 'growth':
        growth(args.scales)
    else:
        datasets(args.datasets)


if __name__ == '__main__':
    main()
