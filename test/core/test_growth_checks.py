"""The growth's log-determinant check (:mod:`graph_opt.core.growth.growth_checks`) against
references.

The kept log-determinant of a Woodbury-updated inverse and the pivots of a fresh factorization
are compared within what either can be trusted to (``||E||_2 tr(M^-1)``); the slow reference
here is the squared singular values of the square root (``Method.DENSE``'s eigenvalues).
"""

from __future__ import annotations

import math

import numpy as np
from graphs import assert_growth_matches_prefix_criteria, dataset

from graph_opt.core.base.kiefer import Criterion, Spectrum
from graph_opt.core.growth.growth import fim_growth, growth_order
from graph_opt.core.growth.growth_checks import compare_log_dets, log_det_trust
from graph_opt.core.information.fim import Frame


def test_log_det_trust_bounds_a_perturbation_of_a_known_matrix() -> None:
    rng = np.random.default_rng(3)
    basis = np.linalg.qr(rng.standard_normal((40, 40)))[0]
    matrix = (basis * np.logspace(-6, 6, 40)) @ basis.T
    error = rng.standard_normal((40, 40)) * 1e-9
    error = 0.5 * (error + error.T)
    change = abs(np.linalg.slogdet(matrix + error)[1] - np.linalg.slogdet(matrix)[1])
    bound = log_det_trust(float(np.linalg.norm(error, 2)), float(np.trace(np.linalg.inv(matrix))))
    assert change <= bound
    assert change > 0.0


def test_compare_log_dets_agrees_within_the_trust_and_not_beyond() -> None:
    inside = compare_log_dets(10.0, 10.0 + 4e-6, 100, 2.0, 1e-6, 1e-6)
    assert inside.agree
    assert math.isclose(inside.uncertainty, 4e-6 + 2e-6)
    beyond = compare_log_dets(10.0, 10.0 + 1e-3, 100, 2.0, 1e-6, 1e-6)
    assert not beyond.agree
    assert math.isclose(beyond.uncertainty, 2e-6, rel_tol=1e-6)
    assert not compare_log_dets(math.inf, 10.0, 100, 2.0, 0.0, 0.0).agree


def test_an_accurate_kept_log_det_is_not_replaced_by_a_less_accurate_factored_one() -> None:
    """INTEL in the adjoint frame at 256 vertices (condition ~1e16): the Woodbury updates'
    log-determinant is nearer the dense reference than the factorization's pivots, and the check
    keeps it (and ``Z``), certifying D exactly when the fresh matrix's best log det is known to
    1e-6 per eigenvalue."""
    graph = growth_order(dataset('INTEL').induced_by_first(256))
    state = fim_growth(graph, Frame.ADJOINT, Spectrum.ANCHORED)
    while state.nodes < graph.node_count:
        state.grow()
    inverse = state.inverses[Criterion.D]
    kept = inverse.log_det
    state.criteria(final=True)
    assert not state.accuracy.rebuilt
    assert inverse.log_det == kept and not inverse.lost
    fresh = state._rebuilt(Criterion.D)
    reference = float(np.log(fresh.eigenvalues(Spectrum.ANCHORED)).sum())
    factored = fresh.factor.log_det  # the pivots'
    assert abs(kept - reference) < abs(factored - reference)
    # the check's uncertainty covers the kept value's error
    assert abs(kept - reference) <= inverse.log_det_uncertainty
    # the fresh matrix's best log det (pivots, pieces, dense square root) bounds its own error,
    # and D of this step is certified exactly when that bound is within 1e-6 per eigenvalue
    best, trust, _ = fresh.log_det_estimate
    assert abs(best - reference) <= trust
    certified = inverse.log_det_uncertainty / inverse.size <= 1e-6
    assert certified == (not any(note.startswith('D (Y)') for note in state.accuracy.notes))


def test_etilde_of_a_long_chain_against_the_dense_reference() -> None:
    """A chain's top spectrum is clustered (relative gaps ~ 1 / n^2): Lanczos alone returned
    182 for the growth's E~ of a 1000-vertex chain (999.998); every step must be right."""
    from graph_opt.core.information.synthetic import chain_graph
    from graph_opt.core.linalg.gauged import Method

    steps = assert_growth_matches_prefix_criteria(
        chain_graph(1000), 333, Method.DENSE, [Criterion.ETILDE], 1e-8
    )
    assert steps == [2, 335, 668, 1000]
