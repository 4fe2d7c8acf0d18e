"""How graph_opt's nodes spin until they are told to stop, and stop quietly."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


@contextmanager
def stopped_quietly() -> Iterator[None]:
    """Take Ctrl-C or SIGTERM in the block as a stop, not a failure.

    A signal that shuts the context down while the executor builds its wait set, or during a
    callback (a publisher on an invalid context), makes rclpy raise its internal ``RCLError``
    instead of ``ExternalShutdownException``: such an error is a stop once the context is
    down; any other is raised.
    """
    try:
        yield
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise


def spin_until_shutdown(node: Node) -> None:
    """Spin ``node`` until Ctrl-C or SIGTERM (:func:`stopped_quietly`), then destroy it and
    shut rclpy down."""
    try:
        with stopped_quietly():
            rclpy.spin(node)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
