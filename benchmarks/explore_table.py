"""The explore-task table of docs/closed_loop.md, from `simulate --task explore --noise --json`.

Each dataset's JSON is made by (default options: node utility, 8 frontiers, 3 noise seeds)

    .venv/bin/python -m graph_opt simulate graph_opt/data/NAME.g2o --noise --json \\
        --plot docs/figures/explore > DIR/NAME.json

and this prints one markdown row per dataset and strategy: coverage, distance, decisions,
ATE and RPE (mean ± sample std over the seeds), seconds deciding, the deciding time as a
fraction of ``fim``'s, and ``laplacian``'s decision agreement with ``fim``. Run from the
repository root:

    .venv/bin/python benchmarks/explore_table.py DIR [MITb INTEL FRH M3500]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

DATASETS = ('MITb', 'INTEL', 'FRH', 'M3500')


def rows(name: str, report: dict[str, object]) -> list[str]:
    """The markdown rows of one dataset's report."""
    strategies = report['strategies']
    assert isinstance(strategies, dict)
    fim_seconds = strategies.get('fim', {}).get('seconds_deciding')
    out = []
    for strategy, entry in strategies.items():
        error = entry['map_error']
        ate = f'{error["ate_rmse"]["mean"]:.3f} ± {error["ate_rmse"]["std"]:.3f}'
        rpe = f'{error["rpe_rmse"]["mean"]:.3f} ± {error["rpe_rmse"]["std"]:.3f}'
        seconds = entry['seconds_deciding']
        fraction = f'{seconds / fim_seconds:.3f}' if fim_seconds else '-'
        agreement = report['decision_agreement'] if strategy == 'laplacian' else None
        cells = [
            name,
            strategy,
            f'{entry["coverage"]:.2f}',
            f'{entry["distance"]:.0f} m',
            str(entry['decisions']),
            ate,
            rpe,
            f'{seconds:.2f}',
            fraction,
            '' if agreement is None else f'{agreement:.2f}',
        ]
        out.append('| ' + ' | '.join(cells) + ' |')
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('directory', type=Path)
    parser.add_argument('datasets', nargs='*', default=list(DATASETS))
    args = parser.parse_args()
    print(
        '| dataset | strategy | coverage | distance | decisions | ATE RMSE [m] | RPE RMSE [m] '
        '| s deciding | of fim | agreement |'
    )
    print('|---|---|---|---|---|---|---|---|---|---|')
    for name in args.datasets:
        path = args.directory / f'{name}.json'
        if path.exists() and path.stat().st_size:
            print('\n'.join(rows(name, json.loads(path.read_text()))))


if __name__ == '__main__':
    main()
