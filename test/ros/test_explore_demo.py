"""``python -m graph_opt explore-demo``: a small floor plan explored to full coverage over real
DDS on loopback by three processes (the grid SLAM simulator, the real ``explorer`` and the
real ``utility_server``), with both rules, each process ended by its PID."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ros_harness import REPO, domain_id, ros_environment

from graph_opt.core.grid.world import write_map

pytest.importorskip('rclpy')

pytestmark = pytest.mark.ros
DOMAIN_OFFSET = 23


def _tiny_plan(path: Path) -> Path:
    """7 x 4 m at 0.1 m: two rooms joined by a 1 m door and a corridor (one loop)."""
    occupied = np.ones((40, 70), dtype=bool)
    occupied[2:38, 2:33] = False  # west room
    occupied[2:38, 37:68] = False  # east room
    occupied[8:18, 33:37] = False  # a door
    occupied[26:34, 33:37] = False  # and a second: a loop round the wall between
    return write_map(path, occupied, 0.1)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_both_rules_cover_a_small_plan_over_dds(tmp_path: Path) -> None:
    plan = _tiny_plan(tmp_path / 'tiny.yaml')
    env = ros_environment(domain_id(DOMAIN_OFFSET))
    command = [sys.executable, '-m', 'graph_opt', 'explore-demo', '--map', str(plan)]
    command += ['--start', '1.0', '1.0', '--rule', 'both', '--json']
    command += ['--log-dir', str(tmp_path / 'logs'), '--wall-timeout', '120']
    done = subprocess.run(
        command, env=env, cwd=REPO, capture_output=True, text=True, timeout=300, check=False
    )
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads(done.stdout)
    assert set(report['rules']) == {'graph_opt', 'baseline'}
    assert report['start'] == [1.0, 1.0]
    assert report['reachable_area'] == pytest.approx(3.1 * 3.6 * 2 + 0.4 * 1.8, rel=0.03)
    for rule, result in report['rules'].items():
        (run,) = result['runs']
        assert run['ended'] == 'done', (rule, run['explorer'])
        assert run['coverage'] >= 0.95, rule
        assert result['coverage']['mean'] == pytest.approx(run['coverage'])
        assert run['decisions'] >= 1 and run['distance'] > 1.0 and run['time'] > 0.0
        assert math.isfinite(result['map_error']['ate_rmse']['mean'])
        assert math.isfinite(result['map_error']['rpe_rmse']['mean'])
        assert run['explorer']['rule'] == rule
        # The explored area grows (up to the map's moves onto the true frame as the ATE's
        # alignment changes), and the route stays in the plan's free space.
        history = np.array([s['coverage'] for s in run['history']])
        assert (np.diff(history) >= -0.01).all() and history[-1] >= 0.95
        assert 0.9 <= run['coverage_map_frame'] <= 1.0
        route = np.array(run['route'])
        assert (route > 0.2).all() and (route[:, 0] < 6.8).all() and (route[:, 1] < 3.8).all()
        assert set(run['pids']) == {'sim', 'explorer', 'server'}
        assert not any(_alive(pid) for pid in run['pids'].values())
    # The graph_opt rule asked the real utility_server.
    assert report['rules']['graph_opt']['runs'][0]['explorer']['batches'] >= 1
