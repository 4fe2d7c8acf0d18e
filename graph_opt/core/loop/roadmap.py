"""The simulated world of closed-loop active SLAM: a dataset's pose graph as a roadmap.

The world is a dataset's pose graph used as a roadmap (:class:`Roadmap`). Its vertices are the
places a robot can be; its edges are the roads between them and, with their recorded FIMs, the
measurements the robot makes. A recorded edge between consecutive ids is odometry: it is
measured each time the robot drives it. Any other recorded edge is a loop closure: it is measured
when both of its places have been visited, and again each time it is driven (it joins two places
the robot recognised as neighbours, so it is a road as well). The robot starts at the first
vertex; the graph it builds holds only the places it visited and the measurements it made.

At each decision :meth:`ActiveSlamSimulation.candidates` proposes candidate paths
(:class:`Candidate`), a strategy picks one (:mod:`graph_opt.core.loop.strategies`) and
:meth:`ActiveSlamSimulation.drive` drives it, so that another program (a planner talking to the
live ``utility_server``) can drive the same loop step by step: state
(:meth:`~ActiveSlamSimulation.graph`) -> candidates -> chosen index -> drive.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from graph_opt.core.base.errors import GraphError
from graph_opt.core.graph.pose_graph import FloatArray, Group, IntArray, PoseGraph


class CandidateKind(enum.Enum):
    """``EXPLORATION``: to a frontier place and on into unvisited places. ``REVISIT``: to an
    old visited place."""

    EXPLORATION = 'exploration'
    REVISIT = 'revisit'


@dataclass(frozen=True, eq=False)
class Roadmap:
    """A recorded pose graph as a world of places and roads.

    Attributes
    ----------
    graph
        The dataset (with poses); place ``i`` is its vertex of index ``i``, road ``j`` its
        edge ``j``.
    positions
        ``(n, 2)`` (SE(2)) or ``(n, 3)`` (SE(3)) positions of the places.
    road_length
        ``(m,)`` Euclidean length of each road [m].
    odometry
        ``(m,)`` true for an edge between consecutive ids (measured when driven), false for a
        loop closure (measured also when both places have been visited).
    neighbours
        Per place, its ``(place, road)`` pairs in road order.
    """

    graph: PoseGraph
    positions: FloatArray
    road_length: FloatArray
    odometry: np.ndarray
    neighbours: tuple[tuple[tuple[int, int], ...], ...]

    @classmethod
    def of(cls, graph: PoseGraph) -> Roadmap:
        """The roadmap of ``graph``.

        Raises
        ------
        GraphError
            A graph without poses, or with fewer than two vertices.
        """
        if graph.poses is None:
            raise GraphError('a simulation needs vertex poses and this graph has none')
        if graph.node_count < 2:
            raise GraphError(f'a simulation needs at least 2 vertices, got {graph.node_count}')
        width = 2 if graph.group is Group.SE2 else 3
        positions = np.ascontiguousarray(graph.poses[:, :width])
        ends = graph.edges
        length = np.linalg.norm(positions[ends[:, 0]] - positions[ends[:, 1]], axis=1)
        ids = graph.ids[ends]
        odometry = np.abs(ids[:, 0] - ids[:, 1]) == 1
        lists: list[list[tuple[int, int]]] = [[] for _ in range(graph.node_count)]
        for road, (a, b) in enumerate(ends.tolist()):
            lists[a].append((b, road))
            lists[b].append((a, road))
        return cls(graph, positions, length, odometry, tuple(tuple(x) for x in lists))

    @property
    def place_count(self) -> int:
        """Number of places ``n``."""
        return self.graph.node_count

    def median_odometry_length(self) -> float:
        """Median length of the odometry roads of positive length (1 if there are none)."""
        lengths = self.road_length[self.odometry & (self.road_length > 0.0)]
        return float(np.median(lengths)) if lengths.size else 1.0


@dataclass(frozen=True, eq=False)
class Candidate:
    """A candidate path over the roadmap, from the robot's place.

    Attributes
    ----------
    kind
        :class:`CandidateKind`.
    places
        Places along the path, the robot's first.
    roads
        The roads driven, ``len(places) - 1``.
    length
        Length of the path [m].
    target
        The frontier place (exploration) or the revisited place.
    target_distance
        Length of the path up to ``target`` [m].
    points
        ``(len(places), 2 or 3)`` positions of ``places``: the polyline a planner sends.
    """

    kind: CandidateKind
    places: tuple[int, ...]
    roads: tuple[int, ...]
    length: float
    target: int
    target_distance: float
    points: FloatArray


class ActiveSlamSimulation:
    """The robot in the roadmap world, one decision at a time.

    Parameters
    ----------
    roadmap
        The world.
    budget
        Length budget of a candidate path [m]; default 20 median odometry roads.
    revisits
        At most this many revisit candidates per decision.
    revisit_min_age
        A revisit goes to a place visited at least this many places before the latest one
        (set it to the model's ``loop_closure_min_id_gap``: only such places close loops).

    Notes
    -----
    The built graph's vertices are the visited places, with ids in the order of their first
    visit (the start has id 0 and is the anchor; the latest new place has the highest id, as
    a SLAM system numbers its vertices), their recorded poses, and the measured edges: an
    edge measured ``c`` times has ``c`` times its recorded information (independent
    measurements add, as parallel edges do in :class:`~graph_opt.core.graph.pose_graph.PoseGraph`;
    local frame, as recorded). Its FIM is ``Y = sum_j E_j (x) Phi_j`` over those edges (paper
    eq. 29). So driving known roads again makes the graph more certain, and visiting a new
    place next to old ones closes the dataset's loops.

    Examples
    --------
    Three places in a row, 1 m apart: one candidate drives the whole corridor, and the built
    graph is then the dataset.

    >>> g = PoseGraph.from_arrays(Group.SE2, [0, 1, 2], [[0, 0, 0], [1, 0, 0], [2, 0, 0]],
    ...                           [[0, 1], [1, 2]], [np.eye(3), np.eye(3)])
    >>> simulation = ActiveSlamSimulation(Roadmap.of(g), budget=5.0)
    >>> [c.places for c in simulation.candidates()]
    [(0, 1, 2)]
    >>> simulation.drive(simulation.candidates()[0])
    >>> simulation.distance, simulation.graph().edge_count, simulation.finished
    (2.0, 2, True)
    """

    def __init__(
        self,
        roadmap: Roadmap,
        budget: float | None = None,
        revisits: int = 4,
        revisit_min_age: int = 10,
    ) -> None:
        if budget is not None and not (math.isfinite(budget) and budget > 0.0):
            raise GraphError(f'the length budget must be positive, not {budget}')
        if revisits < 0:
            raise GraphError(f'revisits must be >= 0, not {revisits}')
        if revisit_min_age < 1:
            raise GraphError(f'revisit_min_age must be >= 1, not {revisit_min_age}')
        self.roadmap = roadmap
        self.budget = budget if budget is not None else 20.0 * roadmap.median_odometry_length()
        self.revisits = revisits
        self.revisit_min_age = revisit_min_age
        n = roadmap.place_count
        self.robot = 0
        self.distance = 0.0
        self.visit_index = np.full(n, -1, dtype=np.int64)
        self.visit_index[0] = 0
        self.visit_order: list[int] = [0]
        self.measurements = np.zeros(roadmap.graph.edge_count, dtype=np.int64)
        self.observation_order: list[int] = []
        self.measurement_log: list[int] = []
        self.route: list[int] = [0]
        self._graph: PoseGraph | None = None
        self._candidates: list[Candidate] | None = None
        self._odometry_next: dict[tuple[int, int], tuple[int, int]] = {}
        for road, (a, b) in enumerate(roadmap.graph.edges.tolist()):
            if roadmap.odometry[road]:
                step = 1 if roadmap.graph.ids[b] > roadmap.graph.ids[a] else -1
                self._odometry_next[(a, step)] = (b, road)
                self._odometry_next[(b, -step)] = (a, road)

    @property
    def visited_count(self) -> int:
        """Number of places visited."""
        return len(self.visit_order)

    @property
    def finished(self) -> bool:
        """True when every place has been visited."""
        return self.visited_count == self.roadmap.place_count

    def graph(self) -> PoseGraph:
        """The pose graph built so far (see the class Notes)."""
        if self._graph is None:
            source = self.roadmap.graph
            assert source.poses is not None
            observed = np.array(self.observation_order, dtype=np.int64)
            order = np.array(self.visit_order, dtype=np.int64)
            counts = self.measurements[observed].astype(np.float64)
            information = counts[:, None, None] * source.information[observed]
            self._graph = PoseGraph.from_arrays(
                source.group,
                np.arange(order.size),
                source.poses[order],
                self.visit_index[source.edges[observed]].reshape(-1, 2),
                information.reshape(-1, source.dof, source.dof),
            )
        return self._graph

    def _distances(self) -> tuple[FloatArray, IntArray]:
        """Shortest distances and predecessors from the robot over roads between visited
        places."""
        ends = self.roadmap.graph.edges
        inside = (self.visit_index[ends] >= 0).all(axis=1)
        n = self.roadmap.place_count
        # Zero-length roads would vanish from a sparse matrix; a tiny length keeps them.
        weights = np.maximum(self.roadmap.road_length[inside], 1e-12)
        a, b = ends[inside, 0], ends[inside, 1]
        matrix = csr_matrix(
            (np.concatenate([weights, weights]), (np.concatenate([a, b]), np.concatenate([b, a]))),
            shape=(n, n),
        )
        distance, predecessor = dijkstra(matrix, indices=self.robot, return_predecessors=True)
        return np.asarray(distance, dtype=np.float64), np.asarray(predecessor, dtype=np.int64)

    def _route_to(self, target: int, predecessor: IntArray) -> list[int]:
        places = [target]
        while places[-1] != self.robot:
            places.append(int(predecessor[places[-1]]))
        return places[::-1]

    def _road_between(self, a: int, b: int) -> int:
        # Parallel edges are merged in a PoseGraph, so one road joins a pair of places.
        return next(road for place, road in self.roadmap.neighbours[a] if place == b)

    def _candidate(
        self, kind: CandidateKind, places: list[int], target: int, target_distance: float
    ) -> Candidate:
        roads = tuple(self._road_between(a, b) for a, b in zip(places, places[1:], strict=False))
        length = float(sum(self.roadmap.road_length[r] for r in roads))
        return Candidate(
            kind,
            tuple(places),
            roads,
            length,
            target,
            target_distance,
            self.roadmap.positions[np.array(places)],
        )

    def _exploration_legs(self, frontier: int, start_length: float) -> Iterable[list[int]]:
        """Unvisited places beyond ``frontier``: across each road to an unvisited place, then
        along the odometry chain away from it while places are unvisited and the budget lasts
        (always at least one place, and on until the leg has positive length)."""
        roadmap = self.roadmap
        for place, road in roadmap.neighbours[frontier]:
            if self.visit_index[place] >= 0:
                continue
            if roadmap.odometry[road]:
                steps = [1 if roadmap.graph.ids[place] > roadmap.graph.ids[frontier] else -1]
            else:
                steps = [1, -1]
            for step in steps:
                leg = [place]
                leg_length = float(roadmap.road_length[road])
                seen = {frontier, place}
                while True:
                    following = self._odometry_next.get((leg[-1], step))
                    if following is None:
                        break
                    nxt, nxt_road = following
                    extra = float(roadmap.road_length[nxt_road])
                    if self.visit_index[nxt] >= 0 or nxt in seen:
                        break
                    if leg_length > 0.0 and start_length + leg_length + extra > self.budget:
                        break
                    leg.append(nxt)
                    seen.add(nxt)
                    leg_length += extra
                yield leg

    def candidates(self) -> list[Candidate]:
        """The candidate paths of the current state, in a deterministic order.

        Exploration candidates first: for each frontier place (a visited place with an
        unvisited neighbour) within the budget of the robot over visited roads, nearest first
        (the nearest frontier whatever its distance if none is within it), the shortest path
        to it, then across each road to an unvisited neighbour and on along the recorded
        odometry chain, away from the frontier (both ways after a loop-closure road), while
        places are unvisited and the budget lasts (at least one new place). Then up to
        :attr:`revisits` revisit candidates: shortest paths to visited places within the
        budget, visited at least ``revisit_min_age`` places before the latest, evenly spread
        by distance from the farthest. Paths of zero length and repeated paths are left out.

        Returns
        -------
        list of Candidate
            Empty when every place has been visited.
        """
        if self._candidates is not None:
            return self._candidates
        out: list[Candidate] = []
        if not self.finished:
            distance, predecessor = self._distances()
            visited = np.array(self.visit_order, dtype=np.int64)
            frontier = [
                int(p)
                for p in visited
                if any(self.visit_index[q] < 0 for q, _ in self.roadmap.neighbours[int(p)])
            ]
            frontier.sort(key=lambda p: (distance[p], p))
            within = [p for p in frontier if distance[p] <= self.budget] or frontier[:1]
            seen: set[tuple[int, ...]] = set()
            for place in within:
                route = self._route_to(place, predecessor)
                for leg in self._exploration_legs(place, float(distance[place])):
                    candidate = self._candidate(
                        CandidateKind.EXPLORATION, route + leg, place, float(distance[place])
                    )
                    if candidate.length > 0.0 and candidate.places not in seen:
                        seen.add(candidate.places)
                        out.append(candidate)
            latest = self.visited_count - 1
            old = visited[: max(latest - self.revisit_min_age + 1, 0)]
            old = old[(old != self.robot) & (distance[old] <= self.budget) & (distance[old] > 0)]
            if self.revisits and old.size:
                old = old[np.lexsort((old, -distance[old]))]
                picks = np.unique(
                    np.linspace(0, old.size - 1, min(self.revisits, old.size)).round()
                )
                for place in old[picks.astype(np.int64)].tolist():
                    candidate = self._candidate(
                        CandidateKind.REVISIT,
                        self._route_to(place, predecessor),
                        place,
                        float(distance[place]),
                    )
                    if candidate.length > 0.0 and candidate.places not in seen:
                        seen.add(candidate.places)
                        out.append(candidate)
        self._candidates = out
        return out

    def _measure(self, edge: int) -> None:
        if self.measurements[edge] == 0:
            self.observation_order.append(edge)
        self.measurements[edge] += 1
        self.measurement_log.append(edge)

    def drive(self, candidate: Candidate) -> None:
        """Drive ``candidate``: measure each road driven, and the loop closures between each
        newly visited place and the places visited before it (those not measured yet).

        Raises
        ------
        GraphError
            If the candidate does not start at the robot's place.
        """
        if not candidate.places or candidate.places[0] != self.robot:
            raise GraphError(
                f'a candidate must start at the robot (place {self.robot}), '
                f'not at {candidate.places[:1]}'
            )
        roadmap = self.roadmap
        for place, road in zip(candidate.places[1:], candidate.roads, strict=True):
            self.distance += float(roadmap.road_length[road])
            self._measure(road)
            if self.visit_index[place] < 0:
                self.visit_index[place] = len(self.visit_order)
                self.visit_order.append(place)
                for other, other_road in roadmap.neighbours[place]:
                    if (
                        self.visit_index[other] >= 0
                        and not roadmap.odometry[other_road]
                        and self.measurements[other_road] == 0
                    ):
                        self._measure(other_road)
            self.route.append(place)
        self.robot = candidate.places[-1]
        self._graph = None
        self._candidates = None
