"""Builders, oracles and hypothesis strategies of small pose graphs for the core tests.

Everything here is independent of the code under test where it can be: poses are turned into
homogeneous matrices with scipy's :class:`~scipy.spatial.transform.Rotation`, not with
:mod:`graph_opt.core.graph.lie`, so a test that compares the two checks something.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

import graph_opt
from graph_opt.core.base.kiefer import Criterion, Spectrum
from graph_opt.core.criteria.analysis import fim_criteria
from graph_opt.core.graph.io import read_g2o
from graph_opt.core.graph.pose_graph import Group, PoseGraph
from graph_opt.core.information.fim import Frame
from graph_opt.core.linalg.gauged import Method

FloatArray = NDArray[np.float64]

#: The bundled g2o files.
DATA = Path(graph_opt.__file__).parent / 'data'

#: Settings of every property test: no deadline (dense references take a while on a loaded
#: 2-core machine) and modest example counts, so that ``test/core`` runs in a few minutes.
#: ``GRAPH_OPT_EXAMPLES=500 pytest test/core`` runs a thorough sweep.
PROPERTY = settings(
    deadline=None,
    max_examples=int(os.environ.get('GRAPH_OPT_EXAMPLES', '40')),
    suppress_health_check=[HealthCheck.too_slow],
)

#: The paper's constant edge FIM (Sec. V-A, its eq. 46).
PHI_BAR = np.array([[11.11, -3.0, 0.0], [-3.0, 6.25, 0.0], [0.0, 0.0, 250.0]])


# --- comparisons -------------------------------------------------------------------------


def relative_error(actual: float, expected: float) -> float:
    """``|actual - expected| / |expected|`` (absolute when ``expected`` is 0; 0 if both inf)."""
    if actual == expected:
        return 0.0
    if math.isnan(actual) or math.isnan(expected):
        return math.inf
    scale = abs(expected)
    return abs(actual - expected) / scale if scale > 0.0 else abs(actual)


def assert_close(actual: float, expected: float, rel: float, what: str = '') -> None:
    """Assert ``actual`` equals ``expected`` to ``rel`` relative, with a readable message."""
    error = relative_error(actual, expected)
    assert error <= rel, f'{what}: {actual!r} != {expected!r} (relative error {error:.3g})'


def assert_criteria_close(
    actual: Mapping[Criterion, float], expected: Mapping[Criterion, float], rel: float, what: str
) -> None:
    """Assert two criterion dictionaries agree on every criterion of ``expected``."""
    for c, value in expected.items():
        assert_close(actual[c], value, rel, f'{what} {c.value}')


def assert_at_most(low: float, high: float, rel: float, what: str) -> None:
    """Assert ``low <= high`` up to ``rel`` relative slack."""
    assert low <= high + rel * max(abs(low), abs(high)), f'{what}: {low!r} > {high!r}'


# --- poses -------------------------------------------------------------------------------


def pose_matrix(group: Group, pose: FloatArray) -> FloatArray:
    """Homogeneous matrix of one pose row, via scipy (independent of graph_opt.core.graph.lie)."""
    pose = np.asarray(pose, dtype=float)
    if group is Group.SE2:
        c, s = math.cos(pose[2]), math.sin(pose[2])
        return np.array([[c, -s, pose[0]], [s, c, pose[1]], [0.0, 0.0, 1.0]])
    t = np.eye(4)
    t[:3, :3] = Rotation.from_quat(pose[3:7]).as_matrix()
    t[:3, 3] = pose[:3]
    return t


def matrix_pose(group: Group, t: FloatArray) -> FloatArray:
    """Pose row of one homogeneous matrix (inverse of :func:`pose_matrix`)."""
    if group is Group.SE2:
        return np.array([t[0, 2], t[1, 2], math.atan2(t[1, 0], t[0, 0])])
    return np.concatenate([t[:3, 3], Rotation.from_matrix(t[:3, :3]).as_quat()])


def random_transform(rng: np.random.Generator, group: Group, spread: float) -> FloatArray:
    """A random homogeneous transform with translation in ``[-spread, spread]``."""
    d = 2 if group is Group.SE2 else 3
    t = np.eye(d + 1)
    if group is Group.SE2:
        angle = rng.uniform(-math.pi, math.pi)
        t[:2, :2] = [[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]]
    else:
        t[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    t[:d, d] = rng.uniform(-spread, spread, d)
    return t


def random_poses(rng: np.random.Generator, group: Group, n: int, spread: float) -> FloatArray:
    """``n`` random pose rows (SE2 ``x, y, theta``; SE3 ``x, y, z, qx, qy, qz, qw``)."""
    return np.array([matrix_pose(group, random_transform(rng, group, spread)) for _ in range(n)])


def change_world(graph: PoseGraph, t0: FloatArray) -> PoseGraph:
    """The same graph with every pose ``T_wi`` replaced by ``T0 T_wi``."""
    assert graph.poses is not None
    poses = np.array(
        [matrix_pose(graph.group, t0 @ pose_matrix(graph.group, p)) for p in graph.poses]
    )
    # replace keeps the merged edges' reversed parts (PoseGraph.reversed_information)
    return dataclasses.replace(graph, poses=poses)


# --- information matrices ----------------------------------------------------------------


def random_spd(rng: np.random.Generator, dof: int, condition: float = 100.0) -> FloatArray:
    """A random SPD matrix with eigenvalues log-uniform in ``[s, s * condition]``."""
    q, _ = np.linalg.qr(rng.standard_normal((dof, dof)))
    scale = math.exp(rng.uniform(-1.0, 3.0))
    lam = scale * np.exp(rng.uniform(0.0, math.log(condition), dof))
    m = (q * lam) @ q.T
    return 0.5 * (m + m.T)


def random_psd(rng: np.random.Generator, dof: int, rank: int) -> FloatArray:
    """A random PSD matrix of exactly ``rank`` (as ``G G^T`` with ``G`` of ``rank`` columns)."""
    g = rng.standard_normal((dof, rank))
    return g @ g.T


# --- graphs ------------------------------------------------------------------------------


def tree_edges(parents: Iterable[int], flips: Iterable[bool]) -> list[tuple[int, int]]:
    """Edges of the tree where vertex ``k + 1`` hangs from ``parents[k] <= k``."""
    edges = []
    for child, (parent, flip) in enumerate(zip(parents, flips, strict=True), start=1):
        edges.append((child, parent) if flip else (parent, child))
    return edges


def make_graph(
    group: Group,
    ids: Iterable[int],
    edges: Iterable[tuple[int, int]],
    information: FloatArray | Iterable[FloatArray],
    poses: FloatArray | None = None,
) -> PoseGraph:
    """A graph from vertex ``ids`` and ``edges`` given by *position* in ``ids``."""
    id_list = list(ids)
    edge_ids = [(id_list[i], id_list[k]) for i, k in edges]
    info = np.asarray(list(information), dtype=float).reshape(-1, group.dof, group.dof)
    return PoseGraph.from_arrays(group, id_list, poses, np.array(edge_ids).reshape(-1, 2), info)


def complete_edges(n: int) -> list[tuple[int, int]]:
    """Edges of the complete graph ``K_n``."""
    return [(i, k) for i in range(n) for k in range(i + 1, n)]


@st.composite
def random_pose_graph(
    draw: st.DrawFn,
    group: Group | None = None,
    n: int | None = None,
    extra_edges: int | None = None,
    *,
    information: FloatArray | None = None,
    condition: float = 100.0,
    spread: float = 3.0,
    simple: bool = False,
    max_nodes: int = 9,
) -> PoseGraph:
    """A connected pose graph: a random tree plus ``extra_edges`` random chords.

    Vertex ids are random (not ``0..n-1``) and given to :meth:`PoseGraph.from_arrays` in a
    shuffled order, edges have random directions, chords may repeat an edge (parallel edges
    are merged) unless ``simple``. Every edge gets a random SPD information of the given
    ``condition``, or the constant ``information``. Poses are random with translations in
    ``[-spread, spread]``.
    """
    if group is None:
        group = draw(st.sampled_from(Group))
    if n is None:
        n = draw(st.integers(2, max_nodes))
    if extra_edges is None:
        extra_edges = draw(st.integers(0, n))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    parents = [int(rng.integers(0, k)) for k in range(1, n)]
    edges = tree_edges(parents, rng.random(n - 1) < 0.5)
    present = {frozenset(e) for e in edges}
    for _ in range(extra_edges):
        i, k = (int(v) for v in rng.choice(n, 2, replace=False))
        if simple and frozenset((i, k)) in present:
            continue
        present.add(frozenset((i, k)))
        edges.append((i, k))
    ids = np.sort(rng.choice(10 * n + 10, n, replace=False))
    poses = random_poses(rng, group, n, spread)
    if information is None:
        info = np.array([random_spd(rng, group.dof, condition) for _ in edges])
    else:
        info = np.broadcast_to(information, (len(edges),) + information.shape).copy()
    order = rng.permutation(n)
    edge_ids = np.array([(ids[i], ids[k]) for i, k in edges])
    return PoseGraph.from_arrays(group, ids[order], poses[order], edge_ids, info)


def dense_fim(graph: PoseGraph, information: FloatArray | None = None) -> FloatArray:
    """``Y = sum_j E_j (x) Phi_j`` built densely from its definition (paper eq. 29)."""
    info = graph.information if information is None else information
    n, dof = graph.node_count, graph.dof
    y = np.zeros((n * dof, n * dof))
    for (i, k), phi in zip(graph.edges, info, strict=True):
        q = np.zeros(n)
        q[i], q[k] = 1.0, -1.0
        y += np.kron(np.outer(q, q), phi)
    return y


def dense_laplacian(
    n: int, edges: Iterable[tuple[int, int]], weights: Iterable[float]
) -> FloatArray:
    """``L = sum_j gamma_j q_j q_j^T`` built densely from its definition (paper eq. 11)."""
    lap = np.zeros((n, n))
    for (i, k), w in zip(edges, weights, strict=True):
        lap[i, i] += w
        lap[k, k] += w
        lap[i, k] -= w
        lap[k, i] -= w
    return lap


def dense_block_laplacian(n: int, edges: NDArray[np.int64], blocks: FloatArray) -> FloatArray:
    """``sum_j E_j (x) B_j`` built densely, block by block (paper eq. 29 and eq. 11)."""
    b = blocks.shape[-1]
    m = np.zeros((n * b, n * b))
    for (a, c), block in zip(edges, blocks, strict=True):
        for i, j, sign in ((a, a, 1.0), (c, c, 1.0), (a, c, -1.0), (c, a, -1.0)):
            m[i * b : (i + 1) * b, j * b : (j + 1) * b] += sign * block
    return m


def assert_growth_matches_prefix_criteria(
    graph: PoseGraph,
    every: int,
    method: Method,
    criteria: Iterable[Criterion],
    rel: float,
) -> list[int]:
    """``run_experiment`` on ``graph`` against ``criteria`` of each evaluated prefix graph.

    Every evaluated step after the first must be certified and each of ``criteria`` of both
    sides within ``rel`` of :func:`~graph_opt.core.criteria.analysis.fim_criteria` (by ``method``)
    and ``laplacian_criteria`` of the graph grown so far. Returns the evaluated vertex counts.
    """
    from graph_opt.core.criteria.analysis import laplacian_criteria
    from graph_opt.core.growth.experiment import run_experiment

    result = run_experiment(graph, every=every)
    for step in result.steps[1:]:
        assert step.accuracy.certified, step.accuracy.notes
        assert step.fim is not None
        prefix = graph.induced_by_first(step.nodes)
        fim = fim_criteria(prefix, Frame.LOCAL, Spectrum.ANCHORED, method)
        lap = laplacian_criteria(prefix, Frame.LOCAL, Spectrum.ANCHORED)
        for c in criteria:
            assert_close(step.fim[c], fim[c], rel, f'Y {c.value} at n={step.nodes}')
            assert_close(step.laplacian[c], lap[c], rel, f'L {c.value} at n={step.nodes}')
    return [s.nodes for s in result.steps]


# --- bundled datasets, loaded and analysed once per session ------------------------------


@functools.cache
def dataset(name: str) -> PoseGraph:
    """A bundled dataset, parsed once."""
    return read_g2o(DATA / f'{name}.g2o')


def dataset_fim_criteria(
    name: str,
    frame: Frame = Frame.LOCAL,
    spectrum: Spectrum = Spectrum.ANCHORED,
    method: Method = Method.SPARSE,
) -> dict[Criterion, float]:
    """All five FIM criteria of a bundled dataset, computed once per session."""
    return _dataset_fim_criteria(name, frame, spectrum, method)


@functools.cache
def _dataset_fim_criteria(
    name: str, frame: Frame, spectrum: Spectrum, method: Method
) -> dict[Criterion, float]:
    # positional and cached on the full key, so defaults and explicit values share an entry
    return fim_criteria(dataset(name), frame, spectrum, method)
