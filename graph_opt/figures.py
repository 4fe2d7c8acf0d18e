"""The paper's Section V figures (Figs. 2, 3a-d, 4a-b) from the bundled datasets.

``python -m graph_opt paper-figures DIR`` runs the growth experiment of each figure with the
paper's conventions (edge information as recorded, non-zero spectrum) and writes small PNGs:
criteria of ``Y`` in blue, of ``L_gamma`` in red, and the time per evaluated step.

=========  ========================================================================
Figure     Experiment
=========  ========================================================================
fig2a/b    reduced FRH (odometry chain before the first loop closure), FIM of eq. 47
fig3a      FRH, recorded FIMs, ``gamma_j = ||Phi_j||_inf`` (the upper bound, eq. 40)
fig3b      FRH, ``gamma_j = ||Phi_j||_p`` (the approximation, eq. 41)
fig3c      MITb, ``gamma_j = ||Phi_j||_p``
fig3d      INTEL, ``gamma_j = ||Phi_j||_p``
fig4a/b    garage, ``gamma_j = ||Phi_j||_p``, criteria and time per step
=========  ========================================================================
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from graph_opt.core.criteria import Criterion, Spectrum
from graph_opt.core.experiment import ExperimentResult, run_experiment
from graph_opt.core.fim import Frame, Information, with_information
from graph_opt.core.growth import Weighting, until_first_loop
from graph_opt.core.io import read_g2o

DATA_DIR = Path(__file__).resolve().parent / 'data'

Progress = Callable[[Iterator[int]], Iterator[int]]


@dataclass(frozen=True)
class FigureSpec:
    """One of the paper's growth figures: which data, which weights, which criteria."""

    name: str
    dataset: str
    caption: str
    criteria: tuple[Criterion, ...]
    weighting: Weighting = Weighting.P
    information: Information = Information.RECORDED
    until_first_loop: bool = False
    time_panel: str | None = None
    time_log: bool = False
    #: Printed on the figure when the bundled file is not the paper's version of the dataset.
    version_note: str | None = None


_MAIN = (Criterion.ETILDE, Criterion.T, Criterion.D, Criterion.E)
_FRH_NOTE = 'bundled FRH: 2820 edges, paper 1485 (another version)'

FIGURES: tuple[FigureSpec, ...] = (
    FigureSpec(
        'fig2a',
        'FRH',
        'Fig. 2: reduced FRH, constant uncertainty (eq. 47)',
        (Criterion.T, Criterion.D, Criterion.A, Criterion.E),
        information=Information.CONSTANT,
        until_first_loop=True,
        time_panel='fig2b',
        version_note=_FRH_NOTE,
    ),
    FigureSpec(
        'fig3a', 'FRH', 'Fig. 3a: FRH, γ = ‖Φ‖∞', _MAIN, Weighting.INF, version_note=_FRH_NOTE
    ),
    FigureSpec('fig3b', 'FRH', 'Fig. 3b: FRH, γ = ‖Φ‖p', _MAIN, version_note=_FRH_NOTE),
    FigureSpec('fig3c', 'MITb', 'Fig. 3c: MIT, γ = ‖Φ‖p', _MAIN),
    FigureSpec('fig3d', 'INTEL', 'Fig. 3d: INTEL, γ = ‖Φ‖p', _MAIN),
    FigureSpec(
        'fig4a',
        'garage',
        'Fig. 4: Garage, γ = ‖Φ‖p',
        _MAIN,
        time_panel='fig4b',
        time_log=True,
        version_note='bundled garage: 6275 edges, paper 2615 (another version)',
    ),
)

_LABELS = {
    Criterion.ETILDE: 'Ẽ-opt',
    Criterion.T: 'T-opt',
    Criterion.D: 'D-opt',
    Criterion.A: 'A-opt',
    Criterion.E: 'E-opt',
}


def figure_experiment(
    spec: FigureSpec, every: int = 1, progress: Progress | None = None
) -> ExperimentResult:
    """Run the growth experiment behind one figure (local frame, non-zero spectrum)."""
    graph = with_information(read_g2o(DATA_DIR / f'{spec.dataset}.g2o'), spec.information)
    if spec.until_first_loop:
        graph = until_first_loop(graph)
    return run_experiment(
        graph, every, Frame.LOCAL, Spectrum.NONZERO, progress=progress, weighting=spec.weighting
    )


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
        ax.set_title(_LABELS[c], fontsize=9)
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


def paper_figures(
    directory: Path,
    every: dict[str, int],
    names: list[str] | None = None,
    progress: Callable[[str], Progress | None] | None = None,
) -> list[Path]:
    """All (or the ``names``) figures into ``directory``; ``every[dataset]`` thins steps."""
    written: list[Path] = []
    for spec in FIGURES:
        if names and spec.name not in names:
            continue
        bar = progress(spec.name) if progress is not None else None
        result = figure_experiment(spec, every.get(spec.dataset, 1), bar)
        written += plot_figure(spec, result, directory)
    return written


def _every(text: str) -> dict[str, int]:
    from graph_opt.arguments import every_option

    every = every_option(text)
    if isinstance(every, int):
        raise argparse.ArgumentTypeError(f'{text!r} is not NAME=K,...')
    return every


def run_paper_figures(args: argparse.Namespace) -> int:
    """The ``paper-figures`` command."""
    from graph_opt.arguments import output_directory
    from graph_opt.cli import _progress

    output_directory(args.directory, 'DIRECTORY')
    for path in paper_figures(
        args.directory, args.every, args.figures, lambda name: _progress(None, name)
    ):
        print(f'wrote {path}', file=sys.stderr)
    return 0


def add_paper_figures_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``paper-figures DIR [--every NAME=K,...] [--figures NAME ...]``."""
    parser = sub.add_parser(
        'paper-figures', help="the paper's Figs. 2, 3a-d and 4a-b as PNGs in DIR"
    )
    parser.add_argument('directory', type=Path, help='where the PNGs go')
    parser.add_argument(
        '--every',
        type=_every,
        default={'garage': 20},
        metavar='NAME=K,...',
        help='evaluate every K-th step of a dataset (default garage=20, others every step)',
    )
    parser.add_argument(
        '--figures', nargs='*', default=None, help='only these (fig2a fig3a ... fig4a)'
    )
    parser.set_defaults(run=run_paper_figures)
