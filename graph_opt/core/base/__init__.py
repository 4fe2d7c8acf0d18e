"""The foundation of the core: errors, limits, Kiefer means, BLAS threads.

The exception tree, the documented work bounds, Kiefer p-means and the criteria
(eq. 2-7, ``Criterion``, ``Spectrum``), and the BLAS thread policy.

May import: numpy and the standard library only.
"""
