"""Figures of a replay: each candidate's utility over the bag's time, one figure per criterion."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402

from graph_opt.plots import saved  # noqa: E402
from graph_opt.replay.replay import ReplayResult  # noqa: E402


def plot_utilities(result: ReplayResult, directory: Path, name: str | None = None) -> list[Path]:
    """Write ``<name>_utility_<criterion>.png`` into ``directory``; the paths written.

    One line per candidate id: its utility at each scoring (time relative to the bag's start),
    the best candidate of each scoring ringed. ``name`` defaults to the bag's name.
    """
    directory.mkdir(parents=True, exist_ok=True)
    stem = name or result.contents.path.with_suffix('').name
    written = []
    for column, criterion in enumerate(result.settings.criteria):
        series: dict[int, tuple[list[float], list[float]]] = {}
        best_t, best_u = [], []
        for output in result.outputs:
            t = (output.timestamp_ns - result.start_ns) * 1e-9
            scored = output.scored
            for row, candidate_id in enumerate(scored.ids.tolist()):
                times, values = series.setdefault(int(candidate_id), ([], []))
                times.append(t)
                values.append(float(scored.utilities[row, column]))
            if scored.best is not None:
                best_t.append(t)
                best_u.append(float(scored.utilities[scored.best, column]))
        fig, ax = plt.subplots(figsize=(7, 4))
        for candidate_id, (times, values) in sorted(series.items()):
            ax.plot(times, values, marker='.', label=f'candidate {candidate_id}')
        if column == 0 and best_t:
            ax.scatter(best_t, best_u, s=80, facecolors='none', edgecolors='k', label='best')
        ax.set_xlabel('bag time [s]')
        ax.set_ylabel(f'{criterion.value} utility ({result.settings.utility.value})')
        ax.set_title(stem)
        ax.grid(True, alpha=0.3)
        if series:
            ax.legend(loc='best', fontsize='small')
        path = saved(fig, directory / f'{stem}_utility_{criterion.value}.png', dpi=100)
        written.append(path)
    return written
