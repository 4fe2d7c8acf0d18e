"""The one exception tree of graph_opt.

Every error that bad input can cause is a :class:`GraphOptError`; its message names where the
problem is (file and line, topic and field, edge or vertex) and what is wrong, so that the
command line can print it as one line and the node can log it as one warning.
"""

from __future__ import annotations


class GraphOptError(Exception):
    """Base of every error graph_opt raises on purpose."""


class ParseError(GraphOptError):
    """A file could not be read: the message names the file and the line.

    Parameters
    ----------
    source
        The file (or stream) name.
    line
        The 1-based line number, or ``None`` for a problem with the whole file.
    reason
        What is wrong.
    """

    def __init__(self, source: str, line: int | None, reason: str) -> None:
        self.source = source
        self.line = line
        self.reason = reason
        where = source if line is None else f'{source}:{line}'
        super().__init__(f'{where}: {reason}')


class GraphError(GraphOptError):
    """A pose graph is not valid (unknown vertex, non-PSD information, bad shape...)."""


class FrameError(GraphError):
    """A FIM frame was asked for that the graph cannot provide (e.g. no vertex poses)."""


class MessageError(GraphOptError):
    """A ROS message could not be converted: the message names the topic and the field.

    Parameters
    ----------
    topic
        The topic the message came from (or the message type when unknown).
    field
        The offending field, dotted (``layout.dim[1].label``).
    reason
        What is wrong.
    """

    def __init__(self, topic: str, field: str, reason: str) -> None:
        self.topic = topic
        self.field = field
        self.reason = reason
        super().__init__(f'{topic}: {field}: {reason}')


class LimitError(MessageError):
    """A message exceeds a configured resource limit and was refused unprocessed."""


class BagError(GraphOptError):
    """A rosbag2 recording could not be read (missing topic, corrupt data, unknown type)."""


class FrameMismatchError(MessageError):
    """A message is stamped in a coordinate frame other than the one the server works in."""
