"""Cluster-tree pose graphs with an exact reference for every criterion of ``Y`` and ``L_gamma``.

Clusters (rings with chords: no bridges inside) are joined in a tree by bridge edges of a given
scale, and a chain hangs off the tree whose edge information spans ``spread`` decades (every
chain edge is a bridge). For such a graph the reduced matrix's log-determinant is the sum of the
pieces' reduced log-determinants and the bridges' ``log det Phi_e``, and the covariance of every
vertex is assembled along the tree path from the anchor (``x_w = x_u + z_e + y_w``, independent
increments), so the reference needs no factorization of the whole ill-conditioned matrix. The
pieces are small and factored in extended precision (``numpy.longdouble``, Cholesky written out
here, independent of the library's factorizations).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graph_opt.core.base.kiefer import Criterion, Spectrum
from graph_opt.core.graph.pose_graph import FloatArray, Group, PoseGraph
from graph_opt.core.information.fim import Frame, edge_information

LD = np.longdouble


@dataclass
class ClusterTree:
    """A generated graph and its structure: ``pieces`` (vertex lists, the root holding vertex
    0) and ``bridges`` (edge index, parent-side vertex, child piece index)."""

    graph: PoseGraph
    pieces: list[list[int]]
    bridges: list[tuple[int, int, int]]


def _random_block(rng: np.random.Generator, dof: int) -> FloatArray:
    """A random SPD block of condition up to ~1e3, translation-rotation scales as in SLAM."""
    q, _ = np.linalg.qr(rng.standard_normal((dof, dof)))
    lam = 10.0 ** rng.uniform(0.0, 3.0, dof)
    return (q * lam) @ q.T


def cluster_tree(
    group: Group,
    clusters: int = 4,
    cluster_size: int = 6,
    chain: int = 6,
    bridge_scale: float = 1e-2,
    spread: float = 0.0,
    offset: float = 0.0,
    seed: int = 0,
) -> ClusterTree:
    """A cluster tree graph (see the module notes).

    Parameters
    ----------
    group
        SE(2) or SE(3).
    clusters, cluster_size
        Number of ring clusters and vertices in each.
    chain
        Vertices of the chain hanging off the last cluster (its edges are bridges).
    bridge_scale
        The bridges between clusters carry this times a random block.
    spread
        Decades the chain's edge scales span (log-uniform over ``10^-spread/2 ... 10^spread/2``).
    offset
        Distance of the whole graph from the world origin (adjoint frame's lever arms).
    seed
        Seeds everything.
    """
    rng = np.random.default_rng(seed)
    dof = group.dof
    edges: list[tuple[int, int]] = []
    info: list[FloatArray] = []
    pieces: list[list[int]] = []
    bridges: list[tuple[int, int, int]] = []
    count = 0
    for k in range(clusters):
        vertices = list(range(count, count + cluster_size))
        count += cluster_size
        if k > 0:
            parent = pieces[int(rng.integers(0, k))]
            u = parent[int(rng.integers(0, len(parent)))]
            bridges.append((len(edges), u, k))
            edges.append((u, vertices[0]))
            info.append(bridge_scale * _random_block(rng, dof))
        pieces.append(vertices)
        for i in range(cluster_size):
            edges.append((vertices[i], vertices[(i + 1) % cluster_size]))
            info.append(_random_block(rng, dof))
        chords = set()
        for _ in range(cluster_size // 3):
            a, b = sorted(rng.choice(cluster_size, 2, replace=False).tolist())
            if b - a > 1 and not (a == 0 and b == cluster_size - 1) and (a, b) not in chords:
                chords.add((a, b))
                edges.append((vertices[a], vertices[b]))
                info.append(_random_block(rng, dof))
    last = pieces[-1][-1] if pieces else 0
    scales = 10.0 ** rng.uniform(-spread / 2, spread / 2, chain)
    for i in range(chain):
        v = count
        count += 1
        bridges.append((len(edges), last, len(pieces)))
        edges.append((last, v))
        info.append(scales[i] * _random_block(rng, dof))
        pieces.append([v])
        last = v
    poses = _poses(rng, group, count, offset)
    graph = PoseGraph.from_arrays(group, np.arange(count), poses, np.array(edges), np.array(info))
    assert np.array_equal(graph.edges, np.array(edges))
    return ClusterTree(graph, pieces, bridges)


def _poses(rng: np.random.Generator, group: Group, n: int, offset: float) -> FloatArray:
    xy = offset / math.sqrt(2.0) + np.cumsum(rng.uniform(-1.0, 1.0, (n, 2)), axis=0)
    if group is Group.SE2:
        return np.column_stack([xy, rng.uniform(-math.pi, math.pi, n)])
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return np.column_stack([xy, rng.uniform(-1.0, 1.0, n), q])


def _cholesky(matrix: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor in ``longdouble`` (raises ``ValueError`` if not PD)."""
    a = np.array(matrix, dtype=LD)
    n = a.shape[0]
    low = np.zeros_like(a)
    for j in range(n):
        d = a[j, j] - np.dot(low[j, :j], low[j, :j])
        if not d > 0:
            raise ValueError('not positive definite')
        low[j, j] = np.sqrt(d)
        low[j + 1 :, j] = (a[j + 1 :, j] - low[j + 1 :, :j] @ low[j, :j]) / low[j, j]
    return low


def _inverse(matrix: np.ndarray) -> tuple[np.ndarray, LD]:
    """``matrix^-1`` and ``log det matrix`` in ``longdouble`` by Cholesky."""
    low = _cholesky(matrix)
    n = low.shape[0]
    inv_low = np.zeros_like(low)
    for i in range(n):
        inv_low[i, i] = 1 / low[i, i]
        for j in range(i):
            inv_low[i, j] = -np.dot(low[i, j:i], inv_low[j:i, j]) / low[i, i]
    return inv_low.T @ inv_low, 2 * np.sum(np.log(np.diagonal(low)))


def _reduced(n: int, edges: np.ndarray, blocks: np.ndarray, anchor: int) -> np.ndarray:
    """The block Laplacian of ``n`` vertices with vertex ``anchor``'s block removed."""
    b = blocks.shape[-1]
    full = np.zeros((n * b, n * b), dtype=LD)
    for (i, k), block in zip(edges, blocks.astype(LD), strict=True):
        si, sk = slice(i * b, i * b + b), slice(k * b, k * b + b)
        full[si, si] += block
        full[sk, sk] += block
        full[si, sk] -= block
        full[sk, si] -= block
    keep = np.ones(n * b, dtype=bool)
    if anchor >= 0:  # else the unreduced matrix
        keep[anchor * b : anchor * b + b] = False
    return full[np.ix_(keep, keep)]


def exact_criteria(
    tree: ClusterTree, blocks: np.ndarray, spectrum: Spectrum = Spectrum.ANCHORED
) -> dict[Criterion, float]:
    """Every criterion of the block Laplacian with ``blocks`` on the tree's edges, anchored
    or of its nonzero spectrum.

    D from the pieces' and bridges' log-determinants; A and E from the covariance assembled
    along the tree; T from the diagonal; E~ from ``eigvalsh`` of the assembled ``M_r`` (its
    largest eigenvalue is accurate to round-off relative to itself). The nonzero spectrum's
    from the pseudo-determinant ``n^b det M_r`` and the pseudo-inverse ``P X P`` (``X`` the
    zero-padded ``M_r^-1``, ``P = I - K K^T``, ``K = 1 (x) I_b / sqrt(n)``), in extended
    precision.
    """
    graph = tree.graph
    n, b = graph.node_count, blocks.shape[-1]
    edges = graph.edges
    bridge_ids = {e for e, _, _ in tree.bridges}
    owner = np.empty(n, dtype=np.int64)
    for k, vertices in enumerate(tree.pieces):
        owner[vertices] = k
    log_det = LD(0)
    cov = np.zeros((n * b, n * b), dtype=LD)
    attach: dict[int, tuple[int, int]] = {k: (e, u) for e, u, k in tree.bridges}
    for k, vertices in enumerate(tree.pieces):
        local = {v: i for i, v in enumerate(vertices)}
        inside = [
            j for j in range(edges.shape[0]) if j not in bridge_ids and owner[edges[j, 0]] == k
        ]
        root = vertices[0]
        part_inverse = np.zeros((len(vertices) * b, len(vertices) * b), dtype=LD)
        if len(vertices) > 1:
            local_edges = np.array([[local[int(i)], local[int(j)]] for i, j in edges[inside]])
            reduced = _reduced(len(vertices), local_edges, blocks[inside], 0)
            inverse, piece_log_det = _inverse(reduced)
            log_det += piece_log_det
            part_inverse[b:, b:] = inverse
        rows = np.concatenate([np.arange(v * b, v * b + b) for v in vertices])
        if k in attach:
            e, u = attach[k]
            bridge_inverse, bridge_log_det = _inverse(blocks[e])
            log_det += bridge_log_det
            su = slice(u * b, u * b + b)
            done = cov[su, :].copy()
            base = cov[su, su] + bridge_inverse
            for v in vertices:
                cov[v * b : v * b + b, :] = done
                cov[:, v * b : v * b + b] = done.T
            cov[np.ix_(rows, rows)] = np.tile(base, (len(vertices), len(vertices))) + part_inverse
        else:
            assert root == 0
            cov[np.ix_(rows, rows)] = part_inverse
    size = (n - 1) * b
    if spectrum is Spectrum.NONZERO:
        kernel = np.tile(np.eye(b, dtype=LD), (n, 1)) / np.sqrt(LD(n))
        side = cov @ kernel
        pseudo = cov - side @ kernel.T - kernel @ side.T + kernel @ (kernel.T @ side) @ kernel.T
        full = _reduced(n, edges, blocks, -1).astype(float)
        return {
            Criterion.ETILDE: float(np.linalg.eigvalsh(full)[-1]),
            Criterion.T: float(np.trace(full) / size),
            Criterion.D: float(np.exp((log_det + b * np.log(LD(n))) / size)),
            Criterion.A: float(size / np.trace(pseudo)),
            Criterion.E: float(1.0 / np.linalg.eigvalsh(pseudo.astype(float))[-1]),
        }
    cov = cov[b:, b:]
    reduced_all = _reduced(n, edges, blocks, 0).astype(float)
    return {
        Criterion.ETILDE: float(np.linalg.eigvalsh(reduced_all)[-1]),
        Criterion.T: float(np.trace(reduced_all) / size),
        Criterion.D: float(np.exp(log_det / size)),
        Criterion.A: float(size / np.trace(cov)),
        Criterion.E: float(1.0 / np.linalg.eigvalsh(cov.astype(float))[-1]),
    }


def exact_weights(blocks: np.ndarray, criterion: Criterion) -> np.ndarray:
    """``||Phi_j||_p`` in extended precision (determinants and inverses by Cholesky)."""
    b = blocks.shape[-1]
    out = np.empty(blocks.shape[0])
    for j, block in enumerate(blocks):
        if criterion is Criterion.T:
            out[j] = np.trace(block) / b
        elif criterion is Criterion.ETILDE:
            out[j] = np.linalg.eigvalsh(block)[-1]
        else:
            inverse, log_det = _inverse(block)
            if criterion is Criterion.D:
                out[j] = float(np.exp(log_det / b))
            elif criterion is Criterion.A:
                out[j] = float(b / np.trace(inverse))
            else:
                out[j] = 1.0 / np.linalg.eigvalsh(inverse.astype(float))[-1]
    return out


def exact_reference(
    tree: ClusterTree, frame: Frame, spectrum: Spectrum = Spectrum.ANCHORED
) -> tuple[dict[Criterion, float], dict[Criterion, float], dict[Criterion, tuple[float, float]]]:
    """Exact criteria of ``Y`` and of ``L_gamma`` (each criterion's weights), and the exact
    Loewner bounds ``X(L_min), X(L_max)``, in ``frame`` and ``spectrum``."""
    phi = edge_information(tree.graph, frame)
    fim = exact_criteria(tree, phi, spectrum)
    laplacian = {}
    for c in Criterion:
        weights = exact_weights(phi, c)[:, None, None]
        laplacian[c] = exact_criteria(tree, weights, spectrum)[c]
    low = exact_criteria(tree, exact_weights(phi, Criterion.E)[:, None, None], spectrum)
    high = exact_criteria(tree, exact_weights(phi, Criterion.ETILDE)[:, None, None], spectrum)
    bounds = {c: (low[c], high[c]) for c in Criterion}
    return fim, laplacian, bounds


def write_g2o(graph: PoseGraph, path: Path) -> Path:
    """The graph as a g2o file (measurements zero: criteria depend on poses and information)."""
    lines = []
    se2 = graph.group is Group.SE2
    assert graph.poses is not None
    for i, pose in zip(graph.ids, graph.poses, strict=True):
        kind = 'VERTEX_SE2' if se2 else 'VERTEX_SE3:QUAT'
        lines.append(f'{kind} {int(i)} ' + ' '.join(repr(float(x)) for x in pose))
    zero = '0 0 0' if se2 else '0 0 0 0 0 0 1'
    for (i, k), block in zip(graph.edges, graph.information, strict=True):
        upper = block[np.triu_indices(block.shape[0])]
        kind = 'EDGE_SE2' if se2 else 'EDGE_SE3:QUAT'
        lines.append(
            f'{kind} {int(graph.ids[i])} {int(graph.ids[k])} {zero} '
            + ' '.join(repr(float(x)) for x in upper)
        )
    path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    return path
