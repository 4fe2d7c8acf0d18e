"""Benchmark: graph_opt's D scoring against the strong peer and the rebuild, side by side.

For each graph (``MITb``, ``M3500``, ``city10000`` from ``graph_opt/data`` and ``walk100k``, a
100,000-vertex random walk with loop closures, :mod:`graphs`), in one process with BLAS on one
thread, 100 random candidates as ``python -m graph_opt score --random 100`` draws them (the
``agreement`` generator, the dataset's model), D gains, medians:

- **unit**: the fastest factorization + log det of the graph's ``L_r`` a pip wheel offers, the
  raw library call (:mod:`yardstick`: raw ``qdldl``, CHOLMOD simplicial and supernodal from
  ``cvxopt``); every ratio is in it, the method named;
- **graph_opt prepared**: the batch on a :class:`CandidateScorer` whose ``current()`` ran;
- **graph_opt cold**: prepare + batch in a fresh process (modules imported, the graph read and
  the paths drawn before the clock starts), medians over ``--cold-runs`` processes;
- **graph_opt keyframe**: 30 consecutive keyframe updates of the graph published as a SLAM node
  publishes it (edges in the order they were made), each 1-5 vertices (seeded) with their
  odometry and loop closures, ending at the whole graph: each update's scorer prepared and its
  batch scored (100 random candidates of that update's graph), on what the previous update
  kept; the median, the worst, how many of the 30 are below one unit, and the batch's cost in
  the first and last five updates (it must not grow with the accumulated growth);
- **strong peer** (:mod:`strong_peer`): CHOLMOD simplicial, determinant lemma per candidate,
  ``(L_r^-1)[U, U]`` from one dense forward solve over the elimination-tree reach; its batch,
  its prepare + batch in this process (warm, medians) and, as graph_opt cold, in fresh
  processes (``peer cold``). Batch geometry (graph_opt's ``extension_batch``) is charged to both
  sides;
- **rebuild peer**: each expected graph's ``L_r`` assembled and factored by the unit's method
  (``--rebuild-candidates`` of them on graphs above 20,000 vertices, times the batch size).

The peer's and the rebuild's D gains are checked against graph_opt's (largest difference
relative to the largest gain) and the best candidates compared. Targets: prepared batch at
least 2x faster than the peer's batch, cold at least 1.5x faster than the peer's prepare +
batch, keyframe update + batch below one unit in at least 27 of 30 updates.

    .venv/bin/python benchmarks/peers.py [--datasets MITb M3500 city10000 walk100k]
        [--quick] [--repeat 5] [--cold-runs 3] [--clock cpu|wall] [--json out/peers.json]

``--clock cpu`` (default): every figure in CPU seconds of the process doing the work (BLAS on
one thread), so that a machine shared with other work does not count the waits for a core;
``wall`` for wall time.

The whole run took 2.5 minutes of wall time on a 2-core machine at load 15 (37 s of CPU);
``--quick`` cuts it further: 3 repeats, 1 cold process, 2 rebuilt candidates per large graph.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from graphs import WALK, load, reduced_upper_d  # noqa: E402
from yardstick import cvxopt_lower  # noqa: E402
from yardstick import measure as yardstick  # noqa: E402

DATASETS = ['MITb', 'M3500', 'city10000', WALK]
#: Above this many vertices the rebuild peer scores only ``--rebuild-candidates``.
REBUILD_ALL_LIMIT = 20_000
#: glibc's thresholds fixed as benchmarks/cold_score.py fixes them (read at start-up).
MALLOC = {'MALLOC_MMAP_THRESHOLD_': str(32 << 20), 'MALLOC_TRIM_THRESHOLD_': str(64 << 20)}
UPDATES = 30
#: The clock of every figure (``--clock``): ``process_time`` (CPU seconds of this process; BLAS
#: on one thread, so the work itself whatever the machine's load) or ``perf_counter`` (wall).
CLOCKS = {'cpu': time.process_time, 'wall': time.perf_counter}
_clock = [time.process_time]


def clock() -> float:
    """The chosen clock's reading, in seconds."""
    return _clock[0]()


def _median_seconds(run: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = clock()
        run()
        times.append(clock() - start)
    return statistics.median(times)


def setup(name: str, candidates: int) -> tuple[Any, Any, list[Any]]:
    """The graph, its model and its random candidates (as ``score --random``)."""
    from graph_opt.commands.score import random_candidates
    from graph_opt.core.scoring.agreement import dataset_model, typical_spacing

    graph = load(name)
    spacing = typical_spacing(graph)
    return (
        graph,
        dataset_model(graph, spacing, 2.0 * spacing),
        random_candidates(graph, candidates, 0),
    )


def scorer(graph: Any, model: Any) -> Any:
    """graph_opt's scorer of D."""
    from graph_opt.core.base.kiefer import Criterion
    from graph_opt.core.scoring.candidates import CandidateScorer

    return CandidateScorer(graph, [Criterion.D], model)


def cold_child(name: str, candidates: int, side: str) -> None:
    """One cold prepare + batch of ``side`` (``graph_opt`` or ``peer``) in this fresh process;
    prints its seconds as JSON."""
    from strong_peer import PeerScorer

    from graph_opt.core.base.blas import single_threaded_blas
    from graph_opt.core.scoring.candidates import Utility

    graph, model, paths = setup(name, candidates)
    import cvxopt.cholmod  # noqa: F401 (the peer's module, imported before the clock starts)

    with single_threaded_blas():
        start = clock()
        if side == 'peer':
            peer = PeerScorer(graph, model)
            prepared = clock()
            peer.gains(paths)
        else:
            s = scorer(graph, model)
            s.current()
            prepared = clock()
            s.score(paths, Utility.GAIN)
        done = clock()
    print(json.dumps({'prepare': prepared - start, 'batch': done - prepared}))


def cold(
    name: str, candidates: int, runs: int, clock_name: str, side: str = 'graph_opt'
) -> tuple[float, float]:
    """Medians of prepare and batch of ``side`` over ``runs`` fresh processes."""
    out = []
    for _ in range(runs):
        done = subprocess.run(
            [
                *(sys.executable, __file__, '--cold-child', name, '--cold-side', side),
                *('--candidates', str(candidates), '--clock', clock_name),
            ],
            capture_output=True,
            text=True,
            check=True,
            env={**os.environ, **MALLOC},
        )
        out.append(json.loads(done.stdout.strip().splitlines()[-1]))
    return (
        statistics.median(r['prepare'] for r in out),
        statistics.median(r['batch'] for r in out),
    )


def rebuild_gain(graph: Any, extension: Any, weights: Any, current: float, fastest: str) -> float:
    """D gain of one expected graph rebuilt: ``L_r`` assembled, factored by ``fastest``."""
    from cvxopt import cholmod
    from yardstick import cholmod_log_det

    from graph_opt.core.base.kiefer import Criterion, kiefer_matrix_norms
    from graph_opt.core.linalg.gauged import scalar_reduced_upper

    n = graph.node_count + extension.ids.size
    edges = np.vstack([graph.edges, extension.edges])
    new = kiefer_matrix_norms(extension.information, Criterion.D)
    upper = scalar_reduced_upper(n, edges, np.concatenate([weights, new]))
    if fastest == 'qdldl':
        import qdldl

        log_det = float(np.log(qdldl.Solver(upper, upper=True).factors()[1]).sum())
    else:
        supernodal = fastest == 'cholmod supernodal'
        cholmod.options['supernodal'] = 2 if supernodal else 0
        lower = cvxopt_lower(upper)
        factor = cholmod.symbolic(lower)
        cholmod.numeric(lower, factor)
        log_det = cholmod_log_det(factor, n - 1, supernodal)
    return float(np.exp(log_det / (n - 1))) - current


def keyframes(name: str, candidates: int) -> dict[str, Any]:
    """:data:`UPDATES` keyframe updates of 1-5 vertices ending at the whole graph."""
    from graph_opt.commands.score import random_candidates
    from graph_opt.core.information import edge_weights
    from graph_opt.core.scoring.candidates import Utility
    from graph_opt.core.scoring.grown_scorer import GrownScorer

    whole, model, _ = setup(name, candidates)
    whole = whole.select_edges(np.argsort(whole.edges.max(axis=1), kind='stable'))
    sizes = np.random.default_rng(0).integers(1, 6, UPDATES)
    counts = whole.node_count - np.concatenate([np.cumsum(sizes[::-1])[::-1], [0]])
    graphs = [whole.induced_by_first(int(n)) for n in counts]
    batches = [random_candidates(g, candidates, 0) for g in graphs]
    edge_weights.forget()
    scorer(graphs[0], model).current()  # the update before the first: prepared and kept
    prepare, batch, grown = [], [], []
    for g, paths in zip(graphs[1:], batches[1:], strict=True):
        start = clock()
        s = scorer(g, model)
        s.current()
        prepared = clock()
        s.score(paths, Utility.GAIN)
        batch.append(clock() - prepared)
        prepare.append(prepared - start)
        grown.append(isinstance(s._extensions, GrownScorer))
    return {'prepare': prepare, 'batch': batch, 'grown': grown, 'sizes': sizes.tolist()}


def measure(name: str, args: argparse.Namespace) -> dict[str, Any]:
    """Every figure of one graph."""
    from strong_peer import PeerScorer

    from graph_opt.core.base.kiefer import Criterion, kiefer_matrix_norms
    from graph_opt.core.information import edge_weights
    from graph_opt.core.scoring.candidate_geometry import extension_batch
    from graph_opt.core.scoring.candidates import Utility, best_candidate

    graph, model, paths = setup(name, args.candidates)
    unit = yardstick(reduced_upper_d(graph), args.repeat, clock)
    fastest = unit['fastest']

    def prepared_scorer() -> Any:
        edge_weights.forget()  # nothing kept from an earlier scorer of this graph
        s = scorer(graph, model)
        s.current()
        return s

    prepare = _median_seconds(prepared_scorer, args.repeat)
    batch_times = []
    for _ in range(args.repeat):
        s = prepared_scorer()
        start = clock()
        gains = s.score(paths, Utility.GAIN)[:, 0]
        batch_times.append(clock() - start)
    prepared = statistics.median(batch_times)
    extensions = s.extensions(paths)
    cold_prepare, cold_batch = cold(name, args.candidates, args.cold_runs, args.clock)
    peer_cold = sum(cold(name, args.candidates, args.cold_runs, args.clock, 'peer'))

    peer_prepare = _median_seconds(lambda: PeerScorer(graph, model), args.repeat)
    peer = PeerScorer(graph, model)
    geometry = _median_seconds(
        lambda: extension_batch(graph, paths, model, peer.index), args.repeat
    )
    peer_gains = peer.gains(paths)
    peer_batch = _median_seconds(lambda: peer.gains(paths), args.repeat)

    weights = kiefer_matrix_norms(graph.information, Criterion.D)
    count = len(extensions) if graph.node_count <= REBUILD_ALL_LIMIT else args.rebuild_candidates
    rebuild_times, rebuild_gains = [], []
    for extension in extensions[:count]:
        start = clock()
        rebuild_gains.append(rebuild_gain(graph, extension, weights, peer.current, fastest))
        rebuild_times.append(clock() - start)
    keyframe = keyframes(name, args.candidates)

    def rel(a: Any, b: Any) -> float:
        return float(np.max(np.abs(np.asarray(a) - b)) / np.max(np.abs(b)))

    return {
        'dataset': name,
        'nodes': graph.node_count,
        'edges': graph.edge_count,
        'candidates': len(paths),
        'unit': unit,
        'seconds': {
            'prepare': prepare,
            'prepared_batch': prepared,
            'cold_prepare': cold_prepare,
            'cold_batch': cold_batch,
            'peer_prepare': peer_prepare,
            'peer_batch': peer_batch,
            'peer_cold': peer_cold,
            'geometry': geometry,
            'rebuild_batch': statistics.median(rebuild_times) * len(paths),
        },
        'rebuild_candidates': count,
        'keyframe': keyframe,
        'gain_relative_difference': {
            'peer': rel(peer_gains, gains),
            'rebuild': rel(rebuild_gains, gains[:count]),
        },
        'best': {
            'graph_opt': best_candidate(gains[:, None]),
            'peer': best_candidate(peer_gains[:, None]),
        },
        'load_after': os.getloadavg(),
    }


def _u(seconds: float, unit: float) -> str:
    return f'{seconds / unit:.3g} ({seconds * 1e3:.3g} ms)'


def table(rows: list[dict[str, Any]]) -> str:
    """Ratios in units of the fastest factorization, absolute ms beside them."""
    lines = [
        '| graph | n | unit: fastest factorization + log det | graph_opt prepared batch '
        '| strong peer batch | peer / graph_opt | graph_opt cold (prepare + batch) '
        '| peer prepare + batch | peer / graph_opt | peer cold (fresh process) | peer / graph_opt '
        '| rebuild peer batch '
        '| D gains: peer, rebuild vs graph_opt | best equal | batch geometry (both) | load |',
        '|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|',
    ]
    for r in rows:
        s, unit = r['seconds'], r['unit']['unit_seconds']
        cold_total = s['cold_prepare'] + s['cold_batch']
        peer_total = s['peer_prepare'] + s['peer_batch']
        d = r['gain_relative_difference']
        lines.append(
            f'| {r["dataset"]} | {r["nodes"]} | {r["unit"]["fastest"]}, {unit * 1e3:.3g} ms '
            f'| {_u(s["prepared_batch"], unit)} | {_u(s["peer_batch"], unit)} '
            f'| {s["peer_batch"] / s["prepared_batch"]:.2f}x '
            f'| {_u(cold_total, unit)} | {_u(peer_total, unit)} '
            f'| {peer_total / cold_total:.2f}x '
            f'| {_u(s["peer_cold"], unit)} | {s["peer_cold"] / cold_total:.2f}x '
            f'| {_u(s["rebuild_batch"], unit)} (of {r["rebuild_candidates"]}) '
            f'| {d["peer"]:.0e}, {d["rebuild"]:.0e} '
            f'| {r["best"]["graph_opt"] == r["best"]["peer"]} '
            f'| {_u(s["geometry"], unit)} '
            f'| {r["load_after"][0]:.1f} |'
        )
    lines += [
        '',
        f'| graph | keyframe update + batch ({UPDATES} updates of 1-5 vertices): median, worst '
        '| under one unit | batch, first 5 / last 5 updates | updates on a kept factorization '
        '| graph_opt prepare alone |',
        '|---|---|---|---|---|---|',
    ]
    for r in rows:
        unit, k = r['unit']['unit_seconds'], r['keyframe']
        total = np.array(k['prepare']) + np.array(k['batch'])
        lines.append(
            f'| {r["dataset"]} | {_u(float(np.median(total)), unit)}, {_u(total.max(), unit)} '
            f'| {int((total < unit).sum())} of {total.size} '
            f'| {_u(float(np.median(k["batch"][:5])), unit)} / '
            f'{_u(float(np.median(k["batch"][-5:])), unit)} '
            f'| {sum(k["grown"])} of {total.size} | {_u(r["seconds"]["prepare"], unit)} |'
        )
    return '\n'.join(lines)


def main() -> None:
    if any(os.environ.get(name) != value for name, value in MALLOC.items()):
        # glibc reads its thresholds at start-up: run again with them fixed (cold_score.py).
        os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, **MALLOC})
    from graph_opt.core.base.blas import single_threaded_blas

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--datasets', nargs='*', default=DATASETS)
    parser.add_argument('--candidates', type=int, default=100)
    parser.add_argument('--repeat', type=int, default=5)
    parser.add_argument('--cold-runs', type=int, default=3)
    parser.add_argument('--rebuild-candidates', type=int, default=5)
    parser.add_argument('--quick', action='store_true', help='fewer repeats (see above)')
    parser.add_argument('--clock', choices=sorted(CLOCKS), default='cpu')
    parser.add_argument('--json', type=Path, default=Path('out/peers.json'))
    parser.add_argument('--cold-child', help=argparse.SUPPRESS)
    parser.add_argument('--cold-side', default='graph_opt', help=argparse.SUPPRESS)
    args = parser.parse_args()
    _clock[0] = CLOCKS[args.clock]
    if args.cold_child:
        cold_child(args.cold_child, args.candidates, args.cold_side)
        return
    if args.quick:
        args.repeat, args.cold_runs, args.rebuild_candidates = 3, 1, 2
    from live_server import machine

    print(f'load before: {os.getloadavg()}', file=sys.stderr)
    rows = []
    with single_threaded_blas():
        for name in args.datasets:
            rows.append(measure(name, args))
            print(f'{name} done, load {os.getloadavg()}', file=sys.stderr)
    report = {'machine': machine(), 'clock': args.clock, 'rows': rows}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=1))
    print(table(rows))
    print(f'\nclock: {args.clock}; machine: {report["machine"]}')


if __name__ == '__main__':
    main()
