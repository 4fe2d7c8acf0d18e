"""Figures: one room for every plot graph_opt draws (matplotlib, imported only here).

:mod:`~graph_opt.plots.growth` (``experiment --plot``), :mod:`~graph_opt.plots.paper_figures`
(``paper-figures``), :mod:`~graph_opt.plots.simulation` (``simulate --plot``) and
:mod:`~graph_opt.plots.replay` (``replay --plot``). Each module draws results handed to it and
imports nothing above :mod:`graph_opt.core`, :mod:`graph_opt.paper` and :mod:`graph_opt.replay`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

#: Axis labels of the criteria, by :class:`~graph_opt.core.base.kiefer.Criterion` value.
CRITERION_LABELS = {'Etilde': 'Ẽ-opt', 'T': 'T-opt', 'D': 'D-opt', 'A': 'A-opt', 'E': 'E-opt'}


def saved(fig: Any, path: Path, dpi: int = 110) -> Path:
    """``fig`` laid out, written to ``path`` as PNG and closed; ``path``."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
