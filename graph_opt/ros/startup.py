"""What ``utility_server`` and ``explorer`` check before and while they start: ``--help``, the
parameters files named on the command line, and parameters given that the node does not have.

Imported without rclpy: :func:`started_node` (each node's ``main``) calls :func:`help_requested`
and :func:`check_params_files` before ``rclpy.init`` (imported there), so ``-h`` prints the
node's usage and a missing or unparsable ``--params-file`` is one line on stderr and exit code 2
(not an ``RCLError`` traceback), and the node warns by name about :func:`unknown_parameters`.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import TypeVar

from graph_opt.core.base.errors import GraphOptError, ParseError
from graph_opt.ros.engine import INPUTS, OUTPUTS
from graph_opt.ros.parameters import PARAMETERS, ParameterSpec

#: Topics the server publishes besides :data:`~graph_opt.ros.engine.OUTPUTS`.
EXTRA_OUTPUTS = (
    ('candidate_utilities/status', 'diagnostic_msgs/msg/DiagnosticArray'),
    ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray'),
)

NodeT = TypeVar('NodeT')

#: Parameters every rclpy node has, or declares when asked (never unknown).
_NODE_PARAMETERS = ('use_sim_time', 'start_type_description_service')


def docs_path() -> str:
    """Where ``docs/utility_server.md`` is: in the source tree, else the installed copy."""
    source = Path(__file__).resolve().parents[2] / 'docs' / 'utility_server.md'
    if source.is_file():
        return str(source)
    try:
        from ament_index_python.packages import get_package_share_directory

        installed = Path(get_package_share_directory('graph_opt')) / 'doc' / 'utility_server.md'
        if installed.is_file():
            return str(installed)
    except Exception:  # no ament index, or the package is not in it
        pass
    return 'docs/utility_server.md in the graph_opt sources'


def usage(program: str = 'utility_server') -> str:
    """The text of ``utility_server --help``: how to run it, its topics and parameters."""
    lines = [
        f'usage: {program} [-h] [--ros-args [-r __ns:=/NS] [-p NAME:=VALUE] '
        '[--params-file FILE] ...]',
        '',
        'Scores candidate paths against the latest pose graph (weighted-Laplacian criteria)',
        'and answers each candidate batch on candidate_utilities, with one final reply per',
        'batch on candidate_utilities/status. Ctrl-C or SIGTERM: exit 0. Invalid start-up',
        'parameters or an unreadable --params-file: one line on stderr, exit 2.',
        '',
        'topics (relative to the node namespace):',
    ]
    for spec in INPUTS.values():
        lines.append(f'  in   {spec.name:<34} {spec.msgtype}')
    for spec in OUTPUTS.values():
        lines.append(f'  out  {spec.name:<34} {spec.msgtype}')
    for name, msgtype in EXTRA_OUTPUTS:
        lines.append(f'  out  {name:<34} {msgtype}')
    lines += ['', 'parameters (name, default, meaning; read-only ones only at start-up):']
    lines += parameter_lines(PARAMETERS)
    lines += ['', f'documentation: {docs_path()}']
    return '\n'.join(lines)


def parameter_lines(specs: Iterable[ParameterSpec]) -> list[str]:
    """Two lines per parameter for a node's ``--help``: name and default, then its meaning
    with its constraints, limits and whether it is read-only."""
    lines = []
    for spec in specs:
        notes = [spec.constraints] if spec.constraints else []
        if spec.limits is not None:
            notes.append(f'{spec.limits[0]:g} to {spec.limits[1]:g}')
        if spec.read_only:
            notes.append('read-only')
        note = f' ({"; ".join(notes)})' if notes else ''
        lines += [f'  {spec.name:<34} {spec.default!r}', f'      {spec.description}{note}']
    return lines


def help_requested(args: Sequence[str]) -> bool:
    """Whether ``-h`` or ``--help`` is among the arguments before ``--ros-args``.

    Examples
    --------
    >>> help_requested(['utility_server', '-h']), help_requested(['x', '--ros-args', '-h'])
    (True, False)
    """
    for arg in args[1:]:
        if arg == '--ros-args':
            return False
        if arg in ('-h', '--help'):
            return True
    return False


def params_files(args: Sequence[str]) -> list[str]:
    """The files named by ``--params-file`` inside ``--ros-args`` sections.

    Examples
    --------
    >>> params_files(['s', '--ros-args', '--params-file', 'a.yaml', '--', '--params-file', 'b'])
    ['a.yaml']
    """
    files = []
    inside = False
    items = list(args[1:])
    for k, arg in enumerate(items):
        if arg == '--ros-args':
            inside = True
        elif arg == '--':
            inside = False
        elif inside and arg == '--params-file' and k + 1 < len(items):
            files.append(items[k + 1])
    return files


def check_params_file(path: str) -> None:
    """Whether ``path`` is a readable YAML mapping, as rcl needs a parameters file to be.

    Raises
    ------
    ParseError
        It cannot be read, is not UTF-8 or YAML, or is not a mapping (naming the file, and
        the line when YAML says which).
    """
    from graph_opt.ros.safe_yaml import load_yaml

    document = load_yaml(path)
    if not isinstance(document, dict):
        raise ParseError(path, None, 'expected a mapping of node names to ros__parameters')
    _check_entries(path, document, [])


def _check_entries(path: str, mapping: dict[object, object], names: list[str]) -> None:
    """Every ``ros__parameters`` is a mapping and every node entry a mapping (rcl refuses
    other files with a multi-line error)."""
    for key, value in mapping.items():
        where = '/'.join([*names, str(key)])
        if key == 'ros__parameters':
            if not isinstance(value, dict):
                raise ParseError(path, None, f'{where}: expected a mapping of parameter names')
        elif isinstance(value, dict):
            _check_entries(path, value, [*names, str(key)])
        else:
            raise ParseError(path, None, f'{where}: expected a node entry with ros__parameters')


def check_params_files(args: Sequence[str]) -> None:
    """:func:`check_params_file` for every ``--params-file`` of the command line."""
    for path in params_files(args):
        check_params_file(path)


def unknown_parameters(given: Iterable[str], declared: Iterable[str]) -> list[str]:
    """Parameters given for this node (``-p``, ``--params-file``) that it does not declare.

    Examples
    --------
    >>> unknown_parameters(['criteria', 'critera', 'use_sim_time', 'qos_overrides./a'],
    ...                    ['criteria'])
    ['critera']
    """
    known = set(declared) | set(_NODE_PARAMETERS)
    return sorted(
        name for name in given if name not in known and not name.startswith('qos_overrides.')
    )


def check_topic_name(parameter: str, topic: str) -> None:
    """Raise ``ValueError`` naming ``parameter`` when ``topic`` is not a valid ROS topic name
    (rclpy would raise a multi-line ``InvalidTopicNameException`` creating its endpoint)."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.validate_topic_name import validate_topic_name

    try:
        validate_topic_name(topic)
    except InvalidTopicNameException as exc:
        why = str(exc).strip().splitlines()[0].removeprefix('Invalid topic name: ').rstrip(':')
        raise ValueError(f'{parameter}: {topic!r} is not a valid topic name: {why}') from None


def started_node(
    args: list[str] | None,
    name: str,
    usage_of: Callable[[str], str],
    make: Callable[[], NodeT],
    invalid: tuple[type[BaseException], ...],
) -> NodeT | int:
    """The node ``make`` builds once the command line ``args`` (default ``sys.argv``) passed,
    or the exit status for ``main`` to return: 0 after printing ``usage_of(program)`` for
    ``-h``; 2 after one line on stderr naming ``name`` for an invalid ``--params-file``,
    arguments rcl refuses, or parameters ``make`` refuses with one of ``invalid``."""
    argv = list(sys.argv if args is None else args)
    if help_requested(argv):
        try:
            print(usage_of(os.path.basename(argv[0]) if argv else name), flush=True)
        except BrokenPipeError:  # `<node> --help | head`: the reader has had enough
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    try:
        check_params_files(argv)
    except GraphOptError as exc:
        print(f'{name}: --params-file {exc}', file=sys.stderr)
        return 2
    import rclpy

    try:
        rclpy.init(args=args)
    except Exception as exc:  # rcl refuses the command line (RCLError): one line, not a trace
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f'{name}: invalid arguments: {first}', file=sys.stderr)
        return 2
    try:
        return make()
    except invalid as exc:
        print(f'{name}: invalid parameters: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
