"""Figures of the growth experiment (the paper's Fig. 3-5): criteria and time per step."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402

from graph_opt.core.base.kiefer import ALL_CRITERIA  # noqa: E402
from graph_opt.core.growth.experiment import ExperimentResult  # noqa: E402
from graph_opt.plots import CRITERION_LABELS, saved  # noqa: E402


def plot_experiment(result: ExperimentResult, directory: Path, name: str) -> list[Path]:
    """Write ``<name>_criteria.png`` and ``<name>_time.png`` into ``directory``.

    Returns the paths written. FIM curves are blue, Laplacian curves red, as in the paper.
    """
    directory.mkdir(parents=True, exist_ok=True)
    nodes = [s.nodes for s in result.steps]
    fig, axes = plt.subplots(len(ALL_CRITERIA), 1, figsize=(6, 10), sharex=True)
    for ax, c in zip(axes, ALL_CRITERIA, strict=True):
        if all(s.fim is not None for s in result.steps):
            ax.plot(nodes, [s.fim[c] for s in result.steps if s.fim], color='tab:blue', label='Y')
        ax.plot(
            nodes,
            [s.laplacian[c] for s in result.steps],
            color='tab:red',
            label='L_γ',
            linestyle='--',
        )
        ax.set_ylabel(CRITERION_LABELS[c.value])
        ax.set_yscale('log')
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc='best')
    axes[-1].set_xlabel('vertices')
    fig.suptitle(f'{name}: criteria of the FIM and of the weighted Laplacian')
    criteria_png = saved(fig, directory / f'{name}_criteria.png')

    fig, ax = plt.subplots(figsize=(6, 3.5))
    if all(s.fim is not None for s in result.steps):
        ax.plot(nodes, [s.fim_seconds for s in result.steps], color='tab:blue', label='Y')
    ax.plot(nodes, [s.laplacian_seconds for s in result.steps], color='tab:red', label='L_γ')
    ax.set_yscale('log')
    ax.set_xlabel('vertices')
    ax.set_ylabel('seconds per evaluated step')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='best')
    time_png = saved(fig, directory / f'{name}_time.png')
    return [criteria_png, time_png]
