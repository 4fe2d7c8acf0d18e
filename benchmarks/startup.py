r"""Start-up window: is a pose graph published ONCE with ROS's default QoS received?

A default-QoS (reliable, volatile) publisher delivers a message only to subscriptions it has
matched when it publishes; one published before that is lost. This benchmark measures how long
that window is for utility_server, in both start orders, each trial on a fresh ROS domain over
loopback:

* ``server_first``: the server is started and prints ``ready``; then a SLAM node is created
  (its own DDS participant, ``pose_graph/vertices`` and ``pose_graph/edges`` publishers,
  default QoS) and publishes a 5-vertex graph once, ``--delay`` seconds after its publishers
  were created.
* ``slam_first``: the SLAM node's publishers exist first; the server is started, and the graph
  is published once ``--delay`` seconds after the server's ``ready``.

Per trial it records whether the server took the graph (``graph_updates`` on its
``/diagnostics``) and when the SLAM publishers first counted the server's subscriptions
(``get_subscription_count() > 0``, from the moment above): a publish-once graph sent before
that moment is lost, one sent after is received. ``--server-pythonpath DIR`` runs
``python -m graph_opt.ros.utility_server`` from another source tree (e.g. main's, for a
before/after comparison). Run from the repository root:

    .venv/bin/python benchmarks/startup.py [--trials 16] [--delay 0.5] [--json out/startup.json]
    git archive main graph_opt | tar -x -C /tmp/main_tree
    .venv/bin/python benchmarks/startup.py --server-pythonpath /tmp/main_tree \
        --json out/startup_main.json
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from live_server import SERVER, machine

from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.ros import conversions

READY = re.compile(r'utility_server\]: ready')
ORDERS = ('server_first', 'slam_first')


def square() -> PoseGraph:
    poses = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 1.57], [0, 1, 3.14], [0.1, 0.1, 0]])
    edges = [[0, 1], [1, 2], [2, 3], [3, 4], [4, 0]]
    return PoseGraph.from_arrays(
        Group.SE2, [0, 1, 2, 3, 4], poses, edges, [np.diag([10.0, 10.0, 100.0])] * 5
    )


class Trial:
    """One server process and one SLAM peer on a private domain."""

    def __init__(self, domain: int, log_path: Path, pythonpath: str | None) -> None:
        self.domain = domain
        self.log_path = log_path
        self.pythonpath = pythonpath
        self.server: subprocess.Popen[bytes] | None = None
        self.graph_updates = 0
        self.publishers: list[Any] = []
        self.node: Any = None

    def _create_node(self) -> None:
        """The SLAM node: its own participant, created when the SLAM process would start."""
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(
            context=self.context,
            domain_id=self.domain,
            signal_handler_options=SignalHandlerOptions.NO,
        )
        self.node = rclpy.create_node('startup_benchmark_slam', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            if status.name.endswith(': scoring'):
                for kv in status.values:
                    if kv.key == 'graph_updates':
                        self.graph_updates = max(self.graph_updates, int(kv.value))

    def start_server(self) -> float:
        """Start the server; the monotonic time its ``ready`` line was seen."""
        env = os.environ.copy()
        env.update(
            ROS_DOMAIN_ID=str(self.domain),
            ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
            RCUTILS_LOGGING_BUFFERED_STREAM='0',
        )
        cwd = None
        if self.pythonpath is None:
            command = [str(SERVER)]
        else:
            # `python -m` puts the working directory first on sys.path: run it from that tree.
            cwd = self.pythonpath
            env['PYTHONPATH'] = self.pythonpath + os.pathsep + env.get('PYTHONPATH', '')
            command = [sys.executable, '-m', 'graph_opt.ros.utility_server']
        command += ['--ros-args', '-p', 'diagnostics_period_sec:=0.1']
        self._log = self.log_path.open('w')
        self.server = subprocess.Popen(
            command, env=env, stdout=self._log, stderr=subprocess.STDOUT, cwd=cwd
        )
        deadline = time.monotonic() + 30
        while not READY.search(self.log_path.read_text()):
            if time.monotonic() > deadline or self.server.poll() is not None:
                raise RuntimeError('utility_server did not start:\n' + self.log_path.read_text())
            if self.node is not None:
                self.executor.spin_once(timeout_sec=0.005)
            else:
                time.sleep(0.005)
        return time.monotonic()

    def create_slam(self) -> float:
        """Default-QoS graph publishers (depth 10, reliable, volatile); the time they exist."""
        from std_msgs.msg import Float64MultiArray

        self._create_node()
        self.publishers = [
            self.node.create_publisher(Float64MultiArray, 'pose_graph/vertices', 10),
            self.node.create_publisher(Float64MultiArray, 'pose_graph/edges', 10),
        ]
        return time.monotonic()

    def run(self, order: str, delay: float, settle: float) -> dict[str, Any]:
        if order == 'server_first':
            self.start_server()
            origin = self.create_slam()
        else:
            self.create_slam()
            self.spin(0.5)
            origin = self.start_server()
        matched_at = None
        published = False
        types = conversions.ros_output_types()
        messages = conversions.graph_messages(types, square())
        deadline = origin + max(delay, 0.0) + settle
        while time.monotonic() < deadline:
            now = time.monotonic()
            if matched_at is None and all(p.get_subscription_count() > 0 for p in self.publishers):
                matched_at = now
            if not published and now >= origin + delay:
                for publisher, msg in zip(self.publishers, messages, strict=True):
                    publisher.publish(msg)
                published = True
            if published and self.graph_updates > 0 and matched_at is not None:
                break
            self.executor.spin_once(timeout_sec=0.002)
        return {
            'received': self.graph_updates > 0,
            'matched_after_s': None if matched_at is None else matched_at - origin,
        }

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        if self.node is not None:
            self.executor.shutdown()
            self.node.destroy_node()
            self.rclpy.try_shutdown(context=self.context)
        if self.server is not None:
            self.server.send_signal(signal.SIGTERM)
            try:
                self.server.wait(10)
            except subprocess.TimeoutExpired:
                self.server.kill()
                self.server.wait()
            self._log.close()


def summary(trials: list[dict[str, Any]]) -> dict[str, Any]:
    matched = [t['matched_after_s'] for t in trials if t['matched_after_s'] is not None]
    return {
        'received': sum(t['received'] for t in trials),
        'trials': len(trials),
        'matched': len(matched),
        'matched_after_s_median': statistics.median(matched) if matched else None,
        'matched_after_s_max': max(matched) if matched else None,
        'matched_after_s_min': min(matched) if matched else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--trials', type=int, default=16)
    parser.add_argument('--delay', type=float, default=0.5, help='publish this long after [s]')
    parser.add_argument('--settle', type=float, default=4.0, help='then wait this long [s]')
    parser.add_argument('--server-pythonpath', default=None)
    parser.add_argument('--orders', nargs='+', default=list(ORDERS), choices=ORDERS)
    parser.add_argument('--domain-base', type=int, default=150)
    parser.add_argument('--json', type=Path, default=Path('out/startup.json'))
    args = parser.parse_args()
    results: dict[str, Any] = {
        'benchmark': 'publish-once default-QoS graph received by utility_server',
        'delay_s': args.delay,
        'server': args.server_pythonpath or str(SERVER),
        'load_average_before': os.getloadavg(),
    }
    logs = Path(tempfile.mkdtemp(prefix='startup_benchmark_'))
    for k, order in enumerate(args.orders):
        trials = []
        for n in range(args.trials):
            domain = args.domain_base + (k * args.trials + n) % 70
            trial = Trial(domain, logs / f'{order}_{n}.log', args.server_pythonpath)
            try:
                trials.append(trial.run(order, args.delay, args.settle))
            finally:
                trial.close()
            print(order, n, trials[-1], flush=True)
        results[order] = {'summary': summary(trials), 'trials': trials}
        log = (logs / f'{order}_0.log').read_text().splitlines()
        results['server_ready_line'] = next((line for line in log if 'ready' in line), '')
        print(order, results[order]['summary'], flush=True)
    results['machine'] = machine()
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(results, indent=2))
    print(f'written {args.json} (server logs in {logs})')


if __name__ == '__main__':
    main()
