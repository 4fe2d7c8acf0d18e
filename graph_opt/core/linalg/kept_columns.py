"""Forward-solve columns kept across batches, and the block of the inverse they give.

:class:`~graph_opt.core.linalg.selected_inverse.PartialInverse` gives ``(M^-1)[S, S]`` as
``Y^T Y`` with ``Y = D_R^-1/2 L_RR^-1 E_S`` over the elimination-tree reach ``R`` of ``S``.
A node scores a batch of candidates on every graph update, and while the graph grows on one kept
factorization (:mod:`~graph_opt.core.scoring.grown_scorer`) the batches touch mostly the same old
vertices (the candidates start where the robot is). :class:`KeptColumns` keeps the columns of
``Y`` solved so far, in chunks (one per batch that brought new columns, each over its own reach)
and the Gram matrix of all of them, so a batch pays only for the columns it adds: their solve
over their own reach and their products with the kept chunks on the rows the reaches share
(``y_i`` is zero off the reach of ``i``, so the product over the shared rows is the whole one).

The entries equal those of one solve over the union to rounding (the sums are grouped by chunk);
the store is bounded (:data:`MOST_COLUMNS`, :data:`MOST_ENTRIES`, :data:`MOST_CHUNKS`) and starts
over when a batch would pass a bound.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from graph_opt.core.base.blas import one_blas_thread
from graph_opt.core.graph.pose_graph import FloatArray, IntArray

#: Most columns kept (their Gram matrix: 8 MB).
MOST_COLUMNS = 1024
#: Most entries of the kept chunks together (24 MB).
MOST_ENTRIES = 3_000_000
#: Most chunks kept (each new one is multiplied with every kept one).
MOST_CHUNKS = 48


@dataclass
class KeptColumns:
    """Columns ``y_i`` of forward solves with one factor, and their Gram matrix.

    Parameters
    ----------
    size
        Rows of the factor (columns are named by their position in the factored order).
    """

    size: int
    _slot: IntArray = field(init=False, repr=False)
    _chunks: list[tuple[IntArray, FloatArray, IntArray]] = field(
        init=False, repr=False, default_factory=list
    )
    _gram: FloatArray | None = field(init=False, repr=False, default=None)
    _count: int = field(init=False, default=0)
    _entries: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        self._slot = np.full(self.size, -1, dtype=np.int64)

    def missing(self, columns: IntArray) -> IntArray:
        """The sorted distinct ``columns`` not kept."""
        return np.unique(columns[self._slot[columns] < 0])

    def fits(self, columns: int, entries: int) -> bool:
        """Whether a chunk of ``columns`` columns and ``entries`` entries fits beside the kept
        ones (else :meth:`clear` first, or do not keep it when it does not fit alone)."""
        return (
            self._count + columns <= MOST_COLUMNS
            and self._entries + entries <= MOST_ENTRIES
            and len(self._chunks) < MOST_CHUNKS
        )

    def clear(self) -> None:
        """Forget every kept column."""
        self._slot[:] = -1
        self._chunks.clear()
        self._count = self._entries = 0

    def add(self, columns: IntArray, reach: IntArray, scaled: FloatArray) -> None:
        """Keep ``scaled`` (``(len(reach), len(columns))``: the columns ``y_i`` of ``columns``
        over their sorted ``reach``) and their products with the kept columns."""
        m, start = columns.size, self._count
        slots = np.arange(start, start + m)
        gram = self._gram
        if gram is None:
            # Reserved whole and left unwritten: only the entries of kept columns are ever
            # written and read, so its pages are touched as columns come (a doubled copy cost
            # 19 ms of page faults on this kind of VM, at 512 columns).
            self._gram = gram = np.empty((MOST_COLUMNS, MOST_COLUMNS))
        new = slice(start, start + m)
        position = np.full(self.size, -1, dtype=np.int64)
        position[reach] = np.arange(reach.size)
        with one_blas_thread():
            gram[new, new] = scaled.T @ scaled
            for rows, kept, kept_slots in self._chunks:
                at = position[rows]
                there = np.flatnonzero(at >= 0)
                cross = scaled[at[there]].T @ kept[there]  # zeros when no row is shared
                gram[new, kept_slots] = cross
                gram[kept_slots, new] = cross.T
        self._chunks.append((reach, scaled, slots))
        self._slot[columns] = slots
        self._count += m
        self._entries += scaled.size

    def block(self, columns: IntArray) -> FloatArray:
        """``Y_S^T Y_S`` of kept ``columns`` (every one kept), in their order."""
        slots = self._slot[columns]
        assert self._gram is not None
        return np.asarray(self._gram[np.ix_(slots, slots)])
