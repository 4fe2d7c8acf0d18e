"""Launch graph_opt's utility_server: ``ros2 launch graph_opt utility_server.launch.py``.

Arguments:

* ``params_file``: the node's parameters (default: the installed
  ``share/graph_opt/config/utility_server.yaml``, every parameter at its default);
* ``namespace``: the node's namespace, which moves every topic (one server per robot);
* ``fastdds_profile``: a Fast DDS XML profile for the server's process, e.g. the installed
  ``config/fastdds_large_graphs.xml`` for graphs of thousands of vertices (give the SLAM node
  the same profile); empty (default) for none;
* ``rviz``: ``true`` to also start RViz with ``rviz/graph_opt.rviz``.

Example: ``ros2 launch graph_opt utility_server.launch.py namespace:=robot1 rviz:=true``.
"""

from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    """The utility_server node (and optionally RViz) with the arguments above."""
    share = get_package_share_directory('graph_opt')
    params_file = LaunchConfiguration('params_file')
    namespace = LaunchConfiguration('namespace')
    fastdds_profile = LaunchConfiguration('fastdds_profile')
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                'params_file',
                default_value=os.path.join(share, 'config', 'utility_server.yaml'),
                description='Parameters file of utility_server',
            ),
            DeclareLaunchArgument(
                'namespace', default_value='', description='Namespace of the node and its topics'
            ),
            DeclareLaunchArgument(
                'fastdds_profile',
                default_value='',
                description='Fast DDS XML profile (FASTRTPS_DEFAULT_PROFILES_FILE); empty: none',
            ),
            DeclareLaunchArgument('rviz', default_value='false', description='Also start RViz'),
            SetEnvironmentVariable(
                'FASTRTPS_DEFAULT_PROFILES_FILE',
                fastdds_profile,
                condition=IfCondition(PythonExpression(["'", fastdds_profile, "' != ''"])),
            ),
            Node(
                package='graph_opt',
                executable='utility_server',
                name='utility_server',
                namespace=namespace,
                parameters=[params_file],
                output='screen',
                emulate_tty=True,
            ),
            Node(
                package='rviz2',
                executable='rviz2',
                namespace=namespace,
                arguments=['-d', os.path.join(share, 'rviz', 'graph_opt.rviz')],
                condition=IfCondition(LaunchConfiguration('rviz')),
            ),
        ]
    )
