"""``python -m graph_opt paper-figures DIR``: the paper's Figs. 2, 3a-d and 4a-b as PNGs in DIR.

Runs each figure's growth experiment (:mod:`graph_opt.paper.figures`) and draws it
(:mod:`graph_opt.plots.paper_figures`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from graph_opt.paper.figures import FIGURES, Progress, figure_experiment
from graph_opt.plots.paper_figures import plot_figure


def paper_figures(
    directory: Path,
    every: dict[str, int],
    names: list[str] | None = None,
    progress: Callable[[str], Progress | None] | None = None,
) -> list[Path]:
    """All (or the ``names``) figures into ``directory``; ``every[dataset]`` thins steps.

    A time panel's name (``fig2b``, ``fig4b``) selects its figure, which writes both.
    """
    written: list[Path] = []
    for spec in FIGURES:
        if names and spec.name not in names and spec.time_panel not in names:
            continue
        bar = progress(spec.name) if progress is not None else None
        result = figure_experiment(spec, every.get(spec.dataset, 1), bar)
        written += plot_figure(spec, result, directory)
    return written


def _every(text: str) -> dict[str, int]:
    from graph_opt.commands.arguments import every_option

    every = every_option(text)
    if isinstance(every, int):
        raise argparse.ArgumentTypeError(f'{text!r} is not NAME=K,...')
    return every


def run_paper_figures(args: argparse.Namespace) -> int:
    """The ``paper-figures`` command."""
    from graph_opt.commands.arguments import output_directory
    from graph_opt.commands.common import progress

    output_directory(args.directory, 'DIRECTORY')
    for path in paper_figures(
        args.directory, args.every, args.figures, lambda name: progress(None, name)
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
    names = [name for spec in FIGURES for name in (spec.name, spec.time_panel) if name]
    parser.add_argument(
        '--figures',
        nargs='*',
        default=None,
        choices=names,
        metavar='NAME',
        help=f'only these ({", ".join(names)}; a time panel draws its figure too)',
    )
    parser.set_defaults(run=run_paper_figures)
