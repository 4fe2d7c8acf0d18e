"""Synthetic pose graphs for scale tests and benchmarks: lawnmower grid worlds, random walks
with loop closures, chains, stars, and a
stiff graph with long lever arms (an ill-conditioned adjoint-frame FIM).

A robot sweeps a ``rows x cols`` grid row by row (boustrophedon), one vertex per cell, with
odometry edges between consecutive vertices and loop closures between vertically adjacent
cells of consecutive rows, each kept with a given probability. The graph is planar, sparse and
well connected, like a building-scale SLAM graph, and scales to any size.
"""

from __future__ import annotations

import numpy as np

from graph_opt.core.graph.pose_graph import FloatArray, Group, PoseGraph
from graph_opt.core.information.fim import CONSTANT_INFORMATION_SE2

#: Edge information of the grid world, over ``(x, y, theta)``: the paper's eq. 47.
GRID_INFORMATION = CONSTANT_INFORMATION_SE2
#: Loop-closure information of :func:`random_walk_world`: looser in translation, with a
#: translation-rotation coupling.
LOOP_INFORMATION = np.array([[4.0, 0.0, 1.0], [0.0, 4.0, -1.0], [1.0, -1.0, 50.0]])


def grid_world(
    rows: int, cols: int, loop_closure_probability: float = 0.5, seed: int = 0
) -> PoseGraph:
    """A lawnmower sweep of a ``rows x cols`` grid as an SE(2) pose graph.

    Parameters
    ----------
    rows, cols
        Grid size; the graph has ``rows * cols`` vertices, 1 m apart.
    loop_closure_probability
        Chance that a cell closes a loop with the cell below it (previous row).
    seed
        Seed of the loop-closure draw.

    Returns
    -------
    PoseGraph
        Ids ``0 .. rows*cols - 1`` in driving order; odometry and loop-closure edges all
        carry :data:`GRID_INFORMATION` in their ``from`` frame.

    Examples
    --------
    >>> g = grid_world(3, 4, loop_closure_probability=1.0)
    >>> g.node_count, g.edge_count
    (12, 17)
    """
    rng = np.random.default_rng(seed)
    r = np.repeat(np.arange(rows), cols)
    c = np.tile(np.arange(cols), rows)
    c = np.where(r % 2 == 0, c, cols - 1 - c)
    ids = np.arange(rows * cols)
    heading = np.where(r % 2 == 0, 0.0, np.pi)
    poses = np.column_stack([c.astype(float), r.astype(float), heading])
    odometry = np.column_stack([ids[:-1], ids[1:]])
    cell = r * cols + c
    by_cell = np.empty(rows * cols, dtype=np.int64)
    by_cell[cell] = ids
    above = ids[r > 0]
    below = by_cell[(r[above] - 1) * cols + c[above]]
    keep = rng.random(above.size) < loop_closure_probability
    # Consecutive vertices at a row's turn are already joined by odometry.
    keep &= np.abs(above - below) > 1
    loops = np.column_stack([above[keep], below[keep]])
    edges = np.vstack([odometry, loops])
    information = np.broadcast_to(GRID_INFORMATION, (edges.shape[0], 3, 3))
    return PoseGraph.from_arrays(Group.SE2, ids, poses, edges, information)


def stiff_lever_graph(n: int = 60) -> PoseGraph:
    """Stiff edges far from the world origin: an ill-conditioned adjoint-frame FIM.

    Parameters
    ----------
    n
        Vertices, 1 m apart along x starting at ``(1e4, 1e4)``, heading turning from 0 to
        3 rad; odometry edges plus loop closures ``(0, n-1)`` and ``(5, n-10)``, all with
        information ``diag(1e6, 1e6, 1e8)``.

    Returns
    -------
    PoseGraph
        In the adjoint frame (paper eq. 28) the lever arms of 1e4 m couple rotation and
        translation: each edge block has eigenvalues from 0.5 to 2e14, and ``Y_r`` (n = 60)
        condition 2.5e17, beyond ``1 / eps``.

    Examples
    --------
    >>> g = stiff_lever_graph()
    >>> g.node_count, g.edge_count
    (60, 61)
    """
    information = np.diag([1e6, 1e6, 1e8])
    pairs = [(i, i + 1) for i in range(n - 1)] + [(0, n - 1), (5, n - 10)]
    poses = np.zeros((n, 3))
    poses[:, 0] = 1e4 + np.arange(n, dtype=float)
    poses[:, 1] = 1e4
    poses[:, 2] = np.linspace(0.0, 3.0, n)
    return PoseGraph.from_arrays(
        Group.SE2, np.arange(n), poses, pairs, np.broadcast_to(information, (len(pairs), 3, 3))
    )


def random_walk_world(
    steps: int,
    arena: float | None = None,
    loop_closure_radius: float = 1.5,
    min_id_gap: int = 20,
    seed: int = 0,
) -> PoseGraph:
    """A random walk of 1 m steps in a square arena, with loop closures, as SE(2).

    Parameters
    ----------
    steps
        Vertices ``n`` (ids ``0 .. n-1`` in driving order).
    arena
        Side of the square arena [m]; default ``sqrt(n)``, so that the walk revisits places
        at every size. The walk turns by a normal angle of 0.3 rad a step and turns back
        when it would leave the arena.
    loop_closure_radius, min_id_gap
        Each vertex closes a loop to the nearest vertex within ``loop_closure_radius`` whose
        id is at least ``min_id_gap`` below its own (if any).
    seed
        Seed of the walk and of the information's scale.

    Returns
    -------
    PoseGraph
        Odometry edges ``(i, i+1)`` and loop closures; information :data:`GRID_INFORMATION`
        (odometry) or :data:`LOOP_INFORMATION` (loop closures) times a factor drawn uniformly
        in ``[0.5, 2]`` per edge, so that the information is neither constant nor of one
        shape (``Y`` is no Kronecker product ``L (x) Phi``).

    Examples
    --------
    >>> g = random_walk_world(2000)
    >>> g.node_count, g.edge_count > 2000
    (2000, True)
    """
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    side = float(np.sqrt(steps)) if arena is None else float(arena)
    turns = rng.normal(0.0, 0.3, steps)
    poses = np.zeros((steps, 3))
    x, y, heading = side / 2, side / 2, 0.0
    for i in range(steps):
        poses[i] = x, y, heading
        heading += turns[i]
        nx, ny = x + np.cos(heading), y + np.sin(heading)
        if not (0.0 <= nx <= side and 0.0 <= ny <= side):
            heading += np.pi
            nx, ny = x + np.cos(heading), y + np.sin(heading)
        x, y = nx, ny
    ids = np.arange(steps)
    tree = cKDTree(poses[:, :2])
    pairs = tree.query_pairs(loop_closure_radius, output_type='ndarray')
    pairs = np.sort(pairs, axis=1)[:, ::-1]  # (newer, older)
    pairs = pairs[pairs[:, 0] - pairs[:, 1] >= min_id_gap]
    distance = np.linalg.norm(poses[pairs[:, 0], :2] - poses[pairs[:, 1], :2], axis=1)
    order = np.lexsort((distance, pairs[:, 0]))
    pairs = pairs[order]
    first = np.ones(pairs.shape[0], dtype=bool)
    first[1:] = pairs[1:, 0] != pairs[:-1, 0]
    loops = pairs[first]
    edges = np.vstack([np.column_stack([ids[:-1], ids[1:]]), loops])
    scale: FloatArray = np.asarray(rng.uniform(0.5, 2.0, edges.shape[0]))
    information = scale[:, None, None] * GRID_INFORMATION
    information[steps - 1 :] = scale[steps - 1 :, None, None] * LOOP_INFORMATION
    return PoseGraph.from_arrays(Group.SE2, ids, poses, edges, information)


def chain_graph(n: int, varying: bool = False, seed: int = 0) -> PoseGraph:
    """``n`` SE(2) vertices 1 m apart on a line, odometry only (:data:`GRID_INFORMATION`).

    With ``varying``, each edge's information is :data:`GRID_INFORMATION` times a factor drawn
    uniformly in ``[0.5, 2]`` (seeded by ``seed``), as :func:`random_walk_world` draws them.

    Examples
    --------
    >>> chain_graph(5).edge_count
    4
    >>> scale = chain_graph(5, varying=True).information[:, 0, 0] / GRID_INFORMATION[0, 0]
    >>> bool(((0.5 <= scale) & (scale <= 2.0)).all()), len(set(scale.tolist()))
    (True, 4)
    """
    ids = np.arange(n)
    poses = np.column_stack([ids.astype(float), np.zeros(n), np.zeros(n)])
    edges = np.column_stack([ids[:-1], ids[1:]])
    information: FloatArray = np.broadcast_to(GRID_INFORMATION, (n - 1, 3, 3))
    if varying:
        scale = np.random.default_rng(seed).uniform(0.5, 2.0, n - 1)
        information = scale[:, None, None] * GRID_INFORMATION
    return PoseGraph.from_arrays(Group.SE2, ids, poses, edges, information)


def star_graph(n: int, hub_last: bool = False) -> PoseGraph:
    """``n`` SE(2) vertices on a circle around a hub joined to each of them.

    Parameters
    ----------
    n
        Vertices, hub included (``n - 1`` edges).
    hub_last
        The hub is vertex ``n - 1`` (the last) instead of 0 (the anchor).

    Examples
    --------
    >>> star_graph(6, hub_last=True).edge_count
    5
    """
    ids = np.arange(n)
    hub = n - 1 if hub_last else 0
    angle = 2.0 * np.pi * ids / max(n - 1, 1)
    poses = np.column_stack([np.cos(angle), np.sin(angle), angle])
    poses[hub] = 0.0
    leaves = ids[ids != hub]
    edges = np.column_stack([np.full(leaves.size, hub), leaves])
    return PoseGraph.from_arrays(
        Group.SE2, ids, poses, edges, np.broadcast_to(GRID_INFORMATION, (n - 1, 3, 3))
    )
