"""The bounds every input is checked against before the expensive work starts.

One rule holds for every entry point (the command line, the node, replay): an input either gets
an answer within a bound of time and memory fixed by these numbers, or it is refused with one
line naming where (``file:line``, ``topic:field``, ``--option``, parameter). The bounds are
parameters with defaults (:class:`Bounds`); the node takes them from its parameters of the same
names, the command line from ``--params`` (or the defaults).

Why each bound exists:

* ``max_coordinate``: a pose or path point beyond it (1e300 is finite) overflows the squared
  distances of the loop-closure search and the adjoints of ``--frame adjoint``;
* ``max_information``: information entries beyond it make ``gamma_j = ||Phi_j||_p`` overflow in
  sums (the trace of a Laplacian) and let the incremental and rebuilt scorers disagree (their
  rounding grows with the weights' range);
* ``max_new_vertices_per_candidate``: a candidate's expected graph has ``round(s /
  node_spacing)`` new vertices for a path of length ``s``; a 10 km path at 1 m spacing would be
  10,000 and its scoring time and memory grow with that count, whatever its few points. A, E
  and E~ handle a candidate's new vertices as one dense block (memory and time of the order of
  its square), so the bound itself is at most :data:`MAX_NEW_VERTICES_PER_CANDIDATE`.

Fixed limits (not parameters):

* :data:`MAX_LINE_BYTES`: the longest line a g2o file may have. The longest g2o line a pose
  graph needs is an ``EDGE_SE3:QUAT`` of 31 numbers (under 1 KB even at 25 characters a
  number) or a ``FIX`` line of many ids; a longer line is refused, naming it, before it is
  split into fields (a 200 MB line of 10^8 tokens would need GBs of token strings).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from graph_opt.core.base.errors import GraphError

#: The largest ``max_new_vertices_per_candidate`` there is: one candidate of this many new
#: vertices under D, A and E peaks at 0.4 GB (measured on MITb; 10,000 took 3.2 GB).
MAX_NEW_VERTICES_PER_CANDIDATE = 3000


@dataclass(frozen=True)
class Bounds:
    """Largest values an input may hold (see the module's docstring).

    Attributes
    ----------
    max_coordinate
        Largest ``|x|``, ``|y|``, ``|z|`` of a vertex pose or a candidate path point [m].
    max_information
        Largest ``|entry|`` of an information matrix (recorded edges and the model's).
    max_new_vertices_per_candidate
        Most new vertices one candidate's expected graph may add (path length over
        ``node_spacing``), at most :data:`MAX_NEW_VERTICES_PER_CANDIDATE`.
    """

    max_coordinate: float = 1e7
    max_information: float = 1e15
    max_new_vertices_per_candidate: int = 1000

    def __post_init__(self) -> None:
        for name in ('max_coordinate', 'max_information'):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise GraphError(f'{name} must be positive and finite, not {value}')
        most = MAX_NEW_VERTICES_PER_CANDIDATE
        if not 1 <= self.max_new_vertices_per_candidate <= most:
            raise GraphError(
                f'max_new_vertices_per_candidate must be in [1, {most}], not '
                f'{self.max_new_vertices_per_candidate}'
            )


#: Longest line of a g2o file [bytes; characters for text given as a string]: 1 MiB, room
#: for a ``FIX`` line of about 100,000 ids.
MAX_LINE_BYTES = 1 << 20


#: The defaults, as ``config/utility_server.yaml`` has them.
DEFAULT_BOUNDS = Bounds()


def first_over(values: ArrayLike, bound: float) -> int | None:
    """Row of the first of ``values`` (rows of numbers) with an entry beyond ``|bound|``.

    ``NaN`` is not beyond any bound (it is refused as not finite elsewhere).

    Examples
    --------
    >>> first_over(np.array([[1.0, 2.0], [3.0, -1e300]]), 1e7)
    1
    >>> first_over(np.zeros((2, 3)), 1.0) is None
    True
    """
    rows = np.asarray(values, dtype=np.float64)
    if rows.size == 0 or not ((rows > bound).any() or (rows < -bound).any()):
        return None
    over = np.flatnonzero((np.abs(rows.reshape(rows.shape[0], -1)) > bound).any(axis=1))
    return int(over[0]) if over.size else None


def _problem(
    values: ArrayLike, bound: float, what: str, parameter: str, unit: str = ''
) -> tuple[int, str] | None:
    """``(row, 'WHAT v exceeds PARAMETER bound UNIT')`` of the first row beyond ``bound``."""
    row = first_over(values, bound)
    if row is None:
        return None
    worst = float(np.abs(np.asarray(values, dtype=np.float64)[row]).max())
    return row, f'{what} {worst:.3g} exceeds {parameter} {bound:g}{unit}'


def coordinate_problem(values: ArrayLike, bound: float) -> tuple[int, str] | None:
    """``(row, reason)`` of the first row of coordinates beyond ``bound``, else ``None``."""
    return _problem(values, bound, 'coordinate', 'max_coordinate', ' m')


def information_problem(information: ArrayLike, bound: float) -> tuple[int, str] | None:
    """``(index, reason)`` of the first matrix with an entry beyond ``bound``, else ``None``."""
    return _problem(information, bound, 'information entry', 'max_information')


def graph_problem(graph: Any, bounds: Bounds = DEFAULT_BOUNDS) -> str | None:
    """Why a :class:`~graph_opt.core.graph.pose_graph.PoseGraph` is beyond ``bounds``, else
    ``None``.

    The reason names the vertex (by id) or the edge (by its ids).

    Examples
    --------
    >>> from graph_opt.core.graph.pose_graph import Group, PoseGraph
    >>> g = PoseGraph.from_arrays(Group.SE2, [0, 1], [[0, 0, 0], [2e7, 0, 0]], [[0, 1]],
    ...                           [np.eye(3)])
    >>> graph_problem(g)
    'vertex 1: coordinate 2e+07 exceeds max_coordinate 1e+07 m'
    """
    if graph.poses is not None:
        found = coordinate_problem(graph.poses, bounds.max_coordinate)
        if found is not None:
            return f'vertex {int(graph.ids[found[0]])}: {found[1]}'
    found = information_problem(graph.information, bounds.max_information)
    if found is not None:
        i, k = (int(graph.ids[v]) for v in graph.edges[found[0]])
        return f'edge {i} -> {k}: {found[1]}'
    return None
