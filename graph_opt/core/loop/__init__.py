"""The closed active-SLAM loop.

The roadmap, the deciding strategies, the revisit simulation and the explore task, the
GTSAM back end (imported lazily) and ATE/RPE map error.

May import: every room of the core but none above it.
"""
