"""Fixtures for the live ROS tests (helpers in :mod:`ros_harness`)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from ros_harness import (
    READY_PATTERN,
    SERVER_EXECUTABLE,
    STARTUP_TIMEOUT,
    Peer,
    ServerProcess,
    domain_id,
    ros_environment,
)


@pytest.fixture(scope='module')
def module_domain(request: pytest.FixtureRequest) -> int:
    return domain_id(int(getattr(request.module, 'DOMAIN_OFFSET', 0)))


@pytest.fixture(scope='module')
def start_server(
    module_domain: int, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Callable[..., ServerProcess]]:
    """Start ``utility_server`` with extra ``--ros-args``; every one is stopped at the end."""
    started: list[ServerProcess] = []

    def start(*ros_args: str, executable: Path = SERVER_EXECUTABLE) -> ServerProcess:
        log_path = tmp_path_factory.mktemp('server') / 'utility_server.log'
        command = [str(executable)]
        if ros_args:
            command += ['--ros-args', *ros_args]
        server = ServerProcess(command, ros_environment(module_domain), log_path)
        started.append(server)
        server.wait_for_log(READY_PATTERN, STARTUP_TIMEOUT)
        return server

    yield start
    for server in started:
        server.stop()


@pytest.fixture(scope='module')
def peer(module_domain: int) -> Iterator[Peer]:
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        patch.setenv('ROS_DOMAIN_ID', str(module_domain))
        node = Peer(module_domain)
        yield node
        node.close()
