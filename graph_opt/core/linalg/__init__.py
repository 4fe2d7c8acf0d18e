"""Sparse linear algebra of block Laplacians.

Fill-reducing orderings, factorizations (scalar and block), selected inversion,
eigensolvers with bounded cost, the gauge-fixed operator and ``BlockLaplacian``.

May import: ``base``, ``graph``.
"""
