"""Benchmark: graph update -> candidate utilities received, through a live utility_server.

Starts the installed ``utility_server`` (with ``config/utility_server.yaml``) as a subprocess
on a private ROS domain over loopback, publishes a batch of candidates from the latest vertex,
then republishes the pose graph (``pose_graph/vertices`` + ``pose_graph/edges``) repeatedly and
times each update from the moment it is published to the moment its ``candidate_utilities``
message arrives. For comparison it also times the core's scoring alone and the server engine's
conversion of the last update's messages into its graph ("convert"), in this process. Run
from the repository root:

    .venv/bin/python benchmarks/latency.py [GRAPH ...] [--candidates 20] [--repeat 20]
        [--length 10] [--grow K] [--json out/latency.json] [--fastdds-profile none|FILE|compare]

``--grow K`` publishes a growing graph instead: its edges in the order they were made, each
update ``K`` vertices more than the one before, the last the whole graph (a node publishing per
keyframe when ``K`` is 1).

``--fastdds-profile FILE`` runs both sides with ``FASTRTPS_DEFAULT_PROFILES_FILE=FILE``;
``compare`` runs the whole benchmark twice, in fresh processes, without a profile and with
``config/fastdds_large_graphs.xml``, and reports both side by side.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from graph_opt.core.graph.io import read_g2o
from graph_opt.core.graph.pose_graph import PoseGraph
from graph_opt.ros import conversions
from graph_opt.ros.settings import settings_from_parameters

sys.path.insert(0, str(Path(__file__).resolve().parent))
from live_server import PARAMS_FILE, REPO, LiveServer, machine

DATA = REPO / 'graph_opt' / 'data'
PROFILE = REPO / 'config' / 'fastdds_large_graphs.xml'
PROFILE_VARIABLE = 'FASTRTPS_DEFAULT_PROFILES_FILE'


def star_candidates(graph: PoseGraph, count: int, length: float) -> list[np.ndarray]:
    """``count`` straight candidates of ``length`` metres from the latest vertex, all around."""
    assert graph.poses is not None
    here = graph.poses[-1, :2]
    angles = np.linspace(0.0, 2 * np.pi, count, endpoint=False)
    return [np.array([here, here + length * np.array([np.cos(a), np.sin(a)])]) for a in angles]


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.array(values), q))


class Bench(LiveServer):
    """The server subprocess and an rclpy peer on a private domain."""

    def __init__(self, domain: int, log_path: Path) -> None:
        self.arrivals: list[tuple[float, int]] = []
        self.published: list[float] = []
        self.has_graph = False
        super().__init__(domain, log_path, 'latency_benchmark', self._on_utilities)
        self.types = conversions.ros_output_types()

    def _on_utilities(self, msg: Any) -> None:
        self.arrivals.append((time.perf_counter(), int(msg.layout.dim[0].size)))

    def server_events(self) -> list[tuple[float, float]]:
        """One entry per scoring, from the server's debug log: when the graph that caused it
        arrived (wall clock [s], NaN if new candidates caused it) and how long scoring took."""
        events = []
        graph_arrived = math.nan
        for line in self.log_path.read_text().splitlines():
            stamp = re.search(r'\[DEBUG\] \[([0-9.]+)\]', line)
            if stamp and ': graph from ' in line:
                graph_arrived = float(stamp.group(1))
            took = re.search(r'candidates scored on .* in ([0-9.]+) ms', line)
            if took:
                by_graph = '(after /pose_graph/' in line
                events.append(
                    (graph_arrived if by_graph else math.nan, float(took.group(1)) / 1e3)
                )
        return events

    def latency(self, vertices: Any, edges: Any, timeout: float = 60.0) -> float:
        """Publish one graph update and wait for the utilities it causes."""
        before = len(self.arrivals)
        self.published.append(time.time())
        start = time.perf_counter()
        self.vertices.publish(vertices)
        self.edges.publish(edges)
        if not self.spin_until(lambda: len(self.arrivals) > before, timeout):
            raise RuntimeError('no utilities after a graph update:\n' + self.log_path.read_text())
        return self.arrivals[before][0] - start


def measure(
    bench: Bench, name: str, count: int, length: float, repeat: int, grow: int = 0
) -> dict[str, Any]:
    graph = read_g2o(DATA / f'{name}.g2o')
    paths = star_candidates(graph, count, length)
    if grow:
        # A growing graph: its edges in the order they were made, each update `grow` vertices
        # more, the last one the whole graph.
        ordered = graph.select_edges(np.argsort(graph.edges.max(axis=1), kind='stable'))
        sizes = [graph.node_count - grow * (repeat - i) for i in range(repeat + 1)]
        updates = [
            conversions.graph_messages(bench.types, ordered.induced_by_first(size))
            for size in sizes
        ]
    else:
        updates = [conversions.graph_messages(bench.types, graph)] * (repeat + 1)
    vertices, edges = updates[0]
    before = len(bench.arrivals)
    bench.candidates.publish(conversions.candidates_message(bench.types, paths, range(count)))
    if bench.has_graph:
        # The new candidates are first scored on the previous graph: wait for that answer.
        bench.spin_until(lambda: len(bench.arrivals) > before, 60.0)
    bench.latency(vertices, edges)  # warm-up, and from here one answer per update
    bench.has_graph = True
    logged = len(bench.arrivals)  # the server logs one event per answer, after publishing it
    bench.spin_until(lambda: len(bench.server_events()) >= logged, 5.0)
    latencies = [bench.latency(*update) for update in updates[1:]]
    bench.spin_until(lambda: len(bench.server_events()) >= logged + repeat, 5.0)
    events = bench.server_events()[logged : logged + repeat]
    received = [e[0] - p for e, p in zip(events, bench.published[-repeat:], strict=True)]
    server_scoring = [e[1] for e in events]

    from graph_opt.ros.safe_yaml import load_yaml

    settings = settings_from_parameters(load_yaml(PARAMS_FILE)['/**']['ros__parameters'])
    scoring = []
    for _ in range(min(repeat, 5)):
        start = time.perf_counter()
        settings.score(graph, paths)
        scoring.append(time.perf_counter() - start)
    conversion = conversion_seconds(settings, bench.types, *updates[-1])
    return {
        'graph': name,
        'nodes': graph.node_count,
        'edges': graph.edge_count,
        'candidates': count,
        'candidate_length_m': length,
        'grown_by_per_update': grow,
        'criteria': [c.value for c in settings.criteria],
        'repetitions': repeat,
        'latency_s': latencies,
        'latency_median_s': statistics.median(latencies),
        'latency_p90_s': percentile(latencies, 90),
        'latency_max_s': max(latencies),
        'graph_received_after_s': received,
        'graph_received_after_median_s': statistics.median(received),
        'server_scoring_s': server_scoring,
        'server_scoring_median_s': statistics.median(server_scoring),
        'scoring_in_process_median_s': statistics.median(scoring),
        'conversion_in_process_median_s': conversion,
    }


def conversion_seconds(settings: Any, types: Any, vertices: Any, edges: Any) -> float:
    """Median seconds of the server's engine turning a deserialized vertices and edges message
    into its validated graph (the messages round-tripped through their serialization)."""
    from rclpy.serialization import deserialize_message, serialize_message

    from graph_opt.ros.engine import InputKind, UtilityEngine

    parsed = [deserialize_message(serialize_message(m), type(m)) for m in (vertices, edges)]
    engine = UtilityEngine(settings, types)
    times = []
    for _ in range(7):
        start = time.perf_counter()
        engine.handle(InputKind.VERTICES, 'pose_graph/vertices', parsed[0])
        engine.handle(InputKind.EDGES, 'pose_graph/edges', parsed[1])
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def compare_profiles(args: argparse.Namespace) -> None:
    """The benchmark without a Fast DDS profile and with PROFILE, each in a fresh process."""
    runs = {}
    for label, profile in (('none', None), ('fastdds_large_graphs.xml', PROFILE)):
        out = args.json.with_name(f'{args.json.stem}_{Path(label).stem}.json')
        command = [
            sys.executable, __file__, *args.graphs, '--candidates', str(args.candidates),
            '--length', str(args.length), '--repeat', str(args.repeat), '--grow', str(args.grow),
            '--domain-id', str(args.domain_id), '--json', str(out),
            '--fastdds-profile', 'none' if profile is None else str(profile),
        ]  # fmt: skip
        subprocess.run(command, check=True)
        runs[label] = json.loads(out.read_text())
    report = {
        'benchmark': 'graph update -> candidate_utilities received, without and with a profile',
        'machine': machine(),
        'runs': runs,
    }
    args.json.write_text(json.dumps(report, indent=2) + '\n')
    print(f'{"graph":<12}{"profile":<26}{"median":>10}{"p90":>10}{"max":>10}')
    for label, run in runs.items():
        for r in run['results']:
            print(
                f'{r["graph"]:<12}{label:<26}{1e3 * r["latency_median_s"]:>8.1f}ms'
                f'{1e3 * r["latency_p90_s"]:>8.1f}ms{1e3 * r["latency_max_s"]:>8.1f}ms'
            )
    print(f'wrote {args.json}')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('graphs', nargs='*', default=['MITb', 'city10000'])
    parser.add_argument('--candidates', type=int, default=20)
    parser.add_argument('--length', type=float, default=10.0, help='candidate length [m]')
    parser.add_argument('--repeat', type=int, default=20)
    parser.add_argument(
        '--grow',
        type=int,
        default=0,
        help='each update grows the graph by this many vertices (default 0: republished)',
    )
    parser.add_argument('--domain-id', type=int, default=10 + os.getpid() % 90)
    parser.add_argument('--json', type=Path, default=REPO / 'out' / 'latency.json')
    parser.add_argument(
        '--fastdds-profile',
        default=None,
        help="'none' (no profile), a Fast DDS XML file for both sides, or 'compare' (both, "
        'side by side); default: the environment as it is',
    )
    args = parser.parse_args()
    args.json.parent.mkdir(parents=True, exist_ok=True)
    if args.fastdds_profile == 'compare':
        compare_profiles(args)
        return
    if args.fastdds_profile == 'none':
        os.environ.pop(PROFILE_VARIABLE, None)
    elif args.fastdds_profile is not None:
        os.environ[PROFILE_VARIABLE] = str(Path(args.fastdds_profile).resolve())
    with tempfile.TemporaryDirectory() as tmp:
        bench = Bench(args.domain_id, Path(tmp) / 'utility_server.log')
        try:
            results = [
                measure(bench, name, args.candidates, args.length, args.repeat, args.grow)
                for name in args.graphs
            ]
        finally:
            bench.close()
    report = {
        'benchmark': 'graph update -> candidate_utilities received (loopback DDS)',
        'machine': machine(),
        'fastdds_profile': os.environ.get(PROFILE_VARIABLE),
        'results': results,
    }
    args.json.write_text(json.dumps(report, indent=2) + '\n')
    print(
        f'{"graph":<12}{"nodes":>7}{"edges":>7}{"cand.":>6}{"median":>10}{"p90":>10}'
        f'{"max":>10}{"received":>10}{"scoring":>10}{"convert":>10}'
    )
    for r in results:
        print(
            f'{r["graph"]:<12}{r["nodes"]:>7}{r["edges"]:>7}{r["candidates"]:>6}'
            f'{1e3 * r["latency_median_s"]:>8.1f}ms{1e3 * r["latency_p90_s"]:>8.1f}ms'
            f'{1e3 * r["latency_max_s"]:>8.1f}ms'
            f'{1e3 * r["graph_received_after_median_s"]:>8.1f}ms'
            f'{1e3 * r["server_scoring_median_s"]:>8.1f}ms'
            f'{1e3 * r["conversion_in_process_median_s"]:>8.1f}ms'
        )
    print(f'wrote {args.json}')


if __name__ == '__main__':
    main()
