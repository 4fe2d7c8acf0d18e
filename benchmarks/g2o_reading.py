"""Benchmark: reading a big g2o file, in units of the fastest factorization of its own ``L_r``.

Writes a 100,000-vertex random walk with loop closures and a 100,000-vertex lawnmower grid
(:mod:`graph_opt.core.information.synthetic`, written by
:func:`graph_opt.core.graph.g2o_writer.write_g2o`; ``--se3`` adds a 3D grid of
``VERTEX_SE3:QUAT``/``EDGE_SE3:QUAT`` lines) into ``--dir`` (kept there for the next run), then
times :func:`graph_opt.core.graph.io.read_g2o_file` on each (median of ``--repeat`` runs, the
whole read: bytes, decoding, parsing, validation, the :class:`PoseGraph`) against the unit of
``benchmarks/yardstick.py`` on the same graph: the fastest factorization + log det of its
anchored ``L_r`` (D weights, eq. 41) a pip wheel offers, timed there as the raw library call
(the method is named). The two are timed in alternation, ``--repeat`` rounds of every
yardstick method once and one read, so that both see the same load; medians. Prints one line
per graph with the load average before and after.
Run from the repository root:

    .venv/bin/python benchmarks/g2o_reading.py [--dir /tmp/g2o_reading] [--repeat 5]
        [--clock wall|cpu] [--se3]

``--clock cpu`` times the CPU seconds of this process (all its threads) for both the read and
the unit; the default is wall time.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def _load() -> str:
    return ' '.join(f'{v:.2f}' for v in os.getloadavg())


def _se3_grid(side: int) -> object:
    """A ``side`` x ``side`` x 4 SE(3) grid: odometry along rows, links between layers."""
    from graph_opt.core.graph.pose_graph import Group, PoseGraph

    rng = np.random.default_rng(0)
    layers = 4
    n = side * side * layers
    index = np.arange(n).reshape(layers, side, side)
    pairs = np.concatenate(
        [
            np.stack([index[:, :, :-1].ravel(), index[:, :, 1:].ravel()], axis=1),
            np.stack([index[:, :-1, :].ravel(), index[:, 1:, :].ravel()], axis=1),
            np.stack([index[:-1].ravel(), index[1:].ravel()], axis=1),
        ]
    )
    grid = np.stack(np.meshgrid(*(np.arange(s) for s in index.shape), indexing='ij'), -1)
    xyz = grid.reshape(-1, 3)[:, ::-1] + rng.normal(0, 0.05, (n, 3))
    quat = rng.normal(0, 0.1, (n, 4)) + [0, 0, 0, 1]
    poses = np.hstack([xyz, quat / np.linalg.norm(quat, axis=1)[:, None]])
    g = rng.normal(size=(pairs.shape[0], 6, 6))
    info = g @ np.swapaxes(g, 1, 2) + 6 * np.eye(6)
    return PoseGraph.from_arrays(Group.SE3, np.arange(n), poses, pairs, info)


def main() -> None:
    from graphs import reduced_upper_d
    from yardstick import FULL, measure, median_seconds

    from graph_opt.core.base.blas import single_threaded_blas
    from graph_opt.core.graph.g2o_writer import write_g2o
    from graph_opt.core.graph.io import read_g2o_file
    from graph_opt.core.information.synthetic import grid_world, random_walk_world

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--dir', type=Path, default=Path('/tmp/g2o_reading'))
    parser.add_argument('--repeat', type=int, default=5)
    parser.add_argument('--vertices', type=int, default=100_000)
    parser.add_argument('--clock', choices=['wall', 'cpu'], default='wall')
    parser.add_argument('--se3', action='store_true', help='also a 3D grid of SE(3) lines')
    args = parser.parse_args()
    clock = time.process_time if args.clock == 'cpu' else time.perf_counter
    args.dir.mkdir(parents=True, exist_ok=True)
    n = args.vertices
    side = int(round(np.sqrt(n)))
    makers = {
        f'walk{n}': lambda: random_walk_world(n, seed=0),
        f'grid{n}': lambda: grid_world(side, -(-n // side), seed=0),
    }
    if args.se3:
        third = int(round(np.sqrt(n / 4)))
        makers[f'se3grid{third * third * 4}'] = lambda: _se3_grid(third)
    print(f'clock: {args.clock}; repeat {args.repeat}', flush=True)
    with single_threaded_blas():
        for name, make in makers.items():
            path = args.dir / f'{name}.g2o'
            if not path.exists():
                write_g2o(make(), path)  # type: ignore[arg-type]
            graph = read_g2o_file(path).graph
            upper = reduced_upper_d(graph)
            before = _load()
            # rounds of (every yardstick method once, one read): both see the same load
            units: dict[str, list[float]] = {}
            reads = []
            for _ in range(args.repeat):
                for method, seconds in measure(upper, 1, clock)['seconds'].items():
                    units.setdefault(method, []).append(seconds)
                reads.append(median_seconds(lambda path=path: read_g2o_file(path), 1, clock))
            medians = {method: statistics.median(times) for method, times in units.items()}
            fastest = min(FULL, key=medians.__getitem__)
            unit, read = medians[fastest], statistics.median(reads)
            size = path.stat().st_size / 1e6
            print(
                f'{name}: n={graph.node_count} m={graph.edge_count} ({size:.1f} MB): '
                f'read_g2o_file {read:.3f} s = {read / unit:.2f} factorizations + log det of '
                f'L_r by {fastest} ({unit * 1e3:.1f} ms; raw qdldl '
                f'{medians["qdldl"] * 1e3:.1f} ms); load {before} -> {_load()}',
                flush=True,
            )


if __name__ == '__main__':
    main()
