"""Figures of the ``simulate`` command: the roadmap with each strategy's route, and the
criteria of the built graph's FIM against the distance driven."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402

from graph_opt.core.criteria import ALL_CRITERIA  # noqa: E402
from graph_opt.core.pose_graph import PoseGraph  # noqa: E402
from graph_opt.core.simulation import SimulationReport, Strategy  # noqa: E402

_LABELS = {'Etilde': 'Ẽ-opt', 'T': 'T-opt', 'D': 'D-opt', 'A': 'A-opt', 'E': 'E-opt'}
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
    assert graph.poses is not None
    directory.mkdir(parents=True, exist_ok=True)
    xy = graph.poses[:, :2]
    runs = list(report.runs.values())
    columns = min(len(runs), 2)
    rows = math.ceil(len(runs) / columns)
    fig, axes = plt.subplots(rows, columns, figsize=(5 * columns, 5 * rows), squeeze=False)
    roads = np.stack([xy[graph.edges[:, 0]], xy[graph.edges[:, 1]]], axis=1)
    for ax, run in zip(axes.ravel(), runs, strict=False):
        ax.add_collection(LineCollection(list(roads), colors='0.8', linewidths=0.5))
        route = xy[np.array(run.route)]
        ax.plot(route[:, 0], route[:, 1], color=_COLOURS[run.strategy], linewidth=1.2)
        ax.plot(xy[0, 0], xy[0, 1], 'ko', markersize=4)
        ax.set_title(
            f'{run.strategy.value}: {run.decisions} decisions, {run.distance:.0f} m, '
            f'{run.places_visited} places',
            fontsize=9,
        )
        ax.set_aspect('equal')
        ax.autoscale_view()
    for ax in axes.ravel()[len(runs) :]:
        ax.set_visible(False)
    fig.suptitle(f'{name}: roadmap (grey) and routes')
    fig.tight_layout()
    routes_png = directory / f'{name}_routes.png'
    fig.savefig(routes_png, dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(len(ALL_CRITERIA), 1, figsize=(6, 10), sharex=True)
    for ax, c in zip(axes, ALL_CRITERIA, strict=True):
        for run in runs:
            points = [(d, v[c]) for d, v in run.trace if math.isfinite(v[c]) and v[c] > 0.0]
            if points:
                distance, value = zip(*points, strict=True)
                ax.plot(distance, value, color=_COLOURS[run.strategy], label=run.strategy.value)
        ax.set_ylabel(_LABELS[c.value])
        ax.set_yscale('log')
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc='best', fontsize=8)
    axes[-1].set_xlabel('distance driven [m]')
    fig.suptitle(f"{name}: criteria of the built graph's FIM Y")
    fig.tight_layout()
    criteria_png = directory / f'{name}_criteria.png'
    fig.savefig(criteria_png, dpi=110)
    plt.close(fig)
    return [routes_png, criteria_png]
