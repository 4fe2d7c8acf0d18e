"""Bags without ROS: reading recordings (rosbags), offline replay through the node's engine.

:func:`~graph_opt.replay.replay.replay` runs a bag through
:class:`~graph_opt.ros.engine.UtilityEngine`, so the utilities are those the live
``utility_server`` publishes. Nothing here imports rclpy; playback onto DDS lives in
:mod:`graph_opt.ros.playback`.
"""
