"""Benchmark: reading a big g2o file, in units of one raw factorization of its own ``L_r``.

Writes a 100,000-vertex random walk with loop closures and a 100,000-vertex lawnmower grid
(:mod:`graph_opt.core.information.synthetic`, written by
:func:`graph_opt.core.graph.g2o_writer.write_g2o`) into ``--dir`` (kept there for the next
run), then times :func:`graph_opt.core.graph.io.read_g2o_file` on each (median of ``--repeat``
runs, the whole read: bytes, decoding, parsing, validation, the :class:`PoseGraph`) against the
unit: raw ``qdldl`` (AMD ordering included) factoring the upper triangle of the graph's anchored
``L_r`` (D weights, eq. 41) plus its log-determinant from the pivots, median of ``--repeat``.
Prints one line per graph and the load average. Run from the repository root:

    .venv/bin/python benchmarks/g2o_reading.py [--dir /tmp/g2o_reading] [--repeat 5]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np


def _median(run: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def _load() -> str:
    path = Path('/proc/loadavg')
    return ' '.join(path.read_text().split()[:3]) if path.exists() else '?'


def main() -> None:
    import qdldl

    from graph_opt.core.base.blas import single_threaded_blas
    from graph_opt.core.base.kiefer import Criterion, kiefer_matrix_norms
    from graph_opt.core.graph.g2o_writer import write_g2o
    from graph_opt.core.graph.io import read_g2o_file
    from graph_opt.core.information.synthetic import grid_world, random_walk_world
    from graph_opt.core.linalg.gauged import scalar_reduced_upper

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--dir', type=Path, default=Path('/tmp/g2o_reading'))
    parser.add_argument('--repeat', type=int, default=5)
    parser.add_argument('--vertices', type=int, default=100_000)
    args = parser.parse_args()
    args.dir.mkdir(parents=True, exist_ok=True)
    n = args.vertices
    side = int(round(np.sqrt(n)))
    makers = {
        f'walk{n}': lambda: random_walk_world(n, seed=0),
        f'grid{n}': lambda: grid_world(side, -(-n // side), seed=0),
    }
    with single_threaded_blas():
        for name, make in makers.items():
            path = args.dir / f'{name}.g2o'
            if not path.exists():
                write_g2o(make(), path)
            graph = read_g2o_file(path).graph
            weights = kiefer_matrix_norms(graph.information, Criterion.D)
            upper = scalar_reduced_upper(graph.node_count, graph.gauge_edges, weights)

            def factor(upper: object = upper) -> float:
                pivots = qdldl.Solver(upper, upper=True).factors()[1]
                return float(np.log(pivots).sum())

            unit = _median(factor, args.repeat)
            load = _load()
            read = _median(lambda path=path: read_g2o_file(path), args.repeat)
            size = path.stat().st_size / 1e6
            print(
                f'{name}: n={graph.node_count} m={graph.edge_count} ({size:.1f} MB): '
                f'read_g2o_file {read:.3f} s = {read / unit:.1f} raw qdldl factorizations '
                f'+ log det of L_r ({unit * 1e3:.1f} ms); load {load} -> {_load()}'
            )


if __name__ == '__main__':
    main()
