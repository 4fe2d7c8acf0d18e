"""Helpers of the live ROS tests: the server as a subprocess, and an rclpy peer in-process.

Each test module sets ``DOMAIN_OFFSET``; its ROS domain is derived from this process's id and
that offset, so concurrent test runs and the modules of one run do not hear each other. All
traffic stays on loopback (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[2]
SERVER_EXECUTABLE = Path(sys.executable).parent / 'utility_server'
READY_PATTERN = re.compile(r'utility_server\]: ready')
STARTUP_TIMEOUT = 20.0


def domain_id(offset: int) -> int:
    """A ROS domain for this process and a test module: 10..99."""
    return 10 + (os.getpid() * 7 + offset) % 90


def ros_environment(domain: int) -> dict[str, str]:
    """This process's environment (the ROS wheels need it) with loopback DDS on ``domain``."""
    env = os.environ.copy()
    env['ROS_DOMAIN_ID'] = str(domain)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'
    env.setdefault('ROS_LOG_DIR', str(REPO / 'out' / 'ros_log'))
    return env


def slow_city_batch(count: int = 100) -> tuple[Any, list[Any]]:
    """city10000 and ``count`` random 8-step paths from its latest vertex: seconds to score
    under D, A and E (the slow-scoring tests)."""
    import numpy as np

    from graph_opt.core.graph.io import read_g2o

    city = read_g2o(REPO / 'graph_opt' / 'data' / 'city10000.g2o')
    assert city.poses is not None
    rng = np.random.default_rng(0)
    here = city.poses[-1, :2]
    paths = [np.vstack([here, here + np.cumsum(rng.normal(0, 3, (8, 2)), axis=0)])
             for _ in range(count)]  # fmt: skip
    return city, paths


class ServerProcess:
    """A running ``utility_server`` whose console output goes to a log file."""

    def __init__(self, command: list[str], env: dict[str, str], log_path: Path) -> None:
        self.command = command
        self.log_path = log_path
        self._log = log_path.open('w')
        self.process = subprocess.Popen(
            command, env=env, stdout=self._log, stderr=subprocess.STDOUT, cwd=REPO
        )

    def log(self) -> str:
        """Everything the server printed so far."""
        return self.log_path.read_text(errors='replace')

    def wait_for_log(self, pattern: str | re.Pattern[str], timeout: float = 10.0) -> str:
        """Wait until the log matches ``pattern``; fail with the log if it does not."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            text = self.log()
            if re.search(pattern, text):
                return text
            if self.process.poll() is not None:
                break
            time.sleep(0.05)
        pytest.fail(
            f'server log never matched {pattern!r} (exit code {self.process.poll()}):\n'
            + self.log()
        )

    def stop(self, timeout: float = 10.0) -> int:
        """Terminate by PID (SIGTERM, then SIGKILL after ``timeout``); the exit code."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout)
        self._log.close()
        return int(self.process.returncode)


class Peer:
    """An rclpy node in this process, on its own context, to talk to the server."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(
            context=self.context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO
        )
        self.node = rclpy.create_node('graph_opt_test_peer', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, condition: Callable[[], bool], timeout: float = 10.0) -> bool:
        """Spin until ``condition()`` holds; whether it did within ``timeout``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return condition()

    def wait_matched(
        self, publishers: list[Any], subscriptions: list[Any], timeout: float = 10.0
    ) -> None:
        """Wait until every publisher and subscription is matched with the server's end."""

        def matched() -> bool:
            return all(p.get_subscription_count() > 0 for p in publishers) and all(
                s.get_publisher_count() > 0 for s in subscriptions
            )

        names = [e.topic_name for e in [*publishers, *subscriptions]]
        assert self.spin_until(matched, timeout), 'not matched: ' + ', '.join(names)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)
