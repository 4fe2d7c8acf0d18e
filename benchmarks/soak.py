"""Live soak: the utility_server under a steady stream of candidate batches and new graphs, its
RSS sampled, every answer compared to the offline ``score`` command.

Starts the installed ``utility_server`` (``config/utility_server.yaml``, ``criteria [D, A]``) on a
private ROS domain over loopback. A planner written the usual rclpy way (a
``create_publisher(MarkerArray, 'candidate_paths', 10)``) publishes a batch of ``--candidates``
straight paths from the robot's latest vertex at ``--rate``, each batch with ids of its own; a
SLAM publisher (latched) sends a new MITb subgraph (the first 300, 350, ... 808 vertices, then
again) every ``--graph-period`` seconds. The server's RSS is read from ``/proc`` every
``--rss-period`` seconds. Afterwards every answer (each names its graph by ``graph_latest_id``
and its batch by its ids) is compared with ``python -m graph_opt score GRAPH.g2o --candidates
BATCH.csv --criteria D,A --json`` run in-process on the same graph and batch, and every batch
must have been answered. Run from the repository root:

    .venv/bin/python benchmarks/soak.py [--seconds 600] [--json out/soak.json]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from graph_opt.commands.entry_points import main as graph_opt_main
from graph_opt.core.graph.g2o_writer import write_g2o
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.graph.pose_graph import PoseGraph
from graph_opt.ros import conversions

sys.path.insert(0, str(Path(__file__).resolve().parent))
from live_server import REPO, LiveServer, machine  # noqa: E402

DATA = REPO / 'graph_opt' / 'data'
#: Candidate ids of batch ``b`` are ``b * ID_STEP + i``.
ID_STEP = 1000
SIZES = list(range(300, 808, 50)) + [808]


def rss_kb(pid: int) -> int:
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1])
    raise RuntimeError(f'no VmRSS for {pid}')


def batch_paths(graph: PoseGraph, count: int, rng: np.random.Generator) -> list[np.ndarray]:
    """``count`` paths of 2-4 points from the latest vertex, 3-15 m long, random headings."""
    assert graph.poses is not None
    here = graph.poses[-1, :2]
    paths = []
    for _ in range(count):
        heading, length = rng.uniform(0, 2 * np.pi), rng.uniform(3.0, 15.0)
        steps = int(rng.integers(1, 4))
        fractions = np.linspace(0.0, 1.0, steps + 1)[:, None]
        bend = rng.uniform(-0.4, 0.4)
        angles = heading + bend * fractions
        points = here + length * fractions * np.hstack([np.cos(angles), np.sin(angles)])
        points[0] = here + 0.05  # off the vertex itself
        paths.append(points)
    return paths


def offline_score(graph_file: Path, paths: list[np.ndarray], ids: list[int], tmp: Path) -> Any:
    """The JSON of ``score --criteria D,A --json`` on ``graph_file`` and the batch."""
    csv = tmp / f'batch_{ids[0] // ID_STEP}.csv'
    pairs = zip(ids, paths, strict=True)
    rows = [f'{i},{float(x)!r},{float(y)!r}' for i, path in pairs for x, y in path]
    csv.write_text('id,x,y\n' + '\n'.join(rows) + '\n')
    out = io.StringIO()
    argv = ['score', str(graph_file), '--candidates', str(csv), '--criteria', 'D,A']
    with contextlib.redirect_stdout(out):
        code = graph_opt_main([*argv, '--json'])
    assert code == 0, out.getvalue()
    return json.loads(out.getvalue())


class Soak(LiveServer):
    """The server and a peer: SLAM publisher (the harness's latched ones) and planner."""

    def __init__(self, domain: int, log_path: Path) -> None:
        self.answers: list[tuple[float, Any]] = []
        super().__init__(
            domain,
            log_path,
            'soak_benchmark',
            self._on_utilities,
            parameters=['criteria:=[D, A]', 'diagnostics_period_sec:=1.0'],
            spin_period=0.005,
            stop_timeout=15.0,
        )
        from visualization_msgs.msg import MarkerArray

        # The planner's publisher, the usual way: default QoS, depth 10.
        self.planner = self.node.create_publisher(MarkerArray, 'candidate_paths', 10)
        self.spin_until(lambda: self.planner.get_subscription_count() > 0, 10.0)

    def _on_utilities(self, msg: Any) -> None:
        self.answers.append((time.time(), conversions.utilities_from_multiarray(msg)))


def run(soak: Soak, args: argparse.Namespace, tmp: Path) -> dict[str, Any]:
    types = conversions.ros_output_types()
    mitb = read_g2o(DATA / 'MITb.g2o')
    rng = np.random.default_rng(0)
    graphs: dict[int, PoseGraph] = {}
    batches: dict[int, tuple[list[int], list[np.ndarray]]] = {}
    rss: list[tuple[float, int]] = []
    pid = soak.server.pid
    start = time.monotonic()
    next_graph = next_batch = next_rss = start
    graph: PoseGraph | None = None
    size_index = 0
    while time.monotonic() - start < args.seconds:
        now = time.monotonic()
        if now >= next_graph:
            graph = mitb.induced_by_first(SIZES[size_index % len(SIZES)])
            size_index += 1
            graphs[int(graph.ids[-1])] = graph
            vertices, edges = conversions.graph_messages(types, graph)
            soak.vertices.publish(vertices)
            soak.edges.publish(edges)
            next_graph += args.graph_period
        if now >= next_batch and graph is not None:
            number = len(batches)
            ids = [number * ID_STEP + i for i in range(args.candidates)]
            paths = batch_paths(graph, args.candidates, rng)
            batches[number] = (ids, paths)
            sec = int(time.time())
            soak.planner.publish(conversions.candidates_message(types, paths, ids, stamp=(sec, 0)))
            next_batch += 1.0 / args.rate
        if now >= next_rss:
            rss.append((now - start, rss_kb(pid)))
            next_rss += args.rss_period
        soak.spin_until(lambda: False, 0.002)
    soak.spin_until(lambda: False, 5.0)  # the last answers
    rss.append((time.monotonic() - start, rss_kb(pid)))
    seconds = time.monotonic() - start

    # every answer against the offline score command, on its graph and batch
    files: dict[int, Path] = {}
    cache: dict[tuple[int, int], Any] = {}
    answered: set[int] = set()
    worst = 0.0
    compared = mismatched = unmatched = 0
    for _, table in soak.answers:
        if table.ids.size == 0 or table.graph_latest_id != table.graph_latest_id:
            unmatched += 1
            continue
        number, latest = int(table.ids[0]) // ID_STEP, int(table.graph_latest_id)
        if number not in batches or latest not in graphs:
            unmatched += 1
            continue
        answered.add(number)
        if (number, latest) not in cache:
            if latest not in files:
                files[latest] = write_g2o(graphs[latest], tmp / f'mitb_{latest + 1}.g2o')
            ids, paths = batches[number]
            cache[number, latest] = offline_score(files[latest], paths, ids, tmp)
        report = cache[number, latest]
        names = [c.value for c in table.criteria]
        want = {int(r['id']): [r['utilities'][n] for n in names] for r in report['candidates']}
        for i, row in zip(table.ids.tolist(), table.utilities, strict=True):
            expected = np.array(want[int(i)], dtype=float)
            got = np.asarray(row, dtype=float)
            compared += 1
            error = float(np.max(np.abs(got - expected) / np.maximum(np.abs(expected), 1e-300)))
            worst = max(worst, error)
            if not np.allclose(got, expected, rtol=1e-9, atol=1e-12):
                mismatched += 1
    values = np.array([kb for _, kb in rss], dtype=float) / 1024
    warm = [kb for t, kb in rss if t >= 60.0] or [kb for _, kb in rss]
    return {
        'seconds': seconds,
        'rate_hz': args.rate,
        'candidates_per_batch': args.candidates,
        'graph_period_s': args.graph_period,
        'graphs_published': size_index,
        'batches_published': len(batches),
        'batches_answered': len(answered),
        'batches_unanswered': sorted(set(batches) - answered)[:20],
        'answers': len(soak.answers),
        'answers_unmatched': unmatched,
        'rows_compared': compared,
        'rows_mismatched': mismatched,
        'worst_relative_difference': worst,
        'offline_scores': len(cache),
        'rss_mb': {
            'start': float(values[0]),
            'after_60_s': float(warm[0]) / 1024,
            'end': float(values[-1]),
            'max': float(values.max()),
            'samples': len(values),
        },
        'rss_samples_mb': [(round(t, 1), round(kb / 1024, 1)) for t, kb in rss],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=600.0)
    parser.add_argument('--rate', type=float, default=2.0, help='batches per second')
    parser.add_argument('--candidates', type=int, default=10)
    parser.add_argument('--graph-period', type=float, default=15.0)
    parser.add_argument('--rss-period', type=float, default=5.0)
    parser.add_argument('--domain-id', type=int, default=10 + (os.getpid() + 37) % 90)
    parser.add_argument('--json', type=Path, default=REPO / 'out' / 'soak.json')
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        soak = Soak(args.domain_id, Path(tmp) / 'server.log')
        try:
            figures = run(soak, args, Path(tmp))
        finally:
            code = soak.close()
        figures['server_exit_code'] = code
        figures['machine'] = machine()
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(figures, indent=1) + '\n')
    shown = {k: v for k, v in figures.items() if k not in ('rss_samples_mb', 'machine')}
    print(json.dumps(shown, indent=1))


if __name__ == '__main__':
    main()
