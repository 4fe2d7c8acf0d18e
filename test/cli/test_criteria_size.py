"""``criteria`` on graphs too large for its costly criteria: T and D answered, the rest refused.

A chain is the easiest graph there is, and T and D of it cost ``O(n)``: its FIM is block
tridiagonal and a factorization has no fill. A, E and Etilde take solves, selected inversion and
eigensolvers whose cost grows faster, so beyond ``--max-unknowns`` they are refused in one line
before any work, naming the option and what to use instead. The chains are written here
(:func:`~graph_opt.core.information.synthetic.chain_graph`); T and D have closed forms: with
every edge's information ``Phi``, ``det Y_r = det(Phi)^(n-1)`` (a tree) and ``L_gamma``'s
reduced path Laplacian has ``det = gamma^(n-1)`` and trace ``gamma (2n - 3)``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from command_line import one_error_line

from graph_opt.commands.entry_points import main
from graph_opt.core.graph.g2o_writer import write_g2o
from graph_opt.core.information.synthetic import GRID_INFORMATION, chain_graph

#: D of both matrices for a chain of :data:`GRID_INFORMATION` edges: ``det(Phi)^(1/3)``.
CHAIN_D = float(np.linalg.det(GRID_INFORMATION)) ** (1.0 / 3.0)
GAMMA_T = float(np.trace(GRID_INFORMATION)) / 3.0

CHILD = """
import json, resource, sys
resource.setrlimit(resource.RLIMIT_AS, ({limit}, {limit}))
from graph_opt.commands.entry_points import main
code = main(['criteria', *sys.argv[1:]])
status = dict(line.split(':', 1) for line in open('/proc/self/status') if ':' in line)
print(json.dumps({{'code': code, 'peak_kb': int(status['VmHWM'].split()[0])}}), file=sys.stderr)
"""


def chain_file(tmp_path: Path, n: int) -> Path:
    return write_g2o(chain_graph(n), tmp_path / f'chain_{n}.g2o')


def test_costly_criteria_beyond_max_unknowns_are_refused_naming_the_option(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = chain_file(tmp_path, 2000)
    line = one_error_line(capsys, ['criteria', str(path), '--max-unknowns', '5000'])
    assert line == (
        f'graph_opt criteria: error: {path}: 2000 vertices (N = 5997 unknowns) are over '
        '--max-unknowns 5000 for Etilde, A, E (their solves and eigensolvers would take '
        'minutes and GBs); use --criteria T,D (O(n)), or raise --max-unknowns'
    )
    line = one_error_line(
        capsys, ['criteria', str(path), '--max-unknowns', '5000', '--criteria', 'D,E']
    )
    assert 'for E (their' in line and 'use --criteria D (O(n))' in line
    for bad, said in (('X', "unknown criterion 'X'"), (',', "',' names no criterion")):
        line = one_error_line(capsys, ['criteria', str(path), '--criteria', bad])
        assert f'argument --criteria: {said}' in line


def test_t_and_d_of_a_chain_beyond_the_bound_are_answered_and_right(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    n = 2000
    path = chain_file(tmp_path, n)
    argv = ['criteria', str(path), '--json', '--criteria', 'd,T']
    assert main([*argv, '--max-unknowns', '5000']) == 0
    got = json.loads(capsys.readouterr().out)
    assert sorted(got['fim']) == sorted(got['laplacian']) == sorted(got['bounds']) == ['D', 'T']
    assert got['accuracy']['certified']
    np.testing.assert_allclose(got['fim']['D'], CHAIN_D, rtol=1e-9)
    np.testing.assert_allclose(got['laplacian']['D'], CHAIN_D, rtol=1e-9)
    np.testing.assert_allclose(got['laplacian']['T'], GAMMA_T * (2 * n - 3) / (n - 1), rtol=1e-12)
    # the same values as the run of all five criteria
    assert main(['criteria', str(path), '--json']) == 0
    every = json.loads(capsys.readouterr().out)
    for name in ('T', 'D'):
        np.testing.assert_allclose(got['fim'][name], every['fim'][name], rtol=1e-12)
        np.testing.assert_allclose(got['bounds'][name], every['bounds'][name], rtol=1e-12)


@pytest.mark.slow
def test_a_380000_vertex_chain_under_a_memory_limit(tmp_path: Path) -> None:
    # SuperLU alone would reserve 8.4 GB of address space for this FIM (qdldl takes it above
    # SUPERLU_MAX_ENTRIES); every run here is limited to 3 GB
    n = 380_000
    path = chain_file(tmp_path, n)

    def run(*argv: str) -> tuple[str, list[str], dict[str, int]]:
        child = subprocess.run(
            [sys.executable, '-c', CHILD.format(limit=3 << 30), str(path), *argv],
            capture_output=True,
            text=True,
            timeout=600,
            check=False,
        )
        assert child.returncode == 0, child.stderr[-2000:]
        *err, last = child.stderr.strip().splitlines()
        return child.stdout, err, json.loads(last)

    out, err, status = run()
    assert status['code'] == 2 and len(err) == 1 and out == ''
    assert '380000 vertices (N = 1139997 unknowns) are over --max-unknowns 300000' in err[0]
    out, err, status = run('--criteria', 'T,D', '--json')
    assert status['code'] == 0 and err == []
    got = json.loads(out)
    assert got['accuracy']['certified']
    np.testing.assert_allclose(got['fim']['D'], CHAIN_D, rtol=1e-9)
    np.testing.assert_allclose(got['laplacian']['D'], CHAIN_D, rtol=1e-9)
    np.testing.assert_allclose(got['laplacian']['T'], GAMMA_T * (2 * n - 3) / (n - 1), rtol=1e-12)
    assert status['peak_kb'] < 2 << 20  # resident peak under 2 GB (1.34 GB measured)
