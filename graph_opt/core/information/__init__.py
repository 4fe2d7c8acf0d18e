"""A graph's information: Y in its frames, L_gamma and its edge weights.

The FIM ``Y = sum E_j (x) Phi_j`` (eq. 29) in the frames of eq. 28, the weighted
Laplacian ``L_gamma`` (eq. 11) and its weights (eq. 41), Laplacians kept across updates, and
the synthetic graphs of the tests and benchmarks.

May import: ``base``, ``graph``, ``linalg``.
"""
