"""The paper's Table I, and its reproduction on the bundled datasets.

``PAPER_TABLE`` holds the published rows (median % error of each Laplacian criterion against
the FIM's over the growth, accumulated minutes) for the datasets graph_opt ships; the
reproduction runs :func:`graph_opt.core.growth.experiment.run_experiment` with the paper's
conventions (``--frame local --spectrum nonzero``: edge information as recorded, non-zero
eigenvalues of the unanchored matrices; measured to reproduce INTEL's row to 0.1 points and MIT's
E-opt exactly) or any other, so the two can be read side by side.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from graph_opt.core.base.kiefer import Criterion, Spectrum
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.growth.experiment import ExperimentResult, run_experiment
from graph_opt.core.information.fim import Frame
from graph_opt.paper import DATA_DIR


@dataclass(frozen=True)
class PaperRow:
    """One published row of the paper's Table I (errors in %, times in minutes)."""

    dataset: str
    nodes: int
    edges: int
    degree: float
    error_pct: dict[Criterion, float]
    fim_minutes: float
    laplacian_minutes: float
    reduction_pct: float


PAPER_TABLE: dict[str, PaperRow] = {
    'MITb': PaperRow(
        'MIT',
        807,
        827,
        2.1,
        {Criterion.ETILDE: 2.76, Criterion.T: 0.0, Criterion.D: 0.16, Criterion.E: 3.53},
        13.75,
        1.96,
        85.7,
    ),
    'CSAIL': PaperRow(
        'CSAIL',
        1045,
        1171,
        2.2,
        {Criterion.ETILDE: 0.11, Criterion.T: 0.0, Criterion.D: 1.68, Criterion.E: 1.05},
        33.90,
        2.73,
        91.9,
    ),
    'INTEL': PaperRow(
        'INTEL',
        1227,
        1481,
        2.4,
        {Criterion.ETILDE: 0.0, Criterion.T: 0.0, Criterion.D: 5.85, Criterion.E: 7.19},
        63.29,
        7.46,
        88.2,
    ),
    'garage': PaperRow(
        'Garage',
        1661,
        2615,
        3.1,
        {Criterion.ETILDE: 0.01, Criterion.T: 0.0, Criterion.D: 6.21, Criterion.E: 7.55},
        1549.9,
        11.70,
        99.2,
    ),
}

#: The criteria the paper's Table reports (it leaves A-opt out), in its column order.
TABLE_CRITERIA = (Criterion.ETILDE, Criterion.T, Criterion.D, Criterion.E)


def reproduce(
    dataset: str,
    every: int,
    frame: Frame,
    spectrum: Spectrum,
    progress: Callable[[Iterator[int]], Iterator[int]] | None = None,
) -> ExperimentResult:
    """Run the growth experiment on a bundled dataset."""
    return run_experiment(
        read_g2o(DATA_DIR / f'{dataset}.g2o'), every, frame, spectrum, progress=progress
    )


def _pct(value: float) -> str:
    return f'{value:.2f}%' if math.isfinite(value) else '-'


def markdown_rows(dataset: str, result: ExperimentResult, label: str) -> list[str]:
    """Two markdown table rows: the paper's published row and graph_opt's reproduction."""
    paper = PAPER_TABLE[dataset]
    errors = result.median_error_pct()
    ours = [_pct(errors[c]) for c in TABLE_CRITERIA] + [_pct(errors[Criterion.A])]
    published = [_pct(paper.error_pct[c]) for c in TABLE_CRITERIA] + ['-']
    fim = result.seconds.get('fim', math.nan)
    lap = result.seconds['laplacian']
    return [
        f'| {paper.dataset} (paper) | {paper.nodes} | {paper.edges} | {paper.degree:.1f} | '
        + ' | '.join(published)
        + f' | {paper.fim_minutes * 60:.0f} s | {paper.laplacian_minutes * 60:.0f} s | '
        f'{paper.reduction_pct:.1f}% |',
        f'| {paper.dataset} ({label}) | {result.nodes - 1} | {result.edges} | '
        f'{result.avg_degree:.1f} | '
        + ' | '.join(ours)
        + f' | {fim:.1f} s | {lap:.1f} s | {_pct(result.time_reduction_pct())} |',
    ]


MARKDOWN_HEADER = [
    '| dataset | n | m | d | ΔẼ-opt | ΔT-opt | ΔD-opt | ΔE-opt | ΔA-opt | t(Y) | t(L_γ) | Δt |',
    '|---|---|---|---|---|---|---|---|---|---|---|---|',
]
