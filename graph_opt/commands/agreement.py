"""``python -m graph_opt agreement FILE.g2o``: candidate batches ranked by ``Y`` and ``L_gamma``.

Thin over :func:`graph_opt.core.scoring.agreement.ranking_agreement`: top-1 agreement and Kendall's
tau.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from graph_opt.commands.arguments import seed
from graph_opt.commands.common import (
    COMMANDS,
    fixed_digits,
    graph_options,
    load_graph,
    print_json,
    progress,
)
from graph_opt.core.base.errors import GraphOptError

if TYPE_CHECKING:
    pass


def add_agreement_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    agreement = sub.add_parser('agreement', help=COMMANDS['agreement'])
    graph_options(agreement)
    from graph_opt.commands.arguments import at_least

    # The caps of graph_opt.core.scoring.agreement (MAX_BATCHES, MAX_CANDIDATES), literal
    # here so that --help imports no numpy.
    agreement.add_argument(
        '--batches', type=at_least(1, 50), default=8, help='growth steps sampled (at most 50)'
    )
    agreement.add_argument(
        '--candidates', type=at_least(1, 100), default=20, help='paths per batch (at most 100)'
    )
    agreement.add_argument('--seed', type=seed, default=0, help='seed of the path generator')
    agreement.set_defaults(run=run_agreement)


def run_agreement(args: argparse.Namespace) -> int:
    """The ``agreement`` command: do Y and L_gamma rank candidate batches alike?"""
    from graph_opt.core.base.kiefer import ALL_CRITERIA, Spectrum
    from graph_opt.core.information.fim import Frame
    from graph_opt.core.scoring.agreement import ranking_agreement

    graph = load_graph(args.file, args)
    if graph.poses is None:
        raise GraphOptError(f'{args.file}: agreement needs vertex poses')
    if graph.edge_count == 0:
        raise GraphOptError(
            f'{args.file}: agreement needs edges (their median information is the model)'
        )
    result = ranking_agreement(
        graph,
        batches=args.batches,
        candidates=args.candidates,
        frame=Frame(args.frame),
        spectrum=Spectrum(args.spectrum),
        seed=args.seed,
        progress=progress(args.batches, args.file.stem),
    )
    payload = {'dataset': args.file.stem, **result.as_json()}
    if args.json:
        print_json(payload, args)
        return 0
    print(f'{args.file.stem}: {result.batches} batches of {result.candidates} candidates')
    print(f'{"criterion":>9}  {"top-1 agreement":>15}  {"Kendall tau":>11}')
    for c in ALL_CRITERIA:
        top1, tau = fixed_digits(result.top1[c], 2), fixed_digits(result.kendall_tau[c], 3)
        print(f'{c.value:>9}  {top1:>15}  {tau:>11}')
    return 0
