"""Figures of the ``simulate`` command: the roadmap with each strategy's route, and the
criteria of the built graph's FIM (``--task revisit``) or the map error (``--task explore
--noise``) against the distance driven."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402

from graph_opt.core.base.kiefer import ALL_CRITERIA  # noqa: E402
from graph_opt.core.graph.pose_graph import PoseGraph  # noqa: E402
from graph_opt.core.loop.exploration import ExplorationReport  # noqa: E402
from graph_opt.core.loop.simulation import SimulationReport  # noqa: E402
from graph_opt.core.loop.strategies import Strategy  # noqa: E402
from graph_opt.plots import CRITERION_LABELS, saved  # noqa: E402

_COLOURS = {
    Strategy.FIM: 'tab:blue',
    Strategy.LAPLACIAN: 'tab:red',
    Strategy.NEAREST: 'tab:green',
    Strategy.RANDOM: 'tab:purple',
}


def plot_simulation(
    graph: PoseGraph, report: SimulationReport, directory: Path, name: str
) -> list[Path]:
    """Write ``<name>_routes.png`` and ``<name>_criteria.png`` into ``directory``.

    The routes figure has one panel per strategy: the roadmap's roads in grey, the route driven
    in the strategy's colour, the start as a black dot. The criteria figure plots each
    criterion of ``Y`` (log scale) against the distance driven, one line per strategy; it needs
    the runs' traces (``simulate(..., trace=True)``). Returns the paths written.
    """
    directory.mkdir(parents=True, exist_ok=True)
    runs = list(report.runs.values())
    routes_png = _plot_routes(
        graph,
        [
            (
                run.strategy,
                run.route,
                f'{run.strategy.value}: {run.decisions} decisions, {run.distance:.0f} m, '
                f'{run.places_visited} places',
            )
            for run in runs
        ],
        directory / f'{name}_routes.png',
        f'{name}: roadmap (grey) and routes',
    )

    fig, axes = plt.subplots(len(ALL_CRITERIA), 1, figsize=(6, 10), sharex=True)
    for ax, c in zip(axes, ALL_CRITERIA, strict=True):
        for run in runs:
            points = [(d, v[c]) for d, v in run.trace if math.isfinite(v[c]) and v[c] > 0.0]
            if points:
                distance, value = zip(*points, strict=True)
                ax.plot(distance, value, color=_COLOURS[run.strategy], label=run.strategy.value)
        ax.set_ylabel(CRITERION_LABELS[c.value])
        ax.set_yscale('log')
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc='best', fontsize=8)
    axes[-1].set_xlabel('distance driven [m]')
    fig.suptitle(f"{name}: criteria of the built graph's FIM Y")
    criteria_png = saved(fig, directory / f'{name}_criteria.png')
    return [routes_png, criteria_png]


def _plot_routes(
    graph: PoseGraph, routes: list[tuple[Strategy, list[int], str]], path: Path, title: str
) -> Path:
    """One panel per route: the roadmap's roads in grey, the route in the strategy's colour,
    the start as a black dot."""
    assert graph.poses is not None
    xy = graph.poses[:, :2]
    columns = min(len(routes), 2)
    rows = math.ceil(len(routes) / columns)
    fig, axes = plt.subplots(rows, columns, figsize=(5 * columns, 5 * rows), squeeze=False)
    roads = np.stack([xy[graph.edges[:, 0]], xy[graph.edges[:, 1]]], axis=1)
    for ax, (strategy, route, label) in zip(axes.ravel(), routes, strict=False):
        ax.add_collection(LineCollection(list(roads), colors='0.8', linewidths=0.5))
        points = xy[np.array(route)]
        ax.plot(points[:, 0], points[:, 1], color=_COLOURS[strategy], linewidth=1.2)
        ax.plot(xy[0, 0], xy[0, 1], 'ko', markersize=4)
        ax.set_title(label, fontsize=9)
        ax.set_aspect('equal')
        ax.autoscale_view()
    for ax in axes.ravel()[len(routes) :]:
        ax.set_visible(False)
    fig.suptitle(title)
    saved(fig, path)
    return path


def plot_exploration(
    graph: PoseGraph, report: ExplorationReport, directory: Path, name: str
) -> list[Path]:
    """Write ``<name>_explore_routes.png`` and, with map errors traced, ``<name>_ate.png``.

    The routes figure is as :func:`plot_simulation`'s (titles give coverage and, with noise,
    the mean ATE); the error figure plots the ATE of the incremental GTSAM estimate (first
    noise seed) against the distance driven, one line per strategy. Returns the paths
    written.
    """
    directory.mkdir(parents=True, exist_ok=True)
    routes = []
    for run in report.runs.values():
        label = (
            f'{run.strategy.value}: {run.decisions} decisions, {run.distance:.0f} m, '
            f'coverage {run.coverage:.2f}'
        )
        if run.map_error is not None:
            label += f', ATE {np.mean(run.map_error.ate):.2f} m'
        routes.append((run.strategy, run.route, label))
    written = [
        _plot_routes(
            graph,
            routes,
            directory / f'{name}_explore_routes.png',
            f'{name}: explore, roadmap (grey) and routes',
        )
    ]
    traced = [run for run in report.runs.values() if run.map_error and run.map_error.trace]
    if traced:
        fig, ax = plt.subplots(figsize=(7, 4))
        for run in traced:
            assert run.map_error is not None
            distance, ate = zip(*run.map_error.trace, strict=True)
            ax.plot(distance, ate, color=_COLOURS[run.strategy], label=run.strategy.value)
        ax.set_xlabel('distance driven [m]')
        ax.set_ylabel('ATE RMSE [m]')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='best', fontsize=8)
        seed = report.seeds[0] if report.seeds else 0
        ax.set_title(f'{name}: map error of the iSAM2 estimate (noise seed {seed})')
        ate_png = saved(fig, directory / f'{name}_ate.png')
        written.append(ate_png)
    return written
