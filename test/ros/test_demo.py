"""``python -m graph_opt demo``: the simulate loop over real DDS on loopback, three processes
(SLAM simulator, planner, the real ``utility_server``), must report what ``simulate --strategy
laplacian`` reports for the same dataset and options."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from ros_harness import REPO, Peer, ServerProcess, domain_id, ros_environment

from graph_opt.commands.simulate import scoring_from_settings
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.graph.lie import se2_from_matrix
from graph_opt.core.loop.backend import IncrementalBackend
from graph_opt.core.loop.map_error import absolute_trajectory_error, relative_pose_error
from graph_opt.core.loop.roadmap import ActiveSlamSimulation, Roadmap
from graph_opt.core.loop.simulation import simulate
from graph_opt.core.loop.strategies import Strategy, laplacian_utilities
from graph_opt.core.scoring.candidates import best_candidate
from graph_opt.ros import conversions

pytest.importorskip('rclpy')

pytestmark = pytest.mark.ros
DOMAIN_OFFSET = 75
#: Small and bundled: 808 places, a decision costs milliseconds.
DATASET = REPO / 'graph_opt' / 'data' / 'MITb.g2o'
DECISIONS = 8
RELATIVE = 1e-9
PIDS = re.compile(
    r'planner pid (\d+), SLAM simulator pid (\d+), utility_server (?:pid (\d+)|yours)'
)


def run_demo(env: dict[str, str], log_dir: Path, *argv: str) -> subprocess.CompletedProcess[str]:
    """``python -m graph_opt demo DATASET ...`` in a subprocess, as a user runs it."""
    command = [sys.executable, '-m', 'graph_opt', 'demo', str(DATASET), *argv]
    command += ['--log-dir', str(log_dir)]
    return subprocess.run(
        command, env=env, cwd=REPO, capture_output=True, text=True, timeout=240, check=False
    )


def demo_json(env: dict[str, str], log_dir: Path, *argv: str) -> tuple[dict[str, Any], str]:
    done = run_demo(env, log_dir, '--decisions', str(DECISIONS), '--json', *argv)
    logs = '\n'.join(f'--- {p.name}\n{p.read_text()}' for p in sorted(log_dir.glob('*.log')))
    assert done.returncode == 0, f'{done.stderr}\n{logs}'
    return json.loads(done.stdout), done.stderr


def expected_report() -> dict[str, Any]:
    """``simulate --strategy laplacian`` on the same dataset and options, in this process."""
    graph = read_g2o(DATASET)
    report = simulate(graph, [Strategy.LAPLACIAN], scoring_from_settings(graph, None), DECISIONS)
    return report.as_json()


def assert_same_report(demo: dict[str, Any], expected: dict[str, Any]) -> None:
    assert set(demo) == {'strategies', 'decision_agreement'}
    assert set(demo['strategies']) == {'laplacian'}
    got, want = demo['strategies']['laplacian'], expected['strategies']['laplacian']
    assert got['decisions'] == want['decisions'] == DECISIONS
    assert got['places_visited'] == want['places_visited']
    assert got['edges_observed'] == want['edges_observed']
    assert math.isclose(got['distance'], want['distance'], rel_tol=RELATIVE)
    assert set(got['final']) == set(want['final'])
    for criterion, value in want['final'].items():
        assert math.isclose(got['final'][criterion], value, rel_tol=RELATIVE), criterion
    assert demo['decision_agreement'] == expected['decision_agreement']


def assert_ended(pid: int) -> None:
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_demo_starts_the_server_and_reports_what_simulate_reports(
    module_domain: int, tmp_path: Path
) -> None:
    demo, stderr = demo_json(ros_environment(module_domain), tmp_path)
    assert_same_report(demo, expected_report())
    match = PIDS.search(stderr)
    assert match is not None, stderr
    assert f'{DECISIONS} batches answered' in stderr
    planner, slam, server = (int(g) for g in match.groups())
    assert planner != slam != server
    assert_ended(slam)
    assert_ended(server)


def test_demo_against_a_server_the_user_started(
    module_domain: int, start_server: Any, peer: Peer, tmp_path: Path
) -> None:
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from visualization_msgs.msg import MarkerArray

    server: ServerProcess = start_server()
    env = ros_environment(module_domain)
    expected = expected_report()
    # The second run finds the server holding the first run's last graph and batch.
    for run in range(2):
        demo, stderr = demo_json(env, tmp_path / f'run{run}', '--no-server')
        assert_same_report(demo, expected)
        assert 'utility_server yours' in stderr
        assert server.process.poll() is None
    assert '[WARN]' not in server.log(), server.log()
    latched = QoSProfile(
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    markers: list[Any] = []
    peer.node.create_subscription(
        MarkerArray, 'candidate_utilities/markers', lambda msg: markers.append(msg), latched
    )
    assert peer.spin_until(lambda: bool(markers)), 'no markers on candidate_utilities/markers'
    lines = [m for m in markers[-1].markers if m.type == conversions.LINE_STRIP]
    assert lines and all(m.header.frame_id == 'map' for m in lines)


def test_demo_with_a_back_end_reports_its_estimates_map_error(tmp_path: Path) -> None:
    """``demo --noise``: the SLAM simulator publishes GTSAM's estimate, and the map error it
    reports is what the same loop gives in this process (the server's scoring of the estimated
    poses, the same noise draws, the same iSAM2 updates)."""
    env = ros_environment(domain_id(DOMAIN_OFFSET + 3))
    demo, _ = demo_json(env, tmp_path, '--noise', '--seed', '2')
    graph = read_g2o(DATASET)
    scoring = scoring_from_settings(graph, None)
    simulation = ActiveSlamSimulation(
        Roadmap.of(graph), None, 4, scoring.model.loop_closure_min_id_gap
    )
    backend = IncrementalBackend(graph, 2)
    estimate = backend.update(simulation.visit_order, simulation.measurement_log)
    for _ in range(DECISIONS):
        candidates = simulation.candidates()
        if not candidates:
            break
        estimated = replace(simulation.graph(), poses=se2_from_matrix(estimate))
        best = best_candidate(laplacian_utilities(estimated, candidates, scoring))
        simulation.drive(candidates[0 if best is None else best])
        estimate = backend.update(simulation.visit_order, simulation.measurement_log)
    got = demo['strategies']['laplacian']
    assert got['places_visited'] == simulation.visited_count
    assert math.isclose(got['distance'], simulation.distance, rel_tol=RELATIVE)
    truth = backend.truth()
    error = demo['map_error']
    assert error['noise_seed'] == 2
    assert math.isclose(
        error['ate_rmse'], absolute_trajectory_error(truth, estimate), rel_tol=1e-9
    )
    assert math.isclose(error['rpe_rmse'], relative_pose_error(truth, estimate), rel_tol=1e-9)
    assert 0.0 < error['ate_rmse'] < 20.0


def test_no_answer_is_an_error_naming_the_topic(tmp_path: Path) -> None:
    # A domain of its own, where no server runs.
    env = ros_environment(domain_id(DOMAIN_OFFSET + 1))
    done = run_demo(env, tmp_path, '--decisions', '2', '--no-server', '--timeout', '2')
    assert done.returncode == 2, done.stderr
    assert done.stdout == ''
    assert 'graph_opt demo: error: no subscriber of /candidate_paths' in done.stderr
    assert 'within 2 s' in done.stderr


def test_the_slam_simulator_drives_only_candidate_paths() -> None:
    from graph_opt.core.base.errors import GraphOptError
    from graph_opt.core.loop.roadmap import ActiveSlamSimulation, Roadmap
    from graph_opt.ros.demo_slam import DRIVE_TOPIC, candidate_through, path_message, path_points

    simulation = ActiveSlamSimulation(Roadmap.of(read_g2o(DATASET)))
    candidate = simulation.candidates()[-1]
    sent = path_points(path_message(candidate.points, 'map'))
    assert sent.shape == (candidate.points.shape[0], 3) and not sent[:, 2].any()
    assert candidate_through(simulation, sent) is candidate
    sent[-1, 0] += 1e-6
    with pytest.raises(GraphOptError, match=f'{DRIVE_TOPIC}: the path of .* is not a candidate'):
        candidate_through(simulation, sent)
