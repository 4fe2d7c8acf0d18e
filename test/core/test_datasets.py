"""The bundled datasets: sparse FIM criteria against the dense references, T-opt exactness.

The dense references cost ``O(N^3)``: MITb takes about 4 s, CSAIL 10 s and INTEL 20 s on this
shared 2-core machine (one BLAS thread); garage (``N = 9960``) is marked slow and uses
``Method.EIGH`` (about 2 minutes).
"""

from __future__ import annotations

import pytest
from graphs import assert_close, assert_criteria_close, dataset, dataset_fim_criteria

from graph_opt.core.base.kiefer import ALL_CRITERIA, Criterion, Spectrum
from graph_opt.core.criteria.analysis import laplacian_criteria
from graph_opt.core.information.fim import Frame, fim_matrix
from graph_opt.core.linalg.gauged import Method


@pytest.mark.parametrize(
    ('name', 'method'),
    [
        ('MITb', Method.DENSE),
        ('CSAIL', Method.DENSE),
        ('INTEL', Method.DENSE),
        pytest.param('garage', Method.EIGH, marks=pytest.mark.slow),
    ],
)
def test_sparse_criteria_match_the_dense_reference(name: str, method: Method) -> None:
    sparse = dataset_fim_criteria(name, Frame.LOCAL, Spectrum.ANCHORED)
    dense = fim_matrix(dataset(name), Frame.LOCAL).dense_criteria(
        ALL_CRITERIA, Spectrum.ANCHORED, method
    )
    assert_criteria_close(sparse, dense, 1e-6, f'{name} sparse vs {method.value}')
    assert all(value > 0.0 for value in sparse.values())


@pytest.mark.parametrize('name', ['MITb', 'CSAIL', 'INTEL', 'garage'])
def test_t_opt_of_fim_equals_t_opt_of_weighted_laplacian(name: str) -> None:
    graph = dataset(name)
    y = dataset_fim_criteria(name, Frame.LOCAL, Spectrum.ANCHORED)[Criterion.T]
    lap = laplacian_criteria(graph, Frame.LOCAL, Spectrum.ANCHORED, which=[Criterion.T])
    assert_close(lap[Criterion.T], y, 1e-9, f'{name} T')


@pytest.mark.parametrize('name', ['MITb', 'CSAIL', 'INTEL'])
def test_dataset_criteria_are_ordered_by_p(name: str) -> None:
    values = [dataset_fim_criteria(name)[c] for c in ALL_CRITERIA]
    assert values == sorted(values, reverse=True)
