"""How graph_opt's nodes spin until they are told to stop, and stop quietly."""

from __future__ import annotations

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


def spin_until_shutdown(node: Node) -> None:
    """Spin ``node`` until Ctrl-C or SIGTERM, then destroy it and shut rclpy down.

    A signal that shuts the context down while the executor builds its wait set, or during a
    callback (a publisher on an invalid context), makes rclpy raise its internal ``RCLError``
    instead of ``ExternalShutdownException``: such an error is a stop, not a failure, once the
    context is down; any other is raised.
    """
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
