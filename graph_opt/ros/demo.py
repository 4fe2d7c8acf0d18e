"""The closed loop of ``simulate --strategy laplacian`` over DDS: SLAM simulator, planner, server.

Three processes on one ROS domain, started and stopped by :func:`run_demo`:

* the **SLAM simulator** (:mod:`graph_opt.ros.demo_slam`, ``python -m graph_opt.ros.demo_slam``):
  the robot in the dataset world, publishing the graph it has built and driving the paths it
  is sent;
* the **planner** (:class:`~graph_opt.ros.demo_planner.DemoPlanner`, in this process): the
  decider that asks the server for each decision's utilities;
* the real ``utility_server`` executable (the venv's, :func:`server_executable`), or the
  user's (``start_server=False``). Its ``candidate_utilities/markers`` are what RViz shows.

The planner keeps its own copy of the simulation
(:func:`~graph_opt.core.loop.simulation.run_strategy` with the planner as decider), so the report
is built exactly as ``simulate``'s; the SLAM simulator's copy drives the same paths, so the graph
the server scores is the graph the report describes.
"""

from __future__ import annotations

import math
import os
import shutil
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from graph_opt.core.base.errors import GraphOptError
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.loop.roadmap import Roadmap
from graph_opt.core.loop.simulation import SimulationReport, run_strategy
from graph_opt.core.loop.strategies import DecisionScoring, Strategy
from graph_opt.ros.child_process import ChildProcess, installed_executable
from graph_opt.ros.demo_planner import DemoPlanner
from graph_opt.ros.demo_slam import DEFAULT_TIMEOUT, PLANNER_NODE_NAME, DemoWorld
from graph_opt.ros.settings import ServerSettings


def server_executable() -> Path:
    """``utility_server`` next to this Python (the venv's ``bin``), else where ``ros2 run``
    finds it (``<prefix>/lib/graph_opt`` of ``AMENT_PREFIX_PATH``), else on ``PATH``.

    Raises
    ------
    GraphOptError
        None of them exists.
    """
    return installed_executable(
        'utility_server', 'run scripts/setup.sh, or start one yourself and pass --no-server'
    )


@dataclass
class DemoResult:
    """The report of the loop over DDS, and how it ran.

    Attributes
    ----------
    report
        As :func:`~graph_opt.core.loop.simulation.simulate`'s for ``laplacian`` alone.
    round_trips
        Per decision, seconds from publishing the batch to receiving its answer.
    pids
        Process ids: ``planner``, ``slam``, and ``server`` when the demo started it.
    map_error
        With a noise seed: ATE and RPE [m] of the SLAM simulator's final estimate (GTSAM's
        iSAM2 after the last drive) against the true poses; ``None`` without.
    """

    report: SimulationReport
    round_trips: list[float] = field(default_factory=list)
    pids: dict[str, int] = field(default_factory=dict)
    map_error: tuple[float, float] | None = None


def run_demo(
    file: Path,
    scoring: DecisionScoring,
    settings: ServerSettings,
    decisions: int = 30,
    seed: int = 0,
    budget: float | None = None,
    revisits: int = 4,
    params: Path | None = None,
    start_server: bool = True,
    timeout: float = DEFAULT_TIMEOUT,
    log_dir: Path | None = None,
    noise_seed: int | None = None,
) -> DemoResult:
    """Run ``simulate --strategy laplacian``'s loop through the live ``utility_server``.

    Parameters
    ----------
    file
        The dataset (g2o, with poses).
    scoring, settings
        The server's settings as the simulation scores (``simulate``'s
        ``scoring_from_settings``) and as the server reads them, from the same ``params``.
    decisions, seed, budget, revisits
        As for :func:`~graph_opt.core.loop.simulation.run_strategy`.
    params
        The server's parameters file, given to the server this function starts.
    start_server
        Start ``utility_server`` from the venv (ended by its PID at the end); ``False``: use
        one already running on this ROS domain, in the default namespace, started with the
        same parameters.
    timeout
        Most seconds to wait for any one answer, match or acknowledgement.
    log_dir
        Where the child processes' output goes (default: a temporary directory, removed
        unless the demo fails).
    noise_seed
        ``None``: the SLAM simulator publishes true poses. A seed: it draws every measurement
        from its edge's information and publishes GTSAM's estimate (a real back end), and the
        result holds the final estimate's map error.

    Raises
    ------
    GraphOptError
        A bad dataset, a timeout (naming the topic), a child process that ended (naming it
        and its log), a message the server rejected.
    """
    if decisions < 0:
        raise GraphOptError(f'decisions must be >= 0, not {decisions}')
    if not (math.isfinite(timeout) and timeout > 0):
        raise GraphOptError(f'the timeout must be positive, not {timeout}')
    graph = read_g2o(file)
    if graph.poses is None:
        raise GraphOptError(f'{file}: the demo needs vertex poses')
    roadmap = Roadmap.of(graph)
    world = DemoWorld(
        file.resolve(), budget, revisits, scoring.model.loop_closure_min_id_gap, noise_seed
    )

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    logs = log_dir if log_dir is not None else Path(tempfile.mkdtemp(prefix='graph_opt_demo_'))
    logs.mkdir(parents=True, exist_ok=True)
    children: list[ChildProcess] = []
    context = rclpy.Context()
    node: Any = None
    executor: Any = None
    failed = True
    try:
        if start_server:
            command = [str(server_executable())]
            if params is not None:
                command += ['--ros-args', '--params-file', str(params)]
            children.append(ChildProcess('utility_server', command, logs / 'utility_server.log'))
        slam_command = [sys.executable, '-m', 'graph_opt.ros.demo_slam', *world.slam_arguments()]
        slam_command += ['--timeout', repr(timeout)]
        children.append(ChildProcess('the SLAM simulator', slam_command, logs / 'slam.log'))
        rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node(PLANNER_NODE_NAME, context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        planner = DemoPlanner(
            node, executor, settings, children, timeout, map_error=noise_seed is not None
        )
        planner.start()
        run = run_strategy(
            roadmap,
            Strategy.LAPLACIAN,
            scoring,
            decisions,
            seed,
            budget,
            revisits,
            compare_with_fim=True,
            decider=planner,
        )
        planner.finish()
        map_error = None if noise_seed is None else planner.map_error()
        failed = False
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        pids = {'planner': os.getpid()}
        for child in reversed(children):
            pids['server' if child.name == 'utility_server' else 'slam'] = child.pid
            child.stop()
        if log_dir is None and not failed:
            shutil.rmtree(logs, ignore_errors=True)
    agreement = float(np.mean(run.agreement)) if run.agreement else None
    return DemoResult(
        SimulationReport({Strategy.LAPLACIAN: run}, agreement),
        planner.round_trips,
        pids,
        map_error,
    )
