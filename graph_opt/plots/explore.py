"""The figure of ``explore-demo``: the true floor plan with each rule's route."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from graph_opt.core.grid.world import GridMap  # noqa: E402
from graph_opt.plots import saved  # noqa: E402
from graph_opt.ros.explore_demo import ExploreReport  # noqa: E402

_COLOURS = {'graph_opt': 'tab:red', 'baseline': 'tab:blue'}


def plot_explore(world: GridMap, report: ExploreReport, directory: Path, name: str) -> list[Path]:
    """Write ``<name>_routes.png`` into ``directory``: one panel per rule, the true map (walls
    black), the first seed's route in the rule's colour, the start as a black dot, and the
    coverage of the reachable free area against the distance driven below. Returns the paths."""
    directory.mkdir(parents=True, exist_ok=True)
    rules = list(report.runs)
    fig, axes = plt.subplots(
        2,
        len(rules),
        figsize=(5.5 * len(rules), 8),
        squeeze=False,
        gridspec_kw={'height_ratios': [2, 1]},
    )
    w, h = world.size
    extent = (world.origin[0], world.origin[0] + w, world.origin[1], world.origin[1] + h)
    for k, rule in enumerate(rules):
        ax = axes[0][k]
        ax.imshow(
            world.occupied, origin='lower', cmap='gray_r', extent=extent, interpolation='nearest'
        )
        run = report.runs[rule][0]
        route = np.array(run.result['route'], dtype=np.float64).reshape(-1, 2)
        ax.plot(route[:, 0], route[:, 1], color=_COLOURS.get(rule, 'tab:green'), lw=1.2)
        ax.plot(*report.start, 'ko', ms=5)
        ax.set_title(
            f'{rule} (seed {run.seed}): {100 * run.result["coverage"]:.1f}% in '
            f'{run.result["distance"]:.0f} m'
        )
        ax.set_xlabel('x [m]')
        ax.set_ylabel('y [m]')
        ax.set_aspect('equal')
        curve = axes[1][k]
        for r in report.runs[rule]:
            history = r.result['history']
            curve.plot(
                [s['distance'] for s in history],
                [100 * (s['coverage'] or 0.0) for s in history],
                color=_COLOURS.get(rule, 'tab:green'),
                alpha=0.8,
                lw=1,
            )
        curve.set_xlabel('distance driven [m]')
        curve.set_ylabel('coverage of reachable free area [%]')
        curve.set_ylim(0, 101)
        curve.grid(alpha=0.3)
    return [saved(fig, directory / f'{name}_routes.png')]
