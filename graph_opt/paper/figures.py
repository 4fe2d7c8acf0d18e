"""The paper's figures as experiments: which dataset, information, frame and criteria each grows.

:data:`FIGURES` lists Figs. 2a-b, 3a-d and 4a-b (:class:`FigureSpec`); :func:`figure_experiment`
runs one figure's growth experiment. Drawing them is :mod:`graph_opt.plots.paper_figures`; the
command is :mod:`graph_opt.commands.paper_figures`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

from graph_opt.core.base.kiefer import Criterion, Spectrum
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.growth.experiment import ExperimentResult, run_experiment
from graph_opt.core.growth.growth import Weighting, until_first_loop
from graph_opt.core.information.fim import Frame, Information, with_information
from graph_opt.paper import DATA_DIR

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
