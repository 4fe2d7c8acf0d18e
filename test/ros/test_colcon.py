"""``colcon build`` of the repository installs a ``utility_server`` that the ament index finds."""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from ros_harness import READY_PATTERN, REPO, Peer, ServerProcess, ros_environment

pytestmark = pytest.mark.ros
DOMAIN_OFFSET = 1
COLCON = Path(sys.executable).parent / 'colcon'


def sourced(workspace: Path, command: str) -> list[str]:
    """``bash -c`` running ``command`` after sourcing the workspace's ``install/setup.bash``."""
    setup = shlex.quote(str(workspace / 'install' / 'setup.bash'))
    return ['bash', '-c', f'set -eu; set +u; source {setup}; set -u; {command}']


@pytest.fixture(scope='module')
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp('ws')
    build = subprocess.run(
        [
            str(COLCON),
            '--log-base',
            str(root / 'log'),
            'build',
            '--base-paths',
            str(REPO),
            '--build-base',
            str(root / 'build'),
            '--install-base',
            str(root / 'install'),
            '--event-handlers',
            'console_direct+',
        ],
        cwd=root,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        env=os.environ.copy(),
        timeout=300,
    )
    assert build.returncode == 0, build.stdout + build.stderr
    return root


def test_colcon_installs_the_executable_where_ros2_run_looks(workspace: Path) -> None:
    executable = workspace / 'install' / 'graph_opt' / 'lib' / 'graph_opt' / 'utility_server'
    assert executable.is_file() and os.access(executable, os.X_OK)
    assert (workspace / 'install' / 'graph_opt' / 'share' / 'graph_opt' / 'config').is_dir()
    query = (
        f'{shlex.quote(sys.executable)} -c "from ament_index_python.packages import '
        "get_package_prefix; print(get_package_prefix('graph_opt'))\""
    )
    found = subprocess.run(
        sourced(workspace, query), capture_output=True, text=True, env=os.environ.copy()
    )
    assert found.returncode == 0, found.stderr
    assert Path(found.stdout.strip()) == workspace / 'install' / 'graph_opt'


def test_colcon_installs_the_launch_file_rviz_config_and_fastdds_profile(
    workspace: Path,
) -> None:
    """``ros2 launch`` is not installable here, so the launch file is checked as far as it
    can be: installed where ``ros2 launch graph_opt utility_server.launch.py`` looks, and it
    compiles; the RViz configuration and the Fast DDS profile are installed and parse."""
    import xml.etree.ElementTree as ElementTree

    import yaml

    share = workspace / 'install' / 'graph_opt' / 'share' / 'graph_opt'
    launch_file = share / 'launch' / 'utility_server.launch.py'
    assert launch_file.is_file()
    code = compile(launch_file.read_text(), str(launch_file), 'exec')
    assert 'generate_launch_description' in code.co_names
    rviz = yaml.safe_load((share / 'rviz' / 'graph_opt.rviz').read_text())
    topics = [
        d['Topic']['Value'] for d in rviz['Visualization Manager']['Displays'] if 'Topic' in d
    ]
    assert 'candidate_utilities/markers' in topics and 'best_path' in topics
    profile = ElementTree.parse(share / 'config' / 'fastdds_large_graphs.xml').getroot()
    assert profile.tag.endswith('profiles')


def test_the_installed_executable_starts_its_node(
    workspace: Path, module_domain: int, peer: Peer, tmp_path: Path
) -> None:
    executable = workspace / 'install' / 'graph_opt' / 'lib' / 'graph_opt' / 'utility_server'
    params = workspace / 'install' / 'graph_opt' / 'share' / 'graph_opt' / 'config'
    command = sourced(
        workspace,
        f'exec {shlex.quote(str(executable))} --ros-args '
        f'--params-file {shlex.quote(str(params / "utility_server.yaml"))}',
    )
    server = ServerProcess(command, ros_environment(module_domain), tmp_path / 'server.log')
    try:
        server.wait_for_log(READY_PATTERN, 20.0)
        assert peer.spin_until(
            lambda: ('utility_server', '/') in peer.node.get_node_names_and_namespaces()
        )
    finally:
        code = server.stop()
    assert code == 0, server.log()


def test_the_venv_serves_both_layouts(module_domain: int, peer: Peer, tmp_path: Path) -> None:
    """``.venv/bin/utility_server`` and ``.venv/lib/graph_opt/utility_server`` (ros2 run's path,
    found through the venv's ament index) are the same program, and it starts."""
    venv = Path(sys.executable).parent.parent
    on_path = venv / 'bin' / 'utility_server'
    ros2_run = venv / 'lib' / 'graph_opt' / 'utility_server'
    assert on_path.resolve() == ros2_run.resolve()
    env = {**os.environ, 'AMENT_PREFIX_PATH': str(venv)}
    query = (
        'from ament_index_python.packages import get_package_prefix as p; print(p("graph_opt"))'
    )
    found = subprocess.run(
        [sys.executable, '-c', query], capture_output=True, text=True, env=env, check=True
    )
    assert Path(found.stdout.strip()) == venv
    server = ServerProcess([str(ros2_run)], ros_environment(module_domain), tmp_path / 'log')
    try:
        server.wait_for_log(READY_PATTERN, 20.0)
    finally:
        code = server.stop()
    assert code == 0, server.log()
