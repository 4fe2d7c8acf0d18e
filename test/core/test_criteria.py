"""Kiefer means (paper eq. 2-7) and the per-edge norms ``||Phi_j||_p`` (eq. 41)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from graphs import PROPERTY, random_psd, random_spd
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from graph_opt.core.base.kiefer import (
    _LDL_CONDITION,
    ALL_CRITERIA,
    Criterion,
    Spectrum,
    _eigen_norms,
    _ldl_norms,
    kiefer_matrix_norms,
    kiefer_mean,
)

ORDER = (Criterion.ETILDE, Criterion.T, Criterion.D, Criterion.A, Criterion.E)

positive_spectra = arrays(
    np.float64,
    st.integers(1, 12),
    elements=st.floats(1e-3, 1e3, allow_nan=False, allow_infinity=False),
)


def _kiefer(lam: np.ndarray, p: float) -> float:
    """The textbook p-mean, written out for the oracle."""
    if p == math.inf:
        return float(lam.max())
    if p == -math.inf:
        return float(lam.min())
    if p == 0.0:
        return float(np.prod(lam) ** (1.0 / lam.size))
    return float(np.mean(lam**p) ** (1.0 / p))


@pytest.mark.parametrize(
    ('eigenvalues', 'expected'),
    [
        ([1.0, 4.0], [4.0, 2.5, 2.0, 1.6, 1.0]),
        ([2.0, 2.0, 2.0], [2.0, 2.0, 2.0, 2.0, 2.0]),
        ([1.0, 2.0, 4.0], [4.0, 7.0 / 3.0, 2.0, 12.0 / 7.0, 1.0]),
        ([1.0, 1.0, 1.0, 81.0], [81.0, 21.0, 3.0, 4.0 / (3.0 + 1.0 / 81.0), 1.0]),
        ([5.0], [5.0] * 5),
    ],
)
def test_kiefer_mean_known_values(eigenvalues: list[float], expected: list[float]) -> None:
    lam = np.array(eigenvalues)
    got = [kiefer_mean(lam, c) for c in ORDER]
    assert got == pytest.approx(expected, rel=1e-14)


def test_kiefer_mean_order_of_all_criteria_is_the_papers() -> None:
    assert ALL_CRITERIA == ORDER
    assert [c.p for c in ORDER] == [math.inf, 1.0, 0.0, -1.0, -math.inf]


def test_zero_eigenvalue_makes_d_a_e_zero() -> None:
    lam = np.array([0.0, 3.0, 6.0])
    got = {c: kiefer_mean(lam, c) for c in ORDER}
    assert got == {
        Criterion.ETILDE: 6.0,
        Criterion.T: 3.0,
        Criterion.D: 0.0,
        Criterion.A: 0.0,
        Criterion.E: 0.0,
    }


def test_tiny_negative_round_off_counts_as_zero() -> None:
    lam = np.array([-1e-17, 2.0])
    assert kiefer_mean(lam, Criterion.E) == 0.0
    assert kiefer_mean(lam, Criterion.D) == 0.0
    assert kiefer_mean(lam, Criterion.A) == 0.0
    assert kiefer_mean(lam, Criterion.T) == 1.0


@pytest.mark.parametrize('criterion', ORDER)
def test_empty_spectrum_is_nan(criterion: Criterion) -> None:
    assert math.isnan(kiefer_mean(np.array([]), criterion))


@PROPERTY
@given(positive_spectra)
def test_kiefer_mean_is_monotone_in_p(lam: np.ndarray) -> None:
    values = [kiefer_mean(lam, c) for c in ORDER]
    for bigger, smaller, (a, b) in zip(
        values, values[1:], zip(ORDER, ORDER[1:], strict=False), strict=False
    ):
        assert smaller <= bigger * (1 + 1e-12), f'{b.value} {smaller} > {a.value} {bigger}'
    assert values[0] == lam.max() and values[-1] == lam.min()


@PROPERTY
@given(positive_spectra, st.floats(1e-3, 1e3))
def test_kiefer_mean_matches_textbook_and_is_homogeneous(lam: np.ndarray, scale: float) -> None:
    rng = np.random.default_rng(lam.size)
    for c in ORDER:
        value = kiefer_mean(lam, c)
        assert value == pytest.approx(_kiefer(lam, c.p), rel=1e-10)
        assert kiefer_mean(scale * lam, c) == pytest.approx(scale * value, rel=1e-10)
        assert kiefer_mean(rng.permutation(lam), c) == pytest.approx(value, rel=1e-12)


@PROPERTY
@given(st.integers(0, 2**32 - 1), st.sampled_from([2, 3, 6]), st.integers(1, 8))
def test_kiefer_matrix_norms_are_kiefer_means_of_eigenvalues(seed: int, dof: int, m: int) -> None:
    rng = np.random.default_rng(seed)
    stack = np.array(
        [
            random_spd(rng, dof, 1e4) if rng.random() < 0.7 else random_psd(rng, dof, dof - 1)
            for _ in range(m)
        ]
    )
    for c in ORDER:
        got = kiefer_matrix_norms(stack, c)
        assert got.shape == (m,)
        for j in range(m):
            expected = kiefer_mean(np.linalg.eigvalsh(stack[j]), c)
            scale = np.linalg.eigvalsh(stack[j])[-1]
            # rank-deficient blocks: D/A/E are 0 exactly in one and round-off in the other
            assert abs(got[j] - expected) <= 1e-10 * max(abs(expected), 1e-3 * scale), (c, j)


def test_kiefer_matrix_norms_known_values() -> None:
    phi = np.array([[[4.0, 0.0], [0.0, 1.0]], [[2.0, 0.0], [0.0, 0.0]]])
    assert kiefer_matrix_norms(phi, Criterion.ETILDE).tolist() == [4.0, 2.0]
    assert kiefer_matrix_norms(phi, Criterion.T).tolist() == [2.5, 1.0]
    assert kiefer_matrix_norms(phi, Criterion.D).tolist() == [2.0, 0.0]
    assert kiefer_matrix_norms(phi, Criterion.A).tolist() == pytest.approx([1.6, 0.0])
    assert kiefer_matrix_norms(phi, Criterion.E).tolist() == [1.0, 0.0]


def _conditioned_stack(rng: np.random.Generator, b: int, cond: float, m: int) -> np.ndarray:
    """``m`` random SPD ``b x b`` blocks of condition ``cond``, scales ``e^-5 .. e^5``."""
    q, _ = np.linalg.qr(rng.standard_normal((m, b, b)))
    lam = np.exp(rng.uniform(0.0, np.log(cond), (m, b)))
    lam[:, 0], lam[:, -1] = 1.0, cond
    lam *= np.exp(rng.uniform(-5.0, 5.0, (m, 1)))
    stack = q @ (lam[:, :, None] * np.swapaxes(q, 1, 2))
    return (stack + np.swapaxes(stack, 1, 2)) / 2.0


@pytest.mark.parametrize('b', [2, 3, 6])
@pytest.mark.parametrize('cond', [1.0, 10.0, 30.0, 100.0, 1e4, 1e8, 1e12])
def test_d_and_a_norms_from_ldl_match_eigvalsh(b: int, cond: float) -> None:
    """D and A from ``L D L^T`` against the eigenvalue path; ill-conditioned blocks are
    left to ``eigvalsh`` itself, bit for bit."""
    stack = _conditioned_stack(np.random.default_rng(int(cond) + b), b, cond, 2000)
    for c, tolerance in ((Criterion.D, 1e-14), (Criterion.A, 3e-14)):
        got = kiefer_matrix_norms(stack, c)
        reference = _eigen_norms(stack, c)
        _, trusted = _ldl_norms(stack, c)
        assert np.all(np.abs(got - reference) <= tolerance * reference), (c, cond)
        assert np.array_equal(got[~trusted], reference[~trusted])
        if cond >= 1e4:
            assert not trusted.any()  # condition bound >= condition number
        if cond <= 10.0:
            assert trusted.all()


def test_ldl_condition_bound_is_at_least_the_condition_number() -> None:
    """Trusted blocks (bound at most ``_LDL_CONDITION``) are at most that ill-conditioned."""
    rng = np.random.default_rng(7)
    for b in (2, 3, 6):
        for cond in (20.0, 50.0, 150.0):
            stack = _conditioned_stack(rng, b, cond, 500)
            _, trusted = _ldl_norms(stack, Criterion.D)
            row_sums = np.abs(stack).sum(axis=2).max(axis=1)
            bound = row_sums * np.trace(np.linalg.inv(stack), axis1=1, axis2=2)
            assert np.all(bound >= cond * (1.0 - 1e-9))
            assert np.all(bound[trusted] <= _LDL_CONDITION * (1.0 + 1e-9))
            assert not trusted[bound > _LDL_CONDITION * (1.0 + 1e-9)].any()


def test_ldl_norms_leave_singular_and_bad_blocks_to_eigvalsh() -> None:
    singular = np.array([[1.0, 1.0], [1.0, 1.0]])
    tiny_negative = np.diag([1.0, -1e-17])
    indefinite = np.diag([1.0, -1.0])
    stack = np.stack([singular, tiny_negative, indefinite, np.eye(2), np.diag([4.0, 1.0])])
    for c in (Criterion.D, Criterion.A):
        values, trusted = _ldl_norms(stack, c)
        assert trusted.tolist() == [False, False, False, True, True]
        got = kiefer_matrix_norms(stack, c)
        assert got[:3].tolist() == [0.0, 0.0, 0.0]
        assert got[3] == 1.0
    assert kiefer_matrix_norms(stack[:0], Criterion.D).shape == (0,)


def test_ldl_norms_read_the_lower_triangle_as_eigvalsh_does() -> None:
    phi = np.array([[[2.0, 5.0], [0.5, 1.0]]])
    lower = np.array([[[2.0, 0.5], [0.5, 1.0]]])
    for c in (Criterion.D, Criterion.A):
        assert kiefer_matrix_norms(phi, c)[0] == pytest.approx(_eigen_norms(lower, c)[0], 1e-15)


@pytest.mark.parametrize(
    ('name', 'expected'),
    [
        ('d', Criterion.D),
        ('Etilde', Criterion.ETILDE),
        ('E~', Criterion.ETILDE),
        (' a ', Criterion.A),
        ('T', Criterion.T),
        ('e', Criterion.E),
    ],
)
def test_criterion_parse(name: str, expected: Criterion) -> None:
    assert Criterion.parse(name) is expected


def test_criterion_parse_rejects_unknown_names() -> None:
    with pytest.raises(ValueError, match='unknown criterion'):
        Criterion.parse('F')


def test_spectrum_values() -> None:
    assert {s.value for s in Spectrum} == {'anchored', 'nonzero'}
