"""The paper's figures drawn from growth experiments (Figs. 2a-b, 3a-d, 4a-b).

:func:`plot_figure` draws one :class:`~graph_opt.paper.figures.FigureSpec`'s
:class:`~graph_opt.core.growth.experiment.ExperimentResult` as the paper does: the criteria of
``Y`` and of ``L_gamma`` against the vertex count, and the times.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from graph_opt.core.growth.experiment import ExperimentResult
from graph_opt.core.growth.growth import Weighting
from graph_opt.core.information.fim import Information
from graph_opt.paper.figures import FigureSpec
from graph_opt.plots import CRITERION_LABELS

#: A curve spanning more than this ratio of values gets a log axis, a narrower one a linear
#: axis (log ticks over less than a decade are unreadable).
LOG_SPAN = 20.0


def _red_label(spec: FigureSpec) -> str:
    if spec.information is Information.CONSTANT:
        return 'L ‖Φ̄‖p (constant FIM, eq. 47)'
    return 'L_γ, γ=‖Φ‖∞' if spec.weighting is Weighting.INF else 'L_γ, γ=‖Φ‖p'


def _set_scale(ax: Any, curves: list[list[float]], log: bool | None = None) -> None:
    """Log y axis when the curves span more than :data:`LOG_SPAN` (or as ``log`` says)."""
    from matplotlib.ticker import NullFormatter

    values = [v for curve in curves for v in curve if math.isfinite(v) and v > 0.0]
    if log is None:
        log = bool(values) and max(values) > LOG_SPAN * min(values)
    if log:
        ax.set_yscale('log')
        ax.yaxis.set_minor_formatter(NullFormatter())
    else:
        ax.ticklabel_format(axis='y', style='sci', scilimits=(-2, 3), useOffset=False)
        if values and max(values) - min(values) <= 1e-9 * max(values):
            # A constant curve (T-opt of a chain under constant uncertainty): show it flat.
            ax.set_ylim(0.9 * min(values), 1.1 * max(values))


def plot_figure(spec: FigureSpec, result: ExperimentResult, directory: Path) -> list[Path]:
    """Write ``<name>.png`` (criteria, 2 x 2 panels) and the time panel if the figure has one.

    ``Y`` is solid blue, ``L_gamma`` dashed red (drawn over it: where they overlap the blue
    shows through the dashes). Criteria axes are logarithmic when a panel spans more than
    :data:`LOG_SPAN`; the time panel of Fig. 4b is log-linear as in the paper, that of
    Fig. 2b linear.
    """
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    directory.mkdir(parents=True, exist_ok=True)
    nodes = [s.nodes for s in result.steps]
    red = _red_label(spec)
    fig, axes = plt.subplots(2, 2, figsize=(5.6, 4.2), sharex=True)
    for ax, c in zip(axes.reshape(-1), spec.criteria, strict=True):
        fim = [s.fim[c] if s.fim is not None else math.nan for s in result.steps]
        lap = [s.laplacian[c] for s in result.steps]
        ax.plot(nodes, fim, color='tab:blue', linewidth=1.8, label='Y (full FIM)')
        ax.plot(nodes, lap, color='tab:red', linewidth=1.0, linestyle='--', label=red)
        ax.set_title(CRITERION_LABELS[c.value], fontsize=9)
        _set_scale(ax, [fim, lap])
        ax.tick_params(labelsize=7)
        ax.yaxis.get_offset_text().set_fontsize(7)
        ax.grid(True, alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel('vertices', fontsize=8)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc='lower center', ncol=2, fontsize=7, frameon=False)
    title = spec.caption if spec.version_note is None else f'{spec.caption}\n{spec.version_note}'
    fig.suptitle(title, fontsize=8 if spec.version_note else 9)
    fig.tight_layout(rect=(0.0, 0.05, 1.0, 1.0))
    written = [directory / f'{spec.name}.png']
    fig.savefig(written[0], dpi=90)
    plt.close(fig)
    if spec.time_panel is not None:
        fim_s = [s.fim_seconds for s in result.steps]
        lap_s = [s.laplacian_seconds for s in result.steps]
        fig, ax = plt.subplots(figsize=(4.2, 2.8))
        ax.plot(nodes, fim_s, color='tab:blue', linewidth=1.2, label='Y (full FIM)')
        ax.plot(nodes, lap_s, color='tab:red', linewidth=1.0, label=red)
        _set_scale(ax, [fim_s, lap_s], log=spec.time_log)
        ax.set_xlabel('vertices', fontsize=8)
        every = result.steps[1].nodes - result.steps[0].nodes if len(result.steps) > 1 else 1
        # Each point is the time since the previous evaluated step: the growth updates of
        # the steps in between and the criteria of this one.
        unit = 'seconds per step' if every == 1 else f'seconds per evaluation ({every} steps)'
        ax.set_ylabel(unit, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.yaxis.get_offset_text().set_fontsize(7)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc='upper left')
        title = spec.caption.split(':')[0] + ': time per step'
        if spec.version_note is not None:
            title += f'\n{spec.version_note}'
        ax.set_title(title, fontsize=7 if spec.version_note else 9)
        fig.tight_layout()
        written.append(directory / f'{spec.time_panel}.png')
        fig.savefig(written[-1], dpi=90)
        plt.close(fig)
    return written
