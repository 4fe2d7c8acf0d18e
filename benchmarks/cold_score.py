"""Benchmark: cold ``score`` in factorizations of ``L_r``, medians of 9 runs.

One cold run is a new ``CandidateScorer`` for the node's default settings
(``settings_from_yaml(None)``), its ``current()`` criteria and one batch of 100 random
candidates (``random_candidates(graph, 100, 0)``), divided by
:func:`graph_opt.commands.score.factorization_seconds` measured right after it, so that each
ratio is taken within one process at one moment's load. The median over ``--runs`` (9) cold
runs is printed per graph (city10000, 10k random walk, 10k grid), with the medians of the
prepare and batch parts in the same unit. The candidates and graphs are built before the clock
starts; the first run of each graph is a warm-up and is not counted. Each run starts without
the edge weights and Laplacians that :mod:`graph_opt.core.information.edge_weights` and
:mod:`graph_opt.core.information.kept_laplacians` keep from earlier graphs (``forget()``, also done
by ``timed_cold_score``), as the first ``score`` of a process does.

    .venv/bin/python benchmarks/cold_score.py
    .venv/bin/python benchmarks/cold_score.py --ref /tmp/ref_main   # side by side

``--parts`` also times the main steps of a cold run (:data:`PARTS`: the factorization, edge
weights, connectivity, assembly, probe, k-d tree, the batch's geometry, its touched-set block
and its stacked determinants, which include the block), medians in ms per cold run, for this
checkout (a step this checkout does not have is left out).

``--ref PATH`` also runs the same measurement with the ``graph_opt`` package of another
checkout (e.g. ``git archive main | tar -x -C /tmp/ref_main``), imported in a child process
with ``PATH`` first on ``sys.path``; the two run alternately, graph by graph, so that both see
the same load. BLAS runs on one thread (as the node does), and ``uptime``'s load average is
printed with the results.

The children run with glibc's ``MALLOC_MMAP_THRESHOLD_`` at 32 MB and ``MALLOC_TRIM_THRESHOLD_``
at 64 MB (``--default-malloc`` leaves them alone): a cold run allocates and frees many arrays of
a few MB, and with glibc's dynamic threshold whether they come from fresh ``mmap`` pages (a
page fault per 4 kB) depends on what the process freed before, which moved the factorization
alone by 20 % between two checkouts that factor alike (city10000: 16.3 ms against 19.7 ms)
and so the ratios. 32 MB is the largest threshold the dynamic rule reaches, where a
long-running node's allocator settles.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

GRAPHS = ('city10000', 'walk', 'grid')
#: The steps ``--parts`` times: (name, module, attribute where it is looked up when called).
PARTS = (
    ('factorization (QdldlLU)', 'graph_opt.core.linalg.ordering', 'QdldlLU.__init__'),
    ('edge weights', 'graph_opt.core.scoring.candidates', 'graph_edge_weights'),
    ('connectivity', 'graph_opt.core.information.kept_laplacians', 'is_connected'),
    ('assembly of L_r', 'graph_opt.core.information.kept_laplacians', 'scalar_reduced_upper'),
    ('probe', 'graph_opt.core.linalg.gauged', 'BlockLaplacian.probe_change'),
    ('k-d tree', 'graph_opt.core.scoring.candidate_geometry', 'VertexIndex.of'),
    ("batch's geometry", 'graph_opt.core.scoring.candidates', 'extension_batch'),
    ('touched-set block', 'graph_opt.core.linalg.selected_inverse', 'PartialInverse._block'),
    ('determinants (block in)', 'graph_opt.core.scoring.batched_extensions', 'stacked_log_dets'),
)


def _timed_parts() -> dict[str, list[float]]:
    """Wrap every step of :data:`PARTS` with a timer; the seconds of each call, by name."""
    import functools
    import importlib
    import time

    seconds: dict[str, list[float]] = {}
    for name, module, attribute in PARTS:
        try:
            owner: Any = importlib.import_module(module)
            *path, leaf = attribute.split('.')
            for step in path:
                owner = getattr(owner, step)
            found = owner.__dict__[leaf]
        except (ImportError, AttributeError, KeyError):
            continue
        cached = isinstance(found, functools.cached_property)
        classy = isinstance(found, classmethod)
        function = found.func if cached else found.__func__ if classy else found
        calls = seconds.setdefault(name, [])

        def timed(*args: Any, _f: Any = function, _calls: list = calls, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return _f(*args, **kwargs)
            finally:
                _calls.append(time.perf_counter() - start)

        functools.update_wrapper(timed, function)
        if cached:
            wrapped = functools.cached_property(timed)
            wrapped.__set_name__(owner, leaf)
            setattr(owner, leaf, wrapped)
        else:
            setattr(owner, leaf, classmethod(timed) if classy else timed)
    return seconds


def _graph(kind: str) -> Any:
    from graph_opt.core.graph.io import read_g2o
    from graph_opt.core.information import synthetic
    from graph_opt.paper import DATA_DIR

    if kind == 'city10000':
        return read_g2o(DATA_DIR / 'city10000.g2o')
    if kind == 'walk':
        return synthetic.random_walk_world(10_000, seed=0)
    if kind == 'grid':
        return synthetic.grid_world(100, 100, seed=0)
    raise ValueError(kind)


def measure(kind: str, runs: int, parts: bool = False) -> dict[str, Any]:
    """Medians of ``runs`` cold runs on ``kind``, in factorizations of ``L_r`` (and with
    ``parts`` the median ms per cold run of each of :data:`PARTS`)."""
    import numpy as np

    from graph_opt.commands.score import (
        factorization_seconds,
        random_candidates,
        timed_cold_score,
    )
    from graph_opt.core.base.blas import single_threaded_blas
    from graph_opt.core.information import edge_weights
    from graph_opt.ros.settings import settings_from_yaml

    graph = _graph(kind)
    settings = settings_from_yaml(None)
    paths = random_candidates(graph, 100, 0)
    rows = []
    utilities = None
    seconds = _timed_parts() if parts else {}
    per_run: dict[str, list[float]] = {name: [] for name in seconds}
    with single_threaded_blas():
        for run in range(runs + 1):
            edge_weights.forget()  # cold: no weights or Laplacians kept from an earlier graph
            for calls in seconds.values():
                calls.clear()
            utilities, prepare, batch = timed_cold_score(graph, settings, paths)
            for name, calls in seconds.items():
                per_run[name].append(sum(calls))
            factorization = factorization_seconds(graph, settings)
            if run:
                rows.append((prepare + batch, prepare, batch, factorization))
    table = np.array(rows)
    ratios = table[:, :3] / table[:, 3:]
    values = np.asarray(utilities.utilities, dtype=float)
    return {
        'cold': float(np.median(ratios[:, 0])),
        'prepare': float(np.median(ratios[:, 1])),
        'batch': float(np.median(ratios[:, 2])),
        'factorization_ms': float(np.median(table[:, 3])) * 1e3,
        'cold_ms': float(np.median(table[:, 0])) * 1e3,
        'utilities': values.ravel().tolist(),
        'parts_ms': {name: float(np.median(t[1:])) * 1e3 for name, t in per_run.items()},
    }


#: Fixed allocator thresholds of the children (see the module docstring).
MALLOC = {'MALLOC_MMAP_THRESHOLD_': str(32 << 20), 'MALLOC_TRIM_THRESHOLD_': str(64 << 20)}


def _child(
    root: str | None, kind: str, runs: int, malloc: bool, parts: bool = False
) -> dict[str, Any]:
    first = f'sys.path.insert(0, {root!r})\n' if root is not None else ''
    code = (
        'import json, sys\n'
        + first
        + f'sys.path.insert(0, {str(Path(__file__).resolve().parent)!r})\n'
        'import cold_score, graph_opt\n'
        f'out = cold_score.measure({kind!r}, {runs}, {parts!r})\n'
        'out["package"] = graph_opt.__file__\n'
        'print(json.dumps(out))\n'
    )
    done = subprocess.run(
        [sys.executable, '-c', code],
        check=True,
        capture_output=True,
        text=True,
        env={
            **os.environ,
            'OMP_NUM_THREADS': '1',
            'OPENBLAS_NUM_THREADS': '1',
            **(MALLOC if malloc else {}),
        },
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--ref', help='another checkout whose graph_opt runs side by side')
    parser.add_argument('--runs', type=int, default=9)
    parser.add_argument('--graphs', nargs='*', default=list(GRAPHS), choices=GRAPHS)
    parser.add_argument(
        '--default-malloc', action='store_true', help="glibc's dynamic mmap threshold"
    )
    parser.add_argument('--parts', action='store_true', help='time the main steps too')
    args = parser.parse_args()
    here = str(Path(__file__).resolve().parents[1])
    trees = {'this': here} | ({'ref': str(Path(args.ref).resolve())} if args.ref else {})
    print(f'load before: {os.getloadavg()}; fixed malloc thresholds: {not args.default_malloc}')
    print('| graph | tree | cold (prepare, batch) [factorizations] | factorization | cold |')
    print('|---|---|---|---|---|')
    for kind in args.graphs:
        results = {
            name: _child(root, kind, args.runs, not args.default_malloc, args.parts)
            for name, root in trees.items()
        }
        for out in results.values():
            print(
                f'| {kind} | {Path(out["package"]).parents[1]} | {out["cold"]:.2f} '
                f'({out["prepare"]:.2f}, '
                f'{out["batch"]:.2f}) | {out["factorization_ms"]:.1f} ms | '
                f'{out["cold_ms"]:.1f} ms |',
                flush=True,
            )
        for name, ms in results['this']['parts_ms'].items():
            print(f'|  | {name} | {ms:.2f} ms | | |', flush=True)
        if 'ref' in results:
            import numpy as np

            a = np.array(results['this']['utilities'])
            b = np.array(results['ref']['utilities'])
            rel = float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300))) if a.size else 0.0
            print(f'|  | max relative utility difference | {rel:.2e} | | |', flush=True)
    print(f'load after: {os.getloadavg()}')


if __name__ == '__main__':
    main()
