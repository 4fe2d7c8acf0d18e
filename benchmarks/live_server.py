"""The live-server harness of the benchmarks: the installed ``utility_server`` as a subprocess
and an rclpy peer, both on a private ROS domain over loopback.

:class:`LiveServer` starts the server (``config/utility_server.yaml``, debug log) with
``ROS_DOMAIN_ID`` set, discovery limited to localhost and an unbuffered log, waits for its
``ready`` line, then creates a node with latched ``pose_graph/vertices`` and
``pose_graph/edges`` publishers, a ``candidate_paths`` publisher and a ``candidate_utilities``
subscription, and waits until they match the server's. Used by ``latency.py`` and ``load.py``
(run from the repository root, which import it as a sibling module).
"""

from __future__ import annotations

import os
import platform
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
PARAMS_FILE = REPO / 'config' / 'utility_server.yaml'
SERVER = Path(sys.executable).parent / 'utility_server'


class LiveServer:
    """The server subprocess and an rclpy peer on a private domain.

    Parameters
    ----------
    domain
        The ROS domain id of both.
    log_path
        Where the server's output goes (read back for its ``ready`` line and debug events).
    node_name
        The peer node's name.
    on_utilities
        Callback of the ``candidate_utilities`` subscription.
    parameters
        Extra ``name:=value`` server parameters (``-p``), after the params file.
    spin_period
        ``spin_once`` timeout of :meth:`spin_until` [s].
    stop_timeout
        How long :meth:`close` waits for the server after SIGTERM before killing it [s].
    """

    def __init__(
        self,
        domain: int,
        log_path: Path,
        node_name: str,
        on_utilities: Callable[[Any], None],
        parameters: Sequence[str] = (),
        spin_period: float = 0.01,
        stop_timeout: float = 10.0,
    ) -> None:
        env = os.environ.copy()
        env.update(
            ROS_DOMAIN_ID=str(domain),
            ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
            RCUTILS_LOGGING_BUFFERED_STREAM='0',
        )
        self.log_path = log_path
        self.spin_period = spin_period
        self.stop_timeout = stop_timeout
        self._log = log_path.open('w')
        command = [str(SERVER), '--ros-args', '--params-file', str(PARAMS_FILE)]
        for parameter in parameters:
            command += ['-p', parameter]
        command += ['--log-level', 'utility_server:=debug']
        self.server = subprocess.Popen(
            command, env=env, stdout=self._log, stderr=subprocess.STDOUT
        )
        deadline = time.monotonic() + 30
        while not re.search(r'utility_server\]: ready', log_path.read_text()):
            if time.monotonic() > deadline or self.server.poll() is not None:
                raise RuntimeError('utility_server did not start:\n' + log_path.read_text())
            time.sleep(0.05)

        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import Float64MultiArray
        from visualization_msgs.msg import MarkerArray

        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(
            context=self.context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO
        )
        self.node = rclpy.create_node(node_name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.vertices = self.node.create_publisher(
            Float64MultiArray, 'pose_graph/vertices', latched
        )
        self.edges = self.node.create_publisher(Float64MultiArray, 'pose_graph/edges', latched)
        self.candidates = self.node.create_publisher(MarkerArray, 'candidate_paths', 1)
        utilities = self.node.create_subscription(
            Float64MultiArray, 'candidate_utilities', on_utilities, 10
        )
        publishers = (self.vertices, self.edges, self.candidates)
        if not self.spin_until(
            lambda: (
                all(p.get_subscription_count() > 0 for p in publishers)
                and utilities.get_publisher_count() > 0
            ),
            10.0,
        ):
            raise RuntimeError("the benchmark never matched the server's topics")

    def spin_until(self, condition: Callable[..., object], timeout: float) -> bool:
        """Spin the peer until ``condition()`` holds (True) or ``timeout`` [s] passes (False)."""
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=self.spin_period)
        return True

    def close(self) -> int:
        """Shut the peer down, stop the server (SIGTERM, then kill); its exit code."""
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)
        self.server.send_signal(signal.SIGTERM)
        try:
            self.server.wait(self.stop_timeout)
        except subprocess.TimeoutExpired:
            self.server.kill()
            self.server.wait()
        self._log.close()
        return int(self.server.returncode)


def machine() -> dict[str, Any]:
    """What the benchmark ran on, for its JSON report."""
    return {
        'platform': platform.platform(),
        'python': platform.python_version(),
        'cpus': os.cpu_count(),
        'load_average': os.getloadavg(),
    }
