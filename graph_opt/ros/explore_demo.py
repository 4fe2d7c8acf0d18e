"""Exploration of a grid world over DDS: the grid SLAM simulator, ``explorer``, ``utility_server``.

:func:`run_explore_demo` runs, for each rule and noise seed, three processes on one ROS domain
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), each ended by its PID:

* the simulator (:mod:`graph_opt.ros.grid_slam_sim`, ``python -m graph_opt.ros.grid_slam_sim``):
  the robot, its navigation and its SLAM, and the ``/clock`` every node runs on;
* the ``explorer`` executable (the venv's) with ``rule:=<rule>``, ``pose_source:=pose``,
  ``server_timeout:=`` :data:`SERVER_TIMEOUT` and ``use_sim_time:=true`` (then any
  ``explorer_parameters``);
* the real ``utility_server`` executable (:func:`graph_opt.ros.demo.server_executable`) with
  ``use_sim_time:=true``.

A run ends when the explorer's ``explore/status`` says ``done`` (no reachable frontier left),
at ``max_time`` simulated seconds, or at ``wall_timeout`` wall seconds; its figures are the
simulator's (the ``--result`` JSON it writes at exit). No rclpy here: this process only starts,
watches and stops the others.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from graph_opt.core.base.errors import GraphOptError
from graph_opt.core.loop.map_error import MapError
from graph_opt.ros.child_process import ChildProcess, installed_executable
from graph_opt.ros.demo import server_executable

#: The explorer's rules, as its ``rule`` parameter names them.
RULES = ('graph_opt', 'baseline')
#: Seconds between looks at the simulator's result file.
POLL_PERIOD = 0.5
#: Longest wait for utility_server's ``ready:`` line before the explorer starts [wall s].
SERVER_READY_TIMEOUT = 60.0
#: The explorer's wait for utility_server's answer before its baseline fallback [wall s]: long,
#: so that the demo measures the rule rather than the server's latency on a loaded machine.
SERVER_TIMEOUT = 30.0
#: Coverage milestones of the explored-area table.
MILESTONES = (0.5, 0.75, 0.9, 0.95)


def explorer_executable() -> Path:
    """``explorer`` next to this Python (the venv's ``bin``), else under ``AMENT_PREFIX_PATH``'s
    ``lib/graph_opt``, else on ``PATH``.

    Raises
    ------
    GraphOptError
        None of them exists.
    """
    return installed_executable('explorer', 'run scripts/setup.sh')


@dataclass
class ExploreRun:
    """One rule with one noise seed.

    Attributes
    ----------
    rule, seed
        The explorer's rule and the simulator's noise seed.
    ended
        ``done`` (the explorer found no reachable frontier), ``max time`` or ``wall timeout``.
    result
        The simulator's final status (:meth:`graph_opt.ros.grid_slam_sim.GridSlamSim.status`):
        ``coverage``, ``distance`` [m], ``time`` [simulated s], ``ate_rmse``, ``rpe_rmse`` [m],
        ``history``, ``route``, ``explorer`` (its last status) and more.
    wall_seconds
        How long the run took.
    pids
        ``sim``, ``explorer`` and ``server``.
    """

    rule: str
    seed: int
    ended: str
    result: dict[str, Any]
    wall_seconds: float
    pids: dict[str, int] = field(default_factory=dict)

    @property
    def decisions(self) -> int:
        """Goals the explorer chose (its status's ``decisions``; else goals the robot got)."""
        explorer = self.result.get('explorer') or {}
        value = explorer.get('decisions')
        return int(value) if isinstance(value, int | float) else int(self.result['goals'])

    def milestones(self) -> dict[float, tuple[float, float] | None]:
        """Per coverage milestone, ``(distance, time)`` when the map first reached it."""
        out: dict[float, tuple[float, float] | None] = {}
        for level in MILESTONES:
            out[level] = None
            for sample in self.result['history']:
                value = sample['coverage']
                if value is not None and value >= level:
                    out[level] = (float(sample['distance']), float(sample['time']))
                    break
        return out

    def as_json(self) -> dict[str, object]:
        """The run's figures, history and route."""
        r = self.result
        return {
            'seed': self.seed,
            'ended': self.ended,
            'coverage': r['coverage'],
            'coverage_map_frame': r.get('coverage_map_frame'),
            'distance': r['distance'],
            'time': r['time'],
            'decisions': self.decisions,
            'ate_rmse': r['ate_rmse'],
            'rpe_rmse': r['rpe_rmse'],
            'keyframes': r['keyframes'],
            'loop_closures': r['loop_closures'],
            'wall_seconds': self.wall_seconds,
            'pids': self.pids,
            'explorer': r.get('explorer'),
            'milestones': {
                f'{level:g}': None if v is None else {'distance': v[0], 'time': v[1]}
                for level, v in self.milestones().items()
            },
            'history': r['history'],
            'route': r['route'],
        }


def _number(value: object) -> float:
    """A JSON number, NaN for ``null`` (how the result file writes NaN)."""
    return math.nan if value is None else float(value)  # type: ignore[arg-type]


def _summary(values: Sequence[object]) -> dict[str, float]:
    array = np.array([_number(v) for v in values], dtype=np.float64)
    std = float(np.std(array, ddof=1)) if array.size > 1 else 0.0
    return {
        'mean': float(np.mean(array)),
        'std': std,
        'min': float(np.min(array)),
        'max': float(np.max(array)),
    }


@dataclass
class ExploreReport:
    """Every rule's runs on one map from one start."""

    map: Path
    start: tuple[float, float]
    runs: dict[str, list[ExploreRun]]

    def as_json(self) -> dict[str, object]:
        """``{"map", "start", "reachable_area", "rules": {rule: {"coverage",
        "coverage_map_frame", "distance", "time", "decisions" (each mean, std, min, max over
        seeds), "map_error": {"ate_rmse",
        "rpe_rmse": {mean, std}}, "runs": [...]}}}``."""
        rules: dict[str, object] = {}
        area = math.nan
        for rule, runs in self.runs.items():
            area = float(runs[0].result['reachable_area'])
            error = MapError(
                [_number(r.result['ate_rmse']) for r in runs],
                [_number(r.result['rpe_rmse']) for r in runs],
            )
            rules[rule] = {
                'coverage': _summary([r.result['coverage'] for r in runs]),
                'coverage_map_frame': _summary([r.result.get('coverage_map_frame') for r in runs]),
                'distance': _summary([r.result['distance'] for r in runs]),
                'time': _summary([r.result['time'] for r in runs]),
                'decisions': _summary([r.decisions for r in runs]),
                'map_error': error.as_json(),
                'runs': [r.as_json() for r in runs],
            }
        return {
            'map': str(self.map),
            'start': list(self.start),
            'reachable_area': area,
            'rules': rules,
        }


def _read_result(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


def _environment(domain_id: int) -> dict[str, str]:
    return {
        'ROS_DOMAIN_ID': str(domain_id),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
    }


def run_one(
    map_path: Path,
    start: tuple[float, float],
    rule: str,
    seed: int,
    domain_id: int,
    logs: Path,
    time_scale: float = 10.0,
    max_time: float = 3600.0,
    wall_timeout: float = 900.0,
    explorer_parameters: Sequence[str] = (),
    noise: bool = True,
    simulator_arguments: Sequence[str] = (),
) -> ExploreRun:
    """One run of the three processes; see the module's docstring.

    Raises
    ------
    GraphOptError
        A process that ended before the run did (naming it and its log), or a simulator that
        wrote no result.
    """
    result_path = logs / 'result.json'
    result_path.unlink(missing_ok=True)
    saved = {k: os.environ.get(k) for k in _environment(domain_id)}
    os.environ.update(_environment(domain_id))
    children: list[ChildProcess] = []
    sim_time = ['--ros-args', '-p', 'use_sim_time:=true']
    began = time.monotonic()
    ended = 'wall timeout'
    try:
        server = ChildProcess(
            'utility_server', [str(server_executable()), *sim_time], logs / 'server.log'
        )
        children.append(server)
        # The graph_opt rule's runs ask the server: the explorer starts once it listens.
        server.wait_for_output('ready: ', SERVER_READY_TIMEOUT)
        explorer = [str(explorer_executable()), *sim_time, '-p', f'rule:={rule}']
        explorer += ['-p', 'pose_source:=pose', '-p', f'server_timeout:={SERVER_TIMEOUT!r}']
        for parameter in explorer_parameters:
            explorer += ['-p', parameter]
        children.append(ChildProcess('explorer', explorer, logs / 'explorer.log'))
        sim = [sys.executable, '-m', 'graph_opt.ros.grid_slam_sim', str(map_path)]
        sim += ['--start', repr(start[0]), repr(start[1]), '0', '--seed', str(seed)]
        sim += ['--time-scale', repr(time_scale), '--result', str(result_path)]
        if not noise:
            sim.append('--no-noise')
        sim += list(simulator_arguments)
        children.append(ChildProcess('the grid SLAM simulator', sim, logs / 'sim.log'))
        while time.monotonic() - began < wall_timeout:
            for child in children:
                child.check()
            status = _read_result(result_path)
            if status is not None:
                explorer_status = status.get('explorer') or {}
                if explorer_status.get('state') == 'done':
                    ended = 'done'
                    break
                if float(status['time']) >= max_time:
                    ended = 'max time'
                    break
            time.sleep(POLL_PERIOD)
    finally:
        pids = {}
        # The explorer first (no new goals), then the simulator (it writes its last result).
        for child in (children[1:2] + children[2:3] + children[:1]) if children else []:
            pids[{'utility_server': 'server', 'explorer': 'explorer'}.get(child.name, 'sim')] = (
                child.pid
            )
            child.stop()
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
    result = _read_result(result_path)
    if result is None:
        raise GraphOptError(f'the grid SLAM simulator wrote no result (log: {logs / "sim.log"})')
    return ExploreRun(rule, seed, ended, result, time.monotonic() - began, pids)


def run_explore_demo(
    map_path: Path,
    start: tuple[float, float],
    rules: Sequence[str] = RULES,
    seeds: int = 1,
    domain_id: int | None = None,
    log_dir: Path | None = None,
    time_scale: float = 10.0,
    max_time: float = 3600.0,
    wall_timeout: float = 900.0,
    explorer_parameters: Sequence[str] = (),
    noise: bool = True,
    on_run: Any = None,
    simulator_arguments: Sequence[str] = (),
) -> ExploreReport:
    """Explore ``map_path`` from ``start`` with each rule and noise seeds ``0 .. seeds-1``.

    Parameters
    ----------
    map_path, start
        The map_server YAML and the robot's start ``(x, y)`` in the map frame [m].
    rules
        Explorer rules (:data:`RULES`).
    seeds
        Noise seeds per rule; every rule runs the same seeds.
    domain_id
        The ROS domain of every run's processes (runs are sequential; default
        ``ROS_DOMAIN_ID`` or 0).
    log_dir
        Where each run's logs go (``<rule>_seed<k>/``); default a temporary directory, removed
        unless a run fails.
    time_scale, max_time, wall_timeout
        Simulated seconds per wall second; most simulated seconds and wall seconds per run.
    explorer_parameters
        More ``name:=value`` parameters for the explorer.
    noise
        ``False``: exact odometry and loop closures.
    on_run
        Called with each :class:`ExploreRun` as it ends (progress).
    simulator_arguments
        More command-line arguments of :mod:`graph_opt.ros.grid_slam_sim`.

    Raises
    ------
    GraphOptError
        An unknown rule, ``seeds < 1``, or as :func:`run_one`.
    """
    unknown = [r for r in rules if r not in RULES]
    if unknown or not rules:
        raise GraphOptError(f'--rule must be one of {", ".join(RULES)} or both, not {unknown}')
    if seeds < 1:
        raise GraphOptError(f'--seeds must be at least 1, not {seeds}')
    domain = int(os.environ.get('ROS_DOMAIN_ID', '0')) if domain_id is None else domain_id
    logs = log_dir if log_dir is not None else Path(tempfile.mkdtemp(prefix='graph_opt_explore_'))
    failed = True
    runs: dict[str, list[ExploreRun]] = {rule: [] for rule in rules}
    try:
        for seed in range(seeds):
            for rule in rules:
                here = logs / f'{rule}_seed{seed}'
                here.mkdir(parents=True, exist_ok=True)
                run = run_one(
                    map_path,
                    start,
                    rule,
                    seed,
                    domain,
                    here,
                    time_scale,
                    max_time,
                    wall_timeout,
                    explorer_parameters,
                    noise,
                    simulator_arguments,
                )
                runs[rule].append(run)
                if on_run is not None:
                    on_run(run)
        failed = False
    finally:
        if log_dir is None and not failed:
            shutil.rmtree(logs, ignore_errors=True)
    return ExploreReport(map_path, start, runs)
