"""Occupancy grids: floor plans, frontiers, inflation and paths over free space.

Grids are numpy arrays in map_server's convention (row 0 at the origin's y, cells of
``resolution`` metres); nothing here knows of pose graphs or ROS.

May import: ``base``.
"""
