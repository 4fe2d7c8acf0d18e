"""Load benchmark: a 10,000-vertex graph updated at 10 Hz with 50 candidates, through a live
utility_server over loopback DDS.

Starts the installed ``utility_server`` (``config/utility_server.yaml``, debug log) on a private
ROS domain, publishes one batch of candidates (straight lines from the latest vertex), then
republishes the pose graph (``pose_graph/vertices`` + ``pose_graph/edges``) at ``--rate`` for
``--seconds``. Each update is a new graph for the server (a new factorization), as in SLAM.
The server scores in its worker thread, latest wins: updates that arrive while it scores
replace each other and are counted as dropped stale. Per scored update the server's debug log
says which graph update it was and when the outputs were published; with the publish times
kept here that gives the latency from graph update to utilities published (and, by the
answer's ``graph_latest_id`` column, which names the update it was scored on, to utilities
received here). The server's ``diagnostics`` give the counters. Run from
the repository root:

    .venv/bin/python benchmarks/load.py [--graph city10000] [--candidates 50] [--rate 10]
        [--seconds 30] [--json out/load.json]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from graph_opt.core.graph.io import read_g2o
from graph_opt.ros import conversions

sys.path.insert(0, str(Path(__file__).resolve().parent))
from live_server import REPO, LiveServer, machine

DATA = REPO / 'graph_opt' / 'data'
SCORED = re.compile(
    r'\[DEBUG\] \[([0-9.]+)\] .*candidates scored on .*\(ids from (\d+)\) in ([0-9.]+) ms.*'
    r', ([0-9.]+) ms after it was accepted'
)
#: Update k shifts every vertex id by k * ID_STEP, so the server's log names the update it
#: scored even when DDS replaced some updates before the server took them.
ID_STEP = 1_000_000


def distribution(values: list[float]) -> dict[str, float]:
    a = np.array(values)
    if a.size == 0:
        return {}
    return {
        'count': int(a.size),
        'median_s': float(np.median(a)),
        'p90_s': float(np.percentile(a, 90)),
        'p99_s': float(np.percentile(a, 99)),
        'max_s': float(a.max()),
        'min_s': float(a.min()),
    }


class Load(LiveServer):
    """The server subprocess and an rclpy peer on a private domain."""

    def __init__(self, domain: int, log_path: Path) -> None:
        self.received: list[float] = []
        #: ``(receive time, update number)`` per answer, the update read from the answer's
        #: ``graph_latest_id`` column (update k shifted every id by k * ID_STEP).
        self.answers: list[tuple[float, int]] = []
        self.diagnostics: dict[str, dict[str, str]] = {}
        super().__init__(
            domain,
            log_path,
            'load_benchmark',
            self._on_utilities,
            parameters=['diagnostics_period_sec:=0.2'],
            spin_period=0.005,
            stop_timeout=15.0,
        )
        from diagnostic_msgs.msg import DiagnosticArray

        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)

    def _on_utilities(self, msg: Any) -> None:
        now = time.time()
        self.received.append(now)
        table = conversions.utilities_from_multiarray(msg)
        if table.graph_latest_id == table.graph_latest_id:  # not NaN
            self.answers.append((now, int(table.graph_latest_id) // ID_STEP))

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            self.diagnostics[status.name] = {kv.key: kv.value for kv in status.values}

    def topic(self, name: str) -> dict[str, str]:
        return self.diagnostics.get(f'/utility_server: /{name}', {})

    def scoring(self) -> dict[str, str]:
        return self.diagnostics.get('/utility_server: scoring', {})


def run(load: Load, name: str, count: int, rate: float, seconds: float) -> dict[str, Any]:
    graph = read_g2o(DATA / f'{name}.g2o')
    assert graph.poses is not None
    types = conversions.ros_output_types()
    here = graph.poses[-1, :2]
    angles = np.linspace(0.0, 2 * np.pi, count, endpoint=False)
    paths = [np.array([here, here + 10.0 * np.array([np.cos(a), np.sin(a)])]) for a in angles]
    vertices, edges = conversions.graph_messages(types, graph)
    vertex_rows = np.array(vertices.data, dtype=np.float64)
    edge_rows = np.array(edges.data, dtype=np.float64)
    vertex_id_column = np.arange(vertex_rows.size) % int(vertices.layout.dim[1].size) == 0
    edge_id_columns = np.arange(edge_rows.size) % int(edges.layout.dim[1].size) < 2
    load.candidates.publish(conversions.candidates_message(types, paths, range(count)))
    published: list[float] = []
    start = time.monotonic()
    period = 1.0 / rate
    late = []
    while len(published) < int(round(seconds * rate)):
        tick = start + len(published) * period
        load.spin_until(lambda t=tick: time.monotonic() >= t, period + 1.0)
        late.append(time.monotonic() - tick)
        shift = float((len(published) + 1) * ID_STEP)
        vertices.data = vertex_rows + np.where(vertex_id_column, shift, 0.0)
        edges.data = edge_rows + np.where(edge_id_columns, shift, 0.0)
        published.append(time.time())
        load.vertices.publish(vertices)
        load.edges.publish(edges)
    updates = len(published)

    def settled() -> bool:
        s = load.scoring()
        done = sum(int(s.get(k, 0)) for k in ('scored', 'dropped_stale', 'failed'))
        return (
            s.get('busy') == 'false'
            and s.get('pending') == 'false'
            and done >= int(s.get('requested', 1))
        )

    load.spin_until(lambda: False, 1.0)
    load.spin_until(settled, 60.0)
    load.spin_until(lambda: False, 0.5)
    scoring = dict(load.scoring())
    events = []
    in_node: list[float] = []
    for line in load.log_path.read_text().splitlines():
        match = SCORED.search(line)
        if match:
            events.append(
                (
                    float(match.group(1)),
                    float(match.group(3)) / 1e3,
                    int(match.group(2)) // ID_STEP,
                )
            )
            in_node.append(float(match.group(4)) / 1e3)
    assert vertices.layout.data_offset == 0 and edges.layout.data_offset == 0
    to_published = [t - published[k - 1] for t, _, k in events if 1 <= k <= updates]
    # Each answer names the graph it was scored on (graph_latest_id): matched exactly.
    to_received = [r - published[k - 1] for r, k in load.answers if 1 <= k <= updates]
    scoring_times = [s for _, s, k in events if 1 <= k <= updates]
    graph_updates = int(scoring.get('graph_updates', 0))
    dropped = int(scoring.get('dropped_stale', 0))
    scored = int(scoring.get('scored', 0))
    thirds = np.array_split(np.array(to_published), 3) if len(to_published) >= 3 else []
    return {
        'graph': name,
        'nodes': graph.node_count,
        'edges': graph.edge_count,
        'candidates': count,
        'rate_hz': rate,
        'seconds': seconds,
        'updates_published': updates,
        'publisher_late_max_s': float(max(late)),
        'server_graph_updates_received': graph_updates,
        'scored': scored,
        'dropped_stale': dropped,
        'failed': int(scoring.get('failed', 0)),
        'requested': int(scoring.get('requested', 0)),
        'latency_update_to_published': distribution(to_published),
        'latency_update_to_received': distribution(to_received),
        'scoring': distribution(scoring_times),
        'latency_accepted_to_published': distribution(in_node),
        'latency_median_by_third_s': [float(np.median(t)) for t in thirds],
        'vertices_received': int(load.topic('pose_graph/vertices').get('received', 0)),
        'edges_received': int(load.topic('pose_graph/edges').get('received', 0)),
        # Latest wins at both ends: DDS (depth 1) may replace an update the executor has not
        # taken yet, the worker's slot one that has not started. Kept up: nothing queues, so
        # latency does not grow over the run, and all requested work is accounted for.
        'kept_up': bool(
            scored + dropped + int(scoring.get('failed', 0)) == int(scoring['requested'])
            and (
                not thirds or float(np.median(thirds[-1])) < 2 * float(np.median(thirds[0])) + 0.5
            )
        ),
        'diagnostics_scoring': scoring,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--graph', default='city10000')
    parser.add_argument('--candidates', type=int, default=50)
    parser.add_argument('--rate', type=float, default=10.0, help='graph updates per second')
    parser.add_argument('--seconds', type=float, default=30.0)
    parser.add_argument('--domain-id', type=int, default=10 + (os.getpid() + 37) % 90)
    parser.add_argument('--json', type=Path, default=REPO / 'out' / 'load.json')
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        load = Load(args.domain_id, Path(tmp) / 'utility_server.log')
        try:
            result = run(load, args.graph, args.candidates, args.rate, args.seconds)
        finally:
            exit_code = load.close()
    result['server_exit_code'] = exit_code
    report = {
        'benchmark': 'graph updates at a fixed rate -> candidate_utilities (loopback DDS)',
        'machine': machine(),
        'result': result,
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=2) + '\n')
    r = result
    print(
        f'{r["graph"]}: {r["nodes"]} vertices, {r["edges"]} edges, {r["candidates"]} candidates, '
        f'{r["updates_published"]} updates at {r["rate_hz"]:g} Hz'
    )
    print(
        f'server took {r["vertices_received"]} vertices and {r["edges_received"]} edges messages, '
        f'{r["server_graph_updates_received"]} graph updates; scored {r["scored"]}, '
        f'dropped as stale {r["dropped_stale"]}, failed {r["failed"]}; kept up: {r["kept_up"]}'
    )
    for key in (
        'latency_update_to_published',
        'latency_update_to_received',
        'latency_accepted_to_published',
        'scoring',
    ):
        d = r[key]
        if d:
            print(
                f'{key}: median {1e3 * d["median_s"]:.0f} ms, p90 {1e3 * d["p90_s"]:.0f} ms, '
                f'p99 {1e3 * d["p99_s"]:.0f} ms, max {1e3 * d["max_s"]:.0f} ms (n={d["count"]})'
            )
    print(f'server exit code {exit_code}; wrote {args.json}')


if __name__ == '__main__':
    main()
