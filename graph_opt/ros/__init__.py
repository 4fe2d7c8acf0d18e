"""The ROS 2 side: the only rclpy and message imports of graph_opt.

:mod:`~graph_opt.ros.utility_server` is the node (a thin shell, declared from
:mod:`~graph_opt.ros.parameters`, validated by :mod:`~graph_opt.ros.settings`) around
:class:`~graph_opt.ros.engine.UtilityEngine`, which converts messages
(:mod:`~graph_opt.ros.conversions`, one module per message family, read by field name so that
rosbags' messages work too), scores with :mod:`graph_opt.core` and builds the replies. The
demo's SLAM simulator and planner are :mod:`~graph_opt.ros.demo_slam` and
:mod:`~graph_opt.ros.demo_planner`; :mod:`~graph_opt.ros.playback` publishes a bag onto DDS.
"""
